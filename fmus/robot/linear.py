"""Linearization and discretization of the robot's equations of motion.

The first-order (perturbation) model about a reference (q, q̇, F) is ẋ = A x + B u with
x = [δq, δq̇], u = δF (paper 1, Eqs. 49–50, obtained here by differentiating the full
nonlinear right-hand side rather than typing Eq. 34). Its discrete counterpart for a
sampling period T with zero-order hold (paper 1, Eqs. 51–53) uses the augmented matrix
exponential

    expm([[A, B], [0, 0]] T) = [[Φ, Γ], [0, I]],

because A is singular (the 12 rigid-body poles at z = 1 of Table 2), so Γ = (e^{AT} − I)A⁻¹B
of Eq. 52 cannot be used as written (SEED-ERRATA.md; DESIGN.md §5).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from flexrobot.errors import InvalidParameter


def linearize(model, q, qd, F, t: float = 0.0, Qext=None, central: bool = True):
    """A (2N × 2N) and B (2N × m) of the linearized robot about (q, q̇, F), with an optional
    constant generalized force Q_ext held (the residual r that makes a zero-order nominal an
    exact solution of the full equations; paper 1 Eq. 38's Q_d = −r)."""
    q = np.asarray(q, float)
    qd = np.asarray(qd, float)
    F = np.asarray(F, float)
    x = np.concatenate([q, qd])
    A = model.jacobian(t, x, F, Qext=Qext, central=central)
    M = model.mass_matrix(q)
    B = np.zeros((2 * model.n, F.size))
    B[model.n:] = np.linalg.solve(M, model.input_matrix(q))
    return A, B


def discretize(A, B, T: float):
    """Φ = e^{AT} and Γ = ∫₀ᵀ e^{As} ds B by the augmented exponential (zero-order hold)."""
    if not T > 0:
        raise InvalidParameter("T", T, "sampling period must be positive")
    n, m = B.shape
    # Γ is linear in B: scale B to the size of A so that the exponential's norm (and so its
    # number of squarings) is set by A alone, then undo the scaling
    sa = max(np.abs(A).max(), 1.0 / T)
    sb = np.abs(B).max()
    scale = sb / sa if sb > 0 else 1.0
    Z = np.zeros((n + m, n + m))
    Z[:n, :n] = A
    Z[:n, n:] = B / scale
    E = sla.expm(Z * T)
    return E[:n, :n], E[:n, n:] * scale


def free_modes(model, q):
    """Free-floating natural frequencies ω (rad/s, ascending, all N of them: the rigid-body
    ones are ≈ 0) and mode shapes of the robot linearized at rest at configuration q:
    K v = ω² M(q) v."""
    M = model.mass_matrix(np.asarray(q, float))
    w2, V = sla.eigh(model.K, M)
    return np.sqrt(np.clip(w2, 0.0, None)), V


def elastic_frequencies(model, q) -> np.ndarray:
    """The N − 6 elastic free-floating frequencies (rad/s), ascending."""
    w, _ = free_modes(model, q)
    return np.sort(w)[6:]


def open_loop_poles(model, q, T: float) -> np.ndarray:
    """All 2N discrete open-loop poles exp(sT) of the robot at rest at q (zero input)."""
    N = model.n
    A = np.zeros((2 * N, 2 * N))
    A[:N, N:] = np.eye(N)
    A[N:, :N] = -np.linalg.solve(model.mass_matrix(q), model.K)
    return np.exp(np.linalg.eigvals(A) * T)


def alias(omega, T: float) -> np.ndarray:
    """Frequency seen by a sampler of period T: |angle(exp(iωT))| / T, in [0, π/T]."""
    return np.abs(np.angle(np.exp(1j * np.asarray(omega) * T))) / T
