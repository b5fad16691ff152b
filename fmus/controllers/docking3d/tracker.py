"""Decoupled Liapunov tracker of paper 2 (Eqs. 39-53) in 3-D: the output vector extended to a
6-D end-effector pose, as paper 2 §8 suggests.

Core law (pure numpy; no pythonfmu). The FMU adapter is
:mod:`flexrobot.controllers.docking3d.tracker_fmu`. It reuses the planar law's pieces from
:mod:`.tracker` (parameters and their validation, σ of Eq. 30b, the Case 2 profile of Eq. 75)
and the 3-D chain :class:`flexrobot.robot3d.model.ChainModel` for the kinematics and the rigid
dynamics.

Output vector (6-D pose, inertial)
----------------------------------
y_e = [x_e, y_e, z_e, ψ_e, θ_e, φ_e]: the end-effector point and the **Z-Y-X (yaw, pitch,
roll) angles** of the end-effector axes, R_e = R_z(ψ) R_y(θ) R_x(φ). In planar motion
ψ_e is the planar θ_e of Eq. 34 and θ_e = φ_e = 0. The inertial angular velocity is
ω = E(ψ, θ) [ψ̇, θ̇, φ̇] with E = [e_z, R_z(ψ) e_y, R_z(ψ) R_y(θ) e_x]; det E = −cos θ, so the
parametrization is **singular at θ_e = ±π/2** (end-effector x axis vertical): the law raises
:class:`~flexrobot.errors.TrackerSingular` (with the time) when |cos θ_e| <= ``pitch_tol``.
Angle errors of ψ and φ are wrapped to (−π, π].

Kinematics (the 3-D analogue of Eqs. 34-38): with v the plant's quasi-velocities,
v = [v_r (base V_o1, ω_1; hinge rates), v_e (elastic)],

    ẏ_e = J̄ v,   J̄ = [[J_p], [E⁻¹ J_ω]],   J̄ = [J_r  J_u]
    ÿ_e = J̄ v̇ + c,   c = [a_p, E⁻¹ (α − Ė ẏ_att)]

J_p, J_ω are the end-effector point's linear and angular velocity Jacobians and a_p, α their
velocity-product accelerations (at v̇ = 0), from :meth:`ChainModel.frames`.

Law (Eqs. 39-51, per component i = 1..6), V_i = ½ z_i², z = ė + βe, e = y_t − y_e::

    J_r u_r = s,   s_i = h_i + ½ α_i z_i + sgn(z_i) δ_i,   h = ÿ_t − c + βė − J_u v̇_u
    Q_r = M_r u_r + h_r(q_r, v_r)       (M_r, h_r: the rigid chain, q_e = 0, v_e = 0)

so that ż_i = −½ α_i z_i − sgn(z_i) δ_i + d_i and V̇_i <= −α_i V_i when |d_i| <= δ_i.

Redundancy (the 3-D analogue of Eqs. 53, 74, 75)
------------------------------------------------
The chain's rigid coordinates are the base (6 quasi-velocities) plus the hinges (2 + 2 + 3 for
the spatial docking robot: 13 in all), 7 more than the pose. The law prescribes 7 of the rigid
accelerations and solves J_r u_r = s for the other 6 (``solve``, default the base translation
V_o1 and the three wrist rotations: the 3-D counterpart of x0, y0, θ3 in Eq. 53, a block-
triangular 6 x 6 system, singular only at the wrist's own gimbal lock or at θ_e = ±π/2):

- ``inplane`` (default the base yaw rate ω_z and the shoulder and elbow z rotations): Case 1
  (Eq. 74) zero; Case 2 (Eq. 75) the bang-bang profiles of the *absolute* angles θ0, θ1, θ2,
  i.e. u(ω_z) = θ̈0, u(shoulder z) = θ̈1 − θ̈0, u(elbow z) = θ̈2 − θ̈1 (the hinge angles are
  relative; the elastic accelerations of the command are zero, so the slope terms vanish);
- ``extra`` (the out-of-plane rigid coordinates: base ω_x, ω_y, shoulder and elbow y
  rotations): ``extra="hold"`` (default) holds them at their first-sample values with a
  critically damped PD, u = −2ζω_n v − ω_n² Δ (ω_n = ``hold_omega`` = 2 rad/s, ζ =
  ``hold_zeta`` = 1; Δ the hinge angle change, or for the base the x, y components of the
  rotation vector of R_1(0)ᵀR_1); ``extra="zero"`` prescribes zero acceleration (Case 1).

In planar motion every out-of-plane quantity is exactly zero (the plant keeps them zero to the
bit; sgn(0) = 0), the hold term vanishes, and the law equals :class:`.tracker.LiapunovTracker`
(decoupled) to round-off: the same Q_r, written in the 3-D chain's coordinates (relative hinge
angles, body-axes base velocity).

Actuators: Q_r in v-space gives the plant inputs directly: base force F = R_1 Q_V (inertial,
chen1993's thrusters), base moment Q_ω (base axes), hinge torques Q_hinge.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field

import numpy as np

from flexrobot.params import param
from flexrobot.errors import InvalidParameter, TrackerSingular
from flexrobot.controllers.docking.tracker import QDDU, TrackerParams, case2_profile, sigma_eq30b

__all__ = ["Tracker3DParams", "LiapunovTracker3D", "ee_kinematics", "pose6", "euler_zyx_E", "euler_zyx_rates",
           "wrap", "rigidify", "EXTRAS", "DEFAULT_SOLVE", "DEFAULT_INPLANE", "DEFAULT_EXTRA", "rigid_model_dynamics"]

EXTRAS = ("hold", "zero")
DEFAULT_SOLVE = ("Vx", "Vy", "Vz", "theta4_z_dot", "theta4_y_dot", "theta4_x_dot")
DEFAULT_INPLANE = ("wz", "theta2_z_dot", "theta3_z_dot")
DEFAULT_EXTRA = ("wx", "wy", "theta2_y_dot", "theta3_y_dot")


@dataclass(frozen=True)
class Tracker3DParams:
    """Parameters of the 3-D decoupled tracker. ``base`` carries the planar law's parameters
    (validated by :class:`.tracker.TrackerParams`; only the decoupled law exists in 3-D);
    ``delta`` has 6 components (x, y, z, yaw, pitch, roll).

    Parameters
    ----------
    base : TrackerParams
        The planar law's parameters (β, ε, t_s, case, t_f, Δθ, α, φ, q̈_u...); ``law`` must be
        ``"decoupled"``. Its ``delta`` and ``lengths`` are not used.
    delta : tuple of 6 float
        δ_i of Eq. 51 per pose component (m/s² for x, y, z; rad/s² for the angles), >= 0.
    extra : {"hold", "zero"}
        The out-of-plane rigid accelerations: a critically damped PD hold of the first-sample
        values, or zero.
    hold_omega : float
        ω_n of the hold, rad/s.
    hold_zeta : float
        ζ of the hold.
    pitch_tol : float
        The law is singular when |cos θ_e| <= pitch_tol.
    cond_max : float
        Largest condition number of the solved 6 x 6 block of J_r.
    solve : tuple of 6 str
        The rigid velocities solved for (default :data:`DEFAULT_SOLVE`).
    inplane : tuple of 3 str
        The velocities prescribed by Case 1/2, those of θ0, θ1, θ2 (default
        :data:`DEFAULT_INPLANE`).
    extra_names : tuple of str
        The velocities prescribed by ``extra`` (default :data:`DEFAULT_EXTRA`).

    Raises
    ------
    InvalidParameter
        A base law other than decoupled, ``delta`` not 6 finite values >= 0, an unknown
        ``extra``, a negative or non-finite ``hold_omega``, ``hold_zeta``, ``pitch_tol`` or
        ``cond_max``, or ``solve``/``inplane`` of the wrong length.
    """

    base: TrackerParams = field(default_factory=TrackerParams)
    delta: tuple = param((20.0,) * 6, ("m/s2",) * 3 + ("rad/s2",) * 3,
                         "delta_i of Eqs. 44-50 (x, y, z, yaw, pitch, roll)")
    extra: str = param("hold", None, "out-of-plane rigid coordinates: hold (PD to the first sample) | zero (Case 1)")
    hold_omega: float = param(2.0, "rad/s", "hold PD natural frequency, rad/s")
    hold_zeta: float = param(1.0, "1", "hold PD damping ratio")
    pitch_tol: float = param(1e-6, "1", "|cos(pitch)| at which the Z-Y-X pose is singular")
    cond_max: float = param(1e10, "1", "largest accepted condition number of the solved block of J_r", port=False)
    solve: tuple = param(DEFAULT_SOLVE, None, "velocities solved from J_r u_r = s", port=False)
    inplane: tuple = param(DEFAULT_INPLANE, None, "velocities of the Eq. 75 profiles", port=False)
    extra_names: tuple = param(DEFAULT_EXTRA, None, "out-of-plane velocities (extra)", port=False)

    def __post_init__(self):
        w = "tracker3d"
        if self.base.law != "decoupled":
            raise InvalidParameter("law", self.base.law, "the 3-D tracker has the decoupled law only", w)
        if len(self.delta) != 6 or not all(math.isfinite(d) and d >= 0 for d in self.delta):
            raise InvalidParameter("delta", self.delta, "need 6 finite values >= 0", w)
        if self.extra not in EXTRAS:
            raise InvalidParameter("extra", self.extra, f"expected one of {EXTRAS}", w)
        for n in ("hold_omega", "hold_zeta", "pitch_tol", "cond_max"):
            v = getattr(self, n)
            if not (math.isfinite(v) and v >= 0):
                raise InvalidParameter(n, v, "must be finite and >= 0", w)
        if len(self.solve) != 6:
            raise InvalidParameter("solve", self.solve, "need exactly 6 solved velocities (the pose is 6-D)", w)
        if len(self.inplane) != 3:
            raise InvalidParameter("inplane", self.inplane, "need 3 velocities (θ0, θ1, θ2 of Eq. 75)", w)


# ------------------------------------------------------------------------------------------
# kinematics
# ------------------------------------------------------------------------------------------
def wrap(a):
    """Angle(s) wrapped to (−π, π].

    Parameters
    ----------
    a : float or array_like
        Angle(s), rad.

    Returns
    -------
    numpy.ndarray or numpy.float64
        The same angles in (−π, π], rad.
    """
    return np.pi - np.mod(np.pi - np.asarray(a, float), 2.0 * np.pi)


def euler_zyx_E(psi: float, theta: float) -> np.ndarray:
    """E(ψ, θ) of ω = E [ψ̇, θ̇, φ̇] (inertial ω, Z-Y-X angles).

    Parameters
    ----------
    psi, theta : float
        Yaw ψ and pitch θ, rad.

    Returns
    -------
    numpy.ndarray (3, 3)
        E = [e_z, R_z(ψ) e_y, R_z(ψ) R_y(θ) e_x]; det E = −cos θ.
    """
    sp, cp, st, ct = math.sin(psi), math.cos(psi), math.sin(theta), math.cos(theta)
    return np.array(((0.0, -sp, cp * ct), (0.0, cp, sp * ct), (1.0, 0.0, -st)))


def euler_zyx_rates(psi: float, theta: float, omega) -> np.ndarray:
    """[ψ̇, θ̇, φ̇] = E⁻¹ ω, written out (exactly zero θ̇, φ̇ for ω along z).

    Parameters
    ----------
    psi, theta : float
        Yaw ψ and pitch θ, rad (cos θ ≠ 0).
    omega : array_like (3,)
        Inertial angular velocity, rad/s.

    Returns
    -------
    numpy.ndarray (3,)
        The Z-Y-X angle rates, rad/s.
    """
    sp, cp, st, ct = math.sin(psi), math.cos(psi), math.sin(theta), math.cos(theta)
    wx, wy, wz = omega
    phid = (cp * wx + sp * wy) / ct
    return np.array((wz + st * phid, -sp * wx + cp * wy, phid))


def _Einv(psi, theta):
    sp, cp, st, ct = math.sin(psi), math.cos(psi), math.sin(theta), math.cos(theta)
    return np.array(((st * cp / ct, st * sp / ct, 1.0), (-sp, cp, 0.0), (cp / ct, sp / ct, 0.0)))


def ee_kinematics(model, q, v):
    """End-effector point position p (3), rotation R (3 x 3), Jacobian J (6 x nv: linear then
    angular velocity, inertial) and velocity-product accelerations a (6: point, angular) at
    v̇ = 0, for a :class:`~flexrobot.robot3d.model.ChainModel` whose last body is rigid.

    Parameters
    ----------
    model : flexrobot.robot3d.model.ChainModel
        The chain.
    q, v : array_like
        Its coordinates and quasi-velocities.

    Returns
    -------
    p, R, J, a : numpy.ndarray
        (3,) m, (3, 3), (6, nv), (6,) m/s² and rad/s², all in the inertial frame.
    """
    return model.ee_kinematics(q, v)       # the compiled kernel's when the model has it


def pose6(p, R):
    """[x, y, z, ψ, θ, φ] (Z-Y-X) of a point and a rotation matrix.

    Parameters
    ----------
    p : array_like (3,)
        The point, m.
    R : array_like (3, 3)
        The rotation matrix R = R_z(ψ) R_y(θ) R_x(φ).

    Returns
    -------
    numpy.ndarray (6,)
        Position (m) and yaw, pitch (in [−π/2, π/2]), roll (rad).
    """
    psi = math.atan2(R[1, 0], R[0, 0])
    theta = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    phi = math.atan2(R[2, 1], R[2, 2])
    return np.array([p[0], p[1], p[2], psi, theta, phi])


def rigid_model_dynamics(rigid_model):
    """``(q_r, v_r) -> (M_r, h_r)`` of a rigid :class:`ChainModel` (the chain with no elastic
    functions): paper 2's M_r = M_rr and C_r q̇_r = h_r at q_e = 0, v_e = 0 (Eq. 23).

    Parameters
    ----------
    rigid_model : flexrobot.robot3d.model.ChainModel
        The chain without elastic functions.

    Returns
    -------
    callable
        ``fn(q_r, v_r) -> (M_r, h_r)``, ``rigid_model.mass_and_h``.
    """

    def fn(qr, vr):
        return rigid_model.mass_and_h(qr, vr)

    return fn


# ------------------------------------------------------------------------------------------
# the tracker
# ------------------------------------------------------------------------------------------
@dataclass
class Tracker3DState:
    started: bool = False
    sigma: float = 0.0
    alpha: list = field(default_factory=lambda: [0.0] * 6)
    V0: float = 0.0
    q_hold: list | None = None          # first-sample rigid coordinates (hold law)
    prev_vdu: list | None = None         # elastic accelerations received at t_{k-1}
    prev_vu: list | None = None          # elastic velocities at t_{k-1} (fd)
    fd_est: list | None = None


class LiapunovTracker3D:
    """Sampled decoupled Liapunov tracker for a 6-D pose.

    Parameters
    ----------
    params : Tracker3DParams
    model : ChainModel
        The plant's chain (flexible): kinematics, J_u and the velocity-product terms.
    rigid_model : ChainModel
        The same chain without elastic functions (M_r, h_r); its coordinates and velocities
        are the leading ``rigid_model.nq`` / ``nv`` entries of the plant's.
    T : float
        Sampling period [s] (``qdd_u="fd"``).
    """

    def __init__(self, params: Tracker3DParams, model, rigid_model, T: float):
        self.p = params
        self.model = model
        self.rigid = rigid_model
        self.T = float(T)
        self.nqr, self.nvr = rigid_model.nq, rigid_model.nv
        vn = list(rigid_model.velocity_names)
        if list(model.velocity_names[:self.nvr]) != vn:
            raise InvalidParameter("rigid_model", rigid_model.chain.name,
                                   "its velocities must be the leading velocities of the plant's chain", "tracker3d")

        def idx(names, what):
            out = []
            for n in names:
                if n not in vn:
                    raise InvalidParameter(what, n, f"not a rigid velocity of the chain ({vn})", "tracker3d")
                out.append(vn.index(n))
            return np.array(out, dtype=np.intp)

        self.i_solve = idx(params.solve, "solve")
        self.i_inplane = idx(params.inplane, "inplane")
        self.i_extra = idx(params.extra_names, "extra_names")
        used = np.concatenate([self.i_solve, self.i_inplane, self.i_extra])
        if len(set(used.tolist())) != len(used) or len(used) != self.nvr:
            raise InvalidParameter("solve/inplane/extra_names", (params.solve, params.inplane, params.extra_names),
                                   f"must partition the {self.nvr} rigid velocities {vn}", "tracker3d")
        self.i_pres = np.concatenate([self.i_inplane, self.i_extra])
        # the coordinate of each extra velocity (hinge angle) or base rotation-vector component
        self._extra_coord = []
        for n in params.extra_names:
            if n in ("wx", "wy", "wz"):
                self._extra_coord.append(("base", "xyz".index(n[1])))
            elif n.endswith("_dot") and n[:-4] in rigid_model.coord_names:
                self._extra_coord.append(("q", rigid_model.coord_names.index(n[:-4])))
            else:
                raise InvalidParameter("extra_names", n, "hold needs a base rate or a hinge-angle rate", "tracker3d")
        self.state = Tracker3DState()

    # -- state (JSON) --
    def get_state(self) -> dict:
        s = self.state
        return {"started": s.started, "sigma": s.sigma, "alpha": list(s.alpha), "V0": s.V0,
                "q_hold": s.q_hold, "prev_vdu": s.prev_vdu, "prev_vu": s.prev_vu, "fd_est": s.fd_est}

    def set_state(self, d: dict) -> None:
        self.state = Tracker3DState(bool(d["started"]), float(d["sigma"]), [float(a) for a in d["alpha"]],
                                    float(d["V0"]), d["q_hold"], d["prev_vdu"], d["prev_vu"], d["fd_est"])

    # -- pieces --
    def rigidify(self, q, v):
        """:func:`rigidify` with this tracker's chain."""
        return rigidify(self.model, self.nqr, self.nvr, q, v)

    def outputs(self, q, v, yt, ydt):
        """(y_e, ẏ_e, e, ė, z, J̄, c, ψ-θ of the end-effector) from the measurements."""
        pos, R, J, a = ee_kinematics(self.model, q, v)
        ye = pose6(pos, R)
        psi, th = ye[3], ye[4]
        if abs(math.cos(th)) <= self.p.pitch_tol:
            raise TrackerSingular(f"end-effector pitch {th:.9g} rad at the Z-Y-X singularity (|cos| <= "
                                  f"{self.p.pitch_tol:g}): E(psi, theta) is not invertible", None)
        Ei = _Einv(psi, th)
        Jb = np.vstack([J[:3], Ei @ J[3:]])
        yde = Jb @ v
        ya = yde[3:]
        sp, cp, st, ct = math.sin(psi), math.cos(psi), math.sin(th), math.cos(th)
        # Ė ẏ_att = θ̇ d(col 2)/dt + φ̇ d(col 3)/dt (col 1 = e_z is constant)
        dcol2 = ya[0] * np.array((-cp, -sp, 0.0))
        dcol3 = ya[0] * np.array((-sp * ct, cp * ct, 0.0)) + ya[1] * np.array((-cp * st, -sp * st, -ct))
        Edot_y = ya[1] * dcol2 + ya[2] * dcol3
        c = np.concatenate([a[:3], Ei @ (a[3:] - Edot_y)])
        yt = np.asarray(yt, float)
        e = yt - ye
        e[3] = wrap(e[3])
        e[5] = wrap(e[5])
        ye_near = yt - e              # the branch of the angles nearest the target
        ed = np.asarray(ydt, float) - yde
        return ye_near, yde, e, ed, ed + self.p.base.beta * e, Jb, c

    def _vdu_estimate(self, vu, vdu_meas):
        p, s = self.p.base, self.state
        n = len(vu)
        if p.qdd_u == "zero":
            est = np.zeros(n)
        elif p.qdd_u == "previous":
            est = np.zeros(n) if s.prev_vdu is None else np.array(s.prev_vdu, float)
        else:
            if s.prev_vu is None:
                est = np.zeros(n)
            else:
                raw = (np.asarray(vu, float) - np.asarray(s.prev_vu, float)) / self.T
                g = self.T / (p.fd_tau_s + self.T)
                old = np.zeros(n) if s.fd_est is None else np.asarray(s.fd_est, float)
                est = old + g * (raw - old)
            s.fd_est = [float(x) for x in est]
        s.prev_vu = [float(x) for x in vu]
        s.prev_vdu = None if vdu_meas is None else [float(x) for x in vdu_meas]
        return est

    def _hold(self, q, v):
        """Prescribed accelerations of the extra coordinates (``extra``)."""
        p = self.p
        vr = v[:self.nvr]
        u = np.zeros(len(self.i_extra))
        if p.extra == "zero":
            return u
        wn, ze = p.hold_omega, p.hold_zeta
        q0 = np.asarray(self.state.q_hold, float)
        rv = None
        for j, (kind, k) in enumerate(self._extra_coord):
            if kind == "base":
                if rv is None:
                    rv = _base_rotation_vector(self.rigid, q0, q)
                dq = rv[k]
            else:
                dq = q[k] - q0[k]
            u[j] = -2.0 * ze * wn * vr[self.i_extra[j]] - wn * wn * dq
        return u

    def step(self, t, q, v, vdot_meas, yt, ydt, yddt) -> dict:
        """One sample at time t from the plant's q, v (and its published v̇, for
        ``qdd_u="previous"``) and the measured 6-D target. Returns a dict with ``Q`` (rigid
        generalized forces, v-space), ``u_in`` (plant inputs: F inertial, M base axes, hinge
        torques), ``ur``, ``z``, ``e``, ``ed``, ``ye``, ``yde``, ``V`` (6), ``Vtot``."""
        p, bp, s = self.p, self.p.base, self.state
        q = np.asarray(q, float)
        v = np.asarray(v, float)
        try:
            ye, yde, e, ed, z, Jb, c = self.outputs(q, v, yt, ydt)
        except TrackerSingular as exc:
            raise TrackerSingular(exc.args[0] if exc.args else str(exc), t) from None
        Vi = 0.5 * z * z
        if not s.started:
            s.started = True
            s.V0 = float(Vi.sum())
            s.sigma = sigma_eq30b(s.V0, bp.eps, bp.ts)
            s.alpha = [s.sigma] * 6 if bp.alpha == "sigma" else [sigma_eq30b(float(x), bp.eps, bp.ts) for x in Vi]
            s.q_hold = [float(x) for x in q[:self.nqr]]
        nvr = self.nvr
        vu = v[nvr:]
        vdu = self._vdu_estimate(vu, None if vdot_meas is None else np.asarray(vdot_meas, float)[nvr:])
        Jr, Ju = Jb[:, :nvr], Jb[:, nvr:]
        a = np.asarray(yddt, float) - c + bp.beta * ed - Ju @ vdu
        sg = np.clip(z / bp.phi, -1.0, 1.0) if bp.phi > 0 else np.sign(z)
        svec = a + 0.5 * np.asarray(s.alpha) * z + sg * np.asarray(p.delta, float)
        ur = np.zeros(nvr)
        if bp.case == 2:
            th = case2_profile(t, bp.tf, bp.dtheta)      # absolute θ̈0, θ̈1, θ̈2
            ur[self.i_inplane] = (th[0], th[1] - th[0], th[2] - th[1])
        ur[self.i_extra] = self._hold(q, v)
        rhs = svec - Jr[:, self.i_pres] @ ur[self.i_pres]
        A = Jr[:, self.i_solve]
        cnd = np.linalg.cond(A)
        if not cnd <= p.cond_max:
            raise TrackerSingular(f"the solved 6 x 6 block of J_r ({', '.join(p.solve)}) is singular: cond "
                                  f"{cnd:.3e} > {p.cond_max:g} (wrist gimbal lock?)", t)
        ur[self.i_solve] = np.linalg.solve(A, rhs)
        qr, vr = self.rigidify(q, v)
        Mr, hr = self.rigid.mass_and_h(qr, vr)
        Q = Mr @ ur + hr
        u_in = Q.copy()
        if self.rigid.chain.base_force_frame == "inertial":
            u_in[0:3] = self.rigid.base_rotation(q) @ Q[0:3]
        return {"Q": Q, "u_in": u_in, "ur": ur, "z": z, "e": e, "ed": ed, "ye": ye, "yde": yde, "V": Vi,
                "Vtot": float(Vi.sum()), "vdu_used": vdu}


def rigidify(model, nqr: int, nvr: int, q, v):
    """Rigid coordinates and velocities (the leading ``nqr`` / ``nvr``) of the chain "at
    q_e = 0" that keep every body's orientation: each hinge angle plus the predecessor's tip
    rotation about the same axis (ψ_z(ℓ), ψ_y(ℓ), ψ_x(ℓ)), and the same for the rates. This is
    paper 2's choice (absolute angles kept, tip displacements dropped) and makes the law equal
    the planar one; out of the plane, with 2-rotation hinges, it is exact to first order in the
    tip slopes (the order of the model's E = I − ψ̃). Quasi-velocity hinges are left as they are.

    Parameters
    ----------
    model : flexrobot.robot3d.model.ChainModel
        The flexible chain.
    nqr, nvr : int
        Number of rigid coordinates and of rigid velocities (they come first in q and v).
    q, v : array_like
        The chain's coordinates and quasi-velocities.

    Returns
    -------
    qr, vr : numpy.ndarray (nqr,), (nvr,)
        The rigid coordinates and velocities with the tip rotations added.
    """
    qr = np.array(q[:nqr], float)
    vr = np.array(v[:nvr], float)
    plan = _RIGIDIFY_PLANS.get(model)
    if plan is None:
        plan = _RIGIDIFY_PLANS[model] = _rigidify_plan(model)
    for iq, iv, coeffs, eq, ev in plan:         # the same sums, in the same order, as the plan's loop
        qr[iq] += coeffs @ q[eq]
        vr[iv] += coeffs @ v[ev]
    return qr, vr


#: per chain model: the (q index, v index, tip-rotation row, elastic q slice, v slice) of rigidify
_RIGIDIFY_PLANS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _rigidify_plan(model) -> list:
    plan = []
    for k, hg in enumerate(model.chain.hinges):
        if k not in model.flex or hg.velocities == "quasi":
            continue
        Ft = model._tip[k]
        for ax, row in (("z", 4), ("y", 3), ("x", 2)):
            j = hg.axes.find(ax)
            if j >= 0 and np.any(Ft[row]):
                plan.append((model.hq[k].start + j, model.hv[k].start + j, Ft[row], model.eq[k], model.ev[k]))
    return plan


def _base_rotation_vector(model, q0, q):
    """Rotation vector of R_1(0)ᵀ R_1 (base axes at the first sample)."""
    Rr = model.base_rotation(q0).T @ model.base_rotation(q)
    w = 0.5 * np.array((Rr[2, 1] - Rr[1, 2], Rr[0, 2] - Rr[2, 0], Rr[1, 0] - Rr[0, 1]))
    sn = float(np.linalg.norm(w))
    cs = 0.5 * (Rr[0, 0] + Rr[1, 1] + Rr[2, 2] - 1.0)
    if sn < 1e-12:
        return w
    return w * (math.atan2(sn, cs) / sn)
