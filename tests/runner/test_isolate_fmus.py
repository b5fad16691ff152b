"""Issue 17 §2, last bullet: ``flexrobot run --isolate-fmus`` runs each FMU in its own worker process
(:mod:`flexrobot.runner.remote`).

- The results are those of a run with every FMU in one process, bit for bit.
- A component that segfaults takes only its worker with it: exit 1, one line naming the
  component, the FMI call and the time, and (unlike the default) the rows so far in
  ``<scene>.csv.partial``; no process and nothing in TMPDIR is left.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flexrobot.runner.sspwriter import Comp, write_scene
from _procs import env_with_tmpdir as _env, live_in as _live_in

R = "Real"
MOCKS = Path(__file__).parent / "mocks"


@pytest.fixture(scope="module")
def segfault_fmu(tmp_path_factory) -> Path:
    from pythonfmu.builder import FmuBuilder

    return Path(FmuBuilder.build_FMU(MOCKS / "flexrobot_mock_segfault.py", dest=tmp_path_factory.mktemp("seg")))


def _run(folder: Path, out: Path, tmpdir: Path, *extra) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flexrobot", "run", str(folder), "--out", str(out), "--quiet",
                           *extra], env=_env(tmpdir), capture_output=True, text=True, timeout=180)


def test_isolated_fmus_give_the_results_of_one_process_bit_for_bit(scene, tmp_path):
    folder = scene(name="ch", base_step=0.1, stop=1.0,
                   components=[Comp("src", "resources/source.fmu", outputs={"y": R}, params={"slope": 0.7}),
                               Comp("g1", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R}, params={"k": 3.0}),
                               Comp("g2", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R},
                                    params={"k": -0.25})],
                   connections=[("src", "y", "g1", "u"), ("g1", "y", "g2", "u")])
    tmpdir = tmp_path / "tmp"
    a = _run(folder, tmp_path / "a", tmpdir, "--in-process")
    b = _run(folder, tmp_path / "b", tmpdir, "--isolate-fmus")
    assert a.returncode == 0 and b.returncode == 0, (a.stderr, b.stderr)
    ca, cb = (tmp_path / "a" / "ch.csv").read_bytes(), (tmp_path / "b" / "ch.csv").read_bytes()
    assert ca == cb
    rows = np.loadtxt(tmp_path / "b" / "ch.csv", delimiter=",", skiprows=1, ndmin=2)
    assert len(rows) == 11 and np.any(rows[1:, 1:] != 0.0)
    assert list(tmpdir.iterdir()) == [] and _live_in(tmpdir) == []


@pytest.mark.parametrize("in_process", [False, True])
def test_a_segfaulting_component_keeps_the_rows_so_far_with_isolated_fmus(tmp_path, mock_fmus, segfault_fmu,
                                                                           in_process):
    """SIGSEGV in the component's fmi2DoStep at t = 0.5 s: its worker dies, the master reports it and
    keeps rows 0..5 (the default run child would have died with it: no rows)."""
    folder = tmp_path / "bad"
    write_scene(folder, "bad", fmus={"resources/source.fmu": mock_fmus["source"], "resources/bad.fmu": segfault_fmu},
                base_step=0.1, stop=1.0,
                components=[Comp("src", "resources/source.fmu", outputs={"y": R}),
                            Comp("bad", "resources/bad.fmu", inputs={"u": R}, outputs={"y": R})],
                connections=[("src", "y", "bad", "u")])
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    p = _run(folder, out, tmpdir, "--isolate-fmus", *(["--in-process"] if in_process else []))
    assert p.returncode == 1, p.stderr
    assert "Traceback" not in p.stderr, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("flexrobot: error:")]
    assert len(lines) == 1, p.stderr
    assert "component 'bad' crashed with SIGSEGV (signal 11) in fmi2DoStep at t = 0.5 s" in lines[0], lines[0]
    names = sorted(x.name for x in out.iterdir())
    assert names == ["bad.csv.partial", "bad.json"], names  # nothing that looks complete
    rows = np.loadtxt(out / "bad.csv.partial", delimiter=",", skiprows=2, ndmin=2)
    assert rows[-1, 0] == pytest.approx(0.5) and len(rows) == 6  # rows 0..5: the step from 0.5 s failed
    summary = json.loads((out / "bad.json").read_text())
    assert summary["status"] == "failed" and summary["component"] == "bad" and summary["t_fail_s"] == 0.5
    assert list(tmpdir.iterdir()) == [] and _live_in(tmpdir) == []


def test_ctrl_c_to_the_process_group_of_an_isolated_fmus_run_is_the_masters(tmp_path, mock_fmus):
    """SIGINT to the whole group (a terminal's Ctrl-C): the FMU workers ignore it, the master stops
    between macro steps: exit 130, the rows so far, no traceback, no process left."""
    import signal
    import time

    from pythonfmu.builder import FmuBuilder

    slow = Path(FmuBuilder.build_FMU(MOCKS / "flexrobot_mock_slow.py", dest=tmp_path))
    folder = tmp_path / "slow"
    write_scene(folder, "slow", fmus={"resources/source.fmu": mock_fmus["source"], "resources/slow.fmu": slow},
                base_step=0.01, stop=100.0,
                components=[Comp("src", "resources/source.fmu", outputs={"y": R}),
                            Comp("slow", "resources/slow.fmu", inputs={"u": R}, outputs={"y": R},
                                 params={"delay": 0.002})],
                connections=[("src", "y", "slow", "u")])
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    proc = subprocess.Popen([sys.executable, "-m", "flexrobot", "run", str(folder), "--out", str(out), "--quiet",
                             "--isolate-fmus"], env=_env(tmpdir), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    t_end = time.monotonic() + 90
    while len(_live_in(tmpdir)) < 4 and time.monotonic() < t_end:  # parent, run child, two FMU workers
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr, stderr
    assert sorted(x.name for x in out.iterdir()) == ["slow.csv.partial", "slow.json"]
    assert json.loads((out / "slow.json").read_text())["status"] == "interrupted"
    rows = np.loadtxt(out / "slow.csv.partial", delimiter=",", skiprows=2, ndmin=2)
    assert len(rows) > 5
    t_end = time.monotonic() + 10
    while _live_in(tmpdir) and time.monotonic() < t_end:
        time.sleep(0.1)
    assert _live_in(tmpdir) == [] and list(tmpdir.iterdir()) == []
