"""Child processes of the reliability tests, found by their TMPDIR: each test runs its flexrobot
command with TMPDIR in a folder of its own, so whatever that command left alive (a sweep's
workers, an isolated run's child) can be listed afterwards. Shared by tests/runner."""

from __future__ import annotations

import os
from pathlib import Path


def env_with_tmpdir(tmpdir: Path) -> dict:
    """This process's environment with TMPDIR = ``tmpdir`` (created) and no PYTHONWARNINGS."""
    tmpdir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    env["TMPDIR"] = str(tmpdir)
    env.pop("PYTHONWARNINGS", None)
    return env


def live_in(tmpdir: Path) -> list[int]:
    """Live processes (zombies aside) whose TMPDIR lies in ``tmpdir``."""
    root, found = str(tmpdir), []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            env = (d / "environ").read_bytes().split(b"\0")
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z" and any(e.startswith(b"TMPDIR=") and e[7:].decode(errors="replace").startswith(root)
                                for e in env):
            found.append(int(d.name))
    return found
