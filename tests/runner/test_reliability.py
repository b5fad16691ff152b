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
from _procs import env_with_tmpdir as _env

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


def _start_run(folder: Path, out: Path, tmpdir: Path, *extra) -> subprocess.Popen:
    tmpdir.mkdir(exist_ok=True)
    return subprocess.Popen([sys.executable, "-m", "flexrobot", "run", str(folder), "--out", str(out),
                             "--quiet", *extra], env=_env(tmpdir), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_stepping(proc: subprocess.Popen, tmpdir: Path, timeout: float = 90.0) -> None:
    """Wait until the run has extracted its FMUs (``flexrobot-fmu-*`` folders in TMPDIR, or in the
    isolated child's run folder ``flexrobot-run-*`` there)."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        assert proc.poll() is None, proc.communicate()
        if list(tmpdir.glob("flexrobot-fmu-*")) or list(tmpdir.glob("flexrobot-run-*/flexrobot-fmu-*")):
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
    """SIGTERM while loading (no FMU stepping yet): exit 143, no result files, TMPDIR clean.

    In-process (``--in-process``: the patched loader must run in the signalled process); the
    isolated run's early signals are in :func:`test_an_early_signal_to_the_parent_of_an_isolated_run`.
    """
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
                             "run", str(folder), "--out", str(out), "--quiet", "--in-process"],
                            env=_env(tmpdir), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr
    assert not out.exists() or list(out.iterdir()) == []
    assert list(tmpdir.iterdir()) == []


# --------------------------------------------------------------------------- 2. checks before the run
def _error_block(err: str) -> str:
    """The ``flexrobot: error:`` line and the problem lines under it, as one string."""
    lines = err.splitlines()
    starts = [i for i, ln in enumerate(lines) if ln.startswith("flexrobot: error:")]
    assert len(starts) == 1, err
    block = [lines[starts[0]]]
    block += [ln for ln in lines[starts[0] + 1:] if ln.startswith("  - ")]
    return "\n".join(block)


def assert_refused(code, err, expected_code, *needles, out_dir: Path | None = None):
    """Exit code, one error (one line, or one problem line per problem), the needles in it, no
    traceback, nothing that looks like a complete result."""
    assert code == expected_code, err
    assert "Traceback" not in err, err
    block = _error_block(err)
    for n in needles:
        assert n in block, (n, block)
    if out_dir is not None and out_dir.exists():
        assert not [p for p in out_dir.rglob("*.csv")], list(out_dir.iterdir())


def test_an_output_folder_that_is_a_file_is_refused_before_the_run(scene, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = cli(capsys, "run", basic(scene), "--out", blocker)
    assert_refused(code, err, 2, "output folder", str(blocker), "existing file")
    assert blocker.read_text() == "x"


def test_an_output_folder_name_too_long_is_refused_before_the_run(scene, tmp_path, capsys):
    out = tmp_path / ("x" * 300)
    code, _, err = cli(capsys, "run", basic(scene), "--out", out)
    assert_refused(code, err, 2, "output folder", "x" * 300, "too long")


def test_a_scene_name_too_long_for_its_result_files_is_refused_before_the_run(scene, tmp_path, capsys):
    name = "s" * 240  # a folder name that fits; ".<name>.csv.partial.XXXXXXXX.tmp" does not
    code, _, err = cli(capsys, "run", basic(scene, name=name), "--out", tmp_path / "out")
    assert_refused(code, err, 2, "output folder", "cannot write a file named", "too long")
    assert list((tmp_path / "out").iterdir()) == []


def test_an_unwritable_output_folder_is_refused_before_the_run(scene, tmp_path, capsys, monkeypatch):
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    if os.geteuid() == 0:  # root writes anyway: make the probe's file creation fail as EACCES would
        import errno
        import tempfile

        def refuse(*a, **k):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))
        monkeypatch.setattr(tempfile, "mkstemp", refuse)
    started = []
    from flexrobot.runner import algorithm
    monkeypatch.setattr(algorithm, "simulate", lambda *a, **k: started.append(1))
    try:
        code, _, err = cli(capsys, "run", basic(scene), "--out", out)
    finally:
        out.chmod(0o755)
    assert_refused(code, err, 2, "output folder", str(out), "Permission denied")
    assert started == [] and list(out.iterdir()) == []


@pytest.fixture
def full_disk(tmp_path):
    """A 64 KiB tmpfs (needs root and mount rights; else the test using it is skipped)."""
    mnt = tmp_path / "full"
    mnt.mkdir()
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True, text=True)
    if p.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {p.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


def test_a_full_disk_removes_the_temporary_file_and_reports_it(scene, tmp_path, full_disk):
    """ENOSPC on a real (tiny tmpfs) file system, through the command line: the probe's few
    bytes fit, the ~200 KB CSV does not. Exit 1, one line naming the file and ENOSPC, nothing
    left in the output folder (no partial, no temporary file, no summary), TMPDIR clean."""
    folder = basic(scene, stop=1000.0)  # 10000 rows
    out, tmpdir = full_disk / "out", tmp_path / "tmp"
    tmpdir.mkdir()
    p = subprocess.run([sys.executable, "-m", "flexrobot", "run", str(folder), "--out", str(out), "--quiet"],
                       env=_env(tmpdir), capture_output=True, text=True, timeout=120)
    assert_clean_error(p.returncode, p.stderr, 1, "cannot write", f"{out / 'basic.csv'}",
                       "No space left on device", "ENOSPC")
    assert list(out.iterdir()) == [] and list(tmpdir.iterdir()) == []


def test_enospc_while_writing_the_csv_removes_its_temporary_file(scene, tmp_path, capsys, monkeypatch):
    """The same, in-process, with the CSV's fsync raising ENOSPC (os.fsync monkeypatched for the
    CSV's temporary file only): the temporary file existed and is gone, and an earlier run's
    complete result and summary are removed too."""
    import errno

    folder = basic(scene)
    out = tmp_path / "out"
    code, _, err = cli(capsys, "run", folder, "--out", out, "--quiet")
    assert code == 0 and sorted(p.name for p in out.iterdir()) == ["basic.csv", "basic.json"]
    seen, real_fsync = [], os.fsync

    def fsync(fd):
        name = os.readlink(f"/proc/self/fd/{fd}")
        if Path(name).name.startswith(".basic.csv.") and ".partial." not in name:
            seen.append(name)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    code, _, err = cli(capsys, "run", folder, "--out", out, "--quiet")
    assert_clean_error(code, err, 1, "cannot write", str(out / "basic.csv"), "No space left on device")
    assert len(seen) == 1 and not Path(seen[0]).exists()
    assert list(out.iterdir()) == []


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, (old, text)
    path.write_text(text.replace(old, new))


BAD_STEPS = ["abc", "0", "-0.1", "nan", "NaN", "inf", "-INF", ""]


@pytest.mark.parametrize("bad", BAD_STEPS)
def test_a_bad_base_step_size_is_refused_in_validation(scene, tmp_path, capsys, bad):
    folder = basic(scene)
    _edit(folder / "SystemStructure.ssd", 'baseStepSize="0.1"', f'baseStepSize="{bad}"')
    code, _, err = cli(capsys, "run", folder, "--out", tmp_path / "out")
    assert_refused(code, err, 2, "SystemStructure.ssd", "baseStepSize", repr(bad), out_dir=tmp_path / "out")
    code, out, _ = cli(capsys, "validate", folder)
    assert code == 1 and "baseStepSize" in out and repr(bad) in out


@pytest.mark.parametrize("bad", BAD_STEPS)
def test_a_bad_step_size_hint_is_refused_in_validation(scene, tmp_path, capsys, bad):
    folder = scene("hint", base_step=0.1, stop=1.0,
                   components=[Comp("src", "resources/source.fmu", outputs={"y": R}, step_size_hint=0.2),
                               Comp("gain", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R})],
                   connections=[("src", "y", "gain", "u")])
    _edit(folder / "SystemStructure.ssd", 'StepSizeHint value="0.2"', f'StepSizeHint value="{bad}"')
    code, _, err = cli(capsys, "run", folder, "--out", tmp_path / "out")
    assert_refused(code, err, 2, "SystemStructure.ssd", "component 'src'", "StepSizeHint", repr(bad),
                   out_dir=tmp_path / "out")


@pytest.mark.parametrize("args, needle", [(["--stop", "1e12"], "1e+13 macro steps"),
                                          (["--step", "1e-300"], "macro steps"),
                                          (["--stop", "1e12", "--step", "1e-300"], "not a finite number of steps")])
def test_absurd_run_lengths_are_refused_before_the_run(scene, tmp_path, capsys, args, needle):
    folder = basic(scene)
    if args == ["--step", "1e-300"]:
        args = ["--step", "1e-300", "--stop", "1e-290"]  # a whole number of steps: 1e10 of them
        needle = "1e+10 macro steps"
    code, _, err = cli(capsys, "run", folder, "--out", tmp_path / "out", *args)
    assert_refused(code, err, 2, needle, out_dir=tmp_path / "out")
    if "finite" not in needle:
        assert "--max-steps 10000000" in err and "GiB" in err


def test_max_steps_overrides_the_bound(scene, tmp_path, capsys):
    folder = basic(scene)
    code, _, err = cli(capsys, "run", folder, "--out", tmp_path / "a", "--max-steps", "5")
    assert_refused(code, err, 2, "10 macro steps", "--max-steps 5")
    code, _, err = cli(capsys, "run", folder, "--out", tmp_path / "b", "--max-steps", "10")
    assert code == 0, err


def test_an_fmus_own_exception_is_one_line_exit_1(tmp_path, mock_fmus, capsys):
    from pythonfmu.builder import FmuBuilder
    from flexrobot.runner.sspwriter import write_scene

    fmu = FmuBuilder.build_FMU(MOCKS / "flexrobot_mock_raising.py", dest=tmp_path)
    folder = write_scene(tmp_path / "raising", "raising", base_step=0.1, stop=1.0,
                         fmus={"resources/source.fmu": mock_fmus["source"], "resources/raising.fmu": fmu},
                         components=[Comp("src", "resources/source.fmu", outputs={"y": R}),
                                     Comp("bad", "resources/raising.fmu", inputs={"u": R}, outputs={"y": R})],
                         connections=[("src", "y", "bad", "u")])
    folder = Path(folder).parent if Path(folder).is_file() else Path(folder)
    out = tmp_path / "out"

    def run(*extra):  # in a subprocess: the exit code and stderr are the whole contract, and a
        # heap corruption after fmi2Fatal (see the next test) shows as an abort (-6) here
        p = subprocess.run([sys.executable, "-m", "flexrobot", "run", str(folder), "--out", str(out), *extra],
                           capture_output=True, text=True, timeout=120)
        return p.returncode, p.stdout, p.stderr

    code, _, err = run()
    assert_refused(code, err, 1, "component 'bad'", "t = 0.5 s", "ValueError", "math domain error", out_dir=out)
    assert len([ln for ln in err.splitlines() if "ValueError" in ln]) == 1
    assert sorted(p.name for p in out.iterdir()) == ["raising.csv.partial", "raising.json"]
    code, _, err = run("--debug")
    assert code == 1 and "Traceback" in err


def test_after_an_fmus_fmi2_fatal_the_master_calls_none_of_its_functions(tmp_path, mock_fmus, capsys,
                                                                          monkeypatch):
    """The hot loop records the fmi2Fatal it refuses, and close() then leaves that FMU alone
    (FMI 2.0 section 2.1.3); freeing it made pythonfmu release its objects twice."""
    from pythonfmu.builder import FmuBuilder
    from flexrobot.runner import execution
    from flexrobot.runner.sspwriter import write_scene

    fmu = FmuBuilder.build_FMU(MOCKS / "flexrobot_mock_raising.py", dest=tmp_path)
    folder = write_scene(tmp_path / "raising", "raising", base_step=0.1, stop=1.0,
                         fmus={"resources/source.fmu": mock_fmus["source"], "resources/raising.fmu": fmu},
                         components=[Comp("src", "resources/source.fmu", outputs={"y": R}),
                                     Comp("bad", "resources/raising.fmu", inputs={"u": R}, outputs={"y": R})],
                         connections=[("src", "y", "bad", "u")])
    folder = Path(folder).parent if Path(folder).is_file() else Path(folder)
    seen, real_close = {}, execution.Execution.close

    def close(self):
        seen.update({name: inst.worst for name, inst in self.instances.items()})
        freed = []
        for inst in self.instances.values():
            inst.slave.freeInstance = (lambda f, n: lambda: (freed.append(n), f()))(inst.slave.freeInstance,
                                                                                   inst.name)
        real_close(self)
        seen["freed"] = freed

    monkeypatch.setattr(execution.Execution, "close", close)
    code, _, err = cli(capsys, "run", folder, "--out", tmp_path / "out", "--quiet")
    assert code == 1, err
    assert seen == {"src": 0, "bad": 4, "freed": ["src"]}


def test_a_metrics_hook_raising_an_uncaught_type_is_one_line(scene, tmp_path, capsys, monkeypatch):
    (tmp_path / "reliab_hook_mod.py").write_text("def boom(result):\n    raise RuntimeError('hook exploded')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    folder = basic(scene, name="hooked", metrics={"module": "reliab_hook_mod", "function": "boom"})
    out = tmp_path / "out"
    code, _, err = cli(capsys, "run", folder, "--out", out)
    assert_refused(code, err, 1, "RuntimeError", "hook exploded", out_dir=out)
    code, _, err = cli(capsys, "run", folder, "--out", out, "--debug")
    assert code == 1 and "Traceback" in err and "hook exploded" in err


@pytest.mark.parametrize("T", ["nan", "-0.01", "0", "inf", "abc"])
def test_modes_refuses_a_bad_sampling_period(capsys, T):
    code, out, err = cli(capsys, "modes", "--preset", "lim1992", f"--T={T}")
    assert_refused(code, err, 2, "--T", repr(T))
    assert out == ""


# --------------------------------------------------------------------------- 3. refuse what is wrong
def _pack(folder: Path, ssp: Path, extra: dict | None = None, bomb: int = 0) -> Path:
    """Zip a scene folder into an .ssp (optionally with extra members and a zero-filled entry)."""
    import zipfile

    with zipfile.ZipFile(ssp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for f in sorted(folder.rglob("*")):
            if f.is_file():
                zf.write(f, f.relative_to(folder).as_posix())
        for name, data in (extra or {}).items():
            zf.writestr(name, data)
        if bomb:
            with zf.open("resources/zeros.bin", "w") as fh:
                chunk = bytes(1 << 20)
                for _ in range(bomb >> 20):
                    fh.write(chunk)
    return ssp


def test_duplicate_variable_names_in_a_model_description_are_refused(scene, tmp_path, capsys):
    import re
    import zipfile

    folder = basic(scene)
    fmu = folder / "resources" / "gain.fmu"
    with zipfile.ZipFile(fmu) as zf:
        members = {i.filename: zf.read(i) for i in zf.infolist()}
    md = members["modelDescription.xml"].decode()
    y = re.search(r'<ScalarVariable name="y".*?</ScalarVariable>', md, re.S).group(0)
    k_vr = re.search(r'<ScalarVariable name="k" valueReference="(\d+)"', md).group(1)
    members["modelDescription.xml"] = md.replace(y, y + "\n" + re.sub(r'valueReference="\d+"',
                                                                       f'valueReference="{k_vr}"', y)).encode()
    with zipfile.ZipFile(fmu, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    out = tmp_path / "out"
    code, _, err = cli(capsys, "run", folder, "--out", out)
    assert_refused(code, err, 2, "component 'gain'", "gain.fmu", "['y'] more than once", out_dir=out)
    code, stdout, _ = cli(capsys, "validate", fmu)
    assert code == 1 and "['y'] more than once" in stdout


@pytest.mark.parametrize("source", ["../gain.fmu", "/tmp/gain.fmu", "resources/../../gain.fmu"])
def test_an_archive_pointing_outside_itself_is_refused(scene, tmp_path, capsys, mock_fmus, source):
    import shutil

    folder = basic(scene)
    ssd = folder / "SystemStructure.ssd"
    _edit(ssd, 'source="resources/gain.fmu"', f'source="{source}"')
    (folder / "resources" / "gain.fmu").unlink()
    shutil.copy(mock_fmus["gain"], tmp_path / "gain.fmu")  # it would be found next to the archive
    if source.startswith("/"):
        shutil.copy(mock_fmus["gain"], source)
    ssp = _pack(folder, tmp_path / "escape.ssp")
    out = tmp_path / "out"
    try:
        code, _, err = cli(capsys, "run", ssp, "--out", out)
    finally:
        if source.startswith("/"):
            os.unlink(source)
    assert_refused(code, err, 2, "component 'gain'", repr(source), "points outside the archive", out_dir=out)


def test_a_zip_bomb_is_refused_and_the_override_lets_it_through(scene, tmp_path, capsys, monkeypatch):
    folder = basic(scene)
    ssp = _pack(folder, tmp_path / "bomb.ssp", bomb=64 << 20)  # 64 MiB of zeros in ~64 KB
    out = tmp_path / "out"
    code, _, err = cli(capsys, "run", ssp, "--out", out)
    assert_refused(code, err, 2, "bomb.ssp", "'resources/zeros.bin'", "expands", "FLEXROBOT_SSP_MAX_RATIO",
                   out_dir=out)
    monkeypatch.setenv("FLEXROBOT_SSP_MAX_BYTES", "1000000")
    code, _, err = cli(capsys, "run", ssp, "--out", out)
    assert_refused(code, err, 2, "more than the limit of 1000000", "FLEXROBOT_SSP_MAX_BYTES")
    monkeypatch.setenv("FLEXROBOT_SSP_MAX_BYTES", "0")
    monkeypatch.setenv("FLEXROBOT_SSP_MAX_RATIO", "0")
    code, _, err = cli(capsys, "run", ssp, "--out", out)
    assert code == 0, err
    monkeypatch.setenv("FLEXROBOT_SSP_MAX_RATIO", "lots")
    code, _, err = cli(capsys, "run", ssp, "--out", out)
    assert_refused(code, err, 2, "FLEXROBOT_SSP_MAX_RATIO='lots'")


def test_a_parameter_given_twice_in_one_ssv_is_refused(scene, tmp_path, capsys):
    from flexrobot.runner.sspwriter import ssv_xml

    folder = basic(scene)
    text = ssv_xml("twice", {"gain.k": 5.0})
    line = next(ln for ln in text.splitlines() if "gain.k" in ln)
    (folder / "twice.ssv").write_text(text.replace(line, line + "\n" + line.replace('"5', '"6')))
    out = tmp_path / "out"
    code, _, err = cli(capsys, "run", folder, "--parameter-set", "twice", "--out", out)
    assert_refused(code, err, 2, "parameter set 'twice'", "gain.k is given twice", "5", "6", out_dir=out)


def _no_hang(code: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    try:
        return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:  # pragma: no cover - the bug this guards against
        raise AssertionError("the loader hung on a FIFO") from None


def test_a_fifo_named_ssv_in_a_scene_folder_is_refused_without_hanging(scene, tmp_path):
    folder = basic(scene)
    os.mkfifo(folder / "evil.ssv")
    out = tmp_path / "out"
    p = _no_hang(f"import sys; from flexrobot.cli import main; sys.exit(main(['run', {str(folder)!r}, "
                 f"'--out', {str(out)!r}, '--quiet']))")
    assert_refused(p.returncode, p.stderr, 2, "evil.ssv", "not a regular file", out_dir=out)


def test_a_fifo_named_ssd_or_ssv_is_skipped_by_the_scene_list(scene, tmp_path):
    folder = basic(scene)
    os.mkfifo(folder / "variant.ssd")
    os.mkfifo(folder / "pset.ssv")
    p = _no_hang("from flexrobot.runner.scenes import scenes_in; "
                 f"print([s.name for s in scenes_in({str(folder)!r})])")
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "['basic']"


# --------------------------------------------------------------------------- 4. the sweep journal
@pytest.fixture
def sweep_scene(scene):
    return basic(scene, name="sw")


def _journal_lines(path: Path) -> list[dict]:
    text = path.read_text(encoding="utf-8")
    assert text.endswith("\n")
    return [json.loads(ln) for ln in text.splitlines()]  # every line a complete record


def test_a_torn_journal_tail_is_recomputed_and_loses_no_record(sweep_scene, tmp_path):
    from flexrobot.runner import sweep as sw

    out = tmp_path / "o"
    grid = sw.parse_grid(["gain.k=1,2,3"])
    first = sw.sweep(str(sweep_scene), grid, out=out, workers=1, plot=False, quiet=True)
    assert first.ran == 3
    journal = out / sw.JOURNAL
    lines = journal.read_bytes().splitlines(keepends=True)
    # a kill in the middle of writing the third record: its line is cut short, no newline
    journal.write_bytes(b"".join(lines[:2]) + lines[2][: len(lines[2]) // 2])
    again = sw.sweep(str(sweep_scene), grid, out=out, workers=1, plot=False, quiet=True)
    assert (again.ran, again.skipped) == (1, 2)  # the torn point runs again, the others are kept
    recs = _journal_lines(journal)  # the new record did not land on the torn line
    assert len(recs) == 3 and sorted(r["point"]["gain.k"] for r in recs) == ["1", "2", "3"]
    final = {r["point"]["gain.k"]: r for r in recs}
    assert final["3"]["status"] == "ok"
    assert sw.sweep(str(sweep_scene), grid, out=out, workers=1, plot=False, quiet=True).ran == 0


@pytest.mark.parametrize("tail", [b'{"point": {"gain.k": "9"', b"\xff\xfe garbage", b"123", b'{"status": "ok"}',
                                  b'[1, 2]'])
def test_the_journal_reader_skips_what_is_not_a_complete_record(tmp_path, tail):
    from flexrobot.runner import sweep as sw

    good = {"point": {"gain.k": "1"}, "status": "ok", "context": "c"}
    j = tmp_path / "sweep.jsonl"
    j.write_bytes((json.dumps(good) + "\n").encode() + tail)
    assert list(sw.read_journal(j, "c")) == [sw._key(good["point"])]
    assert sw.repair_journal_tail(j) == len(tail)
    assert j.read_bytes() == (json.dumps(good) + "\n").encode()
    assert sw.repair_journal_tail(j) == 0


def test_a_journal_record_is_one_write(tmp_path, monkeypatch):
    from flexrobot.runner import sweep as sw

    writes = []
    real = os.write
    monkeypatch.setattr(os, "write", lambda fd, b: writes.append(bytes(b)) or real(fd, b))
    fd = os.open(tmp_path / "j", os.O_WRONLY | os.O_APPEND | os.O_CREAT)
    try:
        sw.append_journal_record(fd, {"point": {"a": "1"}, "status": "ok", "x": float("nan")})
    finally:
        os.close(fd)
    assert len(writes) == 1 and writes[0].endswith(b"\n") and b"NaN" in writes[0]


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_an_in_process_sweep_and_a_resume_recomputes_the_point(mock_fmus, slow_fmu, tmp_path,
                                                                                sig, code):
    """sweep --workers 1: the interrupted point is never journalled (before: recorded as failed,
    the sweep went on, a resume kept it failed); the resume runs it."""
    folder = slow_scene(tmp_path, mock_fmus, slow_fmu, delay=0.002, stop=20.0)
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    tmpdir.mkdir()
    argv = [sys.executable, "-m", "flexrobot", "sweep", str(folder), "--grid", "slow.delay=0.002,0.0005",
            "--workers", "1", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(argv, env=_env(tmpdir), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_stepping(proc, tmpdir)
    time.sleep(0.5)
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr
    journal = out / "sweep.jsonl"
    assert not journal.exists() or journal.read_text() == ""  # the interrupted point is not a result
    assert list(tmpdir.iterdir()) == []
    done = subprocess.run(argv, env=_env(tmpdir), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    recs = _journal_lines(journal)
    assert sorted((r["point"]["slow.delay"], r["status"]) for r in recs) == [("0.0005", "ok"), ("0.002", "ok")]


@pytest.mark.parametrize("in_process", [True, False])
def test_the_console_entry_skips_finalization_once_an_fmu_was_loaded(scene, tmp_path, in_process):
    """``flexrobot``/``python -m flexrobot`` end with ``os._exit`` after an FMU's binary was
    loaded (pythonfmu's export library can corrupt the heap while the interpreter shuts down),
    keeping the command's exit code and complete output; without an FMU they exit normally."""
    folder = basic(scene)
    code = ("import atexit, sys\n"
            "atexit.register(lambda: print('FINALIZED', flush=True))\n"
            "from flexrobot.cli import console\n"
            "sys.argv = ['flexrobot'] + sys.argv[1:]\n"
            "console()\n")
    extra = ["--in-process"] if in_process else []
    p = subprocess.run([sys.executable, "-c", code, "run", str(folder), "--out", str(tmp_path / "o"), "--json",
                        "--quiet", *extra], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    out = p.stdout.replace("FINALIZED\n", "")
    assert json.loads(out)["status"] == "ok"
    # the in-process run loaded the FMUs here: no finalization; the isolated run loads them in
    # its child, and this process exits normally
    assert ("FINALIZED" in p.stdout) == (not in_process)
    p = subprocess.run([sys.executable, "-c", code, "--version"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and "FINALIZED" in p.stdout
