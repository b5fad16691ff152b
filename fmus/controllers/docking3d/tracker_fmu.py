"""3-D Liapunov tracker FMU: paper 2's decoupled law (Eqs. 39-53) for a 6-D end-effector pose
(paper 2 §8), on the 3-D chain of :mod:`flexrobot.plant.plant3d_fmu`.

Thin adapter over :class:`flexrobot.controllers.docking3d.tracker.LiapunovTracker3D`. Build-time
constants: the plant's (``preset``, ``modes``, ``family``, ``theory``, ``torsion``,
``hinges``, ``attitude``); ``model_signature`` must equal the plant's. Sampled with period
``T``: computes at t_k from the plant state published at t_k and the target sample at t_k, and
holds the result over [t_k, t_k + T).

Ports
-----
Inputs: ``q[1..nq]``, ``v[1..nv]``, ``vdot[1..nv]`` (the plant's coordinates, quasi-velocities
and their published rates; ``vdot`` is used by ``qdd_u = previous`` only), ``yt[1..6]``,
``ydt[1..6]``, ``yddt[1..6]`` (measured target pose x, y, z [m], yaw, pitch, roll [rad]
Z-Y-X, rates, accelerations).
Outputs: the plant's rigid inputs (``Fx Fy Fz`` inertial N, ``Mx My Mz`` base axes N m,
hinge torques ``T<i>_<axis>`` N m), ``ur[1..nr]`` (rigid acceleration command, v-space),
``e``, ``ed``, ``z``, ``V`` ``[1..6]`` (V_i = z_i²/2), ``t_sample`` (s).
Parameters: ``T``, ``case`` (1 | 2), ``beta``, ``eps``, ``ts``, ``delta[1..6]``, ``tf``,
``dtheta[1..3]``, ``alpha`` (sigma | per-component), ``phi`` (0: sgn), ``qdd_u`` (zero |
previous | fd), ``fd_tau_s``, ``extra`` (hold | zero), ``hold_omega`` (rad/s), ``hold_zeta``,
``pitch_tol``, workspace box ``x_min`` … ``z_max`` (m), ``model_signature``.
Hidden state: σ, α_i, V0, the hold reference (first sample) and the q̈_u estimator.

Failures (timed, logged; the step is refused): target outside the workspace, end-effector
pitch at ±π/2 or a singular solved block of J_r (:class:`~flexrobot.errors.TrackerSingular`),
a signature mismatch with the plant (at initialization).
"""

from __future__ import annotations

import math

import numpy as np

from flexrobot.errors import SignatureMismatch
from flexrobot.fmi import FlexrobotSlave, Port, ports_from_names
from flexrobot.blocks.target3d import POSE_NAMES

__all__ = ["Tracker3dFmu"]


def _models(c):
    from flexrobot.robot3d.factories import docking3d_models

    keys = ("preset", "modes", "family", "theory", "torsion", "hinges", "attitude")
    return docking3d_models({k: c[k] for k in keys if k in c})


class Tracker3dFmu(FlexrobotSlave):
    """Decoupled Liapunov tracker of paper 2 for a 6-D pose on the 3-D chain (flexrobot)."""

    PERIOD_PORT = "T"

    @classmethod
    def resolve_constants(cls, constants):
        c = dict(constants)
        m, _, r = _models(c)
        c["model"] = {"nq": int(m.nq), "nv": int(m.nv), "nr": int(r.nv), "signature": str(m.signature),
                      "coord_names": list(m.coord_names), "velocity_names": list(m.velocity_names),
                      "rigid_inputs": list(m.input_names[:r.nv]),
                      "rigid_input_descriptions": list(m.input_descriptions[:r.nv])}
        return c

    def ports(self):
        md = self.constants.get("model")
        if md is None:
            md = {"nq": 0, "nv": 0, "nr": 0, "signature": "", "coord_names": [], "velocity_names": [],
                  "rigid_inputs": [], "rigid_input_descriptions": []}
        nq, nv, nr = md["nq"], md["nv"], md["nr"]
        pose = [f"{n}" for n in POSE_NAMES]
        outs = ports_from_names(md["rigid_inputs"], "output", md["rigid_input_descriptions"])
        self._out_ports = [p.name for p in outs]
        return (
            Port("q", "input", size=nq, description=[f"plant coordinate {n}" for n in md["coord_names"]]),
            Port("v", "input", size=nv, description=[f"plant quasi-velocity {n}" for n in md["velocity_names"]]),
            Port("vdot", "input", size=nv, description=[f"plant rate of {n}" for n in md["velocity_names"]]),
            Port("yt", "input", size=6, description=[f"target {c} [m or rad]" for c in pose]),
            Port("ydt", "input", size=6, description=[f"target rate of {c}" for c in pose]),
            Port("yddt", "input", size=6, description=[f"target acceleration of {c}" for c in pose]),
            *outs,
            Port("ur", "output", size=nr, description=[f"u_r: commanded rate of {n} per s" for n in
                                                        md["velocity_names"][:nr]]),
            Port("e", "output", size=6, description=[f"tracking error e = y_t - y_e, {c}" for c in pose]),
            Port("ed", "output", size=6, description=[f"tracking error rate, {c}" for c in pose]),
            Port("z", "output", size=6, description=[f"z = ed + beta e, {c}" for c in pose]),
            Port("V", "output", size=6, description=[f"V_i = z_i^2/2, {c}" for c in pose]),
            Port("t_sample", "output", description="time of the sample the outputs were computed at, s"),
            Port("T", "parameter", start=1e-3, description="sampling period, s"),
            Port("case", "parameter", type="Integer", start=1, description="redundancy: 1 = Eq. 74, 2 = Eq. 75"),
            Port("beta", "parameter", start=20.0, description="beta of Eq. 29b, 1/s"),
            Port("eps", "parameter", start=1e-3, description="epsilon of Eq. 30b"),
            Port("ts", "parameter", start=2.5, description="t_s of Eq. 30b, s"),
            Port("delta", "parameter", size=6, start=20.0, description="delta_i of Eqs. 44-50 (x, y, z, yaw, pitch, roll)"),
            Port("tf", "parameter", start=4.0, description="t_f of Eq. 75, s"),
            Port("dtheta", "parameter", size=3, start=[math.pi / 6, math.pi / 4, -math.pi / 6],
                 description=["Delta theta0 of Eq. 75 [rad]", "Delta theta1 [rad]", "Delta theta2 [rad]"]),
            Port("alpha", "parameter", type="String", start="sigma", description="alpha_i of Eq. 46: sigma | per-component"),
            Port("phi", "parameter", start=0.0, description="boundary layer sat(z/phi); 0 = sgn (the paper)"),
            Port("qdd_u", "parameter", type="String", start="zero", description="elastic accelerations in Eq. 43: zero | previous | fd"),
            Port("fd_tau_s", "parameter", start=0.005, description="time constant of the fd filter, s"),
            Port("extra", "parameter", type="String", start="hold",
                 description="out-of-plane rigid coordinates: hold (PD to the first sample) | zero (Case 1)"),
            Port("hold_omega", "parameter", start=2.0, description="hold PD natural frequency, rad/s"),
            Port("hold_zeta", "parameter", start=1.0, description="hold PD damping ratio"),
            Port("pitch_tol", "parameter", start=1e-6, description="|cos(pitch)| at which the Z-Y-X pose is singular"),
            Port("x_min", "parameter", start=-50.0, description="workspace box, m"),
            Port("x_max", "parameter", start=50.0, description="workspace box, m"),
            Port("y_min", "parameter", start=-50.0, description="workspace box, m"),
            Port("y_max", "parameter", start=50.0, description="workspace box, m"),
            Port("z_min", "parameter", start=-50.0, description="workspace box, m"),
            Port("z_max", "parameter", start=50.0, description="workspace box, m"),
            Port("model_signature", "parameter", type="String", start=md["signature"],
                 description="must match the plant's"),
        )

    def _initialize(self):
        from flexrobot.blocks.target import TargetParams
        from flexrobot.blocks.target3d import Target3DParams
        from flexrobot.controllers.docking.tracker import TrackerParams
        from flexrobot.controllers.docking3d.tracker import LiapunovTracker3D, Tracker3DParams

        c = self.constants
        if self.model_signature != c["model"]["signature"]:
            raise SignatureMismatch(f"model_signature {self.model_signature!r} != {c['model']['signature']!r}")
        m, _, r = _models(c)
        base = TrackerParams(law="decoupled", beta=self.beta, eps=self.eps, ts=self.ts, delta=tuple(self.delta[:3]),
                             case=int(self.case), tf=self.tf, dtheta=tuple(self.dtheta), alpha=self.alpha,
                             phi=self.phi, qdd_u=self.qdd_u, fd_tau_s=self.fd_tau_s)
        tp = Tracker3DParams(base=base, delta=tuple(float(d) for d in self.delta), extra=self.extra,
                             hold_omega=self.hold_omega, hold_zeta=self.hold_zeta, pitch_tol=self.pitch_tol)
        self._ws = Target3DParams(planar=TargetParams(x_min=self.x_min, x_max=self.x_max, y_min=self.y_min,
                                                      y_max=self.y_max), z_min=self.z_min, z_max=self.z_max)
        self._trk = LiapunovTracker3D(tp, m, r, self.T)
        self.t_sample = float("nan")

    def _do_step(self, t, h):
        from flexrobot.blocks.target3d import check_workspace3d

        check_workspace3d(t, self.yt, self._ws, where=self.instance_name)
        out = self._trk.step(t, self.q, self.v, self.vdot, self.yt, self.ydt, self.yddt)
        for name, val in zip(self._out_ports, out["u_in"]):
            setattr(self, name, float(val))
        self.ur[:] = out["ur"]
        self.e[:], self.ed[:], self.z[:], self.V[:] = out["e"], out["ed"], out["z"], out["V"]
        self.t_sample = float(t)
        return True

    def _get_extra_state(self):
        return {"tracker": self._trk.get_state()}

    def _set_extra_state(self, state):
        self._trk.set_state(state["tracker"])
