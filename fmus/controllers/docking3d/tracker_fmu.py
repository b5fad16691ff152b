"""3-D Liapunov tracker FMU: paper 2's decoupled law (Eqs. 39-53) for a 6-D end-effector pose
(paper 2 §8), on the 3-D chain of :mod:`flexrobot.plant.plant3d_fmu`.

Thin adapter over :class:`flexrobot.controllers.docking3d.tracker.LiapunovTracker3D`. Build-time
constants: the plant's (``preset``, ``modes``, ``family``, ``theory``, ``torsion``,
``hinges``, ``attitude``); ``model_signature`` must equal the plant's. Sampled with period
``period_s`` (T; the old name ``T`` stays declared, deprecated): computes at t_k from the plant state published at t_k and the target sample at t_k, and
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
Parameters (derived from :class:`~flexrobot.controllers.docking3d.tracker.Tracker3DParams`, the
planar law's fields but ``law``, ``w``, ``w_const``, ``singular_tol``, and the workspace fields of
:class:`~flexrobot.blocks.target3d.Target3DParams`): ``period_s``, ``case`` (1 | 2), ``beta``, ``eps``, ``ts``, ``delta[1..6]``, ``tf``,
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

from flexrobot.fmi import (PERIOD_NAME, FlexrobotSlave, Port, params_from_slave, period_port, rate_units, energy_units, ports_from_names,
                           ports_from_params, signature_port)
from flexrobot.blocks.target3d import POSE_NAMES, WORKSPACE3D, Target3DParams
from flexrobot.controllers.docking3d.tracker import LiapunovTracker3D, Tracker3DParams
from flexrobot.robot3d.factories import docking3d_models_for

__all__ = ["Tracker3dFmu"]

_POSE_UNITS = ("m", "m", "m", "rad", "rad", "rad")


#: fields of the planar tracker's parameters that the 3-D law does not have (decoupled law only)
PLANAR_ONLY = ("law", "w", "w_const", "singular_tol")


class Tracker3dFmu(FlexrobotSlave):
    """Decoupled Liapunov tracker of paper 2 for a 6-D pose on the 3-D chain (flexrobot)."""

    PERIOD_PORT = PERIOD_NAME
    NEEDS_CONNECTED_INPUTS = True
    RENAMED = {"T": PERIOD_NAME}

    @classmethod
    def resolve_constants(cls, constants):
        c = dict(constants)
        m, _, r = docking3d_models_for(c)
        c["model"] = {"nq": int(m.nq), "nv": int(m.nv), "nr": int(r.nv), "signature": str(m.signature),
                      "coord_names": list(m.coord_names), "velocity_names": list(m.velocity_names),
                      "rigid_inputs": list(m.input_names[:r.nv]),
                      "rigid_input_descriptions": list(m.input_descriptions[:r.nv]),
                      "coord_units": list(m.coord_units), "velocity_units": list(m.velocity_units),
                      "rigid_input_units": list(m.input_units[:r.nv])}
        return c

    def ports(self):
        md = self.constants.get("model")
        if md is None:
            md = {"nq": 0, "nv": 0, "nr": 0, "signature": "", "coord_names": [], "velocity_names": [],
                  "rigid_inputs": [], "rigid_input_descriptions": [], "coord_units": [], "velocity_units": [],
                  "rigid_input_units": []}
        nq, nv, nr = md["nq"], md["nv"], md["nr"]
        pose = [f"{n}" for n in POSE_NAMES]
        outs = ports_from_names(md["rigid_inputs"], "output", md["rigid_input_descriptions"],
                                units=md["rigid_input_units"])
        qu, vu = md["coord_units"], md["velocity_units"]
        self._out_ports = [p.name for p in outs]
        return (
            Port("q", "input", size=nq, description=[f"plant coordinate {n}" for n in md["coord_names"]], unit=qu),
            Port("v", "input", size=nv, description=[f"plant quasi-velocity {n}" for n in md["velocity_names"]],
                 unit=vu),
            Port("vdot", "input", size=nv, description=[f"plant rate of {n}" for n in md["velocity_names"]],
                 unit=rate_units(vu, 1)),
            Port("yt", "input", size=6, description=[f"target {c} [m or rad]" for c in pose], unit=_POSE_UNITS),
            Port("ydt", "input", size=6, description=[f"target rate of {c}" for c in pose], unit=rate_units(_POSE_UNITS, 1)),
            Port("yddt", "input", size=6, description=[f"target acceleration of {c}" for c in pose], unit=rate_units(_POSE_UNITS, 2)),
            *outs,
            Port("ur", "output", size=nr, description=[f"u_r: commanded rate of {n} per s" for n in
                                                        md["velocity_names"][:nr]], unit=rate_units(vu[:nr], 1)),
            Port("e", "output", size=6, description=[f"tracking error e = y_t - y_e, {c}" for c in pose], unit=rate_units(_POSE_UNITS, 0)),
            Port("ed", "output", size=6, description=[f"tracking error rate, {c}" for c in pose], unit=rate_units(_POSE_UNITS, 1)),
            Port("z", "output", size=6, description=[f"z = ed + beta e, {c}" for c in pose], unit=rate_units(_POSE_UNITS, 1)),
            Port("V", "output", size=6, description=[f"V_i = z_i^2/2, {c}" for c in pose],
                 unit=energy_units(rate_units(_POSE_UNITS, 1))),
            Port("t_sample", "output", description="time of the sample the outputs were computed at, s", unit="s"),
            period_port(1e-3),
            *ports_from_params(Tracker3DParams, exclude=PLANAR_ONLY),
            *ports_from_params(Target3DParams, only=WORKSPACE3D),
            signature_port(md["signature"]),
        )

    def _initialize(self):
        m, _, r = docking3d_models_for(self.constants)
        tp = params_from_slave(Tracker3DParams, self)
        self._ws = params_from_slave(Target3DParams, self)
        self._trk = LiapunovTracker3D(tp, m, r, self.period_s)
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
