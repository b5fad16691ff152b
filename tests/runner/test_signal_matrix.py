"""Issue 17, the signal matrix: ``flexrobot sweep`` in a subprocess gets SIGINT, SIGTERM or SIGKILL
mid-sweep; then the exit code, the files left, the processes left, and a resume that must be
bit-identical to an uninterrupted sweep (the journal's records and ``sweep.csv``, ignoring wall
times).

The cells covered elsewhere: ``run`` x SIGINT/SIGTERM (``test_reliability.py``: 130/143, the rows
so far in ``.csv.partial``, TMPDIR clean), ``run`` x SIGKILL (``test_isolation.py``: the child dies
with the parent, the next run removes the stale folder), in-process ``sweep`` x SIGINT/SIGTERM
(``test_reliability.py``: the interrupted point is not journalled, a resume runs it) and the
pool's workers after a SIGKILL (``test_isolation.py``). Here: the process pool x SIGINT, SIGTERM,
SIGKILL and the in-process sweep x SIGKILL, each with the bit-identical resume.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flexrobot.runner import isolation
from flexrobot.runner.sspwriter import Comp, write_scene
from _procs import env_with_tmpdir as _env, live_in as _live_in

R = "Real"
MOCKS = Path(__file__).parent / "mocks"
GRID = ["--grid", "slow.delay=0.005,0.01,0.015,0.02", "--grid", "src.slope=1,-0.5"]


@pytest.fixture(scope="module")
def matrix_scene(tmp_path_factory, mock_fmus):
    """src (y = slope t) -> slow (y = u + 1, sleeping ``delay`` s per step), 2 s at h = 0.1 s,
    with the runner's summary metrics of slow.y (final, peak, RMS)."""
    from pythonfmu.builder import FmuBuilder

    root = tmp_path_factory.mktemp("matrix")
    slow = Path(FmuBuilder.build_FMU(MOCKS / "flexrobot_mock_slow.py", dest=root))
    folder = root / "mx"
    write_scene(folder, "mx", fmus={"resources/source.fmu": mock_fmus["source"], "resources/slow.fmu": slow},
                base_step=0.1, stop=2.0,
                components=[Comp("src", "resources/source.fmu", outputs={"y": R}, params={"slope": 1.0}),
                            Comp("slow", "resources/slow.fmu", inputs={"u": R}, outputs={"y": R})],
                connections=[("src", "y", "slow", "u")],
                metrics={"module": "flexrobot.runner.sweep_metrics", "function": "summary", "record": "slow.y"})
    return folder


def _argv(folder: Path, out: Path, workers: int) -> list[str]:
    return [sys.executable, "-m", "flexrobot", "sweep", str(folder), *GRID, "--workers", str(workers),
            "--out", str(out), "--quiet"]


def _records(out: Path) -> list[dict]:
    text = (out / "sweep.jsonl").read_text(encoding="utf-8") if (out / "sweep.jsonl").exists() else ""
    assert text == "" or text.endswith("\n")
    return [json.loads(ln) for ln in text.splitlines()]


def _without_wall(recs: list[dict]) -> dict[str, dict]:
    out = {}
    for r in recs:
        key = json.dumps(sorted(r["point"].items()))
        assert key not in out, f"point journalled twice: {key}"
        out[key] = {k: v for k, v in r.items() if k != "wall_s"}
    return out


def _csv_without_wall(path: Path) -> list[str]:
    lines = path.read_text().splitlines()
    i = lines[0].split(",").index("wall_s")
    return [",".join(c for j, c in enumerate(ln.split(",")) if j != i) for ln in lines]


@pytest.fixture(scope="module")
def reference(matrix_scene, tmp_path_factory):
    """The uninterrupted sweep (in this process's interpreter, --workers 1)."""
    root = tmp_path_factory.mktemp("ref")
    out = root / "out"
    p = subprocess.run(_argv(matrix_scene, out, 1), env=_env(root / "tmp"), capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    recs = _records(out)
    assert len(recs) == 8 and all(r["status"] == "ok" for r in recs)
    return _without_wall(recs), _csv_without_wall(out / "sweep.csv")


#: (workers, signal, exit code, to the whole process group: a Ctrl-C in a terminal)
CELLS = [(2, signal.SIGINT, 130, False), (2, signal.SIGINT, 130, True), (2, signal.SIGTERM, 143, False),
         (2, signal.SIGKILL, -9, False), (1, signal.SIGKILL, -9, False)]


@pytest.mark.parametrize("workers, sig, code, group", CELLS,
                         ids=[f"workers{w}-{signal.Signals(s).name}{'-group' if g else ''}" for w, s, _, g in CELLS])
def test_a_signalled_sweep_leaves_only_whole_records_and_resumes_bit_identical(matrix_scene, reference, tmp_path,
                                                                               workers, sig, code, group):
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    proc = subprocess.Popen(_argv(matrix_scene, out, workers), env=_env(tmpdir), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=group)
    t_end = time.monotonic() + 120
    while len(_records(out)) < 1 and time.monotonic() < t_end:  # mid-sweep: one point journalled
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    if group:  # the workers get it too: they ignore it (the parent owns the interrupt)
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr, stderr
    t_end = time.monotonic() + 10  # a SIGKILLed parent's workers get their SIGKILL from the kernel
    while _live_in(tmpdir) and time.monotonic() < t_end:
        time.sleep(0.1)
    assert _live_in(tmpdir) == []  # no orphaned worker
    recs = _records(out)
    assert 1 <= len(recs) < 8
    assert all(r["status"] == "ok" for r in recs)  # an interrupted point is never a (failed) result
    ref_recs, ref_csv = reference
    got = _without_wall(recs)
    assert all(got[k] == ref_recs[k] for k in got)  # the journalled points are already the reference's
    if sig == signal.SIGKILL:  # nobody could clean: the next run's remove_stale does
        isolation.remove_stale(tmpdir)
    assert list(tmpdir.iterdir()) == []
    p = subprocess.run(_argv(matrix_scene, out, workers), env=_env(tmpdir), capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    assert _without_wall(_records(out)) == ref_recs  # every point once, bit for bit
    assert _csv_without_wall(out / "sweep.csv") == ref_csv
    assert list(tmpdir.iterdir()) == [] and _live_in(tmpdir) == []
