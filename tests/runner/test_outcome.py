"""The outcome contract (flexrobot.runner.outcome): exit codes, the --json status object, partial
files, atomic writes that honour the umask, and the output-folder lock."""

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

from flexrobot import errors
from flexrobot.cli import main
from flexrobot.runner import outcome
from flexrobot.runner.cli import build_parser, dispatch
from flexrobot.runner.sspwriter import Comp

R = "Real"


def basic(scene, name="basic"):
    return scene(name, base_step=0.1, stop=1.0,
                 components=[Comp("src", "resources/source.fmu", outputs={"y": R}, params={"offset": 2.0}),
                             Comp("gain", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R},
                                  params={"k": 3.0})],
                 connections=[("src", "y", "gain", "u")])


def failing(scene, fail_at=0.5):
    return scene("fails", base_step=0.1, stop=1.0,
                 components=[Comp("src", "resources/source.fmu", outputs={"y": R}),
                             Comp("bad", "resources/failing.fmu", inputs={"u": R}, outputs={"y": R},
                                  params={"fail_at": fail_at})],
                 connections=[("src", "y", "bad", "u")])


def cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_json_object(stdout: str) -> dict:
    obj = json.loads(stdout)  # the whole of stdout is one object
    assert isinstance(obj, dict) and "status" in obj
    return obj


# ------------------------------------------------------------------ the exit-code table
@pytest.mark.parametrize("exc, code, status", [
    (errors.StepFailed("plant", 0.24, "fmi2Discard from fmi2DoStep", "diverged"), 1, "failed"),
    (errors.IntegrationFailed("diverged", t=0.3), 1, "failed"),
    (errors.MetricsFailed("hook failed"), 1, "failed"),
    (errors.BuildFailed("pythonfmu failed"), 1, "failed"),
    (errors.InvalidSystemStructure("x.ssd", ["bad"]), 2, "usage-error"),
    (errors.UsageError("--set x"), 2, "usage-error"),
    (errors.InvalidParameter("k", -1, "must be > 0"), 2, "usage-error"),
    (errors.StepFailed("gen", 0.0, "fmi2Discard from fmi2DoStep",
                       "gen: t = 0 s: initialization failed: parameter 'T' = 0.01: must divide t_f"), 2, "usage-error"),
    (outcome.OutputLocked("/tmp/x", 123, "flexrobot run"), 2, "usage-error"),
    (KeyboardInterrupt(), 130, "interrupted"),
    (outcome.Terminated(), 143, "interrupted"),
])
def test_classify(exc, code, status):
    assert outcome.classify(exc) == (code, status)


def test_failure_fields_and_strict_json():
    exc = errors.StepFailed("plant", 0.24, "fmi2Discard from fmi2DoStep", "energy bound")
    obj = outcome.status_object("failed", outcome.annotate(exc, files={"partial": "a.csv.partial"}))
    assert obj == {"status": "failed", "error": str(exc), "component": "plant", "t_fail_s": 0.24,
                   "files": {"partial": "a.csv.partial"}}
    text = outcome.dumps({"m": float("nan"), "v": [np.float64("inf"), np.int64(3)], "b": np.bool_(True)})
    assert json.loads(text) == {"m": None, "v": [None, 3], "b": True}
    assert "nan" not in text.lower() and "infinity" not in text.lower()


def test_results_summary_writes_nan_as_null(tmp_path):
    from flexrobot.runner.results import _jsonable, write_json

    assert _jsonable({"a": np.nan, "b": [1.0, -np.inf]}) == {"a": None, "b": [1.0, None]}
    p = write_json(tmp_path / "s.json", {"metrics": {"x": float("nan")}})
    assert json.loads(p.read_text()) == {"metrics": {"x": None}}


# ------------------------------------------------------------------ commands
def test_run_failure_exits_1_with_json_status_and_partial(scene, tmp_path, capsys):
    out = tmp_path / "out"
    code, stdout, err = cli(capsys, "run", failing(scene), "--out", out, "--json")
    assert code == 1, err
    obj = one_json_object(stdout)
    assert obj["status"] == "failed" and obj["component"] == "bad" and obj["t_fail_s"] == 0.5
    assert "deliberate failure at t=0.5" in obj["error"]
    assert obj["files"] == {"partial": str(out / "fails.csv.partial"), "json": str(out / "fails.json")}
    head = outcome.read_partial_header(out / "fails.csv.partial")
    assert head["status"] == "failed" and head["t_fail_s"] == 0.5 and "'bad'" in head["cause"]
    assert not [p for p in out.iterdir() if p.name.endswith(".csv")]
    assert err.startswith("flexrobot: error: component 'bad' failed at t = 0.5 s")
    assert f"flexrobot: wrote {out / 'fails.csv.partial'}, {out / 'fails.json'}" in err


def test_success_clears_a_stale_partial(scene, tmp_path, capsys):
    folder = basic(scene)
    out = tmp_path / "out"
    out.mkdir()
    (out / "basic.csv.partial").write_text("# partial: failed at t = 0.1 s: old\n")
    code, stdout, err = cli(capsys, "run", folder, "--out", out, "--json")
    assert code == 0, err
    assert one_json_object(stdout)["status"] == "ok"
    assert sorted(p.name for p in out.iterdir()) == ["basic.csv", "basic.json"]
    assert json.loads((out / "basic.json").read_text())["status"] == "ok"


def test_input_error_exits_2_with_json_status(scene, tmp_path, capsys):
    code, stdout, err = cli(capsys, "run", basic(scene), "--out", tmp_path / "o", "--json", "--set", "gain.kk=1")
    assert code == 2
    obj = one_json_object(stdout)
    assert obj["status"] == "usage-error" and "unknown variable gain.kk" in obj["error"]
    assert obj["t_fail_s"] is None and "Traceback" not in err


@pytest.mark.parametrize("argv, needle", [
    (["run", "x", "--json", "--algorithm", "nope"], "invalid choice: 'nope'"),
    (["run", "--json"], "the following arguments are required: SCENE"),
    (["run", "x", "--json", "--stop", "-1"], "must be positive"),
    (["sweep", "x", "--json", "--workers", "0"], "must be >= 1"),
    (["--json", "no-such-command"], "invalid choice"),
])
def test_argparse_errors_give_the_status_object_with_json(capsys, argv, needle):
    code, stdout, err = cli(capsys, *argv)
    assert code == 2
    obj = one_json_object(stdout)
    assert obj["status"] == "usage-error" and needle in obj["error"]
    assert "usage:" in err and f"flexrobot: error: {obj['error']}" in err


def test_argparse_error_without_json_prints_nothing_on_stdout(capsys):
    code, stdout, err = cli(capsys, "run", "x", "--algorithm", "nope")
    assert code == 2 and stdout == "" and "invalid choice" in err


def test_validate_exits_1_for_problems_2_for_usage(scene, capsys):
    folder = basic(scene)
    (folder / "resources" / "gain.fmu").unlink()
    assert cli(capsys, "validate", folder)[0] == 1
    assert cli(capsys, "validate")[0] == 2


def test_sweep_with_failed_points_exits_1_and_says_failed(scene, tmp_path, capsys):
    folder = failing(scene)
    out = tmp_path / "sw"
    code, stdout, err = cli(capsys, "sweep", folder, "--grid", "bad.fail_at=0.3,2.0", "--workers", "1",
                            "--out", out, "--json")
    assert code == 1, err
    obj = one_json_object(stdout)
    assert obj["status"] == "failed" and obj["failed"] == 1
    # a resume that runs nothing still reports the failed point of the table
    code, stdout, _ = cli(capsys, "sweep", folder, "--grid", "bad.fail_at=0.3,2.0", "--workers", "1",
                          "--out", out, "--json")
    obj = one_json_object(stdout)
    assert code == 1 and obj["ran"] == 0 and obj["status"] == "failed" and obj["failed_total"] == 1


def _parser_with(func):
    def register(sub):
        sub.add_parser("boom").set_defaults(func=func)
    return build_parser("flexrobot", "test", "0", [register])


def test_sigint_exits_130_and_sigterm_143(capsys):
    def interrupted(ns):
        raise KeyboardInterrupt

    def terminated(ns):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler raises Terminated here
        return 0

    assert dispatch(_parser_with(interrupted), ["boom"]) == 130
    assert "flexrobot: interrupted (SIGINT)" in capsys.readouterr().err
    old = signal.getsignal(signal.SIGTERM)
    assert dispatch(_parser_with(terminated), ["boom"]) == 143
    assert signal.getsignal(signal.SIGTERM) == old  # the handler is restored
    assert "terminated (signal 15)" in capsys.readouterr().err


# ------------------------------------------------------------------ files
@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_outputs_honour_the_umask(scene, tmp_path, capsys, mask, mode):
    folder = basic(scene)
    old = os.umask(mask)
    try:
        out = tmp_path / "o"
        assert cli(capsys, "run", folder, "--out", out, "--quiet")[0] == 0
        assert cli(capsys, "pack", folder, "-o", tmp_path / "b.ssp")[0] == 0
        p = outcome.write_text(tmp_path / "t.txt", "x")
    finally:
        os.umask(old)
    for f in (out / "basic.csv", out / "basic.json", tmp_path / "b.ssp", p):
        assert f.stat().st_mode & 0o777 == mode, f


def test_atomic_write_keeps_the_old_file_on_error(tmp_path):
    dest = outcome.write_text(tmp_path / "a.json", "old")
    with pytest.raises(RuntimeError):
        with outcome.atomic_write(dest) as fh:
            fh.write("half")
            raise RuntimeError("disk full")
    assert dest.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]  # no temporary file left


HOLD = """
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_RDONLY)
fcntl.flock(fd, fcntl.LOCK_EX)
print("locked", flush=True)
time.sleep(60)
"""


def test_a_second_run_into_a_locked_folder_fails_fast_naming_the_holder(scene, tmp_path, capsys):
    folder = basic(scene)
    out = tmp_path / "o"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        t0 = time.monotonic()
        code, stdout, err = cli(capsys, "run", folder, "--out", out, "--json")
        assert time.monotonic() - t0 < 10  # fails fast, does not wait for the holder
        assert code == 2
        obj = one_json_object(stdout)
        assert obj["status"] == "usage-error" and f"in use by process {holder.pid}" in obj["error"]
        assert list(out.iterdir()) == []  # nothing written, no lock file
        code, _, err = cli(capsys, "sweep", folder, "--grid", "gain.k=1,2", "--workers", "1", "--out", out)
        assert code == 2 and f"process {holder.pid}" in err
    finally:
        holder.kill()
        holder.wait()
    assert cli(capsys, "run", folder, "--out", out, "--quiet")[0] == 0
    assert sorted(p.name for p in out.iterdir()) == ["basic.csv", "basic.json"]


def test_folder_lock_is_reentrant_and_leaves_no_file(tmp_path):
    d = tmp_path / "d"
    with outcome.FolderLock(d):
        with outcome.FolderLock(d):
            pass
        code = subprocess.run([sys.executable, "-c", "import fcntl, os, sys\n"
                               "fd = os.open(sys.argv[1], os.O_RDONLY)\n"
                               "try:\n    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)\n"
                               "except BlockingIOError:\n    sys.exit(3)\n", str(d)]).returncode
        assert code == 3  # still held by the outer block
    assert list(d.iterdir()) == []
    with outcome.FolderLock(d):  # released: can be taken again
        pass


def test_builder_lock_leaves_no_lock_files(tmp_path):
    import flexrobot.build as fb

    out = tmp_path / "fmus"
    out.mkdir()
    legacy = out / ".plant_x.lock"
    legacy.write_bytes(b"")  # left by the former per-FMU scheme
    keep = out / ".notes.lock"
    keep.write_text("not empty: not ours")
    with fb._lock(out):
        with fb._lock(out):  # build() inside ensure_built()
            pass
    assert sorted(p.name for p in out.iterdir()) == [".notes.lock"]
    assert not legacy.exists() and keep.exists()


def test_an_output_path_that_is_a_file_is_an_input_error(scene, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = cli(capsys, "run", basic(scene), "--out", blocker)
    assert code == 2 and "output folder" in err and "cannot be used" in err and "Traceback" not in err
    assert blocker.read_text() == "x"
