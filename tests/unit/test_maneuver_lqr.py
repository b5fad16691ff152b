"""Paper 1's first-order control along the nominal: model, gains, poles, feedforward."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import linear_sum_assignment

from flexrobot.controllers.maneuver.plan import Maneuver
from flexrobot.controllers.maneuver.lqr_design import design, ticks
from flexrobot.errors import InvalidParameter
from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset

# paper 1, Table 3 (alpha = 0.1), closed-loop poles in the time-invariant period
TABLE3 = np.array([-0.169 + 0.546j, -0.169 - 0.546j, 0.493e-2, 0.120e-1, 0.125, 0.204, 0.302 + 0.148j,
                   0.302 - 0.148j, 0.454 + 0.493j, 0.454 - 0.493j, 0.468 + 0.323j, 0.468 - 0.323j,
                   0.536 + 0.5j, 0.536 - 0.5j, 0.749 + 0.086j, 0.749 - 0.086j, 0.792, 0.803 + 0.0976j,
                   0.803 - 0.0976j, 0.805, 0.807, 0.814 + 0.00362j, 0.814 - 0.00362j, 0.817, 0.817, 0.817,
                   0.819, 0.821 + 0.00366j, 0.821 - 0.00366j, 0.822, 0.822, 0.827])


@pytest.fixture(scope="module")
def model():
    return RobotModel(preset("lim1992"))


@pytest.fixture(scope="module")
def d01(model):
    return design(model, Maneuver(), alpha=0.1)


def match(z, table):
    D = np.abs(z[:, None] - table[None, :])
    i, j = linear_sum_assignment(D)
    return D[i, j].max()


def test_table3_poles_and_prescribed_stability(d01):
    z = d01.closed_loop_poles()
    assert len(z) == 32
    assert match(z, TABLE3) <= 0.05
    assert np.abs(z).max() <= np.exp(-0.1)


def test_alpha1_is_prescribed_but_does_not_match_table4(model):
    d1 = design(model, Maneuver(), alpha=1.0)
    z = d1.closed_loop_poles()
    assert np.abs(z).max() <= np.exp(-1.0)           # the theory's guarantee holds ...
    assert np.linalg.norm(d1.G[d1.k_f]) > 1e5        # ... with gains of order 1e5 (README)


def test_first_order_model_predicts_the_nonlinear_plant(model, d01):
    """Perturb the nominal at t_k by ε δx and integrate one sample: the prediction error of
    Φ_k δx scales as ε²."""
    k = 100
    T = d01.T
    rng = np.random.default_rng(0)
    dx = rng.standard_normal(2 * model.n)
    dx /= np.linalg.norm(dx)
    F = d01.F0[k]
    # the nominal is exact under E F0 + r: integrate the nominal itself the same way
    from flexrobot.controllers.maneuver.plan import nominal_state, zero_order_forces
    q, qd, qdd = nominal_state(model, Maneuver(), k * T)
    _, r = zero_order_forces(model, q, qd, qdd)

    N = model.n

    def step(x0):
        sol = solve_ivp(lambda t, x: np.concatenate([x[N:], model.qdd(x[:N], x[N:], F, t, r)]),
                        (k * T, (k + 1) * T), x0, method="DOP853", rtol=1e-12, atol=1e-14)
        return sol.y[:, -1]

    base = step(d01.x0[k])
    errs = []
    for eps in (1e-2, 1e-3, 1e-4, 1e-5):
        pred = d01.Phi[k] @ (eps * dx)
        errs.append(np.linalg.norm(step(d01.x0[k] + eps * dx) - base - pred))
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all(ratios > 50), ratios          # ~100 per decade: second order


def test_bad_design_input(model):
    with pytest.raises(InvalidParameter, match="must divide t_f"):
        design(model, Maneuver(), T=0.03)
    with pytest.raises(InvalidParameter, match="r_weight"):
        design(model, Maneuver(), r_weight=0.0)
    assert ticks(2.5, 0.01) == 250 and ticks(4.0, 0.0025) == 1600
