"""The vibration controller's partition (paper 2, Eqs. 22-24, Appendix B) through the compiled
kernel (``fr_planar_partition``) against the numpy reference (``RobotModel._virtual_batch`` and
``h_qd_jacobian_elastic``), at random rigid states of paper 2's robot; the compiled Smith
doubling of the Riccati solve (``fr_stein_smith``) against ``stein_smith``; the warm starts."""

from __future__ import annotations

import numpy as np
import pytest

from flexrobot import kernel as K
from flexrobot.controllers.docking import vibration as V
from flexrobot.robot.factories import model_for_docking
from flexrobot.robot.model import RobotModel

needs_kernel = pytest.mark.skipif(K.load() is None, reason=f"compiled kernel unavailable: {K.status()['reason']}")


@pytest.fixture(scope="module")
def models():
    mc = model_for_docking()
    return mc, RobotModel(mc.params, kernel="numpy")


def _states(n, seed=3):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        qr = np.concatenate([rng.normal(0, 0.5, 2), rng.uniform(-np.pi, np.pi, 4)])
        yield qr, rng.normal(0, 0.5, 6), rng.normal(0, 2.0, 6)


@needs_kernel
def test_the_compiled_partition_is_the_numpy_one(models):
    mc, mn = models
    assert mc.kernel == "compiled" and mn.kernel == "numpy"
    for qr, qdr, acc in _states(20):
        pc, pn = V.partition(mc, qr, qdr, acc), V.partition(mn, qr, qdr, acc)
        assert set(pc) == set(pn)
        for k in pn:
            scale = max(np.max(np.abs(pn[k])), 1e-300)
            # K: central differences with s = 1e-3 amplify the summation-order round-off of
            # M q̈ + h (a few ulps of entries up to ~1e3 here) by 1/(2 s) = 500, against a K of
            # order 1e2 (measured up to 1.8e-11 relative); the other blocks are plain sums
            tol = 1e-10 if k in ("Ke", "Kre", "Kfd") else 1e-13
            assert np.max(np.abs(pc[k] - pn[k])) <= tol * scale, (k, np.max(np.abs(pc[k] - pn[k])) / scale)


@needs_kernel
def test_the_compiled_partition_refuses_a_bad_step(models):
    mc, _ = models
    with pytest.raises(ValueError, match="fd_step"):
        mc._kernel.partition(np.zeros(6), np.zeros(6), np.zeros(6), 0.0)


@needs_kernel
def test_the_controller_gives_the_same_command_on_both_paths(models):
    """One sample of the modified scheme (Eqs. 64, 67-68, 61), exact DARE: the piezo moments of
    the two paths agree to round-off."""
    mc, mn = models
    p = V.VibrationParams(riccati="exact")
    rng = np.random.default_rng(7)
    q = np.concatenate([[0.1, -0.2, 0.3, 0.4, -0.5, 0.6], rng.normal(0, 1e-3, mc.n - 6)])
    qd = np.concatenate([[0.05, 0.02, 0.1, -0.2, 0.3, 0.0], rng.normal(0, 1e-2, mc.n - 6)])
    ur = np.array([1.0, -2.0, 0.5, 0.3, -0.1, 0.2])
    out = [V.VibrationController(m, p, 1e-3).step(0.0, q, qd, np.zeros(mc.n), ur, 0.1, -0.2) for m in (mc, mn)]
    tau_c, tau_n = out[0]["tau"], out[1]["tau"]
    assert np.max(np.abs(tau_c - tau_n)) <= 1e-9 * np.max(np.abs(tau_n)), (tau_c, tau_n)


def _stein_case(rho, seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(20, 20))
    A *= rho / max(abs(np.linalg.eigvals(A)))
    W = rng.normal(size=(20, 20))
    return A, W @ W.T


@needs_kernel
@pytest.mark.parametrize("rho", [0.3, 0.9, 0.999])
def test_the_compiled_stein_doubling_is_the_numpy_one(rho):
    S = K.law_kernel()
    assert S is not None
    for seed in range(3):
        A, W = _stein_case(rho, seed)
        X0, X1 = V.stein_smith(A, W), S.stein(A, W, 1e-14, 40)
        # the same products through the same BLAS dgemm, in the same order: equal to round-off
        # (measured: identical bits)
        assert np.linalg.norm(X1 - X0) <= 1e-13 * np.linalg.norm(X0)
        assert np.linalg.norm(A.T @ X1 @ A + W - X1) <= 1e-13 * np.linalg.norm(X1)


@needs_kernel
def test_the_compiled_stein_doubling_reports_a_diverging_sum_as_the_numpy_one_does():
    S = K.law_kernel()
    A, W = _stein_case(1.01, 0)
    with pytest.raises(np.linalg.LinAlgError, match="did not converge"):
        V.stein_smith(A, W)
    with pytest.raises(np.linalg.LinAlgError, match="did not converge"):
        S.stein(A, W, 1e-14, 40)
    A, W = _stein_case(0.9, 0)
    with pytest.raises(np.linalg.LinAlgError):        # too few doublings for the tolerance
        S.stein(A, W, 1e-14, 2)


@needs_kernel
@pytest.mark.parametrize("tol", [1e-6, 1e-12])
def test_the_compiled_newton_kleinman_is_the_numpy_one(models, tol):
    mc, _ = models
    L = K.law_kernel()
    vc = V.VibrationController(mc, V.VibrationParams(), 1e-3)
    z = np.zeros(mc.n - 6)
    compared = 0
    for k, (qr, qdr, ur) in enumerate(_switching_inputs(12)):
        if vc.P is not None:
            Ad, Bd = V.discretize_zoh(*V.lqr_model(V.partition(mc, qr, qdr, ur), "eq67"), 1e-3)
            try:
                ref = V.dare_newton(Ad, Bd, vc.Q, vc.R, vc.P, tol, 8)
            except np.linalg.LinAlgError:           # a guess that does not stabilize: both refuse it
                with pytest.raises(np.linalg.LinAlgError):
                    V.dare_newton(Ad, Bd, vc.Q, vc.R, vc.P, tol, 8, law=L)
                continue
            got = V.dare_newton(Ad, Bd, vc.Q, vc.R, vc.P, tol, 8, law=L)
            # the same steps, the products through the same BLAS, the gain's solve by the kernel's
            # LU (numpy: LAPACK's): equal to round-off. The Newton step's own round-off floor is
            # 5e-13 to 2e-12 here (cond(R + BᵀPB) = 3.4e6), so at tol = 1e-12 the step count is
            # decided by round-off on both paths; well above it, the counts agree
            if tol >= 1e-9:
                assert got[1] == ref[1]
            assert np.linalg.norm(got[0] - ref[0]) <= 1e-11 * np.linalg.norm(ref[0])
            compared += 1
        vc.step(k * 1e-3, np.concatenate([qr, z]), np.concatenate([qdr, z]), np.zeros(mc.n), ur, 0.0, 0.0)
    assert compared >= 8


@needs_kernel
def test_the_compiled_newton_kleinman_refuses_a_guess_that_does_not_stabilize(models):
    mc, _ = models
    vc = V.VibrationController(mc, V.VibrationParams(), 1e-3)
    qr, qdr, ur = next(_switching_inputs(1))
    Ad, Bd = V.discretize_zoh(*V.lqr_model(V.partition(mc, qr, qdr, ur), "eq67"), 1e-3)
    zero = np.zeros((Ad.shape[0], Ad.shape[0]))      # K = 0: the open loop, ρ(Â) = 1 (undamped modes)
    with pytest.raises(np.linalg.LinAlgError):
        V.dare_newton(Ad, Bd, vc.Q, vc.R, zero, 1e-6, 8)
    with pytest.raises(np.linalg.LinAlgError):
        V.dare_newton(Ad, Bd, vc.Q, vc.R, zero, 1e-6, 8, law=K.law_kernel())


def test_the_law_follows_its_models_kernel_for_the_stein_solve(models, monkeypatch):
    mc, mn = models
    assert V.VibrationController(mn, V.VibrationParams(), 1e-3)._law is None
    monkeypatch.setenv(K.ENV_KERNEL, "numpy")
    assert K.law_kernel() is None
    monkeypatch.delenv(K.ENV_KERNEL)
    if K.load() is not None:
        assert isinstance(V.VibrationController(mc, V.VibrationParams(), 1e-3)._law, K.LawKernel)


def _switching_inputs(n=60, seed=11):
    """A design sequence like the docking scene's once z is small: the tracker's command jumps
    between sgn(z) δ patterns at random, on top of a slow drift of q_r, q̇_r."""
    rng = np.random.default_rng(seed)
    base_q = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6])
    base_qd = np.array([0.05, 0.02, 0.1, -0.2, 0.3, 0.0])
    delta = np.array([30.0, 30.0, 10.0, 5.0, 5.0, 5.0])
    for k in range(n):
        qr = base_q + 1e-3 * k * base_qd
        ur = np.array([1.0, -2.0, 0.5, 0.3, -0.1, 0.2]) + delta * rng.choice([-1.0, 1.0], 6)
        yield qr, base_qd, ur


@pytest.mark.parametrize("warm_start", ["auto", "predict", "nearest", "local", "previous"])
def test_every_warm_start_converges_to_the_exact_dare(models, warm_start):
    mc, _ = models
    vc = V.VibrationController(mc, V.VibrationParams(warm_start=warm_start, audit_every=1), 1e-3)
    z = np.zeros(mc.n - 6)
    for k, (qr, qdr, ur) in enumerate(_switching_inputs(30)):
        vc.step(k * 1e-3, np.concatenate([qr, z]), np.concatenate([qdr, z]), np.zeros(mc.n), ur, 0.0, 0.0)
    assert vc.stats["audits"] == 30 and vc.stats["audit_max_rel_err_P"] < 1e-8, vc.stats
    assert vc.stats["newton"] == 29 and vc.stats["exact"] == 1  # the first sample is the exact solve


def test_auto_and_nearest_need_fewer_newton_steps_than_predict_when_the_command_switches(models):
    mc, _ = models
    z = np.zeros(mc.n - 6)
    steps = {}
    for ws in ("predict", "nearest", "auto"):
        vc = V.VibrationController(mc, V.VibrationParams(warm_start=ws), 1e-3)
        for k, (qr, qdr, ur) in enumerate(_switching_inputs()):
            vc.step(k * 1e-3, np.concatenate([qr, z]), np.concatenate([qdr, z]), np.zeros(mc.n), ur, 0.0, 0.0)
        steps[ws] = vc.stats["newton_iterations"] + 40 * vc.stats["predictions_rejected"]
    assert steps["nearest"] < steps["predict"] and steps["auto"] < steps["predict"], steps


def _clustered_inputs(n=120, seed=3):
    """The docking-case2 scene's pattern: the tracker's command alternates, in runs of 1 to 4
    samples, between two clusters (the sgn(z) δ patterns of x0, y0, θ3) that drift slowly, with
    a scatter within each cluster, on top of a slow drift of q_r."""
    rng = np.random.default_rng(seed)
    base_q = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6])
    base_qd = np.array([0.05, 0.02, 0.1, -0.2, 0.3, 0.0])
    centres = [np.array([16.0, -50.0, 0.0, 0.0, 0.0, 24.0]), np.array([-3.0, 29.0, 0.0, 0.0, 0.0, -17.0])]
    moving = np.array([1.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    c, left = 0, 0
    for k in range(n):
        if left == 0:
            c, left = 1 - c, int(rng.integers(1, 5))
        left -= 1
        ur = centres[c] + 0.005 * k * np.array([1.0, -2.0, 0.0, 0.0, 0.0, 1.0]) + rng.normal(0.0, 0.3, 6) * moving
        yield base_q + 1e-3 * k * base_qd, base_qd, ur


def test_the_local_warm_start_needs_fewer_newton_steps_than_nearest_between_two_clusters(models):
    mc, _ = models
    z = np.zeros(mc.n - 6)
    steps, err = {}, {}
    for ws in ("nearest", "local", "auto"):
        vc = V.VibrationController(mc, V.VibrationParams(warm_start=ws, audit_every=1), 1e-3)
        for k, (qr, qdr, ur) in enumerate(_clustered_inputs()):
            vc.step(k * 1e-3, np.concatenate([qr, z]), np.concatenate([qdr, z]), np.zeros(mc.n), ur, 0.0, 0.0)
        steps[ws] = vc.stats["newton_iterations"] + 40 * vc.stats["predictions_rejected"]
        err[ws] = vc.stats["audit_max_rel_err_P"]
    # measured: nearest 325, local 234, auto 259 Newton steps over 119 samples
    assert steps["local"] < 0.85 * steps["nearest"] and steps["auto"] < 0.9 * steps["nearest"], steps
    assert max(err.values()) < 1e-8, err


@needs_kernel
def test_the_compiled_local_guess_is_the_numpy_one(models):
    mc, _ = models
    vc = V.VibrationController(mc, V.VibrationParams(warm_start="local"), 1e-3)
    assert vc._law is not None
    z = np.zeros(mc.n - 6)
    compared = 0
    for k, (qr, qdr, ur) in enumerate(_clustered_inputs(80)):
        if vc._hn >= V.LOCAL_NEIGHBOURS:
            vc._design, vc._t = np.asarray(ur, float), k * 1e-3
            compiled = vc._local()
            law, vc._law = vc._law, None
            reference = vc._local()
            vc._law = law
            assert (compiled is None) == (reference is None), k
            if reference is not None:
                # the same steps; G = DᵀD may be near-singular (the ridge), so the weights carry
                # its conditioning: measured within 4e-9 on the scene's inputs
                assert np.linalg.norm(compiled - reference) <= 1e-7 * np.linalg.norm(reference), k
                compared += 1
        vc.step(k * 1e-3, np.concatenate([qr, z]), np.concatenate([qdr, z]), np.zeros(mc.n), ur, 0.0, 0.0)
    assert compared > 50


def test_the_warm_start_history_survives_a_state_round_trip(models):
    import json

    mc, _ = models
    z = np.zeros(mc.n - 6)
    seq = list(_switching_inputs(20))
    a = V.VibrationController(mc, V.VibrationParams(), 1e-3)
    for k, (qr, qdr, ur) in enumerate(seq[:12]):
        a.step(k * 1e-3, np.concatenate([qr, z]), np.concatenate([qdr, z]), np.zeros(mc.n), ur, 0.0, 0.0)
    b = V.VibrationController(mc, V.VibrationParams(), 1e-3)
    b.set_state(json.loads(json.dumps(a.get_state())))   # as an FMU state is serialized
    for k, (qr, qdr, ur) in enumerate(seq[12:], start=12):
        args = (k * 1e-3, np.concatenate([qr, z]), np.concatenate([qdr, z]), np.zeros(mc.n), ur, 0.0, 0.0)
        assert np.array_equal(a.step(*args)["tau"], b.step(*args)["tau"])
    assert a.stats == b.stats


@needs_kernel
@pytest.mark.parametrize("which", ["eq56", "eq69", "eq67"])
def test_the_compiled_design_model_and_its_zoh_generator_are_the_numpy_ones(models, which):
    # fr_zoh_generator takes lqr_model's and zoh_generator's steps, its products through the same
    # dgemm and its solves by the kernel's LU (numpy: LAPACK's): equal to round-off, which the
    # inverse of the design mass matrix amplifies by its condition number (1e4 to 1e6 here), at
    # random rigid states, for each design model; then Â, B̂ (fr_design_zoh: the scaled generator
    # and the kernel's expm, against scipy.linalg.expm) and the gain agree as well
    mc, _ = models
    L = K.law_kernel()
    vc = V.VibrationController(mc, V.VibrationParams(), 1e-3)
    for qr, qdr, acc in _states(10, seed=5):
        part = V.partition(mc, qr, qdr, acc)
        Ms, Cs, Ks = V.lqr_model(part, which)
        ref = V.zoh_generator(Ms, Cs, Ks, 1e-3)
        got = L.zoh_generator(part["M"], part["Kfd"], part["Ke"], part["Ch"], which, 1e-3)
        tol = 10 * np.finfo(float).eps * np.linalg.cond(Ms)
        assert np.max(np.abs(got - ref)) <= tol * np.max(np.abs(ref)), which
        Ad, Bd = V.zoh_from_generator(ref)
        Ac, Bc = L.design_zoh(part["M"], part["Kfd"], part["Ke"], part["Ch"], which, 1e-3)
        Ag, Bg = L.zoh_from_generator(ref)                 # the generator of numpy's design model
        for c, r in ((Ac, Ad), (Bc, Bd), (Ag, Ad), (Bg, Bd)):
            assert np.max(np.abs(c - r)) <= tol * np.max(np.abs(r)), which
        P = V.dare_exact(Ad, Bd, vc.Q, vc.R)
        g, r = L.gain(Ad, Bd, P, vc.R), V.riccati_gain(Ad, Bd, P, vc.R)
        G = vc.R + Bd.T @ P @ Bd
        assert np.max(np.abs(g - r)) <= 10 * np.finfo(float).eps * np.linalg.cond(G) * np.max(np.abs(r))
    # the design model of Eq. 68 is not Eq. 56's: the comparison above can tell them apart
    part = V.partition(mc, *next(_states(1, seed=5)))
    z56 = L.zoh_generator(part["M"], part["Kfd"], part["Ke"], part["Ch"], "eq56", 1e-3)
    z68 = L.zoh_generator(part["M"], part["Kfd"], part["Ke"], part["Ch"], "eq67", 1e-3)
    assert np.max(np.abs(z56 - z68)) > 1e-6 * np.max(np.abs(z68))


@needs_kernel
@pytest.mark.parametrize("norm", [1e-3, 0.1, 0.5, 1.5, 4.0, 20.0, 300.0, "design"])
def test_the_compiled_expm_is_scipys(models, norm):
    # every Padé degree (3 to 13, chosen by the 1-norm) and scaling with up to 12 squarings (the
    # law's unscaled ZOH generator, 1-norm about 1e4): scipy.linalg.expm to round-off (its 2009
    # refinement may square fewer times)
    import scipy.linalg as sla

    L = K.law_kernel()
    if norm == "design":
        part = V.partition(models[0], *next(_states(1, seed=5)))
        A = V.zoh_generator(*V.lqr_model(part, "eq67"), 1e-3)
        norm = float(np.linalg.norm(A, 1))
        assert norm > 5e3             # 11 to 12 squarings unscaled
    else:
        rng = np.random.default_rng(int(norm * 1000) % 2**31)
        A = rng.normal(size=(30, 30))
        A *= norm / np.linalg.norm(A, 1)
    ref = sla.expm(A)
    got = L.expm(A)
    # round-off of e^A grows with its norm (squaring doubles it each time): 1e-13 up to 20, 1e-12 beyond
    assert np.max(np.abs(got - ref)) <= (1e-13 if norm <= 20 else 1e-11) * np.max(np.abs(ref))


@needs_kernel
def test_the_compiled_gain_and_generator_refuse_what_numpy_refuses(models):
    mc, _ = models
    L = K.law_kernel()
    part = V.partition(mc, *next(_states(1, seed=5)))
    singular = np.zeros_like(part["M"])                    # M_r = 0: no design model
    with pytest.raises(np.linalg.LinAlgError):
        L.zoh_generator(singular, part["Kfd"], part["Ke"], part["Ch"], "eq67", 1e-3)
    with pytest.raises(ValueError, match="do not fit"):
        L.zoh_generator(part["M"][:-1, :-1], part["Kfd"], part["Ke"], part["Ch"], "eq67", 1e-3)
    n, m = 4, 2
    with pytest.raises(np.linalg.LinAlgError):              # R + BᵀPB = 0
        L.gain(np.eye(n), np.zeros((n, m)), np.eye(n), np.zeros((m, m)))
    with pytest.raises(np.linalg.LinAlgError):
        L.design_zoh(singular, part["Kfd"], part["Ke"], part["Ch"], "eq67", 1e-3)
    with pytest.raises(ValueError, match="non-finite"):
        L.expm(np.full((3, 3), np.nan))


@needs_kernel
def test_the_law_on_the_compiled_design_gives_the_numpy_designs_torques(models):
    # the whole law, 40 samples of a switching command: compiled design model, generator and gain
    # against the numpy ones in the same law (the Riccati solve compiled in both)
    mc, _ = models
    a = V.VibrationController(mc, V.VibrationParams(), 1e-3)
    b = V.VibrationController(mc, V.VibrationParams(), 1e-3)
    b._design_zoh = lambda part, which: V.discretize_zoh(*V.lqr_model(part, which), b.T)
    b._gain = lambda Ad, Bd, P: V.riccati_gain(Ad, Bd, P, b.R)
    z = np.zeros(mc.n - 6)
    for k, (qr, qdr, ur) in enumerate(_switching_inputs(40)):
        args = (k * 1e-3, np.concatenate([qr, z]), np.concatenate([qdr, z]), np.zeros(mc.n), ur, 0.0, 0.0)
        ta, tb = a.step(*args)["tau"], b.step(*args)["tau"]
        # the design's round-off (amplified by cond(M*), about 1e5) reaches the torques through P
        assert np.max(np.abs(ta - tb)) <= 1e-8 * max(np.max(np.abs(tb)), 1e-300), k
