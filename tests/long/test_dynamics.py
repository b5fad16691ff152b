"""Equations of motion: structure, independent references, conservation, beam limits.

Long-horizon physics checks split from tests/unit/test_dynamics.py (no FMU; seconds of CPU each): test_free_floating_conservation_10s.
"""


import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset

PRESETS = ["lim1992", "chen1993"]


# --- an independent model: positions of mass points, Jacobians by finite differences -------


@pytest.mark.parametrize("stiffening", ["none", "foreshortening"])
@pytest.mark.parametrize("name", PRESETS)
def test_free_floating_conservation_10s(name, stiffening):
    """Zero input, initial deflection and rigid velocities: p, H, E drift < 1e-8 relative
    (paper's model), < 1e-9 with the foreshortening option (issue 15).

    Quantities that start near zero are measured against m_tot·v_ref (momentum) and
    m_tot·v_ref·L_ref (angular momentum), v_ref = 1 m/s, L_ref = the reach of the arms."""
    # with the option on: 2 modes per arm and tolerances 1e-11 keep the CPU near 30 s (the
    # 10 s run at 3e-2 deflection shortens the tips by 2–4 mm); measured drift <= 2.3e-10
    stiff = stiffening != "none"
    model = RobotModel(preset(name, modes=2 if stiff else 3), stiffening=stiffening)
    tol = 1e-9 if stiff else 1e-8
    itol = 1e-11 if stiff else 1e-12
    p = model.params
    q0 = model.q0.copy()
    # with the option on, deflections large enough for the quadratic terms to matter
    q0[6:] = 1e-3 if stiffening == "none" else 3e-2
    qd0 = np.zeros(model.n)
    qd0[:6] = [0.3, -0.2, 0.05, -0.1, 0.2, 0.15]
    F = np.zeros(len(model.input_names))
    sol = solve_ivp(lambda t, x: model.derivatives(t, x, F), (0, 10), np.concatenate([q0, qd0]),
                    method="DOP853", rtol=itol, atol=itol, t_eval=np.linspace(0, 10, 21))
    assert sol.success
    N = model.n
    mtot = p.base_mass + p.arm1_mass + p.arm2_mass + p.ee_mass
    Lref = p.arm1_length + p.arm2_length
    E = np.array([model.energy(x[:N], x[N:]) for x in sol.y.T])
    mom = np.array([model.momentum(x[:N], x[N:]) for x in sol.y.T])
    assert np.max(np.abs(E - E[0])) < tol * abs(E[0])
    for i, ref in ((0, mtot * 1.0), (1, mtot * 1.0), (2, mtot * 1.0 * Lref)):
        scale = max(abs(mom[0, i]), ref)
        assert np.max(np.abs(mom[:, i] - mom[0, i])) < tol * scale


