"""Issue 17 §2: ``flexrobot run`` simulates in a child process (:mod:`flexrobot.runner.isolation`).

A component that hangs in ``fmi2DoStep`` or segfaults gives, with default options, exit 1 and
one line naming the component, the FMI call and the time; TMPDIR is left empty, no result file
looks complete, and no process survives. Every run here is a ``python -m flexrobot run``
subprocess (the command line is the contract), with TMPDIR set to a folder of the test.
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

from flexrobot.runner import isolation, outcome
from flexrobot.runner.sspwriter import Comp, write_scene
from _procs import env_with_tmpdir as _env, live_in

R = "Real"
MOCKS = Path(__file__).parent / "mocks"


@pytest.fixture(scope="module")
def bad_fmus(tmp_path_factory) -> dict[str, Path]:
    from pythonfmu.builder import FmuBuilder

    out = tmp_path_factory.mktemp("bad_fmus")
    return {k: Path(FmuBuilder.build_FMU(MOCKS / f"flexrobot_mock_{k}.py", dest=out))
            for k in ("hanging", "segfault", "slow")}


def bad_scene(tmp_path, mock_fmus, bad_fmus, kind: str, name: str = "bad", params=None, stop: float = 1.0,
              **kw) -> Path:
    """src -> bad (the ``kind`` mock: y = u until it hangs or crashes at t = 0.5 s), h = 0.1 s."""
    folder = tmp_path / name
    write_scene(folder, name, fmus={"resources/source.fmu": mock_fmus["source"], "resources/bad.fmu": bad_fmus[kind]},
                base_step=0.1, stop=stop,
                components=[Comp("src", "resources/source.fmu", outputs={"y": R}),
                            Comp("bad", "resources/bad.fmu", inputs={"u": R}, outputs={"y": R}, params=params or {})],
                connections=[("src", "y", "bad", "u")], **kw)
    return folder


def run(folder: Path, out: Path, tmpdir: Path, *extra, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flexrobot", "run", str(folder), "--out", str(out), "--quiet",
                           *map(str, extra)], env=_env(tmpdir), capture_output=True, text=True, timeout=timeout)


def start(folder: Path, out: Path, tmpdir: Path, *extra) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "flexrobot", "run", str(folder), "--out", str(out), "--quiet",
                             *map(str, extra)], env=_env(tmpdir), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def survivors(tmpdir: Path) -> list[int]:
    """Live processes (other than this one) whose TMPDIR lies in ``tmpdir``: the runs started
    here and their children (the isolated child's TMPDIR is its run folder inside ``tmpdir``).
    psutil when installed, else /proc; zombies (dead, not yet reaped) do not count."""
    root, found = str(tmpdir), []
    try:
        import psutil
    except ImportError:  # pragma: no cover - psutil is a test dependency here
        psutil = None
    if psutil is not None:
        for p in psutil.process_iter():
            try:
                if p.pid == os.getpid() or p.status() == psutil.STATUS_ZOMBIE:
                    continue
                if p.environ().get("TMPDIR", "").startswith(root):
                    found.append(p.pid)
            except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
                continue
        return found
    return live_in(tmpdir)


def assert_one_line(p, code: int, *needles) -> str:
    assert p.returncode == code, p.stderr
    assert "Traceback" not in p.stderr, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("flexrobot: error:")]
    assert len(lines) == 1, p.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def assert_clean(out: Path, tmpdir: Path, scene: str, partial: bool):
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([f"{scene}.json"] + ([f"{scene}.csv.partial"] if partial else [])), names
    summary = json.loads((out / f"{scene}.json").read_text())
    assert summary["status"] == "failed" and summary["component"] == "bad" and summary["t_fail_s"] == 0.5
    assert list(tmpdir.iterdir()) == []
    assert survivors(tmpdir) == []
    return summary


def wait_stepping(proc: subprocess.Popen, tmpdir: Path, timeout: float = 90.0) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        assert proc.poll() is None, proc.communicate()
        if list(tmpdir.glob("flexrobot-run-*/flexrobot-fmu-*")):
            return
        time.sleep(0.05)
    raise AssertionError("the run never extracted its FMUs")


# --------------------------------------------------------------------------- crash
def test_a_segfaulting_component_is_one_line_exit_1_and_leaves_nothing(tmp_path, mock_fmus, bad_fmus):
    """Default options: exit 1 (not 139), the line names component, call and time; a complete
    CSV of an earlier run is removed (the rows of this one died with the child)."""
    folder = bad_scene(tmp_path, mock_fmus, bad_fmus, "segfault", params={"crash_at": 5.0})
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    assert run(folder, out, tmpdir).returncode == 0  # crash_at after the stop time: a complete run
    assert (out / "bad.csv").exists()
    folder = bad_scene(tmp_path, mock_fmus, bad_fmus, "segfault")
    p = run(folder, out, tmpdir)
    assert_one_line(p, 1, "component 'bad'", "SIGSEGV", "fmi2DoStep", "t = 0.5 s")
    summary = assert_clean(out, tmpdir, "bad", partial=False)
    assert "SIGSEGV" in summary["error"]


def test_a_crash_with_json_prints_the_failed_status_object(tmp_path, mock_fmus, bad_fmus):
    folder = bad_scene(tmp_path, mock_fmus, bad_fmus, "segfault")
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    p = run(folder, out, tmpdir, "--json")
    assert p.returncode == 1
    status = json.loads(p.stdout)
    assert status["status"] == "failed" and status["component"] == "bad" and status["t_fail_s"] == 0.5
    assert list(tmpdir.iterdir()) == []


# --------------------------------------------------------------------------- hang
def test_a_hung_component_times_out_with_the_rows_so_far(tmp_path, mock_fmus, bad_fmus):
    """The child's handler breaks the blocked call: exit 1, rows 0..5 in .csv.partial."""
    folder = bad_scene(tmp_path, mock_fmus, bad_fmus, "hanging")
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    t0 = time.monotonic()
    p = run(folder, out, tmpdir, "--step-timeout", 1)
    assert time.monotonic() - t0 < 60
    assert_one_line(p, 1, "component 'bad'", "fmi2DoStep", "t = 0.5 s", "step timeout of 1 s", "--step-timeout")
    assert_clean(out, tmpdir, "bad", partial=True)
    head = outcome.read_partial_header(out / "bad.csv.partial")
    assert head["status"] == "failed" and head["t_fail_s"] == 0.5
    rows = np.loadtxt(out / "bad.csv.partial", delimiter=",", skiprows=2, ndmin=2)
    np.testing.assert_allclose(rows[:, 0], np.arange(6) * 0.1, atol=1e-12)  # rows 0..5 complete


def test_a_component_stuck_with_signals_blocked_is_killed_after_the_grace(tmp_path, mock_fmus, bad_fmus):
    """A call that never gives control back to Python: the parent kills the child; no rows."""
    folder = bad_scene(tmp_path, mock_fmus, bad_fmus, "hanging", params={"block_signals": 1})
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    t0 = time.monotonic()
    p = run(folder, out, tmpdir, "--step-timeout", 1)
    assert time.monotonic() - t0 < 60
    assert_one_line(p, 1, "component 'bad'", "fmi2DoStep", "t = 0.5 s", "killed")
    assert_clean(out, tmpdir, "bad", partial=False)


def test_the_scene_sets_the_step_timeout_by_an_ssd_annotation(tmp_path, mock_fmus, bad_fmus):
    """Default options: the scene's flexrobot:StepTimeout applies (and is named)."""
    folder = bad_scene(tmp_path, mock_fmus, bad_fmus, "hanging", step_timeout=1.0)
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    p = run(folder, out, tmpdir)
    assert_one_line(p, 1, "component 'bad'", "fmi2DoStep", "t = 0.5 s", "1 s (flexrobot:StepTimeout)")
    assert_clean(out, tmpdir, "bad", partial=True)


@pytest.mark.parametrize("bad", ["abc", "-1", "nan", "inf"])
def test_a_bad_step_timeout_annotation_is_refused(tmp_path, mock_fmus, bad_fmus, bad):
    folder = bad_scene(tmp_path, mock_fmus, bad_fmus, "hanging", step_timeout=bad)
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    p = run(folder, out, tmpdir)
    assert_one_line(p, 2, "flexrobot:StepTimeout", f"seconds={bad!r}")
    assert list(tmpdir.iterdir()) == [] and not list(out.glob("*.csv"))
    from flexrobot.runner.api import validate_path

    assert any("StepTimeout" in pr for pr in validate_path(folder))


def test_the_step_timeout_default_is_finite_and_the_option_overrides_the_scene(tmp_path, mock_fmus, bad_fmus):
    from argparse import Namespace

    from flexrobot.runner.api import load_scene, open_scene

    with open_scene(bad_scene(tmp_path, mock_fmus, bad_fmus, "hanging", name="plain")) as ref:
        plain = load_scene(ref)
    with open_scene(bad_scene(tmp_path, mock_fmus, bad_fmus, "hanging", name="annotated", step_timeout=7)) as ref:
        annotated = load_scene(ref)
    assert isolation.step_timeout(Namespace(step_timeout=None), plain) == (30.0, "default")
    assert isolation.step_timeout(Namespace(step_timeout=None), annotated) == (7.0, "flexrobot:StepTimeout")
    assert isolation.step_timeout(Namespace(step_timeout=0.0), annotated) == (0.0, "--step-timeout")


# --------------------------------------------------------------------------- the normal path
def test_an_isolated_run_writes_what_an_in_process_run_writes(tmp_path, mock_fmus, bad_fmus):
    folder = bad_scene(tmp_path, mock_fmus, bad_fmus, "segfault", params={"crash_at": 5.0})
    tmpdir = tmp_path / "tmp"
    a = run(folder, tmp_path / "iso", tmpdir, "--json")
    b = run(folder, tmp_path / "inp", tmpdir, "--json", "--in-process")
    assert a.returncode == b.returncode == 0, (a.stderr, b.stderr)
    assert (tmp_path / "iso" / "bad.csv").read_bytes() == (tmp_path / "inp" / "bad.csv").read_bytes()
    sa, sb = json.loads(a.stdout), json.loads(b.stdout)
    for s in (sa, sb):
        s.pop("wall_s", None)
        s.pop("files", None)
    assert sa == sb
    assert list(tmpdir.iterdir()) == []


def test_a_crash_while_the_child_exits_after_a_complete_run_keeps_the_results(tmp_path, mock_fmus, bad_fmus):
    """The command had returned (0, results written) when the child's interpreter segfaulted
    at exit: the run's own outcome stands, with a warning line."""
    folder = bad_scene(tmp_path, mock_fmus, bad_fmus, "segfault", params={"crash_at": 5.0, "crash_at_exit": 1})
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    p = run(folder, out, tmpdir)
    assert p.returncode == 0, p.stderr
    assert "warning: the simulation process died with SIGSEGV (signal 11) while exiting" in p.stderr
    assert sorted(x.name for x in out.iterdir()) == ["bad.csv", "bad.json"]
    assert json.loads((out / "bad.json").read_text())["status"] == "ok"
    assert list(tmpdir.iterdir()) == []
    # without the child, the console entry ends with os._exit once an FMU binary is loaded
    # (flexrobot.cli.console): the crash at interpreter exit never runs, and the status stands
    p = run(folder, tmp_path / "inp", tmpdir, "--in-process")
    assert p.returncode == 0, p.stderr
    assert json.loads((tmp_path / "inp" / "bad.json").read_text())["status"] == "ok"


# --------------------------------------------------------------------------- signals to the parent
def test_an_early_signal_to_the_parent_of_an_isolated_run(tmp_path, mock_fmus, bad_fmus):
    """SIGTERM while the child starts (held until it can handle it): 143, nothing left."""
    folder = bad_scene(tmp_path, mock_fmus, bad_fmus, "slow", params={"delay": 0.01}, stop=100.0)
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    proc = start(folder, out, tmpdir)
    t_end = time.monotonic() + 60
    while not list(tmpdir.glob("flexrobot-run-*")) and time.monotonic() < t_end:
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    assert not out.exists() or not list(out.glob("*.csv"))
    assert list(tmpdir.iterdir()) == []
    assert survivors(tmpdir) == []


def test_a_second_ctrl_c_kills_a_child_stuck_in_a_component(tmp_path, mock_fmus, bad_fmus):
    """No timeout (--step-timeout 0), a call that never gives control back: the first SIGINT
    waits, the second is relayed, and GRACE s later the parent kills the child: exit 130."""
    folder = bad_scene(tmp_path, mock_fmus, bad_fmus, "hanging", params={"block_signals": 1})
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    proc = start(folder, out, tmpdir, "--step-timeout", 0)
    wait_stepping(proc, tmpdir)
    time.sleep(1.0)  # the run reaches t = 0.5 s at once and blocks there
    proc.send_signal(signal.SIGINT)
    time.sleep(0.5)
    assert proc.poll() is None
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert isolation.GRACE - 0.5 < time.monotonic() - t0 < isolation.GRACE + 10
    assert "Traceback" not in err
    assert "did not stop in component 'bad''s fmi2DoStep at t = 0.5 s" in err
    assert not list(out.glob("*.csv")) and list(tmpdir.iterdir()) == [] and survivors(tmpdir) == []


def test_after_a_sigkill_the_child_dies_and_the_next_run_removes_the_stale_folder(tmp_path, mock_fmus, bad_fmus):
    """SIGKILL to the parent: the child dies with it (PR_SET_PDEATHSIG); its run folder, named
    with the dead parent's pid, is removed by the next run (§2 of the task)."""
    folder = bad_scene(tmp_path, mock_fmus, bad_fmus, "slow", params={"delay": 0.01}, stop=1000.0)
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    proc = subprocess.Popen([sys.executable, "-m", "flexrobot", "run", str(folder), "--out", str(out), "--quiet"],
                            env=_env(tmpdir), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)  # no pipes: the child's end of them must not keep us waiting
    wait_stepping(proc, tmpdir)
    assert len(survivors(tmpdir)) == 2  # the parent and its child
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    t_end = time.monotonic() + 5  # the 10000-step run would take 100 s
    while survivors(tmpdir) and time.monotonic() < t_end:
        time.sleep(0.1)
    assert survivors(tmpdir) == []
    stale = list(tmpdir.iterdir())
    assert [p.name.startswith(f"flexrobot-run-{proc.pid}-") for p in stale] == [True]
    p = run(bad_scene(tmp_path, mock_fmus, bad_fmus, "slow", name="next", params={"delay": 0.0}),
            tmp_path / "out2", tmpdir)
    assert p.returncode == 0, p.stderr
    assert list(tmpdir.iterdir()) == []


def test_remove_stale_keeps_the_folders_of_live_processes(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    names = [f"flexrobot-run-{dead.pid}-a", f"flexrobot-fmu-{dead.pid}-b", f"flexrobot-ssp-{os.getpid()}-c",
             f"flexrobot-run-{os.getppid()}-d", "flexrobot-probe", f"other-{dead.pid}-e"]
    for n in names:
        (tmp_path / n).mkdir()
        (tmp_path / n / "f").write_text("x")
    (tmp_path / f"flexrobot-run-{dead.pid}-file").write_text("a file, not a folder")
    removed = isolation.remove_stale(tmp_path)
    assert sorted(p.name for p in removed) == sorted(names[:2])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names[2:] + [f"flexrobot-run-{dead.pid}-file"])


# --------------------------------------------------------------------------- pool sweeps (§1)
def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                status = (d / "status").read_text()
            except OSError:
                continue
            if f"\nPPid:\t{pid}\n" in status and "\nState:\tZ" not in status:
                out.append(int(d.name))
    return out


def test_pool_sweep_workers_die_with_a_sigkilled_parent(tmp_path, mock_fmus, bad_fmus):
    """SIGKILL to ``flexrobot sweep --workers 2``: its workers (PR_SET_PDEATHSIG, set by each worker
    of :mod:`flexrobot.runner.sweep_pool`) are gone within a few seconds; the pool's folder (the
    workers' TMPDIR, holding their extracted FMUs) is named with the dead parent's pid, and the
    next run removes it."""
    folder = bad_scene(tmp_path, mock_fmus, bad_fmus, "slow", params={"delay": 0.01}, stop=1000.0)
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    proc = subprocess.Popen([sys.executable, "-m", "flexrobot", "sweep", str(folder), "--grid",
                             "bad.delay=0.01,0.011,0.012,0.013", "--workers", "2", "--out", str(out), "--quiet"],
                            env=_env(tmpdir), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    t_end = time.monotonic() + 120
    while len(list(tmpdir.glob("flexrobot-sweep-*/flexrobot-fmu-*"))) < 2 and time.monotonic() < t_end:  # both workers stepping
        assert proc.poll() is None
        time.sleep(0.1)
    assert len(list(tmpdir.glob("flexrobot-sweep-*/flexrobot-fmu-*"))) >= 2
    assert len(survivors(tmpdir)) >= 3  # the parent, its 2 workers (and the resource tracker)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    t_end = time.monotonic() + 5
    while survivors(tmpdir) and time.monotonic() < t_end:
        time.sleep(0.1)
    assert survivors(tmpdir) == []
    left = sorted(p.name for p in tmpdir.iterdir())
    assert isolation.remove_stale(tmpdir) and list(tmpdir.iterdir()) == [], left
