"""Liapunov-like tracking control of paper 2 (Chen & Meirovitch), Secs. 3-4.

Core law (pure numpy; no pythonfmu). The FMU adapter is
:mod:`flexrobot.controllers.docking.tracker_fmu`.

Kinematics (paper 2, Eqs. 34-38), with q̄ = [q_r, q_u], q_u = [u12, u23]::

    y_e = [x_e, y_e, theta_e] (Eq. 34),  ẏ_e = J̄ q̄̇,  ÿ_e = J̄ q̄̈ + J̄̇ q̄̇,  J̄ = [J_r  J_u]

e = y_t - y_e, ė = ẏ_t - ẏ_e.

Original law (Eqs. 29-33), one coupled Liapunov function V = ½ zᵀz, z = ė + βe::

    Q_r = M_r u_r + C_r q̇_r,  u_r = w (h1 + h2) / (zᵀ J w),
    h1 = zᵀ(ÿ_t - J̄̇q̄̇ + βė - J_u q̈_u),  h2 = ½ σ zᵀz,  σ = ln(V0/ε)/t_s  (Eq. 30b)

with J = J_r and the free vector w = J_rᵀ z by default (``w="JTz"``; ``w="constant"`` uses
the parameter vector ``w_const``). Its real singularity is zᵀJw -> 0 (Eq. 32): when
``|zᵀJw| <= singular_tol * |z| |Jw|`` (the cosine between z and Jw) or zᵀJw = 0 the law raises
:class:`flexrobot.errors.TrackerSingular` with the time. With the default w,
zᵀJw = |J_rᵀz|² > 0 for z != 0, so only z = 0 exactly is singular.

Decoupled law (Eqs. 39-53), V_i = ½ z_i² (Eq. 41)::

    Q_r = M_r u_r + C_r q̇_r                                               (Eq. 39)
    J_r u_r = s,  s_i = h_i + ½ α_i z_i + sgn(z_i) δ_i                    (Eqs. 48-51)
    h = ÿ_t - J̄̇q̄̇ + βė - J_u q̈_u                                         (Eq. 43)

The redundancy is removed by prescribing u_r3, u_r4, u_r5 (the θ0, θ1, θ2 accelerations):
Case 1 (Eq. 74) sets them to zero, and Eq. 53 is the explicit solution; Case 2 (Eq. 75) uses
the bang-bang profiles u_r(2+j) = ±4Δθ_j / t_f² (t_f = 4 s, Δθ = (π/6, π/4, -π/6)), and
J_r u_r = s is solved for the remaining components u_r1, u_r2, u_r6 (a 3x3 system with
columns 1, 2, 6 of J_r, which is unit upper triangular: always solvable).

Choices where the seed is silent
--------------------------------
- **α_i (Eq. 46).** ``alpha="sigma"`` (default): α_i = σ of Eq. 30b with V0 = Σ V_i(0), so
  every V_i decays at least as fast as the coupled design promises (V_i(0) <= V0 gives
  V_i(t_s) <= V_i(0) e^{-σ t_s} <= ε). ``alpha="per-component"``: α_i = ln(V_i(0)/ε)/t_s
  (0 if V_i(0) <= ε), the slowest rate that still guarantees V_i(t_s) <= ε. σ and α are
  frozen at the first sample.
- **sgn term.** ``phi = 0`` (default) is the paper's sgn(z_i) δ_i; ``phi > 0`` replaces it by
  the boundary layer sat(z_i / φ) δ_i.
- **q̈_u (Eq. 43).** It must not come from the current sample's plant output (that closes an
  algebraic loop force -> acceleration -> force). ``qdd_u="zero"`` (default) drops the term;
  ``"previous"`` uses the tip acceleration received at the previous sample; ``"fd"`` a
  first-order filtered finite difference of the measured tip rates (time constant
  ``fd_tau_s``). The report shows the effect of each.
- **Sign convention of Eq. 47.** Eq. 47 misses a minus sign and a factor z_i (SEED-ERRATA):
  with Eq. 46, V̇_i = -½α_i z_i² - |z_i|δ_i + z_i[J_r M_r⁻¹ d_e]_i <= -α_i V_i when
  |[J_r M_r⁻¹ d_e]_i| <= δ_i.

Actuator map: Q_r = [Fx, Fy, M0 - M1, M1 - M2, M2 - M3, M3] (paper 2, Eq. 18 / A.7), so
M3 = Q6, M2 = Q5 + M3, M1 = Q4 + M2, M0 = Q3 + M1. M2 and M3 also act on ξ1, ξ2; the
vibration controller compensates that (its τ_i = G_i⁻¹(Q_e,i + Φ_i'(L_i) M_{i+1})).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexrobot.errors import InvalidParameter, TrackerSingular
from flexrobot.params import param

__all__ = ["TrackerParams", "LiapunovTracker", "pose_eq34", "jacobians_eq36", "jdot_qdot",
           "case2_profile", "rigid_forces_to_actuators", "sigma_eq30b"]

LAWS = ("decoupled", "original")
ALPHAS = ("sigma", "per-component")
QDDU = ("zero", "previous", "fd")
WS = ("JTz", "constant")


@dataclass(frozen=True)
class TrackerParams:
    """Tracker parameters; defaults are paper 2, Eq. 73 (Case 1). Each field's unit and
    meaning are its metadata (:func:`flexrobot.params.param`); the FMU adapters derive their
    parameter ports from them."""

    law: str = param("decoupled", None, "decoupled (Eqs. 39-53) | original (Eqs. 29-33)")
    case: int = param(1, None, "redundancy: 1 = Eq. 74, 2 = Eq. 75")
    beta: float = param(20.0, "1/s", "beta of Eq. 29b, 1/s")
    eps: float = param(1e-3, "1", "epsilon of Eq. 30b (in the units of V = z^2/2)")
    ts: float = param(2.5, "s", "t_s of Eq. 30b, s")
    delta: tuple = param((20.0, 20.0, 20.0), ("m/s2", "m/s2", "rad/s2"), "delta_i of Eqs. 44-50")
    tf: float = param(4.0, "s", "t_f of Eq. 75, s")
    dtheta: tuple = param((math.pi / 6, math.pi / 4, -math.pi / 6), "rad",
                          ("Delta theta0 of Eq. 75 [rad]", "Delta theta1 [rad]", "Delta theta2 [rad]"))
    alpha: str = param("sigma", None, "alpha_i of Eq. 46: sigma | per-component")
    phi: float = param(0.0, "1", "boundary layer sat(z/phi), in the units of z; 0 = sgn (the paper)")
    qdd_u: str = param("zero", None, "elastic accelerations q_u'' in Eq. 43: zero | previous | fd")
    fd_tau_s: float = param(0.005, "s", "time constant of the fd filter, s")
    w: str = param("JTz", None, "w of Eq. 32: JTz | constant")
    w_const: tuple = param((1.0, 0.0, 0.0, 0.0, 0.0, 0.0), "1", "constant w of Eq. 32")
    singular_tol: float = param(1e-9, "1", "zJw singularity tolerance (cosine)")
    #: L0 (hinge offset along the base y axis), L1, L2, L3: from the robot model, not a port
    lengths: tuple = param((2.5, 10.0, 10.0, 2.0), "m", "link lengths L0..L3", port=False)

    def __post_init__(self):
        if self.law not in LAWS:
            raise InvalidParameter("law", self.law, f"expected one of {LAWS}", "tracker")
        if self.alpha not in ALPHAS:
            raise InvalidParameter("alpha", self.alpha, f"expected one of {ALPHAS}", "tracker")
        if self.qdd_u not in QDDU:
            raise InvalidParameter("qdd_u", self.qdd_u, f"expected one of {QDDU}", "tracker")
        if self.w not in WS:
            raise InvalidParameter("w", self.w, f"expected one of {WS}", "tracker")
        if self.case not in (1, 2):
            raise InvalidParameter("case", self.case, "expected 1 (Eq. 74) or 2 (Eq. 75)", "tracker")
        for name in ("beta", "eps", "ts", "tf"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InvalidParameter(name, v, "must be finite and > 0", "tracker")
        if not (math.isfinite(self.phi) and self.phi >= 0):
            raise InvalidParameter("phi", self.phi, "must be finite and >= 0 (0: sgn)", "tracker")


# ------------------------------------------------------------------------------------------
# kinematics (Eqs. 34-38)
# ------------------------------------------------------------------------------------------
def pose_eq34(qr, qu, lengths):
    """End-effector pose (x_e, y_e, θ_e) of Eq. 34 from q_r and q_u = (u12, u23)."""
    L0, L1, L2, L3 = lengths
    x0, y0, t0, t1, t2, t3 = qr
    u12, u23 = qu
    s0, c0, s1, c1 = math.sin(t0), math.cos(t0), math.sin(t1), math.cos(t1)
    s2, c2, s3, c3 = math.sin(t2), math.cos(t2), math.sin(t3), math.cos(t3)
    return np.array([x0 - L0 * s0 + L1 * c1 + L2 * c2 + L3 * c3 - u12 * s1 - u23 * s2,
                     y0 + L0 * c0 + L1 * s1 + L2 * s2 + L3 * s3 + u12 * c1 + u23 * c2,
                     t3])


def jacobians_eq36(qr, qu, lengths):
    """J_r (3x6) and J_u (3x2) of Eqs. 35-36."""
    L0, L1, L2, L3 = lengths
    th = np.asarray(qr[2:6], float)
    s, c = np.sin(th), np.cos(th)
    u12, u23 = qu
    Jr = np.zeros((3, 6))
    Jr[0, 0] = Jr[1, 1] = 1.0
    Jr[0, 2], Jr[1, 2] = -L0 * c[0], -L0 * s[0]
    Jr[0, 3], Jr[1, 3] = -L1 * s[1] - u12 * c[1], L1 * c[1] - u12 * s[1]
    Jr[0, 4], Jr[1, 4] = -L2 * s[2] - u23 * c[2], L2 * c[2] - u23 * s[2]
    Jr[0, 5], Jr[1, 5] = -L3 * s[3], L3 * c[3]
    Jr[2, 5] = 1.0
    Ju = np.array([[-s[1], -s[2]], [c[1], c[2]], [0.0, 0.0]])
    return Jr, Ju


def jdot_qdot(qr, qdr, qu, qdu, lengths):
    """J̄̇ q̄̇ of Eq. 38: the end-effector acceleration at q̄̈ = 0 (3-vector)."""
    L0, L1, L2, L3 = lengths
    th = np.asarray(qr[2:6], float)
    w = np.asarray(qdr[2:6], float)
    s, c = np.sin(th), np.cos(th)
    u12, u23 = qu
    v12, v23 = qdu
    ax = (L0 * s[0] * w[0] ** 2 - L1 * c[1] * w[1] ** 2 - L2 * c[2] * w[2] ** 2 - L3 * c[3] * w[3] ** 2
          + u12 * s[1] * w[1] ** 2 - 2 * v12 * c[1] * w[1] + u23 * s[2] * w[2] ** 2 - 2 * v23 * c[2] * w[2])
    ay = (-L0 * c[0] * w[0] ** 2 - L1 * s[1] * w[1] ** 2 - L2 * s[2] * w[2] ** 2 - L3 * s[3] * w[3] ** 2
          - u12 * c[1] * w[1] ** 2 - 2 * v12 * s[1] * w[1] - u23 * c[2] * w[2] ** 2 - 2 * v23 * s[2] * w[2])
    return np.array([ax, ay, 0.0])


def case2_profile(t: float, tf: float, dtheta):
    """(u_r3, u_r4, u_r5) of Eq. 75: bang-bang accelerations of θ0, θ1, θ2 [rad/s²]."""
    a = 4.0 * np.asarray(dtheta, float) / tf ** 2
    if t <= 0.0 or t > tf:
        return np.zeros(3)
    return a if t <= 0.5 * tf else -a


def sigma_eq30b(V0: float, eps: float, ts: float) -> float:
    """σ = ln(V0/ε)/t_s (Eq. 30b); 0 if V0 <= ε (already inside the ε-neighbourhood)."""
    return math.log(V0 / eps) / ts if V0 > eps else 0.0


def rigid_forces_to_actuators(Qr):
    """[Fx, Fy, M0, M1, M2, M3] from Q_r = [Fx, Fy, M0-M1, M1-M2, M2-M3, M3]."""
    M3 = Qr[5]
    M2 = Qr[4] + M3
    M1 = Qr[3] + M2
    M0 = Qr[2] + M1
    return np.array([Qr[0], Qr[1], M0, M1, M2, M3])


# ------------------------------------------------------------------------------------------
# the tracker (law + its small estimator state)
# ------------------------------------------------------------------------------------------
@dataclass
class TrackerState:
    started: bool = False
    sigma: float = 0.0
    alpha: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    V0: float = 0.0
    prev_qddu: list = field(default_factory=lambda: [0.0, 0.0])   # input received at t_{k-1}
    prev_qdu: list | None = None                                   # tip rates at t_{k-1} (fd)
    fd_est: list = field(default_factory=lambda: [0.0, 0.0])


class LiapunovTracker:
    """Sampled Liapunov tracker (original or decoupled law).

    Parameters
    ----------
    params : TrackerParams
    rigid_dynamics : callable ``(qr, qdr) -> (M_r (6x6), C_r q̇_r (6,))``
        M_r = M_rr and C_r q̇_r = h_r at q_e = 0, q̇_e = 0 (e.g. :func:`rigid_dynamics_from`).
    T : float
        Sampling period [s] (used by the ``fd`` estimator).
    """

    def __init__(self, params: TrackerParams, rigid_dynamics, T: float):
        self.p = params
        self.rigid_dynamics = rigid_dynamics
        self.T = float(T)
        self.state = TrackerState()

    # -- state (JSON) --
    def get_state(self) -> dict:
        s = self.state
        return {"started": s.started, "sigma": s.sigma, "alpha": list(s.alpha), "V0": s.V0,
                "prev_qddu": list(s.prev_qddu), "prev_qdu": None if s.prev_qdu is None else list(s.prev_qdu),
                "fd_est": list(s.fd_est)}

    def set_state(self, d: dict) -> None:
        self.state = TrackerState(bool(d["started"]), float(d["sigma"]), list(d["alpha"]), float(d["V0"]),
                                  list(d["prev_qddu"]), None if d["prev_qdu"] is None else list(d["prev_qdu"]),
                                  list(d["fd_est"]))

    # -- q̈_u estimate --
    def _qddu_estimate(self, qdu, qddu_meas):
        p, s = self.p, self.state
        if p.qdd_u == "zero":
            est = np.zeros(2)
        elif p.qdd_u == "previous":
            est = np.array(s.prev_qddu, float)
        else:
            if s.prev_qdu is None:
                est = np.zeros(2)
            else:
                raw = (np.asarray(qdu, float) - np.asarray(s.prev_qdu, float)) / self.T
                g = self.T / (p.fd_tau_s + self.T)
                est = np.asarray(s.fd_est, float) + g * (raw - np.asarray(s.fd_est, float))
            s.fd_est = [float(v) for v in est]
        s.prev_qdu = [float(v) for v in qdu]
        s.prev_qddu = [float(v) for v in qddu_meas]
        return est

    def errors(self, qr, qdr, qu, qdu, yt, ydt):
        """(y_e, ẏ_e, e, ė, z) from the measurements."""
        L = self.p.lengths
        ye = pose_eq34(qr, qu, L)
        Jr, Ju = jacobians_eq36(qr, qu, L)
        yde = Jr @ qdr + Ju @ qdu
        e = np.asarray(yt, float) - ye
        ed = np.asarray(ydt, float) - yde
        return ye, yde, e, ed, ed + self.p.beta * e, Jr, Ju

    def step(self, t, qr, qdr, qu, qdu, qddu_meas, yt, ydt, yddt) -> dict:
        """One sample at time t: returns a dict with ``Qr``, ``F`` (Fx, Fy, M0..M3), ``ur``,
        ``z``, ``e``, ``ed``, ``V`` (3 components ½z_i²), ``Vtot`` and ``zJw`` (original law).

        Raises :class:`TrackerSingular` (original law) when zᵀJw vanishes.
        """
        p, s = self.p, self.state
        qr = np.asarray(qr, float)
        qdr = np.asarray(qdr, float)
        qu = np.asarray(qu, float)
        qdu = np.asarray(qdu, float)
        ye, yde, e, ed, z, Jr, Ju = self.errors(qr, qdr, qu, qdu, yt, ydt)
        Vi = 0.5 * z * z
        if not s.started:
            s.started = True
            s.V0 = float(Vi.sum())
            s.sigma = sigma_eq30b(s.V0, p.eps, p.ts)
            if p.alpha == "sigma":
                s.alpha = [s.sigma] * 3
            else:
                s.alpha = [sigma_eq30b(float(v), p.eps, p.ts) for v in Vi]
        qddu = self._qddu_estimate(qdu, qddu_meas)
        a = np.asarray(yddt, float) - jdot_qdot(qr, qdr, qu, qdu, p.lengths) + p.beta * ed - Ju @ qddu
        zJw = float("nan")
        if p.law == "original":
            w = Jr.T @ z if p.w == "JTz" else np.asarray(p.w_const, float)
            Jw = Jr @ w
            zJw = float(z @ Jw)
            nz, nJw = float(np.linalg.norm(z)), float(np.linalg.norm(Jw))
            if zJw == 0.0 or abs(zJw) <= p.singular_tol * nz * nJw:
                raise TrackerSingular(
                    f"original law (paper 2, Eq. 32): zᵀJw = {zJw:.3e} vanishes (|z| = {nz:.3e}, "
                    f"|Jw| = {nJw:.3e}, cosine {zJw / max(nz * nJw, 1e-300):.3e} <= tol {p.singular_tol:g})", t)
            h1 = float(z @ a)
            h2 = 0.5 * s.sigma * float(z @ z)
            ur = w * (h1 + h2) / zJw
        else:
            if p.phi > 0:
                sg = np.clip(z / p.phi, -1.0, 1.0)
            else:
                sg = np.sign(z)
            svec = a + 0.5 * np.asarray(s.alpha) * z + sg * np.asarray(p.delta, float)
            ur = np.zeros(6)
            if p.case == 2:
                ur[2:5] = case2_profile(t, p.tf, p.dtheta)
            rhs = svec - Jr[:, 2:5] @ ur[2:5]
            # columns (0, 1, 5) of J_r: [[1, 0, -L3 s3], [0, 1, L3 c3], [0, 0, 1]] (Eq. 53)
            ur[5] = rhs[2]
            ur[0] = rhs[0] - Jr[0, 5] * ur[5]
            ur[1] = rhs[1] - Jr[1, 5] * ur[5]
        Mr, Crqd = self.rigid_dynamics(qr, qdr)
        Qr = Mr @ ur + Crqd
        return {"Qr": Qr, "F": rigid_forces_to_actuators(Qr), "ur": ur, "z": z, "e": e, "ed": ed,
                "ye": ye, "yde": yde, "V": Vi, "Vtot": float(Vi.sum()), "zJw": zJw, "qddu_used": qddu}


def rigid_dynamics_from(model):
    """``(qr, qdr) -> (M_r, C_r q̇_r)`` from a :class:`~flexrobot.robot.model.RobotModel`:
    M_rr and h_r evaluated at q_e = 0, q̇_e = 0 (paper 2, Eq. 23 / B.1-B.2)."""
    n = model.n

    def fn(qr, qdr):
        q = np.zeros(n)
        qd = np.zeros(n)
        q[:6] = qr
        qd[:6] = qdr
        M, h = model.mass_and_h(q, qd)
        return M[:6, :6], h[:6]

    return fn
