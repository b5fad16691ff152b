"""Instance cycles in one process (issue 17 §6): instantiate, step, terminate and free an FMU many
times in one host, and the number of live slave classes stays bounded.

pythonfmu 0.7's loader (``findClass`` in ``PySlaveInstance.cpp``) executed the FMU script again at
every instantiation and kept each execution's slave class alive through an MRO list it never
released: one more class, its methods and MRO per cycle (~20-40 KB of RSS per cycle of the plant
FMU). flexrobot's export library looks the class up in the module's own namespace instead.
The figures of RSS growth are measured by ``flexrobot bench soak`` (a benchmark, not a test:
RSS thresholds flake); these tests count objects, which do not.

Every host runs in a subprocess (a fresh interpreter is the only clean slate for a leak).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from flexrobot.build import ensure_built, export_library, replace_export_library

pytestmark = pytest.mark.integration

MOCKS = Path(__file__).resolve().parents[1] / "runner" / "mocks"
PLANT = "plant_lim1992_n5_quasi-comparison"

#: the host: N fmpy cycles of one FMU; prints the live classes of the slave's name, the length of
#: the script's _PYTHONFMU_GLOBALS_REFS (absent: 0) and how often the resources folder is on sys.path
_CYCLES = """
import gc, json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, n, h = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
md = read_model_description(path)
d = str(extract(path))
for k in range(n):
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=f"c{k}")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.doStep(0.0, h)
    s.terminate()
    s.freeInstance()
gc.collect()
module = open(d + "/resources/slavemodule.txt").read().strip()
mod = sys.modules[module]
names = {v.__name__ for v in vars(mod).values() if isinstance(v, type) and v.__module__ == module}
live = sum(1 for o in gc.get_objects() if isinstance(o, type) and o.__name__ in names)
refs = len(vars(mod).get("_PYTHONFMU_GLOBALS_REFS", ()))
on_path = sum(1 for p in sys.path if p.rstrip("/") == (d + "/resources").rstrip("/"))
print("LEAK", json.dumps({"classes": live, "names": sorted(names), "globals_refs": refs, "on_path": on_path}))
"""


def _cycle(fmu: Path, n: int, h: float) -> dict:
    p = subprocess.run([sys.executable, "-c", _CYCLES, str(fmu), str(n), repr(h)], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, (p.returncode, p.stdout[-1500:], p.stderr[-1500:])
    line = next(ln for ln in p.stdout.splitlines() if ln.startswith("LEAK "))
    return json.loads(line[5:])


@pytest.fixture(scope="module")
def patched():
    lib, why = export_library()
    if lib is None:
        pytest.skip(f"no patched export library: {why}")
    return lib


@pytest.mark.parametrize("n", [3, 40])
def test_instance_cycles_keep_one_slave_class_alive(patched, tmp_path, n):
    """A mock gain (no ``_PYTHONFMU_GLOBALS_REFS`` line): with pythonfmu's loader each cycle left one
    more class alive (and, without that line, the second load freed the module's dict)."""
    from pythonfmu.builder import FmuBuilder

    upstream = Path(FmuBuilder.build_FMU(MOCKS / "flexrobot_mock_gain.py", dest=tmp_path))
    fmu = tmp_path / "patched.fmu"
    shutil.copyfile(upstream, fmu)
    assert replace_export_library(fmu) == "flexrobot"
    got = _cycle(fmu, n, 0.1)
    assert got["names"] == ["FlexrobotMockGain"], got
    assert got["classes"] == 1, got  # the module's own class, however many cycles
    assert got["on_path"] == 1, got  # the resources folder is put on sys.path once, not once per cycle


def test_plant_fmu_cycles_keep_its_classes_and_globals_refs_bounded(patched):
    """The built plant FMU (issue 17 §6: after 20 cycles 21 ``FlexrobotPlant...`` classes and 21
    ``_PYTHONFMU_GLOBALS_REFS`` entries were alive)."""
    fmu = Path(ensure_built(PLANT))
    got = _cycle(fmu, 20, 0.01)
    assert len(got["names"]) == 1 and got["names"][0].startswith("FlexrobotPlant"), got
    assert got["classes"] == 1, got
    assert got["globals_refs"] == 1, got  # the script's import adds its one reference; no re-execution
    assert got["on_path"] == 1, got


def test_bench_soak_json_reports_both_phases_and_refuses_bad_arguments(patched, tmp_path, capsys):
    """The benchmark's JSON shape (not its figures: RSS is the allocator's and the load's)."""
    from flexrobot.cli import main

    fmu = Path(ensure_built(PLANT))
    assert main(["bench", "soak", "--fmu", str(fmu), "--steps", "40", "--cycles", "4", "--samples", "2",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["fmu"] == str(fmu) and len(out["load_average"]) == 2
    steps, cycles = out["steps"], out["cycles"]
    assert steps["n"] == 40 and [x for x, _ in steps["rss_kb"]] == [0, 20, 40]
    assert cycles["n"] == 4 and [x for x, _ in cycles["rss_kb"]] == [0, 2, 4]
    assert all(y > 0 for _, y in steps["rss_kb"] + cycles["rss_kb"])
    assert isinstance(steps["growth_kb_per_1000_steps"], float) and isinstance(cycles["growth_kb_per_cycle"], float)
    assert main(["bench", "soak", "--fmu", str(fmu), "--step", "nan"]) == 2
    assert "--step nan must be a finite number > 0" in capsys.readouterr().err
    assert main(["bench", "soak", "--fmu", str(tmp_path / "missing.fmu")]) == 2
    assert "missing.fmu" in capsys.readouterr().err


def test_slope_fits_the_samples_after_the_warmup():
    from flexrobot.runner.soak import slope

    s = [(0, 100.0), (10, 500.0), (20, 520.0), (30, 540.0), (40, 560.0)]  # a jump, then 2 KB per unit
    assert slope(s, 0.25) == pytest.approx(2.0)
    assert slope(s, 0.0) > 2.0
    assert slope(s[:1], 0.0) != slope(s[:1], 0.0)  # NaN: one sample
