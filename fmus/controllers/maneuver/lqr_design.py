"""Paper 1's first-order control: discrete time-varying LQR with prescribed degree of stability
plus feedforward of the persistent disturbances, designed along the zero-order maneuver.

Design (offline, pure; :func:`design`)
--------------------------------------
For every sample t_k = kT of the maneuver (k = 0 … k_f, t_f = k_f T, checked with integer
ticks) the zero-order nominal (q0, q̇0, q̈0) and forces F0 come from
:mod:`flexrobot.controllers.maneuver.plan`. Let r = M(q0)q̈0 + h(q0, q̇0) + Kq0 − E0F0 be the
generalized force the zero-order control leaves unprovided (Q_d = −r in Eq. 38); the nominal is
then an *exact* solution of the full equations under E(q)F0 + r, and the first-order model
(Eqs. 38, 49–50) is the linearization of the full nonlinear equations about it, with r held:
A_k, B_k = ∂f/∂x, ∂f/∂F. Φ_k, Γ_k follow by the augmented exponential (Eqs. 51–53, DESIGN.md §5).
After t_f the system is time-invariant (the robot at rest at the final pose).

Gains come from :func:`flexrobot.numerics.lqr.dlqr_time_varying` with Q = q_weight·I,
R = r_weight·I, P_N = pn_weight·I and α per sample (Eqs. 54–59), the paper's sign u = G x.
Two schedules (the seed is inconsistent about its horizon: N = 350 at T = 0.01 s covers
3.5 s while the text runs the control to 4 s; SEED-ERRATA.md):

``infinite`` (default)
    The horizon is extended to infinity: for k ≥ k_f the gain is the steady-state gain of the
    time-invariant system (algebraic Riccati equation of (e^α Φ_f, e^α Γ_f)), and the backward
    recursion over the maneuver starts from that solution. No fading terminal weight.
``paper``
    Horizon N (default 350) from P̂_N = e^{−2αN} P_N, holding G_{N−1} after the horizon. The
    terminal weight vanishes (e^{−2αN} = e^{−70} for α = 0.1), so the last gains fade toward
    the unweighted terminal problem; offered to reproduce the seed literally.

Feedforward of the persistent disturbance (Eqs. 47–48). The printed Eq. 47 has the wrong sign
against Eqs. 38 and 49: the feedforward must supply r, E0 F1o ≈ r (SEED-ERRATA.md). Modes:

``pinv``          F1o = E0† r (the paper's pseudo-inverse, sign corrected);
``mass-weighted`` F1o minimizes |M0⁻¹(E0 F1o − r)|, the acceleration error (default);
``none``          F1o = 0.

Run time (:meth:`ManeuverLQR.command`): F = F0 + F1o + G_k (x − x0_k), k = round(t/T).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexrobot.errors import InvalidParameter
from flexrobot.params import param
from flexrobot.robot.linear import discretize, linearize
from flexrobot.numerics.lqr import dlqr, dlqr_time_varying
from flexrobot.controllers.maneuver.plan import Maneuver, nominal_state, zero_order_forces

FEEDFORWARD = ("pinv", "mass-weighted", "none")
SCHEDULES = ("infinite", "paper")


def ticks(duration: float, T: float, what: str = "t_f") -> int:
    """Number of periods T in ``duration``, refusing a T that does not divide it (checked on
    integer ticks: 2.5 % 0.01 ≠ 0 in floating point)."""
    if not (T > 0 and math.isfinite(T)):
        raise InvalidParameter("T", T, "sampling period must be positive and finite")
    k = round(duration / T)
    if k < 1 or abs(k * T - duration) > 1e-9 * max(1.0, duration):
        raise InvalidParameter("T", T, f"the sampling period must divide {what} = {duration} s "
                               f"({duration} / {T} = {duration / T:.6g} is not an integer)")
    return k


def feedforward(model, q0, r, mode: str) -> np.ndarray:
    """F1o for the residual r at configuration q0 (see module docstring)."""
    E = model.input_matrix(q0)
    if mode == "none":
        return np.zeros(E.shape[1])
    if mode == "pinv":
        return np.linalg.pinv(E) @ r
    if mode == "mass-weighted":
        M = model.mass_matrix(q0)
        W = np.linalg.solve(M, np.column_stack([E, r]))
        return np.linalg.lstsq(W[:, :-1], W[:, -1], rcond=None)[0]
    raise InvalidParameter("feedforward", mode, f"choose from {FEEDFORWARD}")


@dataclass(frozen=True)
class LqrParams:
    """Design parameters of the maneuver LQR (paper 1 §7-8 defaults), the arguments of
    :func:`design` after the sampling period, and the adapter's compensation of the FMI
    masters' one-sample command delay (``delay_compensation``, ``disturbance_gain``; not
    arguments of :func:`design`); each field's unit and meaning are its metadata."""

    alpha: float = param(0.1, "1", "prescribed degree of stability per sample (Eq. 54)")
    q_weight: float = param(10.0, "1", "Q = q_weight I (paper 1 §8: 10)")
    r_weight: float = param(1.0, "1", "R = r_weight I (paper 1 §8: 1)")
    pn_weight: float = param(10.0, "1", "P_N = pn_weight I (paper 1 §8: 10)")
    horizon: int = param(350, None, "Riccati horizon N in samples (paper 1 §8: 350; used by schedule 'paper')")
    schedule: str = param("infinite", None, "gain schedule: 'infinite' (steady-state gain from t_f on) or "
                          "'paper' (horizon N, hold G_{N-1})")
    feedforward: str = param("mass-weighted", None, "feedforward of the persistent disturbance: 'mass-weighted', "
                             "'pinv' (Eq. 47, sign corrected) or 'none'")
    delay_compensation: str = param("predict", None, "'predict': the command acts one sample after the state "
                                    "it reads (FMI masters, Jacobi), so predict x_{k+1} = Phi_k x_k + Gam_k u_k "
                                    "first; 'none': the command acts at once (zero-delay Gauss-Seidel order)")
    disturbance_gain: float = param(0.2, "1", "'predict' only: per-sample gain of the estimate of the persistent "
                                    "disturbance left by F1o, from the prediction's miss (0 = none)")


@dataclass(frozen=True)
class ManeuverLQR:
    """Gains and nominal along the maneuver, k = 0 … k_f; constant for k ≥ k_f (or after the
    horizon for the ``paper`` schedule, whose gains are stored up to N − 1)."""

    T: float
    alpha: float
    k_f: int
    x0: np.ndarray        # (k_f + 1, 2N) nominal state
    F0: np.ndarray        # (k_f + 1, m) zero-order forces
    F1o: np.ndarray       # (k_f + 1, m) feedforward
    G: np.ndarray         # (K, m, 2N) gains, u = G x (the paper's sign; K = −G)
    Phi: np.ndarray       # (k_f + 1, 2N, 2N)
    Gam: np.ndarray       # (k_f + 1, 2N, m)
    schedule: str

    def command(self, t: float, x) -> np.ndarray:
        """Total command F = F0 + F1o + G_k (x − x0) at time t for plant state x."""
        k = max(0, int(round(t / self.T)))
        kn = min(k, self.k_f)
        G = self.G[min(k, len(self.G) - 1)]
        return self.F0[kn] + self.F1o[kn] + G @ (np.asarray(x, float) - self.x0[kn])

    def closed_loop_poles(self, k: int | None = None) -> np.ndarray:
        """Eigenvalues of Φ + Γ G_k with the time-invariant (Φ, Γ) of t ≥ t_f. Default k = k_f,
        the first time-invariant sample: the steady-state gain for ``infinite``; for ``paper``
        the converged gain before it fades near the end of the horizon."""
        k = self.k_f if k is None else k
        return np.linalg.eigvals(self.Phi[-1] + self.Gam[-1] @ self.G[min(k, len(self.G) - 1)])


def design(model, man: Maneuver, T: float = 0.01, alpha: float = 0.1, q_weight: float = 10.0,
           r_weight: float = 1.0, pn_weight: float = 10.0, horizon: int = 350,
           schedule: str = "infinite", feedforward_mode: str = "mass-weighted") -> ManeuverLQR:
    """Design the maneuver LQR (paper 1 §7–8 defaults: Q = 10I, R = I, P_N = 10I, α = 0.1,
    T = 0.01 s, N = 350)."""
    if schedule not in SCHEDULES:
        raise InvalidParameter("schedule", schedule, f"choose from {SCHEDULES}")
    if feedforward_mode not in FEEDFORWARD:
        raise InvalidParameter("feedforward", feedforward_mode, f"choose from {FEEDFORWARD}")
    if not (alpha >= 0 and math.isfinite(alpha)):
        raise InvalidParameter("alpha", alpha, "degree of stability must be >= 0")
    if not r_weight > 0:
        raise InvalidParameter("r_weight", r_weight, "R = r_weight I must be positive definite")
    if not q_weight >= 0 or not pn_weight >= 0:
        raise InvalidParameter("q_weight/pn_weight", (q_weight, pn_weight), "must be >= 0")
    kf = ticks(man.tf, T)
    N, m = model.n, len(model.input_names)
    x0 = np.zeros((kf + 1, 2 * N))
    F0 = np.zeros((kf + 1, m))
    F1o = np.zeros((kf + 1, m))
    Phi = np.zeros((kf + 1, 2 * N, 2 * N))
    Gam = np.zeros((kf + 1, 2 * N, m))
    for k in range(kf + 1):
        t = k * T
        q, qd, qdd = nominal_state(model, man, t)
        f0, r = zero_order_forces(model, q, qd, qdd)
        x0[k, :N], x0[k, N:] = q, qd
        F0[k] = f0
        F1o[k] = feedforward(model, q, r, feedforward_mode)
        A, B = linearize(model, q, qd, f0, t, Qext=r, central=False)
        Phi[k], Gam[k] = discretize(A, B, T)
    Q = q_weight * np.eye(2 * N)
    R = r_weight * np.eye(m)
    if schedule == "infinite":
        _, S, _ = dlqr(Phi[kf], Gam[kf], Q, R, alpha)
        tv = dlqr_time_varying(Phi[:kf], Gam[:kf], Q, R, np.exp(2 * alpha * kf) * S, alpha)
        Gf = -np.linalg.solve(R + np.exp(2 * alpha) * Gam[kf].T @ S @ Gam[kf],
                              np.exp(2 * alpha) * Gam[kf].T @ S @ Phi[kf])
        G = np.concatenate([tv.G, Gf[None]])
    else:
        if horizon < kf:
            raise InvalidParameter("horizon", horizon, f"must cover the maneuver ({kf} samples)")
        idx = np.minimum(np.arange(horizon), kf)
        tv = dlqr_time_varying(Phi[idx], Gam[idx], Q, R, pn_weight * np.eye(2 * N), alpha)
        G = tv.G
    return ManeuverLQR(T, float(alpha), kf, x0, F0, F1o, G, Phi, Gam, schedule)
