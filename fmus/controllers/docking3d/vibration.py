"""Vibration control of the 3-D docking scene (paper 2, Secs. 5-6 applied to the 3-D chain): in-plane and out-of-plane laws."""

from __future__ import annotations

import math
import weakref

import numpy as np

from flexrobot.controllers.docking.vibration import (VibrationController, _law_kernel_for, dare_exact, dare_newton,
                                                     discretize_zoh, lqr_model, q_r_eq76)
from flexrobot.controllers.docking3d.tracker import rigidify
from flexrobot.errors import InvalidParameter
from flexrobot.numerics.lqr import riccati_gain
from flexrobot.robot3d.model import _c3

__all__ = ["_inplane_parts", "planar_projection", "state_from_planar", "planar_command", "InPlaneVibration", "OutOfPlaneVibration", "Vibration3D"]


def _inplane_parts(model):
    """The in-plane pieces of the chain: the arms' tip slopes and their v indices.

    Parameters
    ----------
    model : flexrobot.robot3d.model.ChainModel
        The flexible 3-D docking chain (two flexible arms, bodies 1 and 2).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray, numpy.ndarray, numpy.ndarray, list of int)
        Φ_A'(ℓ) and Φ_B'(ℓ) of the u_y functions (tip slopes), the v indices of the u_y
        coordinates of arm A and arm B, and the v index of each hinge's first (z) rotation.
    """
    return _inplane_indices(model)[:5]


def _inplane_indices(model):
    """:func:`_inplane_parts` plus the q indices of the u_y coordinates and hinge z rotations,
    computed once per chain model (they are constants of the chain)."""
    cached = _INPLANE.get(model)
    if cached is not None:
        return cached
    fa, fb = model.flex[1], model.flex[2]
    sA = fa.by.eval(fa.body.length, 1)
    sB = fb.by.eval(fb.body.length, 1)
    ia = np.arange(model.ev[1].start + fa.sl["uy"].start, model.ev[1].start + fa.sl["uy"].stop)
    ib = np.arange(model.ev[2].start + fb.sl["uy"].start, model.ev[2].start + fb.sl["uy"].stop)
    hz = [model.hv[k].start for k in range(3)]      # first (z) rotation of each hinge
    qa = np.arange(model.eq[1].start + fa.sl["uy"].start, model.eq[1].start + fa.sl["uy"].stop)
    qb = np.arange(model.eq[2].start + fb.sl["uy"].start, model.eq[2].start + fb.sl["uy"].stop)
    hq = [model.hq[k].start for k in range(3)]
    for a in (sA, sB, ia, ib, qa, qb):
        a.setflags(write=False)
    cached = (sA, sB, ia, ib, hz, qa, qb, hq)
    _INPLANE[model] = cached
    return cached


#: per chain model: the constants of :func:`_inplane_indices`
_INPLANE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def planar_projection(model, q, v, vdot=None):
    """In-plane part of a 3-D state in planar coordinates: (q_p, q̇_p, q̈_p or None), each of
    length 6 + n_A + n_B. Base yaw from the base rotation; absolute arm angles θ1 = θ0 + θ2_z,
    θ2 = θ1 + θ3_z + Φ_A'(ℓ)ξ1, θ3 = θ2 + θ4_z + Φ_B'(ℓ)ξ2 (planar_state's inverse); base
    velocity and acceleration inertial, R(V), R(V̇ + ω × V).

    Parameters
    ----------
    model : flexrobot.robot3d.model.ChainModel
        The flexible 3-D docking chain (two flexible arms, bodies 1 and 2).
    q, v : array_like
        The chain's coordinates and quasi-velocities.
    vdot : array_like, optional
        The quasi-velocity derivatives (None: no q̈_p).

    Returns
    -------
    qp, qdp, qddp : numpy.ndarray (6 + n_A + n_B,) or None
        Planar coordinates [x0, y0, θ0, θ1, θ2, θ3, ξ1, ξ2] (m, rad, elastic amplitudes),
        their rates and accelerations.
    """
    q = np.asarray(q, float)
    v = np.asarray(v, float)
    sA, sB, ia, ib, hz, qa, qb, hq = _inplane_indices(model)
    R = model.base_rotation(q)
    th0 = math.atan2(R[1, 0], R[0, 0])
    etaA, etaB = q[qa], q[qb]
    th1 = th0 + q[hq[0]]
    th2 = th1 + q[hq[1]] + sA @ etaA
    th3 = th2 + q[hq[2]] + sB @ etaB
    qp = np.concatenate([[q[0], q[1], th0, th1, th2, th3], etaA, etaB])
    V, w = v[0:3], v[3:6]
    xd = R @ V
    w1 = w[2] + v[hz[0]]
    w2 = w1 + v[hz[1]] + sA @ v[ia]
    w3 = w2 + v[hz[2]] + sB @ v[ib]
    qdp = np.concatenate([[xd[0], xd[1], w[2], w1, w2, w3], v[ia], v[ib]])
    if vdot is None:
        return qp, qdp, None
    vd = np.asarray(vdot, float)
    xdd = R @ (vd[0:3] + _c3(w, V))
    a1 = vd[5] + vd[hz[0]]
    a2 = a1 + vd[hz[1]] + sA @ vd[ia]
    a3 = a2 + vd[hz[2]] + sB @ vd[ib]
    qddp = np.concatenate([[xdd[0], xdd[1], vd[5], a1, a2, a3], vd[ia], vd[ib]])
    return qp, qdp, qddp


def state_from_planar(model, q, qd) -> np.ndarray:
    """3-D state x = [q, v] of the docking chain for a planar state (q, q̇) of the planar model
    (:func:`planar_projection`'s inverse; the out-of-plane coordinates zero). Works for any
    hinge set whose first rotation per hinge is about z (``planar_state`` of
    :mod:`flexrobot.robot3d.presets` needs one rotation per hinge).

    Parameters
    ----------
    model : flexrobot.robot3d.model.ChainModel
        The flexible 3-D docking chain (two flexible arms, bodies 1 and 2).
    q, qd : array_like (6 + n_A + n_B,)
        The planar state: [x0, y0, θ0, θ1, θ2, θ3, ξ1, ξ2] and its rates.

    Returns
    -------
    numpy.ndarray (nq + nv,)
        The 3-D state.

    Raises
    ------
    ValueError
        A base with Euler angles whose first rotation is not about z.
    """
    from flexrobot.robot3d.rotations import matrix_to_quat, rot

    q = np.asarray(q, float)
    qd = np.asarray(qd, float)
    sA, sB, ia, ib, hz = _inplane_parts(model)
    nA, nB = len(ia), len(ib)
    etaA, etaB = q[6:6 + nA], q[6 + nA:6 + nA + nB]
    detaA, detaB = qd[6:6 + nA], qd[6 + nA:6 + nA + nB]
    X = model.default_q()
    V = np.zeros(model.nv)
    X[0:2] = q[0:2]
    th0 = q[2]
    if model.na == 4:
        X[3:7] = matrix_to_quat(rot(2, th0))
    else:
        if model.base_axes[0] != 2:
            raise ValueError("state_from_planar needs a z-first base Euler sequence")
        X[3] = th0
    hq = [model.hq[k].start for k in range(3)]
    X[hq[0]] = q[3] - th0
    X[hq[1]] = q[4] - q[3] - sA @ etaA
    X[hq[2]] = q[5] - q[4] - sB @ etaB
    X[ia - model.nv + model.nq] = etaA
    X[ib - model.nv + model.nq] = etaB
    c, s = math.cos(th0), math.sin(th0)
    V[0] = c * qd[0] + s * qd[1]
    V[1] = -s * qd[0] + c * qd[1]
    V[5] = qd[2]
    V[hz[0]] = qd[3] - qd[2]
    V[hz[1]] = qd[4] - qd[3] - sA @ detaA
    V[hz[2]] = qd[5] - qd[4] - sB @ detaB
    V[ia] = detaA
    V[ib] = detaB
    return np.concatenate([X, V])


def planar_command(model, q, v, ur):
    """The planar u_r (ẍ0, ÿ0 inertial, θ̈0..θ̈3 absolute) of the 3-D tracker's rigid command
    ``ur`` (v-space, elastic accelerations zero).

    Parameters
    ----------
    model : flexrobot.robot3d.model.ChainModel
        The flexible 3-D docking chain (two flexible arms, bodies 1 and 2).
    q, v : array_like
        The chain's coordinates and quasi-velocities.
    ur : array_like
        The rigid command in v-space (base V̇, ω̇, hinge accelerations).

    Returns
    -------
    numpy.ndarray (6,)
        (ẍ0, ÿ0 [m/s²], θ̈0, θ̈1, θ̈2, θ̈3 [rad/s²]).
    """
    q = np.asarray(q, float)
    v = np.asarray(v, float)
    ur = np.asarray(ur, float)
    _, _, _, _, hz = _inplane_parts(model)
    R = model.base_rotation(q)
    a = R @ (ur[0:3] + _c3(v[3:6], v[0:3]))
    t0 = ur[5]
    t1 = t0 + ur[hz[0]]
    t2 = t1 + ur[hz[1]]
    t3 = t2 + ur[hz[2]]
    return np.array([a[0], a[1], t0, t1, t2, t3])


class InPlaneVibration:
    """The planar vibration controller acting on the in-plane part of the 3-D state.

    ``step`` returns the 3-D plant's piezo inputs (order of ``model.input_names`` from the
    first piezo: ``piezo1_y, piezo1_z, ...``): the planar τ on the ``_z`` moments, zero on
    ``_y``, plus the planar controller's outputs.

    Parameters
    ----------
    model : flexrobot.robot3d.model.ChainModel
        The flexible 3-D docking chain (two flexible arms, bodies 1 and 2).
    planar_model : flexrobot.robot.model.RobotModel
        The planar model the controller is designed on (as many modes as the chain has piezo
        pairs).
    params : VibrationParams
        The planar controller's parameters.
    T : float
        Sample period, s.

    Raises
    ------
    ValueError
        The chain's piezo pairs and the planar model's elastic coordinates differ in number.
    """

    def __init__(self, model, planar_model, params, T: float):
        self.model = model
        self.planar = planar_model
        self.vc = VibrationController(planar_model, params, T)
        npz = len(model.chain.piezos)
        if npz != planar_model.nA + planar_model.nB:
            raise ValueError(f"3-D chain has {npz} piezo pairs, the planar model {planar_model.nA + planar_model.nB}")
        self.n_piezo = npz

    def step(self, t, q, v, vdot, ur3, M2, M3) -> dict:
        qp, qdp, qddp = planar_projection(self.model, q, v, vdot)
        urp = planar_command(self.model, q, v, ur3)
        out = self.vc.step(t, qp, qdp, qddp, urp, M2, M3)
        piezo = np.zeros(2 * self.n_piezo)
        piezo[1::2] = out["tau"]
        return {**out, "piezo": piezo, "qp": qp, "qdp": qdp}


class OutOfPlaneVibration:
    """Out-of-plane bending control through the piezo moments about y: the 3-D analogue of
    paper 2's modified scheme (Eqs. 64, 67-69) on the u_z coordinates, written in the 3-D
    chain's own (relative-hinge) coordinates, so no hinge-torque term appears.

    Per sample, at the rigidified configuration (:func:`.tracker3d.rigidify`, q_e = 0,
    v_e = 0), one evaluation of M and h of the 3-D chain gives

        Q_er,z = [M_er u_r + h_e]_z                               (Eq. 64: compensation)
        M_z* = M_zz − M_zr M_rr⁻¹ M_rz,  K_z = K_zz               (Eq. 69 design model, C = 0)

    (:func:`.vibration.lqr_model` with ``"eq69"``), the ZOH model (:func:`.vibration.discretize_zoh`),
    P of the DARE (:func:`.vibration.dare_newton` warm-started, exact solve at the first sample
    and on failure), Q_ee,z = −(R + B̂ᵀPB̂)⁻¹B̂ᵀPÂ x_z, and τ_y = G_z⁻¹ (Q_er,z + Q_ee,z) with G_z
    the piezo-y columns of the plant's input matrix. Weights: Eq. 76's (2e4 on arm 1, 1e4 on
    arm 2, the same on the rates, R = I) — our choice; the seed gives none out of the plane.
    The velocity-dependent C_e, K_e corrections of Appendix B are left out (no finite
    differences: one model evaluation per sample). In planar motion every term is exactly zero.

    Parameters
    ----------
    model : flexrobot.robot3d.model.ChainModel
        The flexible 3-D docking chain (two flexible arms, bodies 1 and 2).
    nqr, nvr : int
        Number of rigid coordinates and rigid velocities (they come first).
    T : float
        Sample period, s.
    weights : tuple of 4 float
        The Eq. 76 weights of the u_z amplitudes of arm 1, arm 2 and their rates.
    r : float
        R = r I.
    newton_tol : float
        Relative Newton step at which the warm-started Newton–Kleinman iteration stops
        (:func:`.vibration.dare_newton`'s ``tol``). The default 1e-10 takes 1.0 step per sample on
        docking-3d's states with P within 3.2e-9 of the exact DARE (issue 14 asks 1e-8); 1e-12,
        the earlier default, takes 3.3 (twice the law's cost) for P errors below round-off of
        the commands (measured; docs/kernel.md).

    Raises
    ------
    InvalidParameter
        ``newton_tol`` is not a finite number > 0.
    """

    def __init__(self, model, nqr: int, nvr: int, T: float, weights=(2.0e4, 1.0e4, 2.0e4, 1.0e4), r: float = 1.0,
                 newton_tol: float = 1e-10):
        if not (math.isfinite(newton_tol) and newton_tol > 0.0):
            raise InvalidParameter("oop_riccati_tol", newton_tol, "must be a finite number > 0", "vibration3d")
        self.newton_tol = float(newton_tol)
        self.model, self.nqr, self.nvr, self.T = model, nqr, nvr, float(T)
        fa, fb = model.flex[1], model.flex[2]
        ia = np.arange(model.ev[1].start + fa.sl["uz"].start, model.ev[1].start + fa.sl["uz"].stop)
        ib = np.arange(model.ev[2].start + fb.sl["uz"].start, model.ev[2].start + fb.sl["uz"].stop)
        self.iz = np.concatenate([ia, ib])
        self.iz_q = self.iz + (model.nq - model.nv)
        self.Q, self.R = q_r_eq76(len(ia), len(ib), weights, r)
        cols = [model.input_names.index(f"piezo{j + 1}_y") for j in range(len(model.chain.piezos))]
        self.cols = np.array(cols)
        E = model.input_matrix(model.q0)
        Gz = E[np.ix_(self.iz, self.cols)]
        self.Gz_inv = np.linalg.inv(Gz)
        self.Kz = model.K[np.ix_(self.iz, self.iz)]
        # per-sample constants: the index grids of the partition
        self._ix_zr = np.ix_(self.iz, np.arange(nvr))
        self._ix_zz = np.ix_(self.iz, self.iz)
        self.P = None
        self._law = _law_kernel_for(model)
        self.stats = {"exact": 0, "newton": 0, "newton_iterations": 0, "fallbacks": 0}

    def get_state(self):
        return {"P": None if self.P is None else self.P.tolist(), "stats": dict(self.stats)}

    def set_state(self, d):
        self.P = None if d["P"] is None else np.array(d["P"], float)
        self.stats = dict(d["stats"])

    def step(self, t, q, v, ur) -> dict:
        m = self.model
        q = np.asarray(q, float)
        v = np.asarray(v, float)
        qr, vr = rigidify(m, self.nqr, self.nvr, q, v)
        x = np.zeros(m.nq)
        x[:self.nqr] = qr
        w = np.zeros(m.nv)
        w[:self.nvr] = vr
        M, h = m.mass_and_h(x, w)
        nr, iz = self.nvr, self.iz
        Mzr = M[self._ix_zr]
        Qer = Mzr @ np.asarray(ur, float) + h[iz]
        nz = len(iz)
        part = {"Mr": M[:nr, :nr], "Mre": Mzr.T, "Me": M[self._ix_zz], "Ce": np.zeros((nz, nz)),
                "Ke": self.Kz, "Cre": np.zeros((nr, nz)), "Kre": np.zeros((nr, nz))}
        if self._law is None:
            Ad, Bd = discretize_zoh(*lqr_model(part, "eq69"), self.T)
        else:                       # Eq. 69's model and its scaled generator, compiled
            Z = self._law.zoh_generator_blocks(part, "eq69", self.T)
            Ad, Bd = self._law.zoh_from_generator(Z, overwrite=True)
        P = None
        if self.P is not None:
            try:
                P, it, _ = dare_newton(Ad, Bd, self.Q, self.R, self.P, self.newton_tol, law=self._law)
                self.stats["newton"] += 1
                self.stats["newton_iterations"] += it
            except np.linalg.LinAlgError:
                self.stats["fallbacks"] += 1
        if P is None:
            self.stats["exact"] += 1
            P = dare_exact(Ad, Bd, self.Q, self.R)
        self.P = P
        L = riccati_gain(Ad, Bd, P, self.R) if self._law is None else self._law.gain(Ad, Bd, P, self.R)
        xz = np.concatenate([q[self.iz_q], v[iz]])
        Qee = -L @ xz
        tau_er = self.Gz_inv @ Qer
        tau_ee = self.Gz_inv @ Qee
        return {"tau": tau_er + tau_ee, "tau_er": tau_er, "tau_ee": tau_ee, "Qer": Qer, "Qee": Qee}


class Vibration3D:
    """The scene's vibration control: :class:`InPlaneVibration` (the planar controller, exact in
    the plane) plus, with ``out_of_plane="lqr"`` (default), :class:`OutOfPlaneVibration` on the
    piezo moments about y; ``out_of_plane="none"`` leaves them zero.

    Parameters
    ----------
    model : flexrobot.robot3d.model.ChainModel
        The flexible 3-D docking chain (two flexible arms, bodies 1 and 2).
    planar_model : flexrobot.robot.model.RobotModel
        The planar model of the in-plane controller.
    params : VibrationParams
        The in-plane controller's parameters.
    T : float
        Sample period, s.
    nqr, nvr : int
        Number of rigid coordinates and rigid velocities of the chain.
    out_of_plane : {"lqr", "none"}
        The out-of-plane control.
    oop_newton_tol : float
        :class:`OutOfPlaneVibration`'s ``newton_tol`` (default 1e-10; P within 3.2e-9 of the exact DARE).

    Raises
    ------
    InvalidParameter
        ``out_of_plane`` is neither.
    """

    def __init__(self, model, planar_model, params, T: float, nqr: int, nvr: int, out_of_plane: str = "lqr",
                 oop_newton_tol: float = 1e-10):
        if out_of_plane not in ("lqr", "none"):
            raise InvalidParameter("out_of_plane", out_of_plane, "expected 'lqr' or 'none'", "vibration3d")
        self.model = model
        self.inplane = InPlaneVibration(model, planar_model, params, T)
        self.oop = (OutOfPlaneVibration(model, nqr, nvr, T, newton_tol=oop_newton_tol) if out_of_plane == "lqr"
                    else None)

    def get_state(self):
        return {"vc": self.inplane.vc.get_state(), "oop": None if self.oop is None else self.oop.get_state()}

    def set_state(self, d):
        self.inplane.vc.set_state(d["vc"])
        if self.oop is not None and d.get("oop") is not None:
            self.oop.set_state(d["oop"])

    def step(self, t, q, v, vdot, ur3, M2, M3) -> dict:
        out = self.inplane.step(t, q, v, vdot, ur3, M2, M3)
        if self.oop is not None:
            oo = self.oop.step(t, q, v, ur3)
            out["piezo"][0::2] = oo["tau"]
            out["tau_y"] = oo["tau"]
        else:
            out["tau_y"] = np.zeros(len(out["piezo"]) // 2)
        return out
