"""Discrete-time LQR with prescribed degree of stability (paper 1, Eqs. 54–60).

Design functions are pure and run offline; an FMU only applies the gains. Names follow
python-control (``dlqr`` returns K, S, E with u = −K x). The paper writes û = G x̂
(Eq. 58), so **G = −K**; both are returned where it matters.

Prescribed degree of stability α (per sample). With x̂_k = e^{αk} x_k, û_k = e^{αk} u_k and
P̂_N = e^{−2αN} P_N (Eq. 55), the cost Σ e^{2αk}(xᵀQx + uᵀRu) + x_NᵀP_N x_N becomes a standard
LQR cost for the system x̂_{k+1} = e^{α}(Φ_k x̂_k + B_k û_k) (Eq. 56, with B_k = Γ_k E_0k and
Eq. 56's γ_k read as Γ_k). The Riccati recursion (Eq. 59, Eq. 59b's Γ_{N−1} read as Γ_{N−i})

    G_k = −(R + e^{2α} B_kᵀ P̂_{k+1} B_k)⁻¹ e^{2α} B_kᵀ P̂_{k+1} Φ_k
    P̂_k = e^{2α} (Φ_k + B_k G_k)ᵀ P̂_{k+1} (Φ_k + B_k G_k) + G_kᵀ R G_k + Q

runs backward from P̂_N. The gains apply to the untransformed state, u_k = G_k x_k. For a
time-invariant (Φ, B) the steady-state closed loop Φ + B G has spectral radius ≤ e^{−α}.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from flexrobot.errors import InvalidParameter


def _check_weights(Q, R, n, m):
    Q = np.atleast_2d(np.asarray(Q, float))
    R = np.atleast_2d(np.asarray(R, float))
    if Q.shape != (n, n):
        raise InvalidParameter("Q", Q.shape, f"must be {n} x {n}")
    if R.shape != (m, m):
        raise InvalidParameter("R", R.shape, f"must be {m} x {m}")
    if not np.allclose(R, R.T) or np.linalg.eigvalsh(0.5 * (R + R.T)).min() <= 0:
        raise InvalidParameter("R", np.linalg.eigvalsh(0.5 * (R + R.T)).min(),
                               "must be symmetric positive definite (smallest eigenvalue shown)")
    if not np.allclose(Q, Q.T) or np.linalg.eigvalsh(0.5 * (Q + Q.T)).min() < -1e-12 * max(1.0, abs(Q).max()):
        raise InvalidParameter("Q", np.linalg.eigvalsh(0.5 * (Q + Q.T)).min(),
                               "must be symmetric positive semi-definite (smallest eigenvalue shown)")
    return Q, R


def riccati_gain(A, B, P, R) -> np.ndarray:
    """The discrete LQR gain (R + BᵀPB)⁻¹ BᵀPA of a Riccati solution P (u = −K x).

    Parameters
    ----------
    A, B : numpy.ndarray (n, n), (n, m)
        The discrete model.
    P : numpy.ndarray (n, n)
        A (stabilizing) Riccati solution, or an iterate of one.
    R : numpy.ndarray (m, m)
        The input weight.

    Returns
    -------
    numpy.ndarray (m, n)
        K.
    """
    BtP = B.T @ P
    return np.linalg.solve(R + BtP @ B, BtP @ A)


def dlqr(Phi, B, Q, R, alpha: float = 0.0):
    """Steady-state discrete LQR with prescribed degree of stability α.

    Returns
    -------
    K : (m, n) gain for u = −K x (python-control convention; the paper's G = −K)
    S : (n, n) solution of the algebraic Riccati equation of (e^α Φ, e^α B)
    E : (n,) closed-loop eigenvalues of Φ − B K (all |E| ≤ e^{−α})
    """
    Phi = np.asarray(Phi, float)
    B = np.asarray(B, float)
    Q, R = _check_weights(Q, R, Phi.shape[0], B.shape[1])
    ea = np.exp(alpha)
    S = sla.solve_discrete_are(ea * Phi, ea * B, Q, R)
    K = np.linalg.solve(R + ea**2 * B.T @ S @ B, ea**2 * B.T @ S @ Phi)
    return K, S, np.linalg.eigvals(Phi - B @ K)


@dataclass(frozen=True)
class TimeVaryingGains:
    """Result of :func:`dlqr_time_varying`: ``G[k]`` (u_k = G_k x_k, the paper's sign) for
    k = 0 … N−1, ``P[k]`` the transformed Riccati matrices P̂_k for k = 0 … N, and ``K = −G``."""

    G: np.ndarray
    P: np.ndarray
    alpha: float

    @property
    def K(self) -> np.ndarray:
        return -self.G

    def gain(self, k: int) -> np.ndarray:
        """G_k, holding G_{N−1} after the horizon (paper 1 §8: constant gains for t ≥ t_f)."""
        return self.G[min(max(int(k), 0), len(self.G) - 1)]


def dlqr_time_varying(Phi, B, Q, R, P_N, alpha: float = 0.0) -> TimeVaryingGains:
    """Backward Riccati recursion of Eq. 59 for Φ_k, B_k (k = 0 … N−1; arrays of shape
    (N, n, n) and (N, n, m), or a single matrix repeated), weights Q, R and terminal P_N."""
    Phi = np.asarray(Phi, float)
    B = np.asarray(B, float)
    if Phi.ndim == 2:
        Phi = Phi[None]
    if B.ndim == 2:
        B = B[None]
    Nh = max(len(Phi), len(B))
    if len(Phi) not in (1, Nh) or len(B) not in (1, Nh):
        raise InvalidParameter("Phi/B", (len(Phi), len(B)), "horizons differ")
    n, m = Phi.shape[1], B.shape[2]
    Q, R = _check_weights(Q, R, n, m)
    P_N = np.atleast_2d(np.asarray(P_N, float))
    e2a = np.exp(2 * alpha)
    P = np.empty((Nh + 1, n, n))
    G = np.empty((Nh, m, n))
    P[Nh] = np.exp(-2 * alpha * Nh) * P_N
    for k in range(Nh - 1, -1, -1):
        Ph = Phi[k if len(Phi) > 1 else 0]
        Bk = B[k if len(B) > 1 else 0]
        Pn = P[k + 1]
        BtP = e2a * Bk.T @ Pn
        G[k] = -np.linalg.solve(R + BtP @ Bk, BtP @ Ph)
        Acl = Ph + Bk @ G[k]
        Pk = e2a * Acl.T @ Pn @ Acl + G[k].T @ R @ G[k] + Q
        P[k] = 0.5 * (Pk + Pk.T)
    return TimeVaryingGains(G, P, float(alpha))
