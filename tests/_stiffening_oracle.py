"""The independent point-mass oracle of the foreshortening tests (tests/unit and tests/long):
a Simpson-rule shortening and lumped mass points, written without the model's quadrature."""

import math

import numpy as np


def shortening(basis, eta, x):
    """−½∫₀ˣ (u′)² dξ by an independent composite Simpson rule (4000 intervals)."""
    if x == 0:
        return 0.0
    xx = np.linspace(0.0, x, 4001)
    f = (basis.eval(xx, 1) @ eta) ** 2
    h = xx[1] - xx[0]
    return -0.5 * h / 3 * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum())


def mass_points(model, q):
    """Point masses of the robot with the arms' points drawn back along their root tangents by
    the shortening: written from the kinematics only (issue 15, item 1)."""
    p = model.params
    X, Y, t0, tA, tB, tE = q[:6]
    R = lambda t: np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])  # noqa: E731
    pts, ms = [], []
    xg, wg = np.polynomial.legendre.leggauss(40)
    a = math.sqrt(p.base_J / p.base_mass)
    c0 = np.array([p.base_cx, p.base_cy])
    for d in ([a, 0], [-a, 0], [0, a], [0, -a]):
        pts.append(np.array([X, Y]) + R(t0) @ (c0 + d))
        ms.append(p.base_mass / 4)
    O = np.array([X, Y]) + R(t0) @ np.array([p.hinge_x, p.hinge_y])
    for L, m, th, eta, basis in ((p.arm1_length, p.arm1_mass, tA, q[model.sA], model.basisA),
                                 (p.arm2_length, p.arm2_mass, tB, q[model.sB], model.basisB)):
        x = 0.5 * L * (xg + 1)
        u = basis.eval(x) @ eta
        for xi, ui, wi in zip(x, u, wg):
            pts.append(O + R(th) @ np.array([xi + shortening(basis, eta, xi), ui]))
            ms.append(m / L * 0.5 * L * wi)
        O = O + R(th) @ np.array([L + shortening(basis, eta, L), basis.eval(L) @ eta])
    hinge3 = O
    a = math.sqrt(p.ee_J / p.ee_mass)
    for d in ([a, 0], [-a, 0], [0, a], [0, -a]):
        pts.append(O + R(tE) @ (np.array([p.ee_cx, 0.0]) + d))
        ms.append(p.ee_mass / 4)
    return np.array(pts), np.array(ms), hinge3 + R(tE) @ np.array([p.ee_length, 0.0])


def state(model, seed):
    rng = np.random.default_rng(seed)
    q = model.q0 + 0.3 * rng.standard_normal(model.n)
    q[6:] *= 0.3
    return q, rng.standard_normal(model.n)
