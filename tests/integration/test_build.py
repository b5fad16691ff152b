"""flexrobot.build: bundling, naming, validation, staleness; the demo FMU in fmpy and libcosimpy."""

import math
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from flexrobot import build as fb
from flexrobot.errors import BuildFailed

pytestmark = pytest.mark.integration

# a second variant of the demo with different build-time constants (x0 = 2 m)
fb.add_fmu("demo_oscillator_x2", "flexrobot.plant.oscillator_fmu:OscillatorFmu", default=False, x0=2.0)


def analytic(t, x0=1.0, m=1.0, c=0.1, k=4.0):
    w = math.sqrt(k / m)
    z = c / (2 * math.sqrt(k * m))
    wd = w * math.sqrt(1 - z * z)
    return x0 * np.exp(-z * w * t) * (np.cos(wd * t) + z * w / wd * np.sin(wd * t))


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fmus")


@pytest.fixture(scope="module")
def demo(out_dir):
    return fb.build("demo_oscillator", out_dir)


@pytest.fixture(scope="module")
def demo2(out_dir):
    return fb.build("demo_oscillator_x2", out_dir)


def test_validates_with_zero_problems(demo):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(demo)) == []


def test_names_are_build_unique(demo, demo2):
    p1, p2 = fb.plan("demo_oscillator"), fb.plan("demo_oscillator_x2")
    assert p1.package != p2.package and p1.script != p2.script
    assert p1.package.startswith("_fr_") and p1.script.startswith("flexrobot_demo_oscillator_")
    assert p1.class_name == "FlexrobotDemoOscillator"
    with zipfile.ZipFile(demo) as z:
        names = z.namelist()
        assert f"resources/{p1.script}.py" in names
        assert f"resources/{p1.package}/fmi/__init__.py" in names
        assert z.read("resources/slavemodule.txt").decode().strip() == p1.script
        md = z.read("modelDescription.xml").decode()
    assert 'modelName="demo_oscillator"' in md and 'modelIdentifier="FlexrobotDemoOscillator"' in md
    assert 'canGetAndSetFMUstate="true"' in md and 'canSerializeFMUstate="true"' in md


def test_bundle_has_no_flexrobot_imports(demo):
    with zipfile.ZipFile(demo) as z:
        for name in z.namelist():
            if name.endswith(".py") and "/_fr_" in name:
                src = z.read(name).decode()
                assert "from flexrobot" not in src and "import flexrobot" not in src, name


def test_bundled_modules_load_from_their_bytecode_not_their_source(demo):
    """Every bundled source has a checked-hash .pyc beside it, and a host that extracts the FMU
    afresh (new file times, PYTHONDONTWRITEBYTECODE) compiles none of the bundled modules."""
    tag = sys.implementation.cache_tag
    with zipfile.ZipFile(demo) as z:
        names = set(z.namelist())
    sources = [n for n in names if n.startswith("resources/") and n.endswith(".py")]
    assert len(sources) > 10
    for n in sources:
        folder, _, leaf = n.rpartition("/")
        assert f"{folder}/__pycache__/{leaf[:-3]}.{tag}.pyc" in names, n
    package = fb.plan("demo_oscillator").package
    code = (
        "import importlib._bootstrap_external as be, fmpy\n"
        "compiled = []\n"
        "real = be.SourceLoader.source_to_code\n"
        "def count(self, data, path, *a, **k):\n"
        "    compiled.append(str(path))\n"
        "    return real(self, data, path, *a, **k)\n"
        "be.SourceLoader.source_to_code = count\n"
        f"r = fmpy.simulate_fmu({str(demo)!r}, stop_time=0.1, step_size=0.01)\n"
        f"mine = [c for c in compiled if {package!r} in c or 'flexrobot_demo' in c]\n"
        "print(len(mine), repr(float(r['x'][-1])))\n"
    )
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    n_compiled, x_end = out.stdout.split()
    assert n_compiled == "0", out.stdout
    assert abs(float(x_end) - analytic(np.array([0.1]))[0]) < 1e-7


def test_fmpy_simulation_matches_analytic(demo):
    import fmpy

    r = fmpy.simulate_fmu(str(demo), stop_time=2.0, step_size=0.01, output_interval=0.01)
    assert np.max(np.abs(r["x"] - analytic(r["time"]))) < 1e-7


def test_two_builds_in_one_process_keep_their_own_code(demo, demo2):
    import fmpy

    r1 = fmpy.simulate_fmu(str(demo), stop_time=0.5, step_size=0.01)
    r2 = fmpy.simulate_fmu(str(demo2), stop_time=0.5, step_size=0.01)
    r1b = fmpy.simulate_fmu(str(demo), stop_time=0.5, step_size=0.01)
    assert r1["x"][0] == 1.0 and r2["x"][0] == 2.0 and r1b["x"][0] == 1.0
    assert np.allclose(r2["x"], 2.0 * r1["x"], rtol=1e-6, atol=1e-9)


def test_repeated_loads_in_one_process_do_not_crash(demo, demo2):
    # regression: pythonfmu 0.7 over-releases the script module's globals at every load; the
    # generated script compensates (a segfault here would kill pytest, hence the subprocess)
    code = (
        "import fmpy\n"
        "for i in range(6):\n"
        f"    r = fmpy.simulate_fmu([{str(demo)!r}, {str(demo2)!r}][i % 2], stop_time=0.1, step_size=0.01)\n"
        "    print(r['x'][0])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert [float(v) for v in out.stdout.split()] == [1.0, 2.0] * 3


def test_self_contained_host_without_flexrobot(demo):
    code = (
        "import sys; sys.modules['flexrobot'] = None\n"  # any import of the install fails
        "import fmpy\n"
        f"r = fmpy.simulate_fmu({str(demo)!r}, stop_time=0.2, step_size=0.01)\n"
        "print(repr(float(r['x'][-1])))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         cwd=str(demo.parent))
    assert out.returncode == 0, out.stderr
    assert float(out.stdout.strip().splitlines()[-1]) == pytest.approx(analytic(0.2), abs=1e-7)


def test_libcosimpy_runs_the_fmu(demo):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(step_size=10_000_000)  # 0.01 s in ns
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=str(demo), instance_name="osc"))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
    assert ex.simulate_until(1_000_000_000)
    x = obs.last_real_values(idx, [refs["x"]])[0]
    assert x == pytest.approx(analytic(1.0), abs=1e-7)


def test_fmpy_state_rollback_and_serialization_bit_for_bit(demo):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(demo))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(demo))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="osc")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        h = 0.01
        for k in range(20):
            fmu.setReal([vr["F"]], [math.sin(k)])
            fmu.doStep(k * h, h)
        state = fmu.getFMUstate()
        blob = fmu.serializeFMUstate(state)

        def run():
            out = []
            for k in range(20, 40):
                fmu.setReal([vr["F"]], [math.sin(k)])
                fmu.doStep(k * h, h)
                out.append(fmu.getReal([vr["x"], vr["v"]]))
            return out

        first = run()
        fmu.setFMUstate(state)
        second = run()
        fmu.setFMUstate(fmu.deSerializeFMUstate(blob))
        third = run()
        assert first == second == third  # exact
        fmu.freeFMUstate(state)
        fmu.terminate()
    finally:
        fmu.freeInstance()


def test_failing_fmu_does_not_break_the_host(demo):
    import fmpy
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    logs = []
    r = fmpy.simulate_fmu(str(demo), stop_time=1.0, step_size=0.01, start_values={"F": float("nan")},
                          logger=lambda *a: logs.append(a[-1]), debug_logging=True)
    assert len(r) <= 2  # fmpy stops at the refused first step instead of crashing
    assert any(b"'F' = nan is not finite" in m for m in logs)

    md = read_model_description(str(demo))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(demo)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bad")
    # fmpy's native logger proxy keeps the last Python logger registered (simulate_fmu's, freed
    # by now); the FMU logs errors whatever loggingOn says, so give it a live one
    import ctypes
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
    from fmpy.logging import addLoggerProxy
    logs2 = []
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(lambda *a: logs2.append(a[-1]))
    addLoggerProxy(ctypes.byref(cb))
    fmu.instantiate(callbacks=cb)                      # loggingOn = false
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.setReal([vr["F"]], [float("inf")])
        with pytest.raises(FMICallException) as exc:
            fmu.doStep(0.0, 0.01)
        assert exc.value.status == 2  # fmi2Discard (pythonfmu 0.7 cannot return fmi2Error)
        assert any(b"'F' = inf is not finite" in m for m in logs2), logs2  # with logging off
        fmu.setReal([vr["F"]], [0.0])
        fmu.doStep(0.0, 0.01)  # the instance is still usable
        assert fmu.getReal([vr["x"]])[0] == pytest.approx(analytic(0.01), abs=1e-9)
        fmu.terminate()
    finally:
        fmu.freeInstance()


def test_ensure_built_caches_and_rebuilds_when_stale(out_dir):
    path = fb.ensure_built("demo_oscillator", out_dir)
    mtime = path.stat().st_mtime
    assert fb.ensure_built("demo_oscillator", out_dir) == path
    assert path.stat().st_mtime == mtime  # up to date: not rebuilt
    old = time.time() - 10 * 365 * 86400
    os.utime(path, (old, old))  # now older than its sources
    assert fb.is_stale("demo_oscillator", out_dir)
    fb.ensure_built("demo_oscillator", out_dir)
    assert path.stat().st_mtime > old


def test_the_staleness_check_reads_the_bundled_sources_from_the_archive(demo):
    # is_stale maps the archive's listing back to source files instead of recomputing the
    # import closure; the two must name the same files, else an edit would go unnoticed
    listed = sorted(Path(f).resolve() for f in fb._bundled_sources(demo))
    assert listed == sorted(Path(f).resolve() for f in fb.plan("demo_oscillator").sources.values())


def test_unknown_name_is_key_error(out_dir):
    with pytest.raises(KeyError):
        fb.ensure_built("no_such_fmu", out_dir)


def test_registry_holds_the_scene_plants():
    assert "plant_lim1992_n5_quasi-comparison" in fb.REGISTRY
    assert "plant_chen1993_n5_interleaved" in fb.REGISTRY
    assert fb.class_name("plant_lim1992_n5_quasi-comparison") == "FlexrobotPlantLim1992N5Qc"


def test_rewrite_imports():
    src = "from flexrobot.robot.model import RobotModel\nimport flexrobot.errors as e\nfrom . import x\n"
    out = fb.rewrite_imports(src, "_fr_abc")
    assert "from _fr_abc.robot.model import RobotModel" in out and "import _fr_abc.errors as e" in out
    with pytest.raises(BuildFailed):
        fb.rewrite_imports("import flexrobot.robot.model\nflexrobot.robot.model.f()\n", "_fr_abc")


def test_closure_flags_host_dependencies():
    # flexrobot.build imports fmpy and pythonfmu only inside functions: warnings, not errors
    modules, problems, warnings = fb.closure("flexrobot.build")
    assert "flexrobot.errors" in modules and not problems
    assert any("fmpy" in w for w in warnings)


def test_cli_build_list(capsys):
    from flexrobot.cli import main

    assert main(["build", "--list"]) == 0
    assert "plant_lim1992_n5_quasi-comparison" in capsys.readouterr().out
