"""The plant's ``input_hold`` parameter (issue 14, item 5), on PlantFmu instantiated directly.

``zero`` (the default) must be today's stepping bit for bit; ``first`` must integrate a linear
input exactly (to round-off, the same integrator being used), from the second step on (the
first step has no previous point and holds).
"""

import numpy as np
import pytest

from flexrobot.fmi import instantiate
from flexrobot.numerics.integrator import Stepper
from flexrobot.plant.plant_fmu import PlantFmu

CHEN = {"preset": "chen1993", "modes": 2, "family": "clamped-free"}
T, STEPS = 0.01, 30
A, B = 5.0, 40.0          # M1(t) = A + B t, N m


@pytest.fixture(scope="module")
def constants():
    return PlantFmu.resolve_constants(CHEN)


def vr(s, name):
    return next(v.value_reference for v in s.vars.values() if v.name == name)


def run_fmu(constants, hold, method="RK4", max_step=2.5e-3, save_at=None):
    s = instantiate(PlantFmu, constants, instance_name="plant")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    if hold is not None:
        s.set_string([vr(s, "input_hold")], [hold])
    s.set_string([vr(s, "method")], [method])
    s.set_real([vr(s, "max_step")], [max_step])
    s.exit_initialization_mode()
    assert s.failure is None, s.failure
    m1 = vr(s, "M1")
    X, saved = [], None
    for k in range(STEPS):
        if k == save_at:
            saved = s._get_fmu_state()
        s.set_real([m1], [A + B * k * T])
        assert s.do_step(k * T, T)
        X.append(s.stepper.x.copy())
    return s, np.array(X), saved


def run_reference(model, inputs, method="RK4", max_step=2.5e-3, whole_step=True):
    """The plant's stepping as it was before input_hold: Stepper with the input at each step."""
    x0 = np.concatenate([model.q0, model.qd0])
    st = Stepper(model.derivatives, method=method, rtol=PlantFmu.DEFAULT_RTOL, atol=PlantFmu.DEFAULT_ATOL,
                 max_step=max_step, jac=model.jacobian, max_internal_steps=PlantFmu.MAX_INTERNAL_STEPS,
                 whole_step=model.whole_step if whole_step else None)
    st.reset(0.0, x0)
    X = []
    for k in range(STEPS):
        st.t = k * T
        st.fun = inputs(k)
        X.append(st.step(T, np.zeros(len(model.input_names))).copy())
    return np.array(X)


def test_default_is_zero_and_bad_value_latches(constants):
    s, _, _ = run_fmu(constants, None)
    assert s.input_hold == "zero"
    bad = instantiate(PlantFmu, constants, instance_name="plant")
    bad.setup_experiment(0.0)
    bad.enter_initialization_mode()
    bad.set_string([vr(bad, "input_hold")], ["linear"])
    bad.exit_initialization_mode()
    assert bad.failure and "'input_hold'" in bad.failure and "linear" in bad.failure


@pytest.mark.parametrize("method, max_step", [("RK4", 2.5e-3), ("DOP853", 0.0)])
def test_zero_hold_is_todays_stepping_bit_for_bit(constants, method, max_step):
    s, X, _ = run_fmu(constants, "zero", method, max_step)
    m = s.model
    i1 = m.input_names.index("M1")

    # today's stepper: the held input through the compiled whole step (RK4) or scipy (DOP853)
    st = Stepper(m.derivatives, method=method, rtol=s.rtol, atol=s.atol, max_step=max_step,
                 jac=m.jacobian, max_internal_steps=PlantFmu.MAX_INTERNAL_STEPS, whole_step=m.whole_step)
    st.reset(0.0, np.concatenate([m.q0, m.qd0]))
    ref = []
    for k in range(STEPS):
        st.t = k * T
        u = np.zeros(len(m.input_names))
        u[i1] = A + B * k * T
        ref.append(st.step(T, u).copy())
    assert np.array_equal(X, np.array(ref))
    # and the held input differs visibly from the linear one (the next test's claim has teeth)
    lin = run_reference(m, lambda k: (lambda t, x, _u, k=k: m.derivatives(
        t, x, _unit(m, i1, A + B * (t if k > 0 else 0.0)))), method, max_step, whole_step=False)
    assert np.max(np.abs(X[:, :6] - lin[:, :6])) > 1e-7


def _unit(m, i, v):
    u = np.zeros(len(m.input_names))
    u[i] = v
    return u


def test_first_hold_is_exact_for_a_linear_input(constants):
    s, X, _ = run_fmu(constants, "first")
    m = s.model
    i1 = m.input_names.index("M1")
    # the linear input A + B t, except on the first step (no previous point: held at M1(0))
    ref = run_reference(m, lambda k: (lambda t, x, _u, k=k: m.derivatives(
        t, x, _unit(m, i1, A + B * (t if k > 0 else 0.0)))), whole_step=False)
    scale = np.max(np.abs(ref), axis=0) + 1e-12
    assert np.max(np.abs(X - ref) / scale) < 1e-10
    # the published acceleration is at the extrapolated input at t + h
    x = s.stepper.x
    assert np.allclose(s.qdd, m.derivatives(STEPS * T, x, _unit(m, i1, A + B * STEPS * T))[m.n:],
                       rtol=1e-12, atol=1e-12)


def test_first_hold_state_restore_reproduces(constants):
    s, X, saved = run_fmu(constants, "first", save_at=10)
    s._set_fmu_state(saved)
    m1 = vr(s, "M1")
    for k in range(10, STEPS):
        s.set_real([m1], [A + B * k * T])
        assert s.do_step(k * T, T)
    assert np.array_equal(s.stepper.x, X[-1])
