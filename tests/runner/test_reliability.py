"""Reliability (issue 17): interrupts and termination of ``flexrobot run``, checks before the run,
hostile inputs refused with one clear line, and a journal that survives a torn tail.

Every hostile case asserts the outcome contract (:mod:`flexrobot.runner.outcome`): exit 2 for
bad input found before the run, 1 for a failure during it, one line naming the file, field or
component and the value, no traceback, and no result file that looks complete.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flexrobot.cli import main
from flexrobot.runner import outcome
from flexrobot.runner.sspwriter import Comp

R = "Real"
MOCKS = Path(__file__).parent / "mocks"


# --------------------------------------------------------------------------- helpers
@pytest.fixture(scope="module")
def slow_fmu(tmp_path_factory) -> Path:
    """The mock whose do_step sleeps ``delay`` s (a signal then arrives inside the FMU's code)."""
    from pythonfmu.builder import FmuBuilder

    out = tmp_path_factory.mktemp("slow_fmu")
    return Path(FmuBuilder.build_FMU(MOCKS / "flexrobot_mock_slow.py", dest=out))


def slow_scene(tmp_path, mock_fmus, slow_fmu, delay: float, stop: float = 100.0, name: str = "slow"):
    """src -> slow (y = u + 1 after sleeping ``delay`` s per step), h = 0.01 s."""
    from flexrobot.runner.sspwriter import write_scene

    folder = tmp_path / name
    write_scene(folder, name, fmus={"resources/source.fmu": mock_fmus["source"], "resources/slow.fmu": slow_fmu},
                base_step=0.01, stop=stop,
                components=[Comp("src", "resources/source.fmu", outputs={"y": R}),
                            Comp("slow", "resources/slow.fmu", inputs={"u": R}, outputs={"y": R},
                                 params={"delay": delay})],
                connections=[("src", "y", "slow", "u")])
    return folder


def basic(scene, name="basic", **kw):
    kw.setdefault("base_step", 0.1)
    kw.setdefault("stop", 1.0)
    return scene(name, components=[Comp("src", "resources/source.fmu", outputs={"y": R}, params={"offset": 2.0}),
                                   Comp("gain", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R},
                                        params={"k": 3.0})],
                 connections=[("src", "y", "gain", "u")], **kw)


def cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_clean_error(code, err, expected_code, *needles, out_dir: Path | None = None):
    """The hostile-input contract: exit code, one clear line with the needles, no traceback,
    nothing that looks like a complete result."""
    assert code == expected_code, err
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.startswith("flexrobot: error:")]
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    if out_dir is not None and out_dir.exists():
        assert not [p for p in out_dir.iterdir() if p.name.endswith(".csv")], list(out_dir.iterdir())


def _env(tmpdir: Path) -> dict:
    env = dict(os.environ)
    env["TMPDIR"] = str(tmpdir)
    env.pop("PYTHONWARNINGS", None)
    return env


def _start_run(folder: Path, out: Path, tmpdir: Path, *extra) -> subprocess.Popen:
    tmpdir.mkdir(exist_ok=True)
    return subprocess.Popen([sys.executable, "-m", "flexrobot", "run", str(folder), "--out", str(out),
                             "--quiet", *extra], env=_env(tmpdir), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_stepping(proc: subprocess.Popen, tmpdir: Path, timeout: float = 90.0) -> None:
    """Wait until the run has extracted its FMUs (fmpy's ``tmp*`` folders in TMPDIR)."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        assert proc.poll() is None, proc.communicate()
        if [p for p in tmpdir.iterdir() if p.name.startswith("tmp")]:
            return
        time.sleep(0.05)
    raise AssertionError("the run never extracted its FMUs")


# --------------------------------------------------------------------------- 1. interrupts
def test_a_stop_request_ends_the_loop_between_macro_steps_with_the_rows_so_far(scene):
    """In process: a request made during the run ends it before the next macro step, rows 0..k kept."""
    from flexrobot.runner.algorithm import STOP, simulate
    from flexrobot.runner.api import load_scene, open_scene
    from flexrobot.runner.execution import Execution

    with open_scene(basic(scene, stop=10.0)) as ref:
        s = load_scene(ref)
    calls = []

    def progress(k):
        calls.append(k)
        STOP.request(KeyboardInterrupt())

    try:
        with Execution(s) as ex, pytest.raises(KeyboardInterrupt) as info:
            simulate(s, ex, record=[("gain", "y")], progress=progress, chunk=7)
    finally:
        STOP.clear()
    assert calls == [7]  # the loop stopped right after the first chunk of 7 macro steps
    part = info.value.partial
    assert part.steps == 7 and len(part.time) == 8 and info.value.t == pytest.approx(0.7)
    np.testing.assert_array_equal(part.columns[0][1:], 3.0 * 2.0)  # gain.y = k * offset


def _check_interrupted(proc, out: Path, tmpdir: Path, code: int, scene_name: str, cause: str):
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr, stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == [f"{scene_name}.csv.partial", f"{scene_name}.json"], names  # no complete-looking .csv
    head = outcome.read_partial_header(out / f"{scene_name}.csv.partial")
    assert head["status"] == "interrupted" and cause in head["cause"]
    rows = np.loadtxt(out / f"{scene_name}.csv.partial", delimiter=",", skiprows=2, ndmin=2)
    summary = json.loads((out / f"{scene_name}.json").read_text())
    assert summary["status"] == "interrupted" and summary["steps_done"] == len(rows) - 1
    assert head["t_fail_s"] == pytest.approx(rows[-1, 0] + 0.01 if len(rows) > 1 else 0.0, abs=0.011)
    assert list(tmpdir.iterdir()) == []  # no extracted FMU, no scene folder left in TMPDIR
    return rows, stderr


@pytest.mark.parametrize("sig, code, cause", [(signal.SIGINT, 130, "interrupted (SIGINT)"),
                                              (signal.SIGTERM, 143, "terminated (signal 15)")])
def test_a_signal_during_the_run_stops_it_between_steps(mock_fmus, slow_fmu, tmp_path, sig, code, cause):
    """SIGINT -> 130, SIGTERM -> 143: the rows so far in .csv.partial, status interrupted, TMPDIR clean.

    The FMU sleeps inside its own do_step, where an exception raised by a signal handler would
    become fmi2Fatal (exit 1, "component failed"): the handler only sets a flag.
    """
    folder = slow_scene(tmp_path, mock_fmus, slow_fmu, delay=0.002)
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    proc = _start_run(folder, out, tmpdir)
    _wait_stepping(proc, tmpdir)
    time.sleep(1.0)
    proc.send_signal(sig)
    rows, stderr = _check_interrupted(proc, out, tmpdir, code, "slow", cause)
    assert len(rows) > 5 and np.all(rows[1:, 2] == 2.0)  # slow.y = src.y + 1 = 2 from row 1 on
    assert "stopping before the next macro step" in stderr


def test_a_second_ctrl_c_aborts_at_once(mock_fmus, slow_fmu, tmp_path):
    """Each step sleeps 30 s: the first Ctrl-C waits for the step, the second aborts it (exit 130)."""
    folder = slow_scene(tmp_path, mock_fmus, slow_fmu, delay=30.0)
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    proc = _start_run(folder, out, tmpdir)
    _wait_stepping(proc, tmpdir)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.5)
    assert proc.poll() is None  # still in the first 30-s step
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    rows, _ = _check_interrupted(proc, out, tmpdir, 130, "slow", "interrupted (SIGINT)")
    assert time.monotonic() - t0 < 20.0  # not after the 30-s step
    assert len(rows) == 1  # only row 0 (after initialization)


def test_a_signal_before_the_simulation_leaves_nothing(scene, tmp_path):
    """SIGTERM while loading (no FMU stepping yet): exit 143, no result files, TMPDIR clean."""
    folder = basic(scene)
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    tmpdir.mkdir()
    proc = subprocess.Popen([sys.executable, "-c",
                             "import os, signal, sys\n"
                             "from flexrobot.runner import api\n"
                             "real = api.load_scene\n"
                             "def load(*a, **k):\n"
                             "    os.kill(os.getpid(), signal.SIGTERM)\n"
                             "    return real(*a, **k)\n"
                             "api.load_scene = load\n"
                             "from flexrobot.cli import main\n"
                             "sys.exit(main(sys.argv[1:]))\n",
                             "run", str(folder), "--out", str(out), "--quiet"],
                            env=_env(tmpdir), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr
    assert not out.exists() or list(out.iterdir()) == []
    assert list(tmpdir.iterdir()) == []
