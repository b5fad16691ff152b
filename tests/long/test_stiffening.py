"""The foreshortening option of the planar plant (issue 15, item 1): its kinematics, M and h
against an independent point-mass model, and the paper's model left unchanged.

Conservation with the option on is in test_dynamics.py (test_free_floating_conservation_10s);
the comparison with the geometrically exact Exudyn reference in
tests/integration/test_exact_reference.py.

Long-horizon physics checks split from tests/unit/test_stiffening.py (no FMU; seconds of CPU each): test_mass_matrix_and_h_match_an_independent_point_mass_model.
"""

import math

import numpy as np
import pytest

from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset

PRESETS = ["lim1992", "chen1993"]


def _shortening(basis, eta, x):
    """−½∫₀ˣ (u′)² dξ by an independent composite Simpson rule (4000 intervals)."""
    if x == 0:
        return 0.0
    xx = np.linspace(0.0, x, 4001)
    f = (basis.eval(xx, 1) @ eta) ** 2
    h = xx[1] - xx[0]
    return -0.5 * h / 3 * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum())


def _mass_points(model, q):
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
            pts.append(O + R(th) @ np.array([xi + _shortening(basis, eta, xi), ui]))
            ms.append(m / L * 0.5 * L * wi)
        O = O + R(th) @ np.array([L + _shortening(basis, eta, L), basis.eval(L) @ eta])
    hinge3 = O
    a = math.sqrt(p.ee_J / p.ee_mass)
    for d in ([a, 0], [-a, 0], [0, a], [0, -a]):
        pts.append(O + R(tE) @ (np.array([p.ee_cx, 0.0]) + d))
        ms.append(p.ee_mass / 4)
    return np.array(pts), np.array(ms), hinge3 + R(tE) @ np.array([p.ee_length, 0.0])


def _state(model, seed):
    rng = np.random.default_rng(seed)
    q = model.q0 + 0.3 * rng.standard_normal(model.n)
    q[6:] *= 0.3
    return q, rng.standard_normal(model.n)


@pytest.mark.parametrize("name", PRESETS)
def test_mass_matrix_and_h_match_an_independent_point_mass_model(name):
    """M = Σ m JᵀJ and h = Σ m Jᵀ(J̇q̇) of the point masses, J by central differences
    (error ~1e-10 relative) and J̇q̇ by a second difference (error ~e² ≈ 1e-8): the tolerances.
    The paper's model differs from the same reference by 1e-2 … 4e-4 (M) and 20 % (h) here,
    so the test sees the shortening terms."""
    model = RobotModel(preset(name, modes=3), stiffening="foreshortening")
    q, qd = _state(model, 3)
    N = model.n
    eps, e2 = 1e-6, 1e-4
    P0, m, _ = _mass_points(model, q)
    J = np.empty((len(m), 2, N))
    for j in range(N):
        e = np.zeros(N)
        e[j] = eps
        J[:, :, j] = (_mass_points(model, q + e)[0] - _mass_points(model, q - e)[0]) / (2 * eps)
    acc = (_mass_points(model, q + e2 * qd)[0] - 2 * P0 + _mass_points(model, q - e2 * qd)[0]) / e2**2
    Mr = np.einsum("p,pin,pim->nm", m, J, J)
    hr = np.einsum("p,pin,pi->n", m, J, acc)
    M, h = model.mass_and_h(q, qd)
    assert np.max(np.abs(M - Mr)) < 1e-8 * np.max(np.abs(Mr))
    assert np.max(np.abs(h - hr)) < 1e-6 * np.max(np.abs(hr))
    # the same assembly through the batch and the single-state paths
    Mb, hb = model.mass_and_h_batch(q[None], qd[None])
    assert np.allclose(Mb[0], M, rtol=0, atol=1e-12 * np.abs(M).max())
    assert np.allclose(hb[0], h, rtol=0, atol=1e-12 * np.abs(h).max())


