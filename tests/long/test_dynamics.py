"""Equations of motion: structure, independent references, conservation, beam limits.

Long-horizon physics checks split from tests/unit/test_dynamics.py (no FMU; seconds of CPU each): test_free_floating_conservation_10s.
"""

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


