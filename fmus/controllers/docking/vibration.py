"""Vibration control of paper 2 (Chen & Meirovitch), Secs. 5-6: disturbance compensation plus a
sampled LQR on the elastic state, applied through the piezoelectric actuators.

Core law (pure numpy/scipy; no pythonfmu). The FMU adapter is
:mod:`flexrobot.controllers.docking.vibration_fmu`.

Partitioned model (paper 2, Eqs. 22-24, Appendix B), evaluated numerically from the exact
quadrature model :class:`flexrobot.robot.model.RobotModel` at q_e = 0 (the issue's
definitions, which agree with Appendix B once its typos are corrected; see SEED-ERRATA.md):

    M_r = M_rr, M_re, M_e = M_ee                      blocks of M(q_r, q_e = 0)
    d_r = M_reᵀ q̈_r + h_e(q_r, q̇_r, 0, 0)             (Eq. 63 / B.16)
    C_e = ∂h_e/∂q̇_e,  C_re = ∂h_r/∂q̇_e               at q_e = 0, q̇_e = 0   (B.11, B.5)
    K_e = K + ∂/∂q_e [(M(q) [q̈_r; 0])_e + h_e(q, [q̇_r; 0])]               (B.12-B.15)
    K_M^e + K_C^e = ∂/∂q_e [(M(q) [q̈_r; 0])_r + h_r(q, [q̇_r; 0])]          (B.6-B.9)

C_e and C_re are in closed form (h is quadratic in q̇ and C does not depend on it); K_e and
K_re are central differences in q_e, exact up to round-off because M q̈_r + h is quadratic in
q_e (see :func:`partition`), with step ``fd_step`` (default 1e-3; steps of 1e-2 and 1e-4
agree to 2e-14 relative). The 1 + 2 n_e = 21 configurations go through one batched model
assembly.

Compensation Q_er (Eq. 54):
    ``compensation="naive"``    Eq. 55: d_r(q_r, q̇_r, q̈_r) with q̈_r the plant's published
                                acceleration at t_k (that of the previous sample's input);
    ``compensation="modified"`` Eq. 64: d_r(q_r, q̇_r, u_r), u_r from the tracker.

LQR (Eqs. 56-62) on x = [ξ1, ξ2, ξ̇1, ξ̇2]:
    A = [[0, I], [-M⁻¹K, -M⁻¹C]], B = [0; M⁻¹]             (Eq. 59)
    with (M, C, K) = (M_e, C_e, K_e) for ``model="eq56"`` (the naive design),
    (M_e*, C_e*, K_e*) of Eq. 68 for ``model="eq67"`` (the modified design, default with
    ``compensation="modified"``), or (M_e*, C_e, K_e) for ``model="eq69"`` (mass only);
    Â = e^{AT}, B̂ = ∫₀ᵀ e^{As} ds B (zero-order hold, augmented exponential; Eq. 58 as
    corrected in SEED-ERRATA.md); P from the DARE (Eq. 62) at every sample;
    Q_ee = -(R + B̂ᵀPB̂)⁻¹ B̂ᵀ P Â x (Eq. 61 corrected),
    Q = diag[2e4 I, 1e4 I, 2e4 I, 1e4 I], R = I (Eq. 76).

Riccati solver (``riccati``):
    ``"exact"``  scipy.linalg.solve_discrete_are at every sample;
    ``"newton"`` Newton-Kleinman (Hewer) iteration warm-started from the previous sample's P,
                 each step a Stein equation solved by Smith's doubling; it falls back to the
                 exact solve at the first sample, when the warm start is not stabilizing, or
                 when it has not converged (relative residual <= ``riccati_tol``) within
                 ``riccati_maxit`` steps. With the model on the compiled kernel the iteration, the
                 "local" guess, the design model, its zero-order hold and the gain run compiled
                 (:class:`flexrobot.kernel.LawKernel`: the same steps, the products by scipy's
                 BLAS); the numpy code here is their reference.

Warm start (``warm_start``):
    ``"predict"``  P̂_k = P_{k-1} + 2P_{k-2} − 2P_{k-3} − P_{k-4} + P_{k-5}, the
                 extrapolation that is exact for P_k = A(t_k) + (−1)^k B(t_k) with A quadratic
                 and B linear in t (characteristic polynomial (E − 1)³(E + 1)²): a P that drifts
                 smoothly, and one that alternates between two values as in the sgn(z)δ
                 chattering, where the design model flips with q̇_r every sample. Until five
                 solutions exist, P_{k-1} + P_{k-2} − P_{k-3} (then P_{k-1}). Along the in-process
                 docking loop the guess is 1e-7 from the solution (median), against 1e-3 to
                 1e-2 for P_{k-1}, so one Newton step usually suffices. If it is not
                 stabilizing, P_{k-1} is tried next.
    ``"nearest"``  the P of the sample, among the last :data:`NEAREST_WINDOW`, whose design
                 acceleration q̈_r (u_r: the tracker's switching command, which moves the design
                 model of Eqs. 67-68 by up to 1 % from one sample to the next) is nearest to this
                 sample's. Along the docking-case2 *scene* (its command switches irregularly once
                 z is small) the predicted guess is 7e-3 from the solution (median) and is not
                 stabilizing at 23 % of the samples; the nearest one is 1.2e-4 away (median).
    ``"local"``    P̂ = Σ w_j P_j over the LOCAL_NEIGHBOURS samples, among the last
                 :data:`LOCAL_WINDOW`, whose design q̈_r is nearest, with Σ w_j = 1 and the w that
                 best reproduce this sample's q̈_r and t (least squares): exact for a P affine in
                 (q̈_r, t), so its error is of second order in the neighbours' spread. The scene's
                 command alternates between two drifting clusters of q̈_r; there the guess is 1e-7
                 from the solution (median, against 2.5e-4 for "nearest"), and Newton takes 1.4
                 steps per sample instead of 2.8. Not tried when its weights extrapolate
                 (Σ|w_j| > :data:`LOCAL_MAX_WEIGHT`).
    ``"auto"``     (default) the one of "predict", "nearest" and "local" whose guesses were nearer
                 the solution over the last samples (a running mean of the log of the relative
                 distance). Every :data:`AUTO_PROBE` samples all three are formed to update those
                 means; in between only the best so far, and the next ones only if it fails. Over
                 the first 2 s of the docking-case2 scene's inputs it takes 1.5 Newton steps per
                 sample, "nearest" 2.8 and "predict" 4.1 (with 452 rejected guesses); along the
                 in-process loop 1.2, as "predict" (1.3).
    ``"previous"`` P_{k-1}.
    The warm start changes only where Newton's iteration starts, not the P it converges to
    (relative step ``riccati_tol``).

Piezo moments (Eq. 18, A.7-A.8): Q_e = Q_er + Q_ee; the hinge torques M2, M3 act on ξ1, ξ2
through -Φ_i'(L_i) M_{i+1}, so τ_i = G_i⁻¹ (Q_e,i + Φ_i'(L_i) M_{i+1}), split into
τ_er,i = G_i⁻¹ (Q_er,i + Φ_i'(L_i) M_{i+1}) (disturbance rejection, Fig. 8) and
τ_ee,i = G_i⁻¹ Q_ee,i (LQR, Fig. 9).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from flexrobot.errors import InvalidParameter
from flexrobot.numerics.lqr import riccati_gain
from flexrobot.params import param

__all__ = ["VibrationParams", "partition", "lqr_model", "discretize_zoh", "zoh_generator", "zoh_from_generator", "dare_exact", "dare_newton", "stein_smith", "VibrationController", "elastic_energy", "q_r_eq76"]

COMPENSATIONS = ("modified", "naive", "none")



MODELS = ("auto", "eq56", "eq67", "eq69")
RICCATI = ("exact", "newton")
WARM_STARTS = ("auto", "predict", "nearest", "local", "previous")
#: samples the "nearest" warm start looks back over
NEAREST_WINDOW = 8
#: samples the "local" warm start looks back over, and the neighbours it combines
LOCAL_WINDOW = 32
LOCAL_NEIGHBOURS = 5
#: the design-acceleration and time scales of the "local" fit (m/s² or rad/s², s)
LOCAL_SCALES = (10.0, 0.01)
#: "auto" computes every guess (and updates its running miss) every AUTO_PROBE samples; in
#: between, only the best one so far, and the next ones only if it fails
AUTO_PROBE = 4
#: a "local" combination whose weights sum to more than this in magnitude extrapolates too far
#: and is not tried
LOCAL_MAX_WEIGHT = 30.0


@dataclass(frozen=True)
class VibrationParams:
    """Vibration-controller parameters; defaults are paper 2's modified scheme (Eqs. 64-68, 76).

    Parameters
    ----------
    compensation : {"modified", "naive", "none"}
        The disturbance compensation Q_er: Eq. 64, Eq. 55, or none.
    model : {"auto", "eq56", "eq67", "eq69"}
        The LQR design model (``auto``: eq67 with the modified compensation, else eq56).
    riccati : {"exact", "newton"}
        The DARE solver at every sample (see the module docstring).
    riccati_tol : float
        Relative Newton step at which the Newton-Kleinman iteration stops.
    riccati_maxit : int
        Most Newton steps before the exact solve is used instead.
    warm_start : {"auto", "predict", "nearest", "previous"}
        Newton's initial guess (see the module docstring).
    q_weights : tuple of 4 float
        The Eq. 76 diagonal blocks of Q for ξ1, ξ2, ξ̇1, ξ̇2.
    r_weight : float
        R = r_weight I (Eq. 76).
    fd_step : float
        The q_e step of the central differences of :func:`partition`.
    audit_every : int
        Every N samples also solve the DARE exactly and record the fast solve's error (0: off).
    naive_first : {"measured", "ur"}
        The naive compensation's q̈_r at the first sample: the plant's published one (at
        rest) or u_r, as the modified scheme.
    delay_compensation : {"none", "predict"}
        "predict": the command published at t_k acts one sample later (a Jacobi master), so the
        LQR acts on the predicted elastic state (Eq. 58) plus a low-passed estimate of the
        prediction's miss; "none": it acts at once (the zero-delay reference loop's default).
    disturbance_gain : float
        With "predict": the per-sample gain of that estimate, dimensionless, in [0, 1].

    Raises
    ------
    InvalidParameter
        An unknown compensation, model, riccati or warm_start.
    """
    compensation: str = param("modified", None, "modified (Eq. 64) | naive (Eq. 55) | none")
    #: auto: eq56 for naive/none, eq67 for modified
    model: str = param("auto", None, "LQR design model: auto | eq56 | eq67 | eq69")
    riccati: str = param("newton", None, "newton (warm-started) | exact")
    #: Newton step size at which to stop (error ~ step², measured 1e-9)
    riccati_tol: float = param(1e-6, "1", "Newton step tolerance (relative)")
    riccati_maxit: int = param(8, None, "largest number of Newton steps per sample", port=False)
    #: Newton's initial guess: see the module docstring
    warm_start: str = param("auto", None, "Newton's guess: auto (the best of predict, nearest and local so far) | "
                            "predict (extrapolated P) | nearest (P of the recent sample with the nearest "
                            "design acceleration) | local (affine combination of the recent P's that matches "
                            "this sample's design acceleration and time) | previous (P_k-1)")
    #: Eq. 76 blocks for ξ1, ξ2, ξ̇1, ξ̇2
    q_weights: tuple = param((2.0e4, 1.0e4, 2.0e4, 1.0e4), "1", "Eq. 76 blocks xi1, xi2, xi1', xi2'")
    r_weight: float = param(1.0, "1", "R = r I (Eq. 76)")
    #: q_e step of the (exact) central differences
    fd_step: float = param(1e-3, "1", "q_e step of the central differences", port=False)
    #: every N samples also solve the DARE exactly and record the fast solve's error (0: off)
    audit_every: int = param(0, None, "audit period in samples (0: off)", port=False)
    #: naive compensation at the first sample, where no previous q̈_r exists: "measured" (the
    #: plant's published q̈_r at t_0, i.e. at rest) or "ur" (u_r, as the modified scheme)
    naive_first: str = param("measured", None, "naive compensation at the first sample: measured | ur",
                             port=False)
    #: "predict": the command published at t_k acts over [t_{k+1}, t_{k+2}) (a Jacobi master:
    #: every connection carries one sample), so the LQR acts on the predicted elastic state
    #: x̂_{k+1} = Â x_k + B̂ Q_ee,k (Eq. 58, with Q_ee,k the force last published, the
    #: compensation assumed exact) plus a low-passed estimate of the prediction's miss (gain
    #: ``disturbance_gain`` per sample); "none": it acts at once (zero-delay Gauss-Seidel order).
    #: The law's default is the zero-delay reference loop's; the planar FMU starts at "predict".
    delay_compensation: str = param("none", None, "predict: tau acts one sample after the state it reads "
                                    "(FMI masters, Jacobi), so the LQR acts on the predicted elastic state; "
                                    "none: zero-delay Gauss-Seidel")
    disturbance_gain: float = param(0.2, "1", "predict only: per-sample gain of the estimate of the "
                                    "prediction's miss")

    def __post_init__(self):
        if self.delay_compensation not in ("none", "predict"):
            raise InvalidParameter("delay_compensation", self.delay_compensation, "expected 'none' or 'predict'",
                                   "vibration")
        if self.compensation not in COMPENSATIONS:
            raise InvalidParameter("compensation", self.compensation, f"expected one of {COMPENSATIONS}",
                                   "vibration")
        if self.model not in MODELS:
            raise InvalidParameter("model", self.model, f"expected one of {MODELS}", "vibration")
        if self.riccati not in RICCATI:
            raise InvalidParameter("riccati", self.riccati, f"expected one of {RICCATI}", "vibration")
        if self.warm_start not in WARM_STARTS:
            raise InvalidParameter("warm_start", self.warm_start, f"expected one of {WARM_STARTS}", "vibration")

    @property
    def resolved_model(self) -> str:
        if self.model != "auto":
            return self.model
        return "eq67" if self.compensation == "modified" else "eq56"


def q_r_eq76(nA: int, nB: int, weights=(2.0e4, 1.0e4, 2.0e4, 1.0e4), r: float = 1.0):
    """Q and R of Eq. 76 for x = [ξ1 (nA), ξ2 (nB), ξ̇1, ξ̇2].

    Parameters
    ----------
    nA, nB : int
        Elastic coordinates of arm 1 and arm 2.
    weights : tuple of 4 float
        The diagonal weights of the ξ1, ξ2, ξ̇1, ξ̇2 blocks (Eq. 76: 2e4, 1e4, 2e4, 1e4).
    r : float
        R = r I.

    Returns
    -------
    Q, R : numpy.ndarray (2(nA+nB), 2(nA+nB)), (nA+nB, nA+nB)
    """
    q = np.concatenate([np.full(nA, weights[0]), np.full(nB, weights[1]),
                        np.full(nA, weights[2]), np.full(nB, weights[3])])
    return np.diag(q), r * np.eye(nA + nB)


def partition(model, qr, qdr, acc_r, fd_step: float = 1e-3) -> dict:
    """The partitioned matrices of Eqs. 22-24 / 66 at (q_r, q̇_r), q_e = 0, with q̈_r := acc_r.

    Returns a dict with Mr, Mre, Me, hr0, he0 (h at q_e = q̇_e = 0), dr, Ce, Cre, Ke, Kre
    (K_M^e + K_C^e).

    C_e, C_re = ∂h/∂q̇_e come in closed form (:meth:`RobotModel.h_qd_jacobian_elastic`).
    K_M^e + K_C^e = ∂(M q̈ + h)/∂q_e are central differences, exact up to round-off: in the
    virtual-point form M = CᵀC, h = Cᵀγ both C and γ are affine in q_e, so M q̈ + h is
    quadratic in q_e. The 1 + 2 n_e configurations go through one batched assembly
    (:meth:`RobotModel._virtual_batch`); ``fd_step`` is the q_e step (it only sets the
    round-off).

    Parameters
    ----------
    model : flexrobot.robot.model.RobotModel
        The planar model (6 rigid coordinates, then the elastic ones).
    qr : array_like (6,)
        Rigid coordinates q_r (m, m, rad, rad, rad, rad).
    qdr : array_like (6,)
        Their rates q̇_r (m/s, rad/s).
    acc_r : array_like (6,)
        The rigid accelerations q̈_r used in d_r and K (Eq. 55: measured; Eq. 64: u_r).
    fd_step : float
        The q_e step of the central differences.

    Returns
    -------
    dict
        Mr, Mre, Me, hr0, he0, dr, Ce, Cre, Ke, Kre as numpy arrays.
    """
    n = model.n
    ne = n - 6
    kern = getattr(model, "_kernel", None)
    if kern is not None and getattr(model, "stiffening", "none") == "none":
        # the compiled kernel: the same equations in one call (flexrobot.kernel); its closed-form
        # ∂h/∂q̇_e is the paper's model's (a stiffened model takes the numpy path below)
        return _blocks(model, *kern.partition(qr, qdr, acc_r, fd_step), acc_r)
    q = np.zeros(n)
    qd = np.zeros(n)
    q[:6] = qr
    qd[:6] = qdr
    acc = np.zeros(n)
    acc[:6] = acc_r
    s = float(fd_step)
    Qb = np.tile(q, (1 + 2 * ne, 1))
    QDb = np.tile(qd, (1 + 2 * ne, 1))
    j = np.arange(ne)
    Qb[1 + j, 6 + j] += s                        # q_e ± s e_j
    Qb[1 + ne + j, 6 + j] -= s
    # M = CᵀC, h = Cᵀγ; M q̈ + h = Cᵀ(C q̈ + γ) needs no batch of full mass matrices
    C, g = model._virtual_batch(Qb, QDb)
    Ct = np.swapaxes(C, 1, 2)
    M = Ct[0] @ C[0]
    v = g
    v[1:] += C[1:] @ acc
    f = (Ct @ v[:, :, None])[:, :, 0]              # h (base row), M q̈ + h (q_e rows)
    h0 = f[0]
    Cfull = model.h_qd_jacobian_elastic(q, qd, C=C[0])
    Kfull = ((f[1:1 + ne] - f[1 + ne:]) / (2.0 * s)).T
    return _blocks(model, M, h0, Kfull, Cfull, acc_r)


def _blocks(model, M, h0, Kfull, Cfull, acc_r) -> dict:
    """The dict of :func:`partition` from M, h at q_e = 0, ∂(M q̈ + h)/∂q_e and ∂h/∂q̇_e
    (kept whole as ``M``, ``Kfd`` and ``Ch`` too, for the compiled design model)."""
    Mr, Mre, Me = M[:6, :6], M[:6, 6:], M[6:, 6:]
    return {"Mr": Mr, "Mre": Mre, "Me": Me, "hr0": h0[:6], "he0": h0[6:],
            "dr": Mre.T @ np.asarray(acc_r, float) + h0[6:],
            "Ce": Cfull[6:], "Cre": Cfull[:6], "Ke": model.K[6:, 6:] + Kfull[6:], "Kre": Kfull[:6],
            "M": M, "Kfd": Kfull, "Ch": Cfull}


def lqr_model(part: dict, which: str):
    """(M, C, K) of the elastic design model: Eq. 56, Eq. 67-68 or Eq. 69.

    Parameters
    ----------
    part : dict
        The partitioned matrices (:func:`partition`).
    which : {"eq56", "eq67", "eq69"}
        ``eq56``: (M_e, C_e, K_e); ``eq69``: (M_e*, C_e, K_e); anything else: Eq. 68's
        (M_e*, C_e*, K_e*).

    Returns
    -------
    M, C, K : numpy.ndarray (n_e, n_e)
    """
    if which == "eq56":
        return part["Me"], part["Ce"], part["Ke"]
    X = np.linalg.solve(part["Mr"], np.hstack([part["Mre"], part["Cre"], part["Kre"]]))
    ne = part["Me"].shape[0]
    MreT = part["Mre"].T
    Ms = part["Me"] - MreT @ X[:, :ne]
    Ms = 0.5 * (Ms + Ms.T)
    if which == "eq69":
        return Ms, part["Ce"], part["Ke"]
    return Ms, part["Ce"] - MreT @ X[:, ne:2 * ne], part["Ke"] - MreT @ X[:, 2 * ne:]


def discretize_zoh(M, C, K, T: float):
    """Â, B̂ of Eq. 58 (corrected) for ẋ = A x + B u, Eq. 59, by the augmented exponential.

    Parameters
    ----------
    M, C, K : array_like (n_e, n_e)
        The elastic design model (:func:`lqr_model`); M invertible.
    T : float
        Sample period (zero-order hold), s.

    Returns
    -------
    Ahat, Bhat : numpy.ndarray (2 n_e, 2 n_e), (2 n_e, n_e)
        e^{AT} and ∫₀ᵀ e^{As} ds B for x = [ξ, ξ̇].
    """
    return zoh_from_generator(zoh_generator(M, C, K, T))


def zoh_generator(M, C, K, T: float) -> np.ndarray:
    """Z = T [[0, I, 0], [−M⁻¹K, −M⁻¹C, M⁻¹], [0, 0, 0]]: e^Z = [[Â, B̂], [0, I]] (Eq. 58,
    corrected), the augmented exponential of :func:`discretize_zoh`.

    Parameters
    ----------
    M, C, K : array_like (n_e, n_e)
        The elastic design model (:func:`lqr_model`); M invertible.
    T : float
        Sample period, s.

    Returns
    -------
    numpy.ndarray (3 n_e, 3 n_e)
    """
    ne = M.shape[0]
    Minv = np.linalg.inv(M)
    Z = np.zeros((3 * ne, 3 * ne))
    Z[:ne, ne:2 * ne] = np.eye(ne)
    Z[ne:2 * ne, :ne] = -Minv @ K
    Z[ne:2 * ne, ne:2 * ne] = -Minv @ C
    Z[ne:2 * ne, 2 * ne:] = Minv
    return Z * T


def zoh_from_generator(Z):
    """(Â, B̂) from the generator of :func:`zoh_generator`: the blocks of ``scipy.linalg.expm(Z)``.

    Parameters
    ----------
    Z : numpy.ndarray (3 n_e, 3 n_e)
        The generator.

    Returns
    -------
    Ahat, Bhat : numpy.ndarray (2 n_e, 2 n_e), (2 n_e, n_e)
    """
    ne = Z.shape[0] // 3
    E = sla.expm(Z)
    return E[:2 * ne, :2 * ne], E[:2 * ne, 2 * ne:]


def dare_exact(A, B, Q, R):
    """P of the DARE (Eq. 62) by ``scipy.linalg.solve_discrete_are``.

    Parameters
    ----------
    A, B : array_like
        The discrete model Â, B̂ (:func:`discretize_zoh`).
    Q, R : array_like
        The weights (:func:`q_r_eq76`).

    Returns
    -------
    numpy.ndarray
        The stabilizing solution P.
    """
    return sla.solve_discrete_are(A, B, Q, R)


def dare_residual(P, A, B, Q, R) -> float:
    """‖AᵀPA - P - AᵀPB(R + BᵀPB)⁻¹BᵀPA + Q‖_F / ‖P‖_F."""
    G = riccati_gain(A, B, P, R)
    Res = A.T @ P @ A - P - (A.T @ P @ B) @ G + Q
    return float(np.linalg.norm(Res) / max(np.linalg.norm(P), 1e-300))


def stein_smith(Ac, W, tol: float = 1e-14, maxit: int = 40):
    """X = Acᵀ X Ac + W by Smith's doubling (requires ρ(Ac) < 1).

    Raises ``np.linalg.LinAlgError`` if the sum has not converged in ``maxit`` doublings
    (2^maxit terms) or has overflowed, which is what happens when ρ(Ac) ≥ 1.

    Parameters
    ----------
    Ac : array_like (n, n)
        The closed-loop matrix, spectral radius < 1.
    W : numpy.ndarray (n, n)
        The constant term (not modified).
    tol : float
        Stop when the Frobenius norm of the added term is <= tol times that of X.
    maxit : int
        Most doublings.

    Returns
    -------
    numpy.ndarray (n, n)
        X.
    """
    X = W.copy()
    Ak = Ac
    tol2 = tol * tol
    nx = math.sqrt(float(np.vdot(W, W)))                     # an upper bound of ‖X‖_F
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(maxit):
            dX = Ak.T @ X @ Ak
            X += dX
            d2 = float(np.vdot(dX, dX))
            if not math.isfinite(d2):
                break
            nd = math.sqrt(d2)
            # ‖X‖_F ≤ nx + ‖dX‖_F: the exact test below can pass only if this one does, so ‖X‖_F
            # itself is computed near convergence only (the same decisions, one product less)
            if nd <= tol * (nx + nd):
                x2 = float(np.vdot(X, X))
                if not math.isfinite(x2):
                    break
                if d2 <= tol2 * x2:                          # ‖dX‖_F ≤ tol ‖X‖_F
                    return X
                nx = math.sqrt(x2)
            else:
                nx += nd
            Ak = Ak @ Ak
    raise np.linalg.LinAlgError(f"Stein iteration did not converge in {maxit} doublings (ρ(A_c) ≥ 1?)")


def dare_newton(A, B, Q, R, P0, tol: float = 1e-12, maxit: int = 8, law=None):
    """Newton-Kleinman (Hewer) iteration for the DARE from a stabilizing guess P0.

    Returns (P, iterations, relative residual); raises ``np.linalg.LinAlgError`` if the warm
    start is not stabilizing or the iteration does not reach ``tol``.

    Parameters
    ----------
    A, B : array_like
        The discrete model Â, B̂.
    Q, R : array_like
        The weights.
    P0 : numpy.ndarray
        The warm start (its gain must stabilize (A, B)).
    tol : float
        Relative Frobenius norm of the Newton step at which to stop.
    maxit : int
        Most Newton steps; after them a relative residual <= 1e-10 is still accepted.
    law : flexrobot.kernel.LawKernel, optional
        The compiled iteration (:meth:`~flexrobot.kernel.LawKernel.newton`, the same steps);
        None: the loop below, on numpy.

    Returns
    -------
    (numpy.ndarray, int, float)
        P, the number of steps, and the relative residual (NaN when stopped by ``tol``,
        where it is not computed).
    """
    if law is not None:
        P, it = law.newton(A, B, Q, R, P0, tol, maxit)
        if it:
            return P, it, float("nan")
        return _accept_unconverged(P, A, B, Q, R, maxit)
    P = P0
    for it in range(1, maxit + 1):
        Kg = riccati_gain(A, B, P, R)
        Ac = A - B @ Kg
        # a warm start that does not stabilize (ρ(A_c) ≥ 1) makes the doubling diverge, and
        # stein_smith raises: the caller falls back to the exact solve
        P_new = stein_smith(Ac, Q + Kg.T @ R @ Kg)
        P_new = 0.5 * (P_new + P_new.T)
        step = np.linalg.norm(P_new - P) / max(np.linalg.norm(P_new), 1e-300)
        P = P_new
        if step <= tol:
            return P, it, float("nan")
    return _accept_unconverged(P, A, B, Q, R, maxit)


def _accept_unconverged(P, A, B, Q, R, maxit):
    """After ``maxit`` Newton steps short of the step tolerance: P if its relative residual is
    <= 1e-10, else ``numpy.linalg.LinAlgError``."""
    res = dare_residual(P, A, B, Q, R)
    if res <= 1e-10:
        return P, maxit, res
    raise np.linalg.LinAlgError(f"Newton-Kleinman did not converge in {maxit} steps (residual {res:.3e})")


def _law_kernel_for(model):
    """The laws' compiled pieces (:func:`flexrobot.kernel.law_kernel`: the Newton–Kleinman
    iteration with its Smith doubling, the local guess, the design model, its zero-order hold and
    the gain) when ``model`` runs on the compiled kernel (a planar model's ``_kernel``, a chain's
    ``kernel == "compiled"``), else None: the law follows its model's choice of kernel."""
    compiled = getattr(model, "_kernel", None) is not None or getattr(model, "kernel", None) == "compiled"
    if not compiled:
        return None
    from flexrobot import kernel

    return kernel.law_kernel()


def elastic_energy(model, q, qd) -> float:
    """Elastic energy ½ q_eᵀ K q_e + ½ q̇_eᵀ M_ee(q) q̇_e [J] (the divergence test's measure).

    Parameters
    ----------
    model : flexrobot.robot.model.RobotModel
        The planar model.
    q, qd : array_like (n,)
        Generalized coordinates and rates (the first 6 rigid, the rest q_e).

    Returns
    -------
    float
        The energy, J.
    """
    q = np.asarray(q, float)
    qd = np.asarray(qd, float)
    qe, qde = q[6:], qd[6:]
    M = model.mass_matrix(q)
    return float(0.5 * qe @ model.K[6:, 6:] @ qe + 0.5 * qde @ M[6:, 6:] @ qde)


class VibrationController:
    """Sampled disturbance compensation + LQR; holds the warm-start P (its only state).

    Parameters
    ----------
    model : flexrobot.robot.model.RobotModel
        The planar model of the controlled robot (modes, G_i, Φ_i'(L_i)).
    params : VibrationParams
        Compensation, design model, Riccati solver and weights.
    T : float
        Sample period, s.
    """

    def __init__(self, model, params: VibrationParams, T: float):
        self.model = model
        self.p = params
        self.T = float(T)
        self.Q, self.R = q_r_eq76(model.nA, model.nB, params.q_weights, params.r_weight)
        self.P: np.ndarray | None = None
        self._older: list = []                 # [P_{k-2}, ..., P_{k-5}] for the predicted warm start
        nx = 2 * (model.n - 6)
        # the last LOCAL_WINDOW samples' design q̈_r, time and P, a ring (slot k % LOCAL_WINDOW)
        self._hu = np.zeros((LOCAL_WINDOW, 6))
        self._ht = np.zeros(LOCAL_WINDOW)
        self._hP = np.zeros((LOCAL_WINDOW, nx, nx))
        self._hn = 0                           # samples stored so far
        self._design = None                    # this sample's design q̈_r
        self._t = 0.0                          # this sample's time
        self._miss = {"predict": 0.0, "nearest": 0.0, "local": 0.0}   # running mean of log10 of each guess's distance
        self._tried: dict = {}                 # this sample's guesses, by method
        # the compiled Newton-Kleinman iteration and local guess when the model runs compiled
        self._law = _law_kernel_for(model)
        self.G1inv = np.linalg.inv(model.G1)
        self.G2inv = np.linalg.inv(model.G2)
        self.dphiA = np.asarray(model.modA.dphi_L, float)
        self.dphiB = np.asarray(model.modB.dphi_L, float)
        self.stats = {"exact": 0, "newton": 0, "newton_iterations": 0, "fallbacks": 0,
                      "predictions_rejected": 0,
                      "audits": 0, "audit_max_rel_err_P": 0.0, "audit_max_rel_err_gain": 0.0}
        self._k = 0
        ne = model.n - 6
        self._Qee_prev = np.zeros(ne)          # the LQR force last published (predict)
        self._xhat = None                      # the last prediction of the elastic state
        self._w = np.zeros(2 * ne)             # low-passed prediction miss

    def get_state(self):
        return {"P": None if self.P is None else self.P.tolist(), "older": [X.tolist() for X in self._older],
                "history": self._history(), "miss": dict(self._miss),
                "stats": dict(self.stats), "k": self._k, "Qee_prev": self._Qee_prev.tolist(),
                "xhat": None if self._xhat is None else self._xhat.tolist(), "w": self._w.tolist()}

    def set_state(self, d):
        self.P = None if d["P"] is None else np.array(d["P"], float)
        self._older = [np.array(X, float) for X in d.get("older", [])]
        self._hn = 0
        for t, u, X in d.get("history", []):         # oldest first
            self._store(float(t), np.array(u, float), np.array(X, float))
        self._miss = {"predict": 0.0, "nearest": 0.0, "local": 0.0}
        self._miss.update(d.get("miss", {}))
        self.stats = dict(d["stats"])
        self._k = int(d.get("k", 0))
        if "Qee_prev" in d:
            self._Qee_prev = np.array(d["Qee_prev"], float)
            self._xhat = None if d["xhat"] is None else np.array(d["xhat"], float)
            self._w = np.array(d["w"], float)

    def _predicted(self):
        o = self._older
        if len(o) == 4:
            return self.P + 2.0 * (o[0] - o[1]) - o[2] + o[3]
        if len(o) >= 2:
            return self.P + o[0] - o[1]
        return None

    def _slots(self, n: int):
        """Ring slots of the last min(n, stored) samples, the most recent first."""
        m = min(n, self._hn, LOCAL_WINDOW)
        return (self._hn - 1 - np.arange(m)) % LOCAL_WINDOW

    def _store(self, t, design, P):
        i = self._hn % LOCAL_WINDOW
        self._ht[i] = t
        self._hu[i] = design
        self._hP[i] = P
        self._hn += 1

    def _history(self):
        idx = self._slots(LOCAL_WINDOW)[::-1]
        return [(float(self._ht[i]), self._hu[i].tolist(), self._hP[i].tolist()) for i in idx]

    def _nearest(self):
        if not self._hn or self._design is None:
            return None
        idx = self._slots(NEAREST_WINDOW)
        du = self._hu[idx] - self._design
        return self._hP[idx[int(np.argmin(np.einsum("ij,ij->i", du, du)))]]   # the most recent of ties

    def _local(self):
        """The affine combination of the recent P's that reproduces this sample's design q̈_r and t.

        Among the last LOCAL_WINDOW samples, the LOCAL_NEIGHBOURS whose design q̈_r is nearest;
        weights w with Σw = 1 (exactly), Σw (u_j − u) = 0 and Σw (t_j − t) = 0 in the
        least-squares sense (scales LOCAL_SCALES): P̂ = Σ w_j P_j, exact
        for P affine in (q̈_r, t), so its error is of second order in the neighbours' spread.
        None when fewer samples are stored, or when Σ|w| > LOCAL_MAX_WEIGHT (extrapolation).
        """
        if self._hn < LOCAL_NEIGHBOURS or self._design is None:
            return None
        m = min(self._hn, LOCAL_WINDOW)            # the filled slots (their order does not matter)
        if self._law is not None:                  # the same steps, compiled
            return self._law.local(self._hu, self._ht, self._hP, m, LOCAL_NEIGHBOURS, self._design, self._t,
                                   LOCAL_SCALES, LOCAL_MAX_WEIGHT)
        du = self._hu[:m] - self._design
        d2 = np.einsum("ij,ij->i", du, du)
        sel = np.argsort(d2, kind="stable")[:LOCAL_NEIGHBOURS]
        us, ts = LOCAL_SCALES
        A = np.empty((7, LOCAL_NEIGHBOURS))          # the constraints Σ w_j a_j = 0, besides Σ w_j = 1
        A[:6] = du[sel].T / us
        A[6] = (self._ht[sel] - self._t) / ts
        # Σw = 1 exactly: w = e_1 + (e_j − e_1) z, and z by least squares (its normal equations,
        # with a ridge of 1e-12 of their trace: the constraints are rank-deficient when fewer
        # directions vary than there are neighbours)
        D = A[:, 1:] - A[:, :1]
        G = D.T @ D
        G.flat[::G.shape[0] + 1] += 1e-12 * float(np.trace(G)) + 1e-300
        try:
            z = np.linalg.solve(G, -(D.T @ A[:, 0]))
        except np.linalg.LinAlgError:
            return None
        w = np.concatenate(([1.0 - z.sum()], z))
        if not np.all(np.isfinite(w)) or float(np.abs(w).sum()) > LOCAL_MAX_WEIGHT:
            return None
        return (w @ self._hP[sel].reshape(LOCAL_NEIGHBOURS, -1)).reshape(self._hP.shape[1:])

    def _guesses(self):
        ws = self.p.warm_start
        self._tried = {}
        if ws in ("predict", "nearest", "local", "auto"):
            make = {"predict": self._predicted, "nearest": self._nearest, "local": self._local}
            if ws == "auto":
                order = sorted(make, key=lambda k: self._miss[k])
                if self._k % AUTO_PROBE == 0:      # every guess, to keep each one's running miss
                    self._tried = {k: make[k]() for k in order}
            else:
                order = [ws]
            for k in order:
                if k not in self._tried:
                    self._tried[k] = make[k]()
                X = self._tried[k]
                if X is not None and not (X is self.P or np.array_equal(X, self.P)):
                    yield X, True
        yield self.P, False

    def solve_riccati(self, Ad, Bd):
        if self.p.riccati == "newton" and self.P is not None:
            for P0, predicted in self._guesses():
                try:
                    P, it, _ = dare_newton(Ad, Bd, self.Q, self.R, P0, self.p.riccati_tol, self.p.riccati_maxit,
                                           self._law)
                except np.linalg.LinAlgError:
                    self.stats["predictions_rejected" if predicted else "fallbacks"] += 1
                    continue
                self.stats["newton"] += 1
                self.stats["newton_iterations"] += it
                return P
        self.stats["exact"] += 1
        return dare_exact(Ad, Bd, self.Q, self.R)

    def _remember(self, P):
        if self.P is not None:
            self._older = [self.P] + self._older[:3]
        self.P = P
        if self._tried and self.p.warm_start == "auto":  # how near each guess came (a running mean)
            scale = max(float(np.linalg.norm(P)), 1e-300)
            for k, X in self._tried.items():
                miss = float(np.linalg.norm(X - P)) / scale if X is not None else 1.0
                self._miss[k] += 0.125 * (math.log10(max(miss, 1e-16)) - self._miss[k])
            self._tried = {}
        if self.p.warm_start in ("nearest", "local", "auto") and self._design is not None:
            self._store(self._t, self._design, P)       # after the misses: it may overwrite a guess's slot

    def _design_zoh(self, part: dict, which: str):
        """Â, B̂ of the design model ``which`` (:func:`lqr_model`, :func:`discretize_zoh`); the
        model and the generator compiled when the law is (the same steps, one call)."""
        if self._law is not None:
            # the generator's blocks scaled by powers of two, then the compiled exponential
            # (LawKernel.design_zoh); Â, B̂ agree with scipy.linalg.expm's to round-off
            return self._law.design_zoh(part["M"], part["Kfd"], part["Ke"], part["Ch"], which, self.T)
        return discretize_zoh(*lqr_model(part, which), self.T)

    def _gain(self, Ad, Bd, P):
        """The LQR gain of P (:func:`~flexrobot.numerics.lqr.riccati_gain`; compiled with the law)."""
        return riccati_gain(Ad, Bd, P, self.R) if self._law is None else self._law.gain(Ad, Bd, P, self.R)

    def step(self, t, q, qd, qdd_meas, ur, M2, M3) -> dict:
        p, m = self.p, self.model
        q = np.asarray(q, float)
        qd = np.asarray(qd, float)
        qr, qdr = q[:6], qd[:6]
        if p.compensation == "naive" and not (self._k == 0 and p.naive_first == "ur"):
            acc = np.asarray(qdd_meas, float)[:6]
        else:
            acc = np.asarray(ur, float)
        part = partition(m, qr, qdr, acc, p.fd_step)
        # the design model's sample-to-sample jumps come from q̈_r (the tracker's switching
        # command), its slow drift from q_r, q̇_r: the "nearest" warm start compares q̈_r
        self._design = acc.copy() if p.warm_start in ("nearest", "local", "auto") else None
        self._t = float(t)
        Qer = part["dr"] if p.compensation != "none" else np.zeros(m.n - 6)
        Ad, Bd = self._design_zoh(part, p.resolved_model)
        P = self.solve_riccati(Ad, Bd)
        self._remember(P)
        Lg = self._gain(Ad, Bd, P)
        if p.audit_every and self._k % p.audit_every == 0:
            Pe = dare_exact(Ad, Bd, self.Q, self.R)
            Le = self._gain(Ad, Bd, Pe)
            st = self.stats
            st["audits"] += 1
            st["audit_max_rel_err_P"] = max(st["audit_max_rel_err_P"],
                                            float(np.linalg.norm(P - Pe) / np.linalg.norm(Pe)))
            st["audit_max_rel_err_gain"] = max(st["audit_max_rel_err_gain"],
                                               float(np.linalg.norm(Lg - Le) / np.linalg.norm(Le)))
        self._k += 1
        x = np.concatenate([q[6:], qd[6:]])
        if p.delay_compensation == "predict":
            if self._xhat is not None:
                self._w = self._w + p.disturbance_gain * (x - self._xhat)
            x = Ad @ x + Bd @ self._Qee_prev + self._w
            self._xhat = x
        Qee = -Lg @ x
        self._Qee_prev = Qee
        nA = m.nA
        hinge = np.concatenate([self.dphiA * M2, self.dphiB * M3])
        comp = Qer + hinge
        tau_er = np.concatenate([self.G1inv @ comp[:nA], self.G2inv @ comp[nA:]])
        tau_ee = np.concatenate([self.G1inv @ Qee[:nA], self.G2inv @ Qee[nA:]])
        return {"tau": tau_er + tau_ee, "tau_er": tau_er, "tau_ee": tau_ee, "Qer": Qer, "Qee": Qee,
                "gain": Lg}
