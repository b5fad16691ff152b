"""The compiled 3-D chain kernel (``_chain3d.so``) in built 3-D plant FMUs: bundled as data with
its source, in the build hash, and in use (parameter ``kernel``, info log line) in a host that
cannot import flexrobot."""

import os
import shutil
import subprocess
import sys
import zipfile

import pytest

from flexrobot import build as fb
from flexrobot import kernel
from flexrobot.kernel import chain3d

pytestmark = pytest.mark.integration

PLANT3D = "plant3d_chen1993_n3"
REQUIRED = os.environ.get(kernel.ENV_REQUIRE, "").strip() not in ("", "0")


def _need_kernels():
    for st in (kernel.status(), chain3d.status()):
        if not st["compiled"]:
            if REQUIRED:
                pytest.fail(f"FLEXROBOT_REQUIRE_KERNEL=1 but a compiled kernel is unavailable: {st['reason']}")
            pytest.skip(f"compiled kernel unavailable: {st['reason']}")


def test_plan_bundles_the_3d_library_and_hashes_its_bytes(tmp_path, monkeypatch):
    _need_kernels()
    monkeypatch.delenv(kernel.ENV_KERNEL, raising=False)
    p = fb.plan(PLANT3D)
    assert p.sources["kernel/_chain3d.so"] == chain3d.library_path()
    assert p.sources["kernel/chain3d.c"].name == "chain3d.c"
    assert p.constants["kernel"] == "compiled"
    other = tmp_path / chain3d.LIBRARY_NAME
    shutil.copyfile(chain3d.library_path(), other)
    with open(other, "ab") as f:
        f.write(b"\0")
    files = kernel.bundle_files()
    monkeypatch.setattr(kernel, "bundle_files", lambda: {**files, chain3d.LIBRARY_NAME: other})
    assert fb.plan(PLANT3D).digest != p.digest


def test_built_3d_plant_uses_the_compiled_kernel_without_flexrobot(tmp_path):
    """Under FLEXROBOT_REQUIRE_KERNEL=1 this is the CI proof of the compiled 3-D path in a built
    FMU: the ``kernel`` parameter and the info log line say ``compiled``, and a hinge torque
    moves the end effector."""
    _need_kernels()
    fmu = fb.build(PLANT3D, tmp_path)
    with zipfile.ZipFile(fmu) as z:
        names = z.namelist()
    assert any(n.endswith("/kernel/_chain3d.so") for n in names) and any(n.endswith("/kernel/chain3d.c") for n in names)
    code = (
        "import sys; sys.modules['flexrobot'] = None\n"
        "from fmpy import read_model_description, extract\n"
        "from fmpy.fmi2 import FMU2Slave\n"
        f"p = {str(fmu)!r}\n"
        "md = read_model_description(p); vr = {v.name: v.valueReference for v in md.modelVariables}\n"
        "fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(p), modelIdentifier=md.coSimulation.modelIdentifier,"
        " instanceName='plant')\n"
        "fmu.instantiate(loggingOn=True)\n"
        "fmu.setupExperiment(startTime=0.0); fmu.enterInitializationMode(); fmu.exitInitializationMode()\n"
        "x0 = fmu.getReal([vr['xe']])[0]\n"
        "fmu.setReal([vr['T2_z']], [5.0])\n"
        "for k in range(5): fmu.doStep(k * 0.01, 0.01)\n"
        "print('KERNEL', fmu.getString([vr['kernel']])[0].decode(), fmu.getReal([vr['xe']])[0] - x0)\n"
        "fmu.terminate(); fmu.freeInstance()\n"
    )
    env = {k: v for k, v in os.environ.items() if k != kernel.ENV_KERNEL}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         cwd=str(tmp_path), env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "plant: dynamics kernel compiled" in out.stdout + out.stderr
    line = next(s for s in out.stdout.splitlines() if s.startswith("KERNEL"))
    assert line.split()[1] == "compiled"
    assert abs(float(line.split()[2])) > 0.0
    assert "KernelFallbackWarning" not in out.stderr
