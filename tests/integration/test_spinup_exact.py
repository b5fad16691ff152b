"""The spin-up manoeuvre (Kane, Ryan & Banerjee 1987) against a geometrically exact reference:
a coarse Exudyn ANCF rerun against the committed reference CSV (guards the reference model), and
the stiffened 3-D chain (stiffening="foreshortening", prescribed hub angle) against that CSV.

The reference (tests/data/exact/spinup_ancf.csv) was made by
``python -m flexrobot.studies.exact.exudyn_spinup study --write tests/data/exact/spinup_ancf.csv``
(64 elements, h = 1e-3 s; its header records the Exudyn version and every setting)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexrobot.robot3d.model import ChainModel
from flexrobot.robot3d.prescribed import SpinUp
from flexrobot.robot3d.spec import Chain3D, FlexibleBody3D, Hinge3D, RigidBody3D
from flexrobot.studies.exact.exudyn_spinup import CASE, read_csv

pytestmark = pytest.mark.integration

CSV = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data", "exact", "spinup_ancf.csv")
#: φ₁'(L) L / φ₁(L) of the first cantilever mode: tip slope = 1.377 × tip deflection / L
TIP_SLOPE_FACTOR = 1.3765
#: coarse rerun against the reference: 16 elements and h = 2e-3 s differ from the 64-element,
#: h = 1e-3 s reference by 2.6e-5 m, almost all of it the time-step error (convergence study in
#: flexrobot.studies.exact.exudyn_spinup: 2.7e-5 m between h = 2e-3 and 1e-3 s at 32 elements,
#: 1e-6 m between 16 and 64 elements); 1e-4 m allows another Exudyn build's round-off and is still
#: 5700× below the peak deflection
COARSE_TOL = 1e-4


@pytest.fixture(scope="module")
def reference():
    if not os.path.exists(CSV):
        pytest.fail(f"missing reference {CSV}")
    return read_csv(CSV)


def test_reference_header_records_the_settings(reference):
    st = reference["settings"]
    for k in ("exudyn", "n_el", "h", "EA", "EI", "length", "mass_per_length", "rate", "duration", "rho_inf"):
        assert k in st, k
    assert int(st["n_el"]) >= 32 and float(st["rho_inf"]) == 0.9
    t = reference["t"]
    assert t[0] == 0.0 and t[-1] >= 18.0 > float(st["duration"])


def test_coarse_exudyn_rerun_matches_committed_reference(reference):
    pytest.importorskip("exudyn", reason="exudyn is a test extra: pip install 'flexrobot[test]'")
    from flexrobot.studies.exact.exudyn_spinup import spinup_reference

    r = spinup_reference(n_el=16, h=2e-3, t_end=float(reference["t"][-1]), sample=0.05)
    assert np.allclose(r["t"], reference["t"], atol=1e-9)
    d = np.max(np.abs(r["tip_transverse"] - reference["tip_transverse"]))
    assert d < COARSE_TOL, f"coarse Exudyn rerun differs from the committed reference by {d:.3e} m"
    assert np.max(np.abs(reference["tip_transverse"])) > 0.5


def _stiffened_tip(ts, n=4):
    c = CASE
    beam = FlexibleBody3D("beam", c["length"], c["mass_per_length"], c["EI"], c["EI"], modes_y=n, modes_z=0,
                          family="clamped-free", stiffening="foreshortening")
    ch = Chain3D("spinup", (RigidBody3D("hub", 1.0, second_moments=(1, 1, 1)), beam), (Hinge3D("z"),))
    m = ChainModel(ch, locked=["Vx", "Vy", "Vz", "wx", "wy", "wz"],
                   prescribed={"theta2_z_dot": SpinUp(c["rate"], c["duration"])})
    u = np.zeros(m.nu)
    s = solve_ivp(lambda t, x: m.derivatives(t, x, u), (0, ts[-1]), m.impose(0, m.x0()), method="DOP853",
                  rtol=1e-9, atol=1e-11, t_eval=ts)
    assert s.success
    tip = np.array([m.tip_deflections(s.y[:m.nq, k])[0, 0] for k in range(len(ts))])
    short = np.array([m.shortening(s.y[:m.nq, k])[0] for k in range(len(ts))])
    return tip, short


def test_stiffened_model_matches_the_exact_spin_up(reference):
    """Tolerance: the stiffened model is exact to second order in the slopes (kinematics) and
    drops the third-order terms of the equations (e.g. the tangent angle w'/(1 + u_x') and the
    curvature's w''w'² part), whose relative size is the squared slope s² at the tip,
    s = 1.377 u_max/L (first-mode shape). So |Δ tip| ≤ s² u_max ≈ 3.7 mm for u_max = 0.57 m,
    plus the reference's discretization error (< 2e-5 m) and the model's 4-function Ritz error
    (< 2e-5 m, 3 against 8 functions). The axial shortening is held to the same relative order
    (ANCF includes the centrifugal stretch, ρAΩ²L³/3EA = 0.5 mm at Ω_s = 6 rad/s, which the
    inextensible model has not: that is added to its tolerance)."""
    t = reference["t"]
    ref = reference["tip_transverse"]
    tip, short = _stiffened_tip(t)
    umax = float(np.max(np.abs(ref)))
    slope = TIP_SLOPE_FACTOR * umax / CASE["length"]
    tol = slope**2 * umax + 4e-5
    d = np.abs(tip - ref)
    assert np.max(d) < tol, f"max |tip - exact| = {np.max(d):.4e} m at t = {t[np.argmax(d)]:.2f} s, tol {tol:.4e} m"
    # the shortening (≤ 0) against x_hub(L) − L of the exact run, less its stretch
    Om = np.array([SpinUp(CASE["rate"], CASE["duration"])(tk)[1] for tk in t])
    stretch = CASE["mass_per_length"] * Om**2 * CASE["length"] ** 3 / (3 * CASE["EA"])
    da = np.abs(short - (reference["tip_axial"] - stretch))
    assert np.max(da) < slope**2 * float(np.max(np.abs(short))) + 1e-4
    assert np.max(np.abs(short)) > 0.01
