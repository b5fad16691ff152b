"""LQR design functions on systems with known answers."""

import numpy as np
import pytest
import scipy.linalg as sla

from flexrobot.errors import InvalidParameter
from flexrobot.numerics.lqr import dlqr, dlqr_time_varying
from flexrobot.robot.linear import discretize

T = 0.01
A = np.array([[0.0, 1.0], [0.0, 0.0]])          # double integrator
B = np.array([[0.0], [1.0]])


def test_discretize_double_integrator_exactly():
    Phi, Gam = discretize(A, B, T)
    assert np.allclose(Phi, [[1, T], [0, 1]], atol=1e-15)
    assert np.allclose(Gam, [[T * T / 2], [T]], atol=1e-15)


def test_time_varying_recursion_converges_to_dare():
    Phi, Gam = discretize(A, B, T)
    Q, R = 10 * np.eye(2), np.eye(1)
    tv = dlqr_time_varying(np.repeat(Phi[None], 3000, 0), Gam, Q, R, 10 * np.eye(2), 0.0)
    S = sla.solve_discrete_are(Phi, Gam, Q, R)
    assert np.allclose(tv.P[0], S, rtol=1e-8)
    K, S2, E = dlqr(Phi, Gam, Q, R)
    assert np.allclose(tv.K[0], K, rtol=1e-8) and np.allclose(tv.G[0], -K)
    assert np.allclose(S2, S)


@pytest.mark.parametrize("alpha", [0.01, 0.1, 1.0])
def test_prescribed_degree_of_stability(alpha):
    Phi, Gam = discretize(A, B, T)
    K, S, E = dlqr(Phi, Gam, np.eye(2), np.eye(1), alpha=alpha)
    assert np.max(np.abs(E)) <= np.exp(-alpha) * (1 + 1e-9)
    tv = dlqr_time_varying(np.repeat(Phi[None], 4000, 0), Gam, np.eye(2), np.eye(1), np.eye(2), alpha)
    rho = np.max(np.abs(np.linalg.eigvals(Phi + Gam @ tv.G[0])))
    assert rho <= np.exp(-alpha) * (1 + 1e-6)
    # gains fade near the end of the horizon (P̂_N = e^{−2αN} P_N): the last gain is smaller
    assert np.linalg.norm(tv.G[-1]) < np.linalg.norm(tv.G[0])
    assert np.array_equal(tv.gain(10**6), tv.G[-1])


def test_R_not_positive_definite_is_refused():
    Phi, Gam = discretize(A, B, T)
    with pytest.raises(InvalidParameter, match="'R'.*positive definite"):
        dlqr_time_varying(Phi, Gam, np.eye(2), -np.eye(1), np.eye(2))
