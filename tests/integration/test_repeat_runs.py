"""Clean teardown (issue 13 item 3): 20 runs of ``flexrobot run maneuver --stop 0.05`` in
subprocesses all exit 0. A heap corruption at interpreter exit (glibc ``corrupted
double-linked list``, rc 134) is timing-dependent, so one run proves nothing: this repeats it.
Runs in CI (marked integration, not slow); two at a time, the budget is 2 minutes in all (the
wall time is printed, not asserted; the per-run timeout only guards against a hang)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

pytestmark = pytest.mark.integration
RUNS = 20


def test_twenty_runs_of_maneuver_exit_0(tmp_path, capsys):
    from flexrobot.build import ensure_built
    from flexrobot.runner.structure import parse_scene
    from flexrobot.runner.scenes import resolve_scene

    for c in parse_scene(resolve_scene("maneuver")).components:      # build once, not in the runs
        ensure_built(os.path.splitext(os.path.basename(c.source))[0])
    env = dict(os.environ, MPLBACKEND="Agg")

    def one(i: int):
        cmd = [sys.executable, "-m", "flexrobot", "run", "maneuver", "--stop", "0.05", "--quiet",
               "--out", str(tmp_path / f"run{i}")]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
        return p.returncode, p.stderr[-2000:]

    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(one, range(RUNS)))
    wall = time.perf_counter() - t0
    codes = [rc for rc, _ in results]
    with capsys.disabled():
        print(f"\n{RUNS} runs of 'flexrobot run maneuver --stop 0.05', 2 at a time: exit codes {codes}, "
              f"{wall:.1f} s wall in all, load average {os.getloadavg()[0]:.1f}")
    bad = [(i, rc, err) for i, (rc, err) in enumerate(results) if rc != 0]
    assert not bad, f"{len(bad)} of {RUNS} runs failed; first: run {bad[0][0]} rc {bad[0][1]}:\n{bad[0][2]}"
    for i in range(RUNS):
        assert (tmp_path / f"run{i}" / "maneuver.csv").is_file()
