"""The compiled planar kernel with geometric stiffening (``stiffening="foreshortening"``), and
its input ramp (``input_hold = first``), against the numpy reference.

Issue 14's tolerances, as in test_kernel.py: M and h within 1e-13 relative to their largest
entry; q̈ by its backward error ‖M q̈ + h + K q − E F‖ ≤ 1e-13 (‖M‖‖q̈‖ + ‖h‖ + ‖K q‖ + ‖E F‖);
whole steps against Stepper's Python loops over the same compiled right-hand side. The
stiffened trajectory over the torque case (1e-9 m) is in tests/long/test_kernel_stiffened.py.
The states bend the arms far enough (elastic coordinates of the order of the tip deflection)
that the foreshortening terms are many orders above the tolerances: each test also checks that
the linear model's values violate them.
"""

import math
import os

import numpy as np
import pytest

from flexrobot import kernel
from flexrobot.numerics.integrator import Stepper
from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset

REQUIRED = os.environ.get(kernel.ENV_REQUIRE, "").strip() not in ("", "0")
FS = "foreshortening"

#: (preset, modes1, modes2, family)
VARIANTS = [
    ("chen1993", 5, 5, "interleaved"),
    ("lim1992", 5, 5, "quasi-comparison"),
    ("lim1992", 2, 2, "clamped-free"),
    ("chen1993", 4, 1, "eq13-literal"),
    ("lim1992", 8, 8, "interleaved"),
    ("chen1993", 0, 0, "interleaved"),
]
IDS = [f"{p}-n{a},{b}-{f}" for p, a, b, f in VARIANTS]
#: whole steps against the Python loop, relative to the state's largest entry. RK4: the C loop
#: does Stepper's operations in Stepper's order. DOP853-fixed: the stage sums a_j·K run in
#: another order than numpy's matrix product, and the ~1e-16 differences of the stage states
#: move q̈ by its rounding noise (cond M ~ 1e6): on chen1993 with centimetre deflections the
#: paper's (linear) model already parts by 1e-10 to 7e-10 in one 1 ms step, the stiffened one
#: by 1e-10 to 3e-10 (measured)
DOP853_TOL = 2e-9


def _params(name, m1, m2, family):
    return preset(name, modes1=m1, modes2=m2, family=family)


def _pair(params, stiffening=FS):
    st = kernel.status()
    if not st["compiled"]:
        if REQUIRED:
            pytest.fail(f"FLEXROBOT_REQUIRE_KERNEL=1 but the compiled kernel is unavailable: {st['reason']}")
        pytest.skip(f"compiled kernel unavailable: {st['reason']}")
    ref = RobotModel(params, kernel="numpy", stiffening=stiffening)
    comp = RobotModel(params, kernel="compiled", stiffening=stiffening)
    assert ref.kernel == "numpy" and comp.kernel == "compiled"
    return ref, comp


def _states(model, count=5, seed=0):
    """Random states: angles ±0.3 rad about the initial ones, elastic coordinates and rates of
    order 1 in their units (tip deflections of centimetres), random inputs."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = model.q0 + 0.3 * rng.standard_normal(model.n)
        q[6:] = 0.05 * rng.standard_normal(model.n - 6)
        qd = rng.standard_normal(model.n)
        F = 10.0 * rng.standard_normal(len(model.input_names))
        yield q, qd, F


def _rel(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


def _backward_error(ref, q, qd, F, qdd):
    M, h = ref.mass_and_h(q, qd)
    Kq = ref.K @ q
    EF = ref.input_matrix(q) @ F
    r = M @ qdd + h + Kq - EF
    scale = np.linalg.norm(M, 2) * np.linalg.norm(qdd) + np.linalg.norm(h) + np.linalg.norm(Kq) + np.linalg.norm(EF)
    return np.linalg.norm(r) / scale


def test_stiffened_model_selects_the_compiled_kernel():
    st = kernel.status()
    if not st["compiled"]:
        pytest.skip(f"compiled kernel unavailable: {st['reason']}")
    m = RobotModel(preset("chen1993"), stiffening=FS)
    assert m.kernel == "compiled" and m._kernel.stiffened and m.whole_step is not None
    assert not RobotModel(preset("chen1993"))._kernel.stiffened


@pytest.mark.parametrize("variant", VARIANTS, ids=IDS)
def test_stiffened_mass_matrix_and_h_match_numpy(variant):
    ref, comp = _pair(_params(*variant))
    lin = RobotModel(_params(*variant), kernel="numpy")
    ne = ref.n - 6
    for q, qd, _ in _states(ref):
        Mr, hr = ref.mass_and_h(q, qd)
        Mc, hc = comp.mass_and_h(q, qd)
        assert _rel(Mc, Mr) <= 1e-13 and _rel(hc, hr) <= 1e-13
        assert _rel(comp.mass_matrix(q), Mr) <= 1e-13
        assert np.array_equal(Mc, Mc.T)
        assert comp.energy(q, qd) == pytest.approx(ref.energy(q, qd), rel=1e-13)
        if ne:
            # the foreshortening terms are far above the tolerance at these states
            Ml, hl = lin.mass_and_h(q, qd)
            assert _rel(Ml, Mr) > 1e-6 and _rel(hl, hr) > 1e-6


@pytest.mark.parametrize("variant", VARIANTS, ids=IDS)
def test_stiffened_qdd_backward_error(variant):
    ref, comp = _pair(_params(*variant))
    lin = RobotModel(_params(*variant), kernel="compiled")
    rng = np.random.default_rng(3)
    for q, qd, F in _states(ref, seed=1):
        x = np.concatenate([q, qd])
        xd = comp.derivatives(0.0, x, F)
        assert np.array_equal(xd[:ref.n], qd)
        assert _backward_error(ref, q, qd, F, xd[ref.n:]) <= 1e-13
        assert _backward_error(ref, q, qd, F, comp.qdd(q, qd, F)) <= 1e-13
        noisy = xd[ref.n:] * (1.0 + 1e-8 * rng.standard_normal(ref.n))
        assert _backward_error(ref, q, qd, F, noisy) > 1e-11
        if ref.n > 6:
            assert _backward_error(ref, q, qd, F, lin.qdd(q, qd, F)) > 1e-9


@pytest.mark.parametrize("variant", VARIANTS[:3] + VARIANTS[5:], ids=IDS[:3] + IDS[5:])
def test_stiffened_outputs_match_numpy(variant):
    """Pose and rate (the tip shortening moves joints 2, 3 and the end-effector), a12, a23,
    tip deflections and energy from the compiled outputs."""
    ref, comp = _pair(_params(*variant))
    lin = RobotModel(_params(*variant), kernel="compiled")
    for q, qd, F in _states(ref, count=3, seed=2):
        x = np.concatenate([q, qd])
        for diagnostics in (False, True):
            o_r = ref.outputs(0.0, x, F, diagnostics=diagnostics)
            o_c = comp.outputs(0.0, x, F, diagnostics=diagnostics)
            assert list(o_c) == list(o_r) and list(o_c)[-2:] == ["a12", "a23"]
            assert _backward_error(ref, q, qd, F, o_c["qdd"]) <= 1e-13
            for k in ("xe", "ye", "thetae", "xe_dot", "ye_dot", "thetae_dot", "u12", "u23", "u12_dot",
                      "u23_dot", "a12", "a23"):
                assert isinstance(o_c[k], float)
                assert abs(o_c[k] - o_r[k]) <= 1e-13 * max(1.0, abs(o_r[k])), k
            assert o_c["energy"] == pytest.approx(o_r["energy"], rel=1e-13)
            if diagnostics:
                for k in ("body_x", "body_y", "px", "py", "hz"):
                    assert np.allclose(o_c[k], o_r[k], rtol=0, atol=1e-12), k
        if ref.n > 6:
            a12, a23 = ref.shortening(q)
            assert a12 < -1e-6 and a23 < -1e-6
            o_l = lin.outputs(0.0, x, F, diagnostics=False)
            assert abs(o_l["xe"] - o_r["xe"]) + abs(o_l["ye"] - o_r["ye"]) > 1e-6
            assert abs(o_l["xe_dot"] - o_r["xe_dot"]) + abs(o_l["ye_dot"] - o_r["ye_dot"]) > 1e-6


@pytest.mark.parametrize("method, max_step", [("RK4", 0.0), ("RK4", 4e-4), ("DOP853-fixed", 5e-4)])
def test_stiffened_whole_step_matches_the_python_loop(method, max_step):
    _, comp = _pair(preset("chen1993"))
    x0 = np.concatenate([comp.q0, np.zeros(comp.n)])
    x0[6:comp.n] = 2e-2
    x0[comp.n + 3] = 0.5                                   # arm 1 spinning: centrifugal stiffening
    u = np.linspace(-1.0, 1.0, len(comp.input_names))
    steppers = [Stepper(comp.derivatives, method=method, max_step=max_step, whole_step=ws)
                for ws in (None, comp.whole_step)]
    for st in steppers:
        st.reset(0.0, x0)
        for _ in range(5):
            st.step(1e-3, u)
    a, b = steppers
    assert a.n_internal_steps == b.n_internal_steps == (1 if max_step == 0.0 else math.ceil(1e-3 / max_step))
    tol = 1e-14 if method == "RK4" else DOP853_TOL
    assert np.max(np.abs(b.x - a.x)) <= tol * np.max(np.abs(a.x))
    assert np.max(np.abs(b.x - x0)) > 1e-6


def _ramped(fun, t0, slope):
    """fun with the input ramped as ContinuousSlave._ramped ramps it: u + slope (t − t0)."""
    return lambda t, x, u: fun(t, x, u + slope * (t - t0))


@pytest.mark.parametrize("stiffening", ["none", FS])
@pytest.mark.parametrize("method, max_step", [("RK4", 0.0), ("RK4", 2.5e-4), ("DOP853-fixed", 0.0),
                                              ("DOP853-fixed", 5e-4)])
def test_whole_step_with_an_input_slope_matches_the_python_loop(stiffening, method, max_step):
    """u(t) = u0 + (t − t0) s over the step: the compiled step evaluates the input at every stage
    time as the Python loop does; a held input (slope None) differs visibly."""
    _, comp = _pair(preset("chen1993"), stiffening)
    x0 = np.concatenate([comp.q0, np.zeros(comp.n)])
    x0[6:comp.n] = 1e-2
    nu = len(comp.input_names)
    u0 = np.linspace(-5.0, 5.0, nu)
    slope = np.linspace(300.0, -200.0, nu)
    h = 1e-3
    ends = {}
    for t0 in (0.0, 0.37):                                   # t0 ≠ 0: the ramp is relative to t0
        loop = Stepper(_ramped(comp.derivatives, t0, slope), method=method, max_step=max_step)
        comp_st = Stepper(comp.derivatives, method=method, max_step=max_step, whole_step=comp.whole_step)
        held = Stepper(comp.derivatives, method=method, max_step=max_step, whole_step=comp.whole_step)
        for st in (loop, comp_st, held):
            st.reset(t0, x0)
        xa = loop.step(h, u0)
        xb = comp_st.step(h, u0, slope=slope)
        xh = held.step(h, u0)
        tol = 1e-14 if method == "RK4" else DOP853_TOL
        assert np.max(np.abs(xb - xa)) <= tol * np.max(np.abs(xa)), t0
        assert np.max(np.abs(xh - xa)) > 1e3 * tol * np.max(np.abs(xa))
        ends[t0] = xb
    # the ramp is taken relative to t0 (an absolute t would add 0.37 s × slope ≈ 100 N m);
    # (t0 + c dt) − t0 rounds differently for t0 = 0.37, hence not bit for bit
    assert np.max(np.abs(ends[0.0] - ends[0.37])) <= 1e-8 * np.max(np.abs(ends[0.0]))


def test_whole_step_refuses_a_slope_of_the_wrong_length():
    _, comp = _pair(preset("chen1993", modes=2))
    x0 = np.concatenate([comp.q0, np.zeros(comp.n)])
    nu = len(comp.input_names)
    with pytest.raises(ValueError, match="slope"):
        comp.whole_step("RK4", 0.0, x0, 1e-3, 1, np.zeros(nu), slope=np.zeros(nu + 1))


def test_first_hold_runs_compiled_whole_steps():
    """The plant FMU with input_hold = first hands the slope to the compiled whole step (one call
    per communication step, with the slope from the previous point) and its states match the
    Python loop over the ramped input."""
    from flexrobot.fmi import instantiate
    from flexrobot.plant.plant_fmu import PlantFmu

    if not kernel.status()["compiled"]:
        pytest.skip("compiled kernel unavailable")
    constants = PlantFmu.resolve_constants({"preset": "chen1993", "modes": 3, "family": "interleaved"})
    s = instantiate(PlantFmu, constants, instance_name="plant")
    vr = {v.name: v.value_reference for v in s.vars.values()}
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.set_string([vr["method"], vr["input_hold"]], ["RK4", "first"])
    s.set_real([vr["max_step"]], [2.5e-4])
    s.exit_initialization_mode()
    assert s.failure is None and s.model.kernel == "compiled"
    calls = []
    ws = s.stepper.whole_step
    s.stepper.whole_step = lambda *a, **k: calls.append(k.get("slope")) or ws(*a, **k)
    m = s.model
    i1 = m.input_names.index("M1")
    T, steps = 1e-3, 6
    ref = Stepper(m.derivatives, method="RK4", max_step=2.5e-4)
    ref.reset(0.0, s.stepper.x)
    prev = None
    for k in range(steps):
        t = k * T
        v = 50.0 * math.sin(3.0 * t) + 20.0 * t
        s.set_real([vr["M1"]], [v])
        assert s.do_step(t, T)
        u = np.zeros(len(m.input_names))
        u[i1] = v
        slope = None if prev is None else (u - prev[1]) / (t - prev[0])
        ref.t = t
        ref.fun = m.derivatives if slope is None else _ramped(m.derivatives, t, slope)
        ref.step(T, u)
        prev = (t, u)
        assert np.max(np.abs(s.stepper.x - ref.x)) <= 1e-13 * np.max(np.abs(ref.x)), k
    assert len(calls) == steps and calls[0] is None
    assert all(c is not None and c[i1] != 0.0 for c in calls[1:])


def test_a_stiffened_arm_beyond_the_kernel_falls_back_with_the_reason(monkeypatch):
    """More modes on one arm than the compiled foreshortening supports: numpy with a warning
    naming the limit, or KernelUnavailable when the kernel is required; the paper's model of
    the same size stays compiled."""
    if not kernel.status()["compiled"]:
        pytest.skip("compiled kernel unavailable")
    monkeypatch.delenv(kernel.ENV_KERNEL, raising=False)
    monkeypatch.delenv(kernel.ENV_REQUIRE, raising=False)
    limit = kernel.load().fr_max_stiffened_arm_modes()
    p = preset("chen1993", modes1=limit + 1, modes2=1, family="clamped-free")
    with pytest.warns(kernel.KernelFallbackWarning, match=f"{limit + 1} modes on one arm"):
        m = RobotModel(p, stiffening=FS)
    assert m.kernel == "numpy" and m.whole_step is None
    with pytest.raises(kernel.KernelUnavailable, match="per arm"):
        RobotModel(p, kernel="compiled", stiffening=FS)
    assert RobotModel(p, kernel="compiled").kernel == "compiled"
