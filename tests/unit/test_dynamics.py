"""Equations of motion: structure, independent references, conservation, beam limits."""

import math

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset

PRESETS = ["lim1992", "chen1993"]


def _random_state(model, seed=0, scale=0.3):
    rng = np.random.default_rng(seed)
    q = model.q0 + scale * rng.standard_normal(model.n)
    qd = rng.standard_normal(model.n)
    return q, qd


# --- an independent model: positions of mass points, Jacobians by finite differences -------
def _mass_points(model, q):
    """Inertial positions (P, 2) and masses (P,) of a point-mass/Gauss discretization of the
    robot, written from the kinematics of paper 1 §2 / paper 2 §2 only."""
    p = model.params
    X, Y, t0, tA, tB, tE = q[:6]
    etaA, etaB = q[model.sA], q[model.sB]
    R = lambda t: np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])  # noqa: E731
    pts, ms = [], []
    xg, wg = np.polynomial.legendre.leggauss(40)
    # base: four points reproducing mass, centroid and polar inertia
    a = math.sqrt(p.base_J / p.base_mass)
    c0 = np.array([p.base_cx, p.base_cy])
    for d in ([a, 0], [-a, 0], [0, a], [0, -a]):
        pts.append(np.array([X, Y]) + R(t0) @ (c0 + d))
        ms.append(p.base_mass / 4)
    O = np.array([X, Y]) + R(t0) @ np.array([p.hinge_x, p.hinge_y])
    for L, m, th, eta, basis in ((p.arm1_length, p.arm1_mass, tA, etaA, model.basisA),
                                 (p.arm2_length, p.arm2_mass, tB, etaB, model.basisB)):
        x = 0.5 * L * (xg + 1)
        u = basis.eval(x) @ eta
        for xi, ui, wi in zip(x, u, wg):
            pts.append(O + R(th) @ np.array([xi, ui]))
            ms.append(m / L * 0.5 * L * wi)
        uL = basis.eval(L) @ eta
        O = O + R(th) @ np.array([L, uL])
    a = math.sqrt(p.ee_J / p.ee_mass)
    for d in ([a, 0], [-a, 0], [0, a], [0, -a]):
        pts.append(O + R(tE) @ (np.array([p.ee_cx, 0.0]) + d))
        ms.append(p.ee_mass / 4)
    return np.array(pts), np.array(ms)


def _reference_M_h(model, q, qd, eps=1e-6):
    N = model.n
    J = np.empty((len(_mass_points(model, q)[1]), 2, N))
    for j in range(N):
        e = np.zeros(N)
        e[j] = eps
        J[:, :, j] = (_mass_points(model, q + e)[0] - _mass_points(model, q - e)[0]) / (2 * eps)
    P0, m = _mass_points(model, q)
    e2 = 1e-4
    acc = (_mass_points(model, q + e2 * qd)[0] - 2 * P0 + _mass_points(model, q - e2 * qd)[0]) / e2**2
    M = np.einsum("p,pin,pim->nm", m, J, J)
    h = np.einsum("p,pin,pi->n", m, J, acc)
    return M, h


@pytest.mark.parametrize("name", PRESETS)
def test_mass_matrix_and_h_match_an_independent_point_mass_model(name):
    model = RobotModel(preset(name, modes=3))
    q, qd = _random_state(model, 1)
    M, h = model.mass_and_h(q, qd)
    Mr, hr = _reference_M_h(model, q, qd)
    assert np.max(np.abs(M - Mr)) <= 1e-6 * np.max(np.abs(Mr))
    assert np.max(np.abs(h - hr)) <= 1e-4 * np.max(np.abs(hr))


@pytest.mark.parametrize("name", PRESETS)
def test_mass_matrix_symmetric_positive_definite_along_random_trajectory(name):
    model = RobotModel(preset(name))
    for seed in range(20):
        q, _ = _random_state(model, seed, scale=1.0)
        M = model.mass_matrix(q)
        assert np.array_equal(M, M.T) or np.max(np.abs(M - M.T)) < 1e-13 * np.abs(M).max()
        assert np.linalg.eigvalsh(M).min() > 0


@pytest.mark.parametrize("name", PRESETS)
@pytest.mark.parametrize("modes", [0, 5])
def test_batched_assembly_equals_the_single_one(name, modes):
    """mass_and_h_batch (the assembly behind the vibration controller's batched partitions) is the same M and h as
    mass_and_h, state by state, to round-off; large angles and rates exercise every term."""
    model = RobotModel(preset(name, modes=modes))
    rng = np.random.default_rng(7)
    Q = rng.standard_normal((9, model.n)) * 2.0
    QD = rng.standard_normal((9, model.n)) * 3.0
    Mb, hb = model.mass_and_h_batch(Q, QD)
    for i in range(9):
        M, h = model.mass_and_h(Q[i], QD[i])
        assert np.max(np.abs(Mb[i] - M)) <= 1e-13 * np.max(np.abs(M))
        assert np.max(np.abs(hb[i] - h)) <= 1e-13 * np.max(np.abs(h))


@pytest.mark.parametrize("name", PRESETS)
def test_closed_form_velocity_jacobian_of_h(name):
    """∂h/∂q̇_e in closed form against central differences of h, which are exact for the
    quadratic h(q̇) up to round-off, at a random (bent, moving) state."""
    model = RobotModel(preset(name))
    rng = np.random.default_rng(11)
    q, qd = rng.standard_normal(model.n), 2.0 * rng.standard_normal(model.n)
    d = 1e-3
    num = np.column_stack([(model.h(q, qd + d * e) - model.h(q, qd - d * e)) / (2 * d)
                           for e in np.eye(model.n)[6:]])
    assert np.max(np.abs(model.h_qd_jacobian_elastic(q, qd) - num)) <= 1e-10 * np.max(np.abs(num))


@pytest.mark.parametrize("name", PRESETS)
def test_h_equals_lagrange_form_eq28(name):
    """h = (Ṁ − ½ q̇ᵀ ∂M/∂q) q̇ (paper 1, Eq. 28) by differentiating M numerically."""
    model = RobotModel(preset(name))
    q, qd = _random_state(model, 3)
    eps = 1e-6
    Mdot = (model.mass_matrix(q + eps * qd) - model.mass_matrix(q - eps * qd)) / (2 * eps)
    dT = np.array([(qd @ model.mass_matrix(q + eps * e) @ qd - qd @ model.mass_matrix(q - eps * e) @ qd) / (2 * eps)
                   for e in np.eye(model.n)])
    hL = Mdot @ qd - 0.5 * dT
    assert np.max(np.abs(model.h(q, qd) - hL)) <= 1e-7 * np.max(np.abs(hL))


def test_zero_modes_equals_independent_rigid_four_body_chain():
    """With rigid arms the model is a 4-body chain: T = Σ ½ m |v_c|² + ½ J_c θ̇²."""
    p = preset("lim1992", modes=0)
    model = RobotModel(p)
    rng = np.random.default_rng(7)
    q = rng.standard_normal(6)
    qd = rng.standard_normal(6)

    def centroid_jacobians(q):
        t = q[2:6]
        e = lambda th: np.array([math.cos(th), math.sin(th)])      # noqa: E731
        n = lambda th: np.array([-math.sin(th), math.cos(th)])     # noqa: E731
        rot = lambda th, v: v[0] * e(th) + v[1] * n(th)           # noqa: E731
        drot = lambda th, v: v[0] * n(th) - v[1] * e(th)          # noqa: E731
        Js = []
        base = np.zeros((2, 6))
        base[:, 0], base[:, 1] = (1, 0), (0, 1)
        Jc0 = base.copy()
        Jc0[:, 2] = drot(t[0], (p.base_cx, p.base_cy))
        Js.append((p.base_mass, p.base_J, Jc0))
        JO = base.copy()
        JO[:, 2] = drot(t[0], (p.hinge_x, p.hinge_y))
        for k, (L, m) in enumerate(((p.arm1_length, p.arm1_mass), (p.arm2_length, p.arm2_mass))):
            Jc = JO.copy()
            Jc[:, 3 + k] += drot(t[1 + k], (L / 2, 0))
            Js.append((m, m * L * L / 12, Jc))
            JO = JO.copy()
            JO[:, 3 + k] += drot(t[1 + k], (L, 0))
        Jc = JO.copy()
        Jc[:, 5] += drot(t[3], (p.ee_cx, 0))
        Js.append((p.ee_mass, p.ee_J, Jc))
        return Js

    def M_chain(q):
        M = np.zeros((6, 6))
        for k, (m, J, Jc) in enumerate(centroid_jacobians(q)):
            M += m * Jc.T @ Jc
            M[2 + k, 2 + k] += J
        return M

    assert np.allclose(model.mass_matrix(q), M_chain(q), rtol=1e-12, atol=1e-12)
    eps = 1e-6
    Mdot = (M_chain(q + eps * qd) - M_chain(q - eps * qd)) / (2 * eps)
    dT = np.array([(qd @ M_chain(q + eps * e) @ qd - qd @ M_chain(q - eps * e) @ qd) / (2 * eps) for e in np.eye(6)])
    assert np.allclose(model.h(q, qd), Mdot @ qd - 0.5 * dT, rtol=1e-7, atol=1e-7)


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


def _clamped_arm_frequencies(model):
    """Lock the rigid coordinates: the arm-A elastic block with arm B and the end-effector
    translating with A's tip (their angles are locked), i.e. a clamped beam with a tip mass."""
    q = model.q0.copy()
    q[2:6] = 0.0
    M = model.mass_matrix(q)[model.sA, model.sA]
    K = model.K[model.sA, model.sA]
    return np.sqrt(sla.eigh(K, M, eigvals_only=True))


def _tip_mass_roots(mu, n):
    """Roots of 1 + cos λ cosh λ + μ λ (cos λ sinh λ − sin λ cosh λ) = 0."""
    f = lambda l: (1 + math.cos(l) * math.cosh(l) + mu * l * (math.cos(l) * math.sinh(l) - math.sin(l) * math.cosh(l))) / math.cosh(l)  # noqa: E731
    grid = np.linspace(0.05, 4 * n + 4, 40000)
    vals = [f(g) for g in grid]
    roots = [brentq(f, a, b) for a, b, fa, fb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:]) if fa * fb < 0]
    return np.array(roots[:n])


def test_single_arm_with_tip_mass_converges_to_exact_roots():
    p0 = preset("lim1992", modes2=0)
    mu = (p0.arm2_mass + p0.ee_mass) / p0.arm1_mass
    lam = _tip_mass_roots(mu, 3)
    rho = p0.arm1_mass / p0.arm1_length
    exact = lam**2 * math.sqrt(p0.arm1_EI / (rho * p0.arm1_length**4))
    errs = []
    for n in (3, 5, 8):
        w = _clamped_arm_frequencies(RobotModel(preset("lim1992", modes1=n, modes2=0, family="quasi-comparison")))
        errs.append(np.abs(w[:3] - exact) / exact)
    assert np.all(np.asarray(errs[-1]) < 2e-4)          # converged
    assert errs[-1][2] < errs[0][2]                       # and converging
    # the clamped-free basis alone is not exact with a tip mass
    wcf = _clamped_arm_frequencies(RobotModel(preset("lim1992", modes1=3, modes2=0, family="clamped-free")))
    assert np.abs(wcf[0] - exact[0]) / exact[0] > 1e-7


def test_static_tip_load_through_the_chain():
    """A y-force P at the end-effector point of a straight robot, with the rigid coordinates
    locked, deflects arm A's tip by PL³/3EI. The angles are absolute (paper 1, Eq. 20), so
    locking θ_B holds arm B's orientation: the load reaches A's tip as a pure shear force and
    the lever arm of B carries no moment into A."""
    p = preset("lim1992", modes1=10, modes2=0, family="clamped-free")
    model = RobotModel(p)
    q = np.zeros(model.n)
    P = 1.0
    Q = model.ee_jacobian(q).T @ np.array([0.0, P, 0.0])
    eta = np.linalg.solve(model.K[model.sA, model.sA], Q[model.sA])
    u = model.modA.phi_L @ eta
    L, EI = p.arm1_length, p.arm1_EI
    exact = P * L**3 / (3 * EI)
    assert abs(u - exact) / exact < 1e-4           # clamped-free series converges as ~n⁻⁴
    # the same through the quasi-comparison basis of the preset (5 functions)
    m5 = RobotModel(preset("lim1992", modes2=0))
    Q5 = m5.ee_jacobian(np.zeros(m5.n)).T @ np.array([0.0, P, 0.0])
    u5 = m5.modA.phi_L @ np.linalg.solve(m5.K[m5.sA, m5.sA], Q5[m5.sA])
    assert abs(u5 - exact) / exact < 1e-3


def test_frequencies_converge_with_number_of_functions():
    from flexrobot.robot.configs import configuration
    from flexrobot.robot.linear import elastic_frequencies
    ws = []
    for n in range(3, 11):
        m = RobotModel(preset("lim1992", modes=n, family="clamped-free"))
        ws.append(elastic_frequencies(m, configuration(m, "final"))[:4])
    ws = np.array(ws)
    # Rayleigh–Ritz with a nested basis: upper bounds that decrease monotonically ...
    assert np.all(np.diff(ws, axis=0) <= 1e-9 * ws[1:])
    # ... and converge: the last increment is far smaller than the first
    d = np.abs(np.diff(ws, axis=0)) / ws[1:]
    assert np.all(d[-1] < 2e-3) and np.all(d[-1] < 0.2 * d[0] + 1e-12)


def test_jacobian_structure_and_implicit_solvers_run():
    model = RobotModel(preset("lim1992", modes=2))
    x0 = np.concatenate([model.q0 + 1e-3, np.zeros(model.n)])
    F = np.zeros(len(model.input_names))
    Jm = model.jacobian(0.0, x0, F)
    assert np.all(Jm[:, :2] == 0) and np.all(np.isfinite(Jm))
    ref = solve_ivp(lambda t, x: model.derivatives(t, x, F), (0, 0.2), x0, method="DOP853", rtol=1e-11, atol=1e-12)
    for method in ("Radau", "BDF"):
        sol = solve_ivp(lambda t, x: model.derivatives(t, x, F), (0, 0.2), x0, method=method, rtol=1e-8,
                        atol=1e-10, jac=lambda t, x: model.jacobian(t, x, F))
        assert sol.success
        assert np.max(np.abs(sol.y[:, -1] - ref.y[:, -1])) < 1e-5
