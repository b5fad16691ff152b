"""Stepper (flexrobot.numerics.integrator) on toy ODEs with analytic solutions."""

import math

import numpy as np
import pytest
from scipy.linalg import expm

from flexrobot.errors import IntegrationFailed, InvalidParameter
from flexrobot.numerics.integrator import METHODS, Stepper

# damped oscillator x'' + 0.2 x' + 4 x = u, as a first-order system
A = np.array([[0.0, 1.0], [-4.0, -0.2]])
B = np.array([0.0, 1.0])


def rhs(t, x, u):
    return A @ x + B * (0.0 if u is None else u[0])


def jac(t, x, u):
    return A


def exact(t, x0):
    return expm(A * t) @ x0


def norm_err(x, ref, rtol, atol):
    return np.max(np.abs(x - ref) / (atol + rtol * np.abs(ref)))


@pytest.mark.parametrize("method", [m for m in METHODS if m not in ("RK4", "DOP853-fixed")])
def test_adaptive_methods_match_analytic_solution(method):
    x0 = np.array([1.0, 0.0])
    st = Stepper(rhs, method=method, rtol=1e-9, atol=1e-12, jac=jac)
    st.reset(0.0, x0)
    h = 0.05
    for k in range(40):
        st.step(h, [0.0])
    assert st.t == pytest.approx(2.0)
    # global error over 40 restarts: allow a factor 1000 over the local tolerance
    assert norm_err(st.x, exact(2.0, x0), 1e-9, 1e-12) < 1e3


def test_input_is_held_over_the_step():
    st = Stepper(lambda t, x, u: np.array([u[0]]), method="RK45")
    st.reset(0.0, [0.0])
    st.step(0.5, [2.0])
    st.step(0.5, [-1.0])
    assert st.x[0] == pytest.approx(2.0 * 0.5 - 1.0 * 0.5, abs=1e-14)


def _fixed_step_error(method, max_step, h, steps):
    x0 = np.array([1.0, 0.0])
    st = Stepper(rhs, method=method, max_step=max_step)
    st.reset(0.0, x0)
    for _ in range(steps):
        st.step(h, [0.0])
    assert st.n_internal_steps == round(h / max_step)
    return np.abs(st.x - exact(h * steps, x0)).max()


@pytest.mark.parametrize("method, steps, h, n, bounds", [("RK4", (0.02, 0.01), 0.1, 10, (12.0, 20.0)),
                                                         ("DOP853-fixed", (0.2, 0.1), 0.4, 5, (150.0, 400.0))])
def test_fixed_step_methods_converge_at_their_order(method, steps, h, n, bounds):
    """Halving the sub-step divides the error by about 2^order (RK4: 16, DOP853-fixed: 256)."""
    ratio = _fixed_step_error(method, steps[0], h, n) / _fixed_step_error(method, steps[1], h, n)
    assert bounds[0] < ratio < bounds[1]


def test_dop853_fixed_is_scipys_step():
    """DOP853-fixed takes exactly the step of scipy's DOP853 (the same tableau)."""
    from scipy.integrate import DOP853

    x0 = np.array([1.0, 0.0])
    st = Stepper(rhs, method="DOP853-fixed")
    st.reset(0.0, x0)
    st.step(0.1, [0.0])
    sc = DOP853(lambda t, x: rhs(t, x, [0.0]), 0.0, x0, 0.1, first_step=0.1, rtol=1e-3, atol=1e-6)
    sc.step()
    assert sc.t == 0.1 and np.abs(st.x - sc.y).max() < 1e-15


@pytest.mark.parametrize("method", ["RK45", "DOP853", "Radau", "BDF", "LSODA", "RK4", "DOP853-fixed"])
def test_restore_reproduces_bit_for_bit(method):
    st = Stepper(rhs, method=method, rtol=1e-7, atol=1e-10, jac=jac,
                 max_step=0.01 if method in ("RK4", "DOP853-fixed") else 0.0)
    st.reset(0.0, [1.0, 0.5])
    for k in range(5):
        st.step(0.1, [math.sin(k)])
    saved = st.get_state()
    first = [st.step(0.1, [math.cos(k)]).copy() for k in range(5)]
    st.set_state(saved)
    second = [st.step(0.1, [math.cos(k)]).copy() for k in range(5)]
    for a, b in zip(first, second):
        assert np.array_equal(a, b)  # exact, not approximate
    # the state itself is plain data
    assert isinstance(saved["x"], list) and isinstance(saved["t"], float)


def test_nonfinite_state_raises_with_time_and_leaves_state():
    # x' = x^2 blows up at t = 1 for x0 = 1
    st = Stepper(lambda t, x, u: x ** 2, method="RK45", rtol=1e-6, atol=1e-9)
    st.reset(0.0, [1.0])
    st.step(0.5, None)
    before = st.get_state()
    with pytest.raises(IntegrationFailed, match=r"t = 0\.5 s"):
        st.step(1.0, None)
    assert st.get_state() == before


@pytest.mark.parametrize("method", ["RK4", "DOP853-fixed", "RK45"])
def test_overflow_in_the_python_loops_is_a_failure_not_a_warning(method):
    # the stepper's own loops set numpy's error state (the FMU adapters no longer wrap a
    # compiled step in numpy.errstate): overflow on the way to inf raises IntegrationFailed,
    # and no RuntimeWarning reaches the host
    import warnings

    st = Stepper(lambda t, x, u: x ** 4, method=method, max_step=0.5)
    st.reset(0.0, [1e100])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(IntegrationFailed, match="non-finite"):
            st.step(1.0, None)


@pytest.mark.parametrize("method", METHODS)
def test_rhs_returning_nan_fails_cleanly(method):
    # regression: scipy's initial step selection makes h = NaN from a NaN derivative and its
    # step loop then never ends (the host hung); the stepper must fail at once instead
    st = Stepper(lambda t, x, u: np.array([np.nan]), method=method, jac=lambda t, x, u: np.zeros((1, 1)))
    st.reset(0.0, [1.0])
    with pytest.raises(IntegrationFailed, match="non-finite derivative"):
        st.step(0.1, None)


@pytest.mark.parametrize("method", METHODS)
def test_rhs_turning_nan_later_fails_cleanly(method):
    f = (lambda t, x, u: np.array([1.0 if x[0] < 1.05 else np.nan]))
    st = Stepper(f, method=method, jac=lambda t, x, u: np.zeros((1, 1)), max_step=0.01)
    st.reset(0.0, [1.0])
    st.step(0.01, None)  # fine
    with pytest.raises(IntegrationFailed):
        for _ in range(20):
            st.step(0.01, None)


def test_rk4_nonfinite_detected():
    st = Stepper(lambda t, x, u: np.array([np.inf]), method="RK4")
    st.reset(0.0, [1.0])
    with pytest.raises(IntegrationFailed, match="non-finite"):
        st.step(0.1, None)


def test_runaway_step_loop_is_bounded():
    st = Stepper(rhs, method="RK45", max_step=1e-4, max_internal_steps=50)
    st.reset(0.0, [1.0, 0.0])
    with pytest.raises(IntegrationFailed, match="internal steps"):
        st.step(0.1, [0.0])


def test_rhs_exception_becomes_integration_failed():
    def bad(t, x, u):
        raise np.linalg.LinAlgError("singular mass matrix")

    st = Stepper(bad, method="Radau", jac=jac)
    st.reset(0.0, [1.0, 0.0])
    with pytest.raises(IntegrationFailed, match="singular mass matrix"):
        st.step(0.1, None)


@pytest.mark.parametrize("kwargs", [{"method": "Euler"}, {"rtol": 0.0}, {"atol": math.nan}, {"max_step": -1.0}])
def test_invalid_settings(kwargs):
    with pytest.raises(InvalidParameter):
        Stepper(rhs, **kwargs)


def test_step_size_suggestion_is_carried_and_bounded():
    st = Stepper(rhs, method="RK45", rtol=1e-6, atol=1e-9)
    st.reset(0.0, [1.0, 0.0])
    st.step(1.0, [0.0])
    assert st.h_abs is not None and st.h_abs > 0
    st.step(1e-3, [0.0])  # first_step is clipped to the (short) step: must not raise
    assert st.t == pytest.approx(1.001)
