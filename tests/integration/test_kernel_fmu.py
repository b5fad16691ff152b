"""The compiled kernel in built FMUs: bundled as data, in the build hash, refused when it cannot
be bundled, and in use (parameter ``kernel``, info log line) in a host without flexrobot."""

import os
import shutil
import subprocess
import sys
import zipfile

import pytest

from flexrobot import build as fb
from flexrobot import kernel
from flexrobot.errors import BuildFailed

pytestmark = pytest.mark.integration

PLANT = "plant_lim1992_n5_quasi-comparison"
REQUIRED = os.environ.get(kernel.ENV_REQUIRE, "").strip() not in ("", "0")


def _need_kernel():
    st = kernel.status()
    if not st["compiled"]:
        if REQUIRED:
            pytest.fail(f"FLEXROBOT_REQUIRE_KERNEL=1 but the compiled kernel is unavailable: {st['reason']}")
        pytest.skip(f"compiled kernel unavailable: {st['reason']}")


@pytest.fixture(scope="module")
def plant_fmu(tmp_path_factory):
    _need_kernel()
    return fb.build(PLANT, tmp_path_factory.mktemp("fmus"))


def test_plan_bundles_the_library_and_hashes_its_bytes(tmp_path, monkeypatch):
    _need_kernel()
    monkeypatch.delenv(kernel.ENV_KERNEL, raising=False)
    p = fb.plan(PLANT)
    assert p.sources["kernel/_planar.so"] == kernel.library_path()
    assert p.sources["kernel/planar.c"].name == "planar.c"
    assert p.constants["kernel"] == "compiled"
    # other library bytes, another build
    other = tmp_path / kernel.LIBRARY_NAME
    shutil.copyfile(kernel.library_path(), other)
    with open(other, "ab") as f:
        f.write(b"\0")
    files = kernel.bundle_files()
    monkeypatch.setattr(kernel, "bundle_files", lambda: {**files, kernel.LIBRARY_NAME: other})
    assert fb.plan(PLANT).digest != p.digest


def test_an_unbundleable_kernel_is_a_build_error(monkeypatch):
    monkeypatch.delenv(kernel.ENV_KERNEL, raising=False)
    monkeypatch.delenv(kernel.ENV_REQUIRE, raising=False)
    monkeypatch.setattr(kernel, "_loaded", True)
    monkeypatch.setattr(kernel, "_lib", None)
    monkeypatch.setattr(kernel, "_lib_error", "simulated: no library")
    with pytest.raises(BuildFailed, match="cannot bundle it: .*simulated"):
        fb.plan(PLANT, resolve=False)
    # an explicit numpy-only build: no library, a warning, and the plant says numpy
    monkeypatch.setenv(kernel.ENV_KERNEL, "numpy")
    with pytest.warns(kernel.KernelFallbackWarning):
        p = fb.plan(PLANT)
    assert not any(rel.startswith("kernel/_planar") for rel in p.sources)
    assert any("not bundled" in w for w in p.warnings)
    assert p.constants["kernel"] == "numpy"


def test_closure_refuses_a_compiled_extension_module(tmp_path, monkeypatch):
    import importlib.machinery

    pkg = tmp_path / "flexrobot_fake_ext"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / ("native" + importlib.machinery.EXTENSION_SUFFIXES[0])).write_bytes(b"\x7fELF")
    monkeypatch.syspath_prepend(str(tmp_path))
    loc = fb._locate("flexrobot_fake_ext.native")
    assert loc is not None and loc[0].suffix != ".py"
    mod = tmp_path / "flexrobot_fake_user.py"
    mod.write_text("from flexrobot import fake_native\n")
    fake = {"flexrobot.fake_native": loc, "flexrobot.fake_user": (mod, False)}
    real = fb._locate
    monkeypatch.setattr(fb, "_locate", lambda name: fake[name] if name in fake else real(name))
    _, problems, _ = fb.closure("flexrobot.fake_user")
    assert any("is compiled" in p and "fake_native" in p for p in problems), problems


def test_built_plant_uses_the_compiled_kernel_without_flexrobot(plant_fmu):
    """The bundled library is loaded by the FMU in a host that cannot import flexrobot: the
    ``kernel`` parameter and the info log line say ``compiled`` (under FLEXROBOT_REQUIRE_KERNEL=1
    this is the CI proof of the compiled path in a built FMU)."""
    with zipfile.ZipFile(plant_fmu) as z:
        names = z.namelist()
    assert any(n.endswith("/kernel/_planar.so") for n in names) and any(n.endswith("/kernel/planar.c") for n in names)
    code = (
        "import sys; sys.modules['flexrobot'] = None\n"
        "from fmpy import read_model_description, extract\n"
        "from fmpy.fmi2 import FMU2Slave\n"
        f"p = {str(plant_fmu)!r}\n"
        "md = read_model_description(p); vr = {v.name: v.valueReference for v in md.modelVariables}\n"
        "fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(p), modelIdentifier=md.coSimulation.modelIdentifier,"
        " instanceName='plant')\n"
        "fmu.instantiate(loggingOn=True)\n"
        "fmu.setupExperiment(startTime=0.0); fmu.enterInitializationMode(); fmu.exitInitializationMode()\n"
        "fmu.setReal([vr['M1']], [1.0])\n"
        "for k in range(5): fmu.doStep(k * 0.01, 0.01)\n"
        "print('KERNEL', fmu.getString([vr['kernel']])[0].decode(), fmu.getReal([vr['xe']])[0])\n"
        "fmu.terminate(); fmu.freeInstance()\n"
    )
    env = {k: v for k, v in os.environ.items() if k != kernel.ENV_KERNEL}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         cwd=str(plant_fmu.parent), env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "plant: dynamics kernel compiled" in out.stdout + out.stderr
    line = next(s for s in out.stdout.splitlines() if s.startswith("KERNEL"))
    assert line.split()[1] == "compiled"
    assert "KernelFallbackWarning" not in out.stderr
