"""flexrobot's build of pythonfmu's FMI export library (``fmus/fmi/export``, issue 13 items 1 and 3).

- A law whose inputs are not wired, run by fmpy with its defaults (``loggingOn = false``), says
  why it stops with an error-level message; pythonfmu's own library drops every message then.
- A Python exception inside an FMU (fmi2Fatal) followed by ``fmi2FreeInstance`` no longer
  releases the instance's objects twice (pythonfmu's library then corrupts the heap).

Every host runs in a subprocess: its exit code and its output are the contract.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from flexrobot.build import build, ensure_built, export_library, replace_export_library

pytestmark = pytest.mark.integration

MOCKS = Path(__file__).resolve().parents[1] / "runner" / "mocks"
LQR = "maneuver_lqr_lim1992_n5_quasi-comparison"

_SIMULATE = """
import sys, fmpy
r = fmpy.simulate_fmu(sys.argv[1])
print("ROWS", len(r))
"""

_FATAL_THEN_FREE = """
import gc, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
              instanceName="bad")
s.instantiate()                      # loggingOn = false, fmpy's default
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
t = 0.0
try:
    for k in range(10):
        s.doStep(k * 0.1, 0.1)
except Exception as exc:
    print("RAISED", type(exc).__name__, exc)
s.freeInstance()
gc.collect()
junk = [bytearray(64 * (i % 50 + 1)) for i in range(20000)]   # reuse the heap: a corruption aborts here
del junk
gc.collect()
print("FREED")
"""


def _rows(stdout: str) -> int:
    return int(next(ln for ln in stdout.splitlines() if ln.startswith("ROWS ")).split()[1])


def _host(script: str, fmu: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", script, str(fmu)], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def patched():
    lib, why = export_library()
    if lib is None:
        pytest.skip(f"no patched export library: {why}")
    return lib


def test_an_unwired_lqr_says_why_in_fmpy_with_its_defaults(patched, tmp_path, monkeypatch):
    p = _host(_SIMULATE, ensure_built(LQR))
    assert p.returncode == 0, p.stderr[-2000:]
    errors = [ln for ln in p.stdout.splitlines() if ln.startswith("[ERROR]")]
    assert errors, p.stdout[-2000:]
    assert "Real inputs reads 0.0" in errors[0] and "not connected" in errors[0], errors[0]
    assert "t = 0.01 s" in errors[0]
    rows = _rows(p.stdout)
    assert rows < 101, p.stdout[-2000:]          # stopped at the refused step, not at 1 s
    # the same FMU with pythonfmu's own library: the run stops at the same point, silently
    monkeypatch.setenv("FLEXROBOT_PYTHONFMU_EXPORT", "pythonfmu")
    p0 = _host(_SIMULATE, build(LQR, tmp_path))
    assert p0.returncode == 0 and _rows(p0.stdout) == rows, (p0.stdout[-2000:], p0.stderr[-2000:])
    assert "[ERROR]" not in p0.stdout, p0.stdout[-2000:]


def test_fmi2_fatal_then_free_instance_keeps_the_heap_intact(patched, tmp_path):
    from pythonfmu.builder import FmuBuilder

    upstream = Path(FmuBuilder.build_FMU(MOCKS / "flexrobot_mock_raising.py", dest=tmp_path))
    fmu = tmp_path / "patched.fmu"
    shutil.copyfile(upstream, fmu)
    assert replace_export_library(fmu) == "flexrobot"
    # pythonfmu's own library: the same host dies (SIGSEGV in 10 of 10 runs when measured)
    codes = [_host(_FATAL_THEN_FREE, upstream).returncode for _ in range(3)]
    assert any(c != 0 for c in codes), codes
    for run in range(5):
        p = _host(_FATAL_THEN_FREE, fmu)
        assert p.returncode == 0 and "FREED" in p.stdout, (run, p.returncode, p.stdout[-1500:], p.stderr[-1500:])
        assert "RAISED" in p.stdout
        # the fatal message reaches fmpy's logger although logging is off
        assert "[FATAL]" in p.stdout and "math domain error" in p.stdout, p.stdout[-1500:]


_SHORT_GET = """
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
              instanceName="short")
s.instantiate()
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
s.setReal([vr["u"]], [2.5])
s.doStep(0.0, 0.1)
try:
    print("VALUES", s.getReal([vr["u"], vr["y"]]))
except Exception as exc:
    print("RAISED", type(exc).__name__, exc)
print("DONE")
"""


def test_a_get_real_answer_of_the_wrong_length_is_fatal_not_read_past(patched, tmp_path):
    # the patched GetReal checks the slave's answer: a list of nvr values, else fmi2Fatal with the
    # reason (pythonfmu's library indexes past the list and hands PyFloat_AsDouble a null pointer,
    # leaving a Python error set and -1.0 in the host's array)
    from pythonfmu.builder import FmuBuilder

    upstream = Path(FmuBuilder.build_FMU(MOCKS / "flexrobot_mock_short_get.py", dest=tmp_path))
    fmu = tmp_path / "patched.fmu"
    shutil.copyfile(upstream, fmu)
    assert replace_export_library(fmu) == "flexrobot"
    p = _host(_SHORT_GET, fmu)
    assert p.returncode == 0 and "DONE" in p.stdout, (p.returncode, p.stdout[-1500:], p.stderr[-1500:])
    assert "VALUES" not in p.stdout and "RAISED" in p.stdout, p.stdout[-1500:]
    assert "[FATAL]" in p.stdout and "get_real returned no list of 2 values" in p.stdout, p.stdout[-1500:]
