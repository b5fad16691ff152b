"""The packed scenes in four FMI masters: libcosimpy, ecospy, fmpy's simulate_ssp and ours.

Acceptance of issue 12 item 4 for ``maneuver`` (fast tier: one full 4 s run per master) and
``docking-case1``/``-case2`` (slow tier). Metrics are computed by one function
(:func:`flexrobot.studies.masters.metrics`) from each master's columns and times.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from flexrobot.runner import pack_scene
from flexrobot.studies import masters as M

from _ecos import ecos_unavailable

pytestmark = pytest.mark.integration


NO_ECOS = ecos_unavailable()
needs_ecos = pytest.mark.skipif(NO_ECOS is not None, reason=NO_ECOS or "")


@pytest.fixture(scope="module", autouse=True)
def _single_thread_blas():
    # the agreement criterion is stated for OPENBLAS_NUM_THREADS=1 (set before numpy's first
    # BLAS call in the FMUs, which load in this process)
    old = os.environ.get("OPENBLAS_NUM_THREADS")
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    yield
    if old is None:
        os.environ.pop("OPENBLAS_NUM_THREADS", None)
    else:
        os.environ["OPENBLAS_NUM_THREADS"] = old


class _Runs:
    def __init__(self, ssp):
        self.ssp, self._cache = ssp, {}

    def __call__(self, master):
        if master not in self._cache:
            self._cache[master] = M.run_master(master, self.ssp)
        return self._cache[master]


@pytest.fixture(scope="module")
def maneuver(tmp_path_factory):
    return _Runs(pack_scene("maneuver", tmp_path_factory.mktemp("masters") / "maneuver.ssp"))


MANEUVER_MASTERS = ["flexrobot-gs", "flexrobot-jacobi", "libcosim",
                    pytest.param("ecos", marks=needs_ecos), "fmpy"]


@pytest.mark.parametrize("master", MANEUVER_MASTERS)
def test_maneuver_meets_the_figures_in_every_master(maneuver, master):
    run = maneuver(master)
    assert run.to_stop, (run.steps_done, run.error)
    m = M.metrics(run)
    assert m["t_end_s"] == pytest.approx(4.0)
    # issue 12 item 4: 0.03 m during the maneuver, 0.01 m over 2.5-4 s
    assert m["ee_error_maneuver_m"] <= 0.03, m
    assert m["ee_error_final_m"] <= 0.01, m
    # and not trivially: the zero-delay baseline is 0.026 / 0.0094 m
    assert m["ee_error_maneuver_m"] > 0.02


def test_default_run_is_jacobi_on_the_portable_scene(maneuver):
    gs, jac = maneuver("flexrobot-gs"), maneuver("flexrobot-jacobi")
    assert M.compare(gs, jac, rtol=1e-12)["max_rel"] <= 1e-12


def test_our_jacobi_agrees_with_libcosim(maneuver):
    """Issue 12's criterion, 1e-9 relative; measured: bit for bit (max_rel 0).

    Both masters call every FMU at the same communication points, the doubles nearest to
    k * 0.01 s, with the step h_k = t_{k+1} - t_k of those doubles (libcosim's rule). With a
    constant h = 0.01 s the plant's adaptive integrator ended its steps one ulp away from
    libcosim's from t = 0.05 s on, and the runs drifted apart to 2.1e-8 relative.
    """
    ours, theirs = maneuver("flexrobot-jacobi"), maneuver("libcosim")
    c = M.compare(ours, theirs, rtol=1e-9)
    assert c["outputs"] >= 150 and c["rows"] == 400
    assert c["max_rel"] <= 1e-9, c
    assert c["first_diff"] is None, c
    mo, mt = M.metrics(ours), M.metrics(theirs)
    for k in ("ee_error_maneuver_m", "ee_error_final_m"):
        assert mo[k] == pytest.approx(mt[k], rel=1e-12)


def test_fmpy_quirks_are_handled(maneuver):
    run = maneuver("fmpy")
    # simulate_ssp accumulates t += h: 401 steps for 4.0 / 0.01; the adapter keeps 400
    assert run.steps_done == 400 and any("past the stop time" in s for s in run.skipped)
    np.testing.assert_allclose(run.time, np.arange(1, 401) * 0.01, rtol=0, atol=1e-12)


SLOW = pytest.mark.slow


@pytest.fixture(scope="module")
def docking(tmp_path_factory):
    """``docking(case)(master)``: the packed docking-case<case> run in that master, once."""
    packs = {}

    def runs(case):
        if case not in packs:
            ssp = pack_scene(f"docking-case{case}", tmp_path_factory.mktemp("dock") / f"docking-case{case}.ssp")
            packs[case] = _Runs(ssp)
        return packs[case]

    return runs


@pytest.mark.parametrize("case, master", [
    # fmpy.ssp sets every input to 0.0 before the first step: the combined controller then samples
    # the nominal initial inputs (controller_fmu.py); with a zero command instead the plant ran
    # two samples uncontrolled and the tip peaked at 57.1 mm
    (1, "flexrobot-jacobi"), (1, "libcosim"), (1, "fmpy"),          # in CI
    pytest.param(2, "flexrobot-jacobi", marks=SLOW), pytest.param(2, "libcosim", marks=SLOW),
    pytest.param(1, "ecos", marks=(needs_ecos, SLOW)), pytest.param(2, "ecos", marks=(needs_ecos, SLOW)),
    pytest.param(2, "fmpy", marks=SLOW),
])
def test_docking_meets_the_figures(docking, case, master):
    run = docking(case)(master)
    assert run.to_stop, (run.steps_done, run.error)
    m = M.metrics(run)
    assert all(v is not None and v < 1.0 for v in m["settle_time_s"].values()), m
    assert abs(m["peak_tip_deflection_m"] - 0.0356) <= 0.2 * 0.0356, m


def test_docking_jacobi_agrees_with_libcosim(docking):
    """Issue 12's 1e-9 criterion on docking-case1 (both runs are the figures test's, cached);
    measured: bit for bit over 90 outputs x 5000 rows."""
    c = M.compare(docking(1)("flexrobot-jacobi"), docking(1)("libcosim"), rtol=1e-9)
    assert c["outputs"] >= 90 and c["rows"] == 5000
    assert c["max_rel"] <= 1e-9 and c["first_diff"] is None, c


@pytest.mark.parametrize("scene", ["maneuver", "docking-case1", "docking-case2"])
def test_every_binding_of_a_portable_scene_is_its_fmus_default(scene):
    """Ecos applies an SSD's inline ParameterBindings only for a named parameter set, and fmpy.ssp
    none (the adapter passes them, but it cannot set a String). So each portable scene binds only
    what its FMUs already default to (the registry's ``defaults``), and runs as written in every
    master. (Before: Ecos ran docking-case2 as Case 1 and the plant at adaptive DOP853.)"""
    from flexrobot.runner.api import load_scene, open_scene

    with open_scene(scene) as ref:
        s = load_scene(ref)
    differ = []
    for c in s.components:
        for var, value in c.parameters.items():
            v = c.fmu.variables[var]
            start = {"Real": float, "Integer": int, "Boolean": lambda x: x in ("true", "1", True),
                     "String": str}.get(v.type, str)(v.start)
            if start != value:
                differ.append(f"{c.name}.{var}: bound {value!r}, FMU default {v.start!r}")
    assert not differ, differ


def test_fmpy_hosts_after_a_flexrobot_run_in_one_process(tmp_path):
    """fmpy's native logger proxy keeps the last Python logger registered; an Execution that
    freed its own left it dangling, and the next fmpy-hosted FMU that logged segfaulted (seen:
    the docking controller's first-step warning in fmpy.ssp). Here the logging FMU is the
    unwired LQR in fmpy.simulate_fmu, whose error reaches the host whatever loggingOn says.
    In a subprocess: the conftest repair does not apply there."""
    import subprocess
    import sys

    from flexrobot.build import ensure_built

    lqr = ensure_built("maneuver_lqr_lim1992_n5_quasi-comparison")
    ssp = pack_scene("docking-case1", tmp_path / "docking-case1.ssp")
    code = ("from flexrobot import app; app.install()\n"
            "from flexrobot.runner import run_scene\n"
            "import fmpy\n"
            f"run_scene({str(ssp)!r}, stop=0.003)\n"
            "try:\n"
            f"    fmpy.simulate_fmu({str(lqr)!r}, stop_time=0.05)\n"
            "except Exception as exc:\n"
            "    print('fmpy refused:', type(exc).__name__)\n"
            "print('host alive')\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, (p.returncode, p.stderr[-2000:])
    assert "host alive" in p.stdout and "not connected" in p.stdout + p.stderr
