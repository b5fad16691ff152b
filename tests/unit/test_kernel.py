"""The compiled planar kernel (flexrobot.kernel) against the numpy reference model.

Tolerances are issue 14's: M and h within 1e-13 relative to their largest entry; q̈ by its
backward error ‖M q̈ + h + K q − E F‖ ≤ 1e-13 (‖M‖‖q̈‖ + ‖h‖ + ‖K q‖ + ‖E F‖) (M has cond ~1e6:
two correct summation orders give q̈ differing by ~5e-11 relative, so q̈ is not compared
entry by entry); trajectories within 1e-9 m over the torque case and the maneuver's input
history. Under FLEXROBOT_REQUIRE_KERNEL=1 a missing compiled kernel fails these tests instead
of skipping them.
"""

import math
import os
import warnings

import numpy as np
import pytest
from scipy.integrate import DOP853

from flexrobot import kernel
from flexrobot.errors import IntegrationFailed
from flexrobot.kernel.bench import torque_case
from flexrobot.numerics.integrator import Stepper
from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset

REQUIRED = os.environ.get(kernel.ENV_REQUIRE, "").strip() not in ("", "0")

#: (preset, modes1, modes2, family): both presets, several mode counts and every family
VARIANTS = [
    ("lim1992", 5, 5, "quasi-comparison"),
    ("chen1993", 5, 5, "interleaved"),
    ("lim1992", 2, 2, "clamped-free"),
    ("chen1993", 3, 3, "quasi-comparison"),
    ("chen1993", 0, 0, "interleaved"),
    ("lim1992", 8, 8, "interleaved"),
    ("chen1993", 4, 1, "eq13-literal"),
    ("lim1992", 1, 3, "clamped-free"),
]
IDS = [f"{p}-n{a},{b}-{f}" for p, a, b, f in VARIANTS]


def _params(name, m1, m2, family):
    return preset(name, modes1=m1, modes2=m2, family=family)


def _pair(params):
    """(numpy reference, compiled) models; skips, or fails when the kernel is required, if the
    compiled kernel is unavailable."""
    st = kernel.status()
    if not st["compiled"]:
        if REQUIRED:
            pytest.fail(f"FLEXROBOT_REQUIRE_KERNEL=1 but the compiled kernel is unavailable: {st['reason']}")
        pytest.skip(f"compiled kernel unavailable: {st['reason']}")
    ref, comp = RobotModel(params, kernel="numpy"), RobotModel(params, kernel="compiled")
    assert ref.kernel == "numpy" and comp.kernel == "compiled"
    return ref, comp


def _states(model, count=5, seed=0):
    """Random states well away from the initial one: angles ±0.3 rad about it, elastic
    coordinates of the order of the arm's tip deflection, rates of 1 per s, random inputs."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = model.q0 + 0.3 * rng.standard_normal(model.n)
        qd = rng.standard_normal(model.n)
        F = 10.0 * rng.standard_normal(len(model.input_names))
        yield q, qd, F


def _backward_error(ref, q, qd, F, qdd, Qext=None):
    """‖M q̈ + h + K q − E F − Q_ext‖ / (‖M‖‖q̈‖ + ‖h‖ + ‖K q‖ + ‖E F‖ + ‖Q_ext‖), with the
    numpy reference's M, h, K and E(q)."""
    M, h = ref.mass_and_h(q, qd)
    Kq = ref.K @ q
    EF = ref.input_matrix(q) @ F
    Q = np.zeros(ref.n) if Qext is None else Qext
    r = M @ qdd + h + Kq - EF - Q
    scale = (np.linalg.norm(M, 2) * np.linalg.norm(qdd) + np.linalg.norm(h) + np.linalg.norm(Kq)
             + np.linalg.norm(EF) + np.linalg.norm(Q))
    return np.linalg.norm(r) / scale


@pytest.mark.parametrize("variant", VARIANTS, ids=IDS)
def test_mass_matrix_and_h_match_numpy(variant):
    ref, comp = _pair(_params(*variant))
    for q, qd, _ in _states(ref):
        Mr, hr = ref.mass_and_h(q, qd)
        Mc, hc = comp.mass_and_h(q, qd)
        assert np.max(np.abs(Mc - Mr)) <= 1e-13 * np.max(np.abs(Mr))
        assert np.max(np.abs(hc - hr)) <= 1e-13 * np.max(np.abs(hr))
        Mc2 = comp.mass_matrix(q)
        assert np.max(np.abs(Mc2 - Mr)) <= 1e-13 * np.max(np.abs(Mr))
        assert np.array_equal(Mc, Mc.T)
        assert comp.energy(q, qd) == pytest.approx(ref.energy(q, qd), rel=1e-13)


@pytest.mark.parametrize("variant", VARIANTS, ids=IDS)
def test_qdd_backward_error(variant):
    ref, comp = _pair(_params(*variant))
    rng = np.random.default_rng(7)
    for q, qd, F in _states(ref, seed=1):
        x = np.concatenate([q, qd])
        xd = comp.derivatives(0.0, x, F)
        assert np.array_equal(xd[:ref.n], qd)
        assert _backward_error(ref, q, qd, F, xd[ref.n:]) <= 1e-13
        assert _backward_error(ref, q, qd, F, comp.qdd(q, qd, F)) <= 1e-13
        Qext = rng.standard_normal(ref.n)
        assert _backward_error(ref, q, qd, F, comp.qdd(q, qd, F, 0.0, Qext), Qext) <= 1e-13
        # the bound is not vacuous: q̈ off by 1e-8 relative, at random, violates it by orders of magnitude
        noisy = xd[ref.n:] * (1.0 + 1e-8 * rng.standard_normal(ref.n))
        assert _backward_error(ref, q, qd, F, noisy) > 1e-11


@pytest.mark.parametrize("variant", VARIANTS[:2] + VARIANTS[4:5], ids=IDS[:2] + IDS[4:5])
def test_outputs_match_numpy(variant):
    ref, comp = _pair(_params(*variant))
    for q, qd, F in _states(ref, count=3, seed=2):
        x = np.concatenate([q, qd])
        for diagnostics in (False, True):
            o_r = ref.outputs(0.0, x, F, diagnostics=diagnostics)
            o_c = comp.outputs(0.0, x, F, diagnostics=diagnostics)
            assert list(o_c) == list(o_r)
            assert np.array_equal(o_c["q"], q) and np.array_equal(o_c["qd"], qd)
            assert _backward_error(ref, q, qd, F, o_c["qdd"]) <= 1e-13
            for k in ("xe", "ye", "thetae", "xe_dot", "ye_dot", "thetae_dot", "u12", "u23", "u12_dot", "u23_dot"):
                assert isinstance(o_c[k], float)
                assert abs(o_c[k] - o_r[k]) <= 1e-13 * max(1.0, abs(o_r[k])), k
            tips = comp.tip_deflections(q, qd, o_c["qdd"])       # numpy, from the compiled q̈
            assert o_c["u12_ddot"] == pytest.approx(tips[4], rel=1e-12, abs=1e-15)
            assert o_c["u23_ddot"] == pytest.approx(tips[5], rel=1e-12, abs=1e-15)
            assert o_c["energy"] == pytest.approx(o_r["energy"], rel=1e-13)
            for k in ("body_x", "body_y", "px", "py", "hz"):
                if diagnostics:
                    assert np.allclose(o_c[k], o_r[k], rtol=0, atol=1e-12), k
                else:
                    assert o_c[k] is None


def test_dop853_tableau_is_scipys():
    stages, A, B, C = kernel._DOP853
    assert stages == DOP853.n_stages == len(B)
    assert np.array_equal(A, DOP853.A[:stages, :stages])
    assert np.array_equal(B, DOP853.B) and np.array_equal(C, DOP853.C[:stages])


@pytest.mark.parametrize("method, max_step", [("RK4", 0.0), ("RK4", 4e-4), ("DOP853-fixed", 0.0),
                                              ("DOP853-fixed", 5e-4)])
def test_whole_step_matches_the_python_loop(method, max_step):
    """The compiled step against Stepper's own loop over the same compiled right-hand side:
    only the loop's arithmetic differs."""
    _, comp = _pair(preset("lim1992"))
    x0 = np.concatenate([comp.q0, np.zeros(comp.n)])
    x0[6:comp.n] = 1e-2
    u = np.linspace(-1.0, 1.0, len(comp.input_names))
    steppers = [Stepper(comp.derivatives, method=method, max_step=max_step, whole_step=ws)
                for ws in (None, comp.whole_step)]
    for st in steppers:
        st.reset(0.0, x0)
        for k in range(5):
            st.step(1e-3, u)
    a, b = steppers[0], steppers[1]
    assert a.n_internal_steps == b.n_internal_steps == (1 if max_step == 0.0 else math.ceil(1e-3 / max_step))
    # RK4: the C loop does Stepper's operations in Stepper's order. DOP853-fixed: the stage sums
    # a_j·K run in another order than numpy's matrix product; the ~1e-16 differences of the
    # stage states move q̈ by its rounding noise (cond M ~ 1e6), ~1e-12 of the state's size
    tol = 1e-14 if method == "RK4" else 1e-11
    assert np.max(np.abs(b.x - a.x)) <= tol * np.max(np.abs(a.x))


def test_whole_step_failure_is_reported_as_by_the_python_loop():
    """DOP853-fixed at T = 10 ms is beyond its stability limit for paper 2's robot (elastic
    modes up to ~800 rad/s): both paths fail at the same communication point, as a
    non-finite state, and leave the stepper at the start of the failed step."""
    ref, comp = _pair(preset("chen1993"))
    failures = []
    for m in (ref, comp):
        with np.errstate(all="ignore"), pytest.raises(IntegrationFailed) as info:
            torque_case(m, "DOP853-fixed", T=1e-2, duration=0.2)
        failures.append(info.value)
    assert failures[0].t == failures[1].t
    for f in failures:
        assert "state became non-finite" in str(f)


def test_wrong_sizes_are_refused():
    _, comp = _pair(preset("lim1992"))
    x = np.concatenate([comp.q0, np.zeros(comp.n)])
    u = np.zeros(len(comp.input_names))
    with pytest.raises(ValueError):
        comp.derivatives(0.0, x[:-1], u)
    with pytest.raises(ValueError):
        comp.derivatives(0.0, x, u[:-1])
    with pytest.raises(ValueError):
        comp.mass_and_h(x[:comp.n - 1], x[comp.n:])
    with pytest.raises(ValueError):
        comp.qdd(x[:comp.n], x[comp.n:], u, 0.0, np.zeros(3))


def test_forced_fallback_works_and_warns(monkeypatch):
    monkeypatch.setenv(kernel.ENV_KERNEL, "numpy")
    monkeypatch.delenv(kernel.ENV_REQUIRE, raising=False)
    p = preset("chen1993", modes=3)
    with pytest.warns(kernel.KernelFallbackWarning, match="FLEXROBOT_KERNEL=numpy"):
        m = RobotModel(p)
    assert m.kernel == "numpy" and m.whole_step is None and m._kernel is None
    ref = RobotModel(p, kernel="numpy")                  # explicit choice: no warning
    x = np.concatenate([m.q0, 0.1 * np.ones(m.n)])
    u = np.ones(len(m.input_names))
    assert np.array_equal(m.derivatives(0.0, x, u), ref.derivatives(0.0, x, u))
    t, X, ee = torque_case(m, "RK4", T=2.5e-3, duration=0.1)
    assert np.all(np.isfinite(X)) and np.ptp(ee[:, 0]) > 0.0
    # the forced fallback contradicts a required kernel
    monkeypatch.setenv(kernel.ENV_REQUIRE, "1")
    with pytest.raises(kernel.KernelUnavailable, match="contradicts"):
        RobotModel(p)


def test_missing_library_falls_back_or_fails_when_required(monkeypatch):
    monkeypatch.delenv(kernel.ENV_KERNEL, raising=False)
    monkeypatch.delenv(kernel.ENV_REQUIRE, raising=False)
    monkeypatch.setattr(kernel, "_loaded", True)
    monkeypatch.setattr(kernel, "_lib", None)
    monkeypatch.setattr(kernel, "_lib_error", "simulated: _planar.so is missing")
    p = preset("lim1992", modes=2)
    with pytest.warns(kernel.KernelFallbackWarning, match="simulated"):
        m = RobotModel(p)
    assert m.kernel == "numpy"
    x = np.concatenate([m.q0, np.zeros(m.n)])
    assert np.all(np.isfinite(m.derivatives(0.0, x, np.zeros(len(m.input_names)))))
    with pytest.raises(kernel.KernelUnavailable, match="simulated"):
        RobotModel(p, kernel="compiled")
    monkeypatch.setenv(kernel.ENV_REQUIRE, "1")
    with pytest.raises(kernel.KernelUnavailable, match="simulated"):
        RobotModel(p)


def test_bad_kernel_choice_is_refused(monkeypatch):
    from flexrobot.errors import InvalidParameter

    with pytest.raises(InvalidParameter, match="kernel"):
        RobotModel(preset("lim1992", modes=1), kernel="fortran")
    monkeypatch.setenv(kernel.ENV_KERNEL, "fast")
    with pytest.raises(InvalidParameter, match="FLEXROBOT_KERNEL"):
        RobotModel(preset("lim1992", modes=1))


@pytest.mark.skipif(not REQUIRED, reason="FLEXROBOT_REQUIRE_KERNEL is not set")
def test_required_kernel_is_in_use_in_process():
    """Under FLEXROBOT_REQUIRE_KERNEL=1 (CI): the compiled kernel is loaded, and a model built
    the default way, and the plant's stepper, use it."""
    st = kernel.status()
    assert st["compiled"], st["reason"]
    with warnings.catch_warnings():
        warnings.simplefilter("error", kernel.KernelFallbackWarning)
        m = RobotModel(preset("chen1993"))
    assert m.kernel == "compiled" and isinstance(m._kernel, kernel.PlanarKernel)
    assert m.whole_step is not None
    calls = []
    ws = m.whole_step
    st = Stepper(m.derivatives, method="RK4", whole_step=lambda *a: calls.append(a) or ws(*a))
    st.reset(0.0, np.concatenate([m.q0, np.zeros(m.n)]))
    st.step(1e-3, np.zeros(len(m.input_names)))
    assert len(calls) == 1


def test_plant_adapter_refuses_an_unknown_kernel():
    from flexrobot.fmi import instantiate
    from flexrobot.plant.plant_fmu import PlantFmu

    constants = PlantFmu.resolve_constants({"preset": "lim1992", "modes": 1, "family": "clamped-free"})
    s = instantiate(PlantFmu, constants, instance_name="plant")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.kernel = "fortran"
    s.exit_initialization_mode()
    assert s.failure and "kernel" in s.failure and "fortran" in s.failure
    assert s.do_step(0.0, 0.01) is False


@pytest.mark.parametrize("variant", VARIANTS[:4], ids=IDS[:4])
@pytest.mark.parametrize("central", [True, False])
def test_the_compiled_jacobian_takes_the_numpy_loops_steps(variant, central):
    # fr_planar_jacobian runs RobotModel.jacobian's finite differences over the kernel's own q̈:
    # the same bits as that loop over PlanarKernel.qdd (what a compiled model's jacobian computed
    # before), and the numpy reference's Jacobian to within the differences' amplification of the
    # two q̈'s disagreement: cond(M) ε |q̈| (cond(M) about 1e6 for chen1993) over a step of 1e-6,
    # 1.7e-5 of the largest entry measured
    ref, comp = _pair(_params(*variant))
    rng = np.random.default_rng(4)
    for q, qd, F in _states(ref, 3):
        x = np.concatenate([q, qd])
        Qext = rng.standard_normal(ref.n)
        J = comp.jacobian(0.0, x, F, Qext=Qext, central=central)
        loop = comp._jacobian_fd(comp._kernel.qdd, 0.0, x, F, 1e-6, Qext, central)
        assert np.array_equal(J, loop)
        Jn = ref.jacobian(0.0, x, F, Qext=Qext, central=central)
        scale = np.abs(Jn).max()
        assert np.max(np.abs(J - Jn)) <= 1e-4 * scale, np.max(np.abs(J - Jn)) / scale
        assert np.array_equal(J[:ref.n, ref.n:], np.eye(ref.n)) and not J[:, :2].any()
