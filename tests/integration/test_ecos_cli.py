"""The ``ecos`` command-line tool (a C++ master with no Python interpreter) runs the packed scene
(issue 13 item 3, "any master").

pythonfmu's export library does not link libpython, so a host without Python cannot load a
pythonfmu FMU: ``dlopen`` fails with ``undefined symbol: _Py_NoneStruct`` (PythonFMU issue
#202), and Ecos then calls ``fmi2FreeInstance`` of the FMU it failed to load and dies with
SIGSEGV, printing nothing. flexrobot's FMUs carry a small loader as their model library
(``fmus/fmi/export/loader/loader.c``): in a host without Python it loads the libpython named in
``binaries/linux64/flexrobot-python.cfg`` and forwards every FMI call to the export library
beside it.

The ``ecos`` binary is the one ecospy's wheel ships (``ecospy/binaries/ecos``); it needs
Debian's libtbb12 (``.ci/run`` installs it). The runs get an environment without PYTHONPATH,
PYTHONHOME or LD_PRELOAD, as a user's shell would.
"""

from __future__ import annotations

import csv
import os
import shutil
import stat
import subprocess
import zipfile
from pathlib import Path

import pytest

from _ecos import ecos_unavailable

pytestmark = pytest.mark.integration
RUNS = 20
STOP, STEP = 0.2, 0.01  # the maneuver's base step (its SSD)


def _ecos_binary() -> Path | None:
    if ecos_unavailable() is not None:
        return None
    import ecospy

    p = Path(ecospy.__file__).parent / "binaries" / "ecos"
    return p if p.is_file() else None


ECOS = _ecos_binary()
needs_ecos = pytest.mark.skipif(ECOS is None, reason=ecos_unavailable() or "ecospy's wheel ships no ecos binary here")


@pytest.fixture(scope="module")
def ecos(tmp_path_factory) -> Path:
    exe = tmp_path_factory.mktemp("ecos") / "ecos"
    shutil.copy(ECOS, exe)  # the wheel installs it without the execute bit
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    return exe


@pytest.fixture(scope="module")
def packed(tmp_path_factory) -> Path:
    from flexrobot.runner.api import pack_scene

    return Path(pack_scene("maneuver", tmp_path_factory.mktemp("ssp") / "maneuver.ssp"))


def _clean_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "LD_PRELOAD",
                                                            "FLEXROBOT_LIBPYTHON")}
    return env


def _simulate(ecos: Path, ssp: Path, cwd: Path) -> subprocess.CompletedProcess:
    cwd.mkdir(parents=True, exist_ok=True)
    return subprocess.run([str(ecos), "simulate", "--path", str(ssp), "--stopTime", str(STOP), "--stepSize",
                           str(STEP), "--noParallel", "-l", "warn"], cwd=cwd, capture_output=True, text=True,
                          timeout=300, env=_clean_env())


def _column(csv_path: Path, name: str) -> tuple[list[float], list[float]]:
    rows = list(csv.reader(csv_path.open()))
    head = [c.strip() for c in rows[0]]
    i = head.index(name)
    return [float(r[1]) for r in rows[1:]], [float(r[i]) for r in rows[1:]]


@needs_ecos
def test_the_ecos_cli_runs_the_packed_maneuver_20_times_and_agrees_with_our_jacobi(ecos, packed, tmp_path, capsys):
    from flexrobot.runner.api import run_scene

    codes, errs = [], []
    for i in range(RUNS):
        p = _simulate(ecos, packed, tmp_path / f"r{i}")
        codes.append(p.returncode)
        errs.append(p.stderr[-1500:])
    with capsys.disabled():
        print(f"\n{RUNS} runs of 'ecos simulate' on the packed maneuver (stop {STOP} s): exit codes {codes}")
    bad = [(i, rc) for i, rc in enumerate(codes) if rc != 0]
    assert not bad, f"{len(bad)} of {RUNS} ecos runs failed; first run {bad[0][0]} rc {bad[0][1]}:\n{errs[bad[0][0]]}"
    # the numbers: Ecos is a Jacobi master; it stops one step short of stopTime (t = 0.19 s)
    t, q1 = _column(tmp_path / "r0" / "maneuver.csv", "plant::q[1][REAL]")
    _, th = _column(tmp_path / "r0" / "maneuver.csv", "plant::q[4][REAL]")
    ours = run_scene(packed, stop=STOP, algorithm="jacobi", record=["plant.q[1]", "plant.q[4]"])
    assert len(t) == len(ours.time) - 1
    assert max(abs(a - float(b)) for a, b in zip(t, ours.time)) < 1e-9
    # Ecos's CSV prints six decimals (5e-7 of rounding); its Jacobi agrees with ours to 1.8e-8
    # (docs/masters.md), so every row must agree to 6e-7
    for mine, theirs in ((q1, ours["plant.q[1]"]), (th, ours["plant.q[4]"])):
        err = max(abs(a - float(b)) for a, b in zip(mine, theirs))
        assert err <= 6e-7, err
    assert max(abs(v) for v in q1) > 1e-5 and max(abs(v) for v in th) > 1e-3  # the robot moves
    for i in range(1, RUNS):  # every run the same numbers
        assert _column(tmp_path / f"r{i}" / "maneuver.csv", "plant::q[1][REAL]") == (t, q1)


C_HOST = r"""
/* a host without Python: load an FMU's model library, run it for a few steps */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include "fmi2Functions.h"
static void logger(fmi2ComponentEnvironment e, fmi2String inst, fmi2Status s, fmi2String cat, fmi2String msg, ...)
{
    va_list ap; va_start(ap, msg); printf("LOG %d %s: ", (int)s, cat); vprintf(msg, ap); printf("\n"); va_end(ap);
}
int main(int argc, char **argv)
{
    void *h = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!h) { printf("DLOPEN %s\n", dlerror()); return 3; }
    fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)dlsym(h, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)dlsym(h, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = (fmi2EnterInitializationModeTYPE *)dlsym(h, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *leave = (fmi2ExitInitializationModeTYPE *)dlsym(h, "fmi2ExitInitializationMode");
    fmi2DoStepTYPE *step = (fmi2DoStepTYPE *)dlsym(h, "fmi2DoStep");
    fmi2GetRealTYPE *get = (fmi2GetRealTYPE *)dlsym(h, "fmi2GetReal");
    fmi2TerminateTYPE *term = (fmi2TerminateTYPE *)dlsym(h, "fmi2Terminate");
    fmi2FreeInstanceTYPE *freei = (fmi2FreeInstanceTYPE *)dlsym(h, "fmi2FreeInstance");
    fmi2CallbackFunctions cb = {logger, NULL, NULL, NULL, NULL};
    fmi2Component c = inst("g", fmi2CoSimulation, argv[2], argv[3], &cb, fmi2False, fmi2False);
    if (!c) { printf("INSTANTIATE NULL\n"); return 4; }
    int st = setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) | enter(c) | leave(c);
    double t = 0.0, T = atof(argv[4]);
    for (int k = 0; k < 5; k++, t += T) st |= step(c, t, T, fmi2True);
    fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[5]);
    double v = -1.0;
    st |= get(c, &vr, 1, &v);
    printf("STATUS %d VALUE %.17g\n", st, v);
    term(c);
    freei(c);
    return 0;
}
"""


@pytest.fixture(scope="module")
def c_host(tmp_path_factory) -> Path:
    if shutil.which("cc") is None:
        pytest.skip("no C compiler")
    from flexrobot.build import _EXPORT_SOURCES

    d = tmp_path_factory.mktemp("host")
    (d / "host.c").write_text(C_HOST)
    subprocess.run(["cc", "-O0", "-o", str(d / "host"), str(d / "host.c"), f"-I{_EXPORT_SOURCES / 'fmi'}", "-ldl"],
                   check=True, capture_output=True)
    return d / "host"


def _extracted_generator(tmp: Path) -> tuple[Path, str, str, float, int]:
    """The maneuver generator FMU, extracted: (model library, guid, resource URI, period, vr of a time output)."""
    from fmpy import extract, read_model_description

    from flexrobot.build import ensure_built

    fmu = ensure_built("maneuver_generator_lim1992_n5_quasi-comparison")
    d = Path(extract(str(fmu), unzipdir=str(tmp / "gen")))
    md = read_model_description(str(fmu))
    lib = d / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    out = next(v for v in md.modelVariables if v.causality == "output" and v.type == "Real")
    return lib, md.guid, (d / "resources").as_uri(), float(md.defaultExperiment.stepSize), int(out.valueReference)


def test_a_host_without_python_runs_an_fmu_through_its_loader(c_host, tmp_path):
    lib, guid, res, T, vr = _extracted_generator(tmp_path)
    p = subprocess.run([str(c_host), str(lib), guid, res, repr(T), str(vr)], capture_output=True, text=True,
                       timeout=120, env=_clean_env())
    assert p.returncode == 0, p.stdout + p.stderr
    line = next(ln for ln in p.stdout.splitlines() if ln.startswith("STATUS"))
    assert line.startswith("STATUS 0 VALUE"), p.stdout
    # the export library alone (pythonfmu's situation) cannot be loaded by this host
    q = subprocess.run([str(c_host), str(lib.parent / "_pythonfmu_export.so"), guid, res, repr(T), str(vr)],
                       capture_output=True, text=True, timeout=120, env=_clean_env())
    assert q.returncode == 3 and "_Py_NoneStruct" in q.stdout, q.stdout


def test_a_loader_that_cannot_find_python_logs_why_and_returns_null(c_host, tmp_path):
    lib, guid, res, T, vr = _extracted_generator(tmp_path)
    (lib.parent / "flexrobot-python.cfg").write_text("libpython=/nonexistent/libpython3.so\n")
    p = subprocess.run([str(c_host), str(lib), guid, res, repr(T), str(vr)], capture_output=True, text=True,
                       timeout=120, env=_clean_env())
    assert p.returncode == 4, p.stdout + p.stderr  # fmi2Instantiate returned NULL
    assert "LOG 4 logStatusFatal: flexrobot FMU loader: the host has no Python interpreter, and loading " \
           "/nonexistent/libpython3.so failed" in p.stdout, p.stdout


def _rewrite_member(ssp: Path, out: Path, fmu_part: str, edit) -> None:
    """Copy ``ssp`` with the FMUs whose name contains ``fmu_part`` rewritten member by member."""
    import io

    with zipfile.ZipFile(ssp) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            body = zin.read(item.filename)
            if item.filename.endswith(".fmu") and fmu_part in item.filename:
                buf = io.BytesIO()
                with zipfile.ZipFile(io.BytesIO(body)) as fin, zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as fout:
                    for it in fin.infolist():
                        fout.writestr(it, edit(it.filename, fin.read(it.filename)))
                body = buf.getvalue()
            zout.writestr(item, body)


@needs_ecos
@pytest.mark.xfail(strict=True, reason="Ecos (ecospy 0.7.2's ecos CLI) calls fmi2FreeInstance after it failed to "
                                       "load an FMU's binary and dies with SIGSEGV; not yet reported upstream "
                                       "(docs/masters.md has the reproducer)")
def test_ecos_reports_an_fmu_binary_it_cannot_load_without_crashing(ecos, packed, tmp_path):
    """The reproducer of the crash: pythonfmu's situation, the export library as the model
    library (no loader), in a host without Python."""
    bad = tmp_path / "unloadable.ssp"

    with zipfile.ZipFile(packed) as z:  # the export library's bytes, from one FMU
        import io
        fmu = next(n for n in z.namelist() if n.endswith(".fmu") and "generator" in n)
        with zipfile.ZipFile(io.BytesIO(z.read(fmu))) as f:
            export = f.read("binaries/linux64/_pythonfmu_export.so")
            model = next(n for n in f.namelist() if n.startswith("binaries/linux64/") and n.endswith(".so")
                         and not n.endswith("_pythonfmu_export.so"))
    _rewrite_member(packed, bad, "generator", lambda name, body: export if name == model else body)
    p = _simulate(ecos, bad, tmp_path / "run")
    assert p.returncode >= 0, f"ecos died by signal {-p.returncode}"
