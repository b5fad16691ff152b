"""Liapunov tracker FMU (paper 2, Eqs. 29-33 original, Eqs. 39-53 decoupled).

Thin adapter over :class:`flexrobot.controllers.docking.tracker.LiapunovTracker`. Sampled with
period ``period_s`` (T; the old name ``T`` stays declared, deprecated): ``do_step(t_k, T)`` computes the control from its inputs at t_k (the plant
state published at t_k, the target sample at t_k) and holds it over [t_k, t_k + T).

Ports
-----
Inputs (held samples):
    ``qr[1..6]``, ``qdr[1..6]``   rigid coordinates [x0, y0, θ0, θ1, θ2, θ3] (m, rad) and rates
    ``qu[1..2]``, ``qdu[1..2]``, ``qddu[1..2]``   tip deflections u12, u23 (m), rates, accelerations
    ``yt[1..3]``, ``ydt[1..3]``, ``yddt[1..3]``   measured target pose, rate, acceleration
Outputs:
    ``Fx``, ``Fy`` (N), ``M0`` ... ``M3`` (N m)   actuators from Q_r (Eq. 39, A.7)
    ``ur[1..6]``   rigid acceleration command u_r (for the vibration controller, Eq. 64)
    ``e[1..3]``, ``ed[1..3]``, ``z[1..3]``, ``V[1..3]`` (½ z_i²), ``zJw`` (original law),
    ``t_sample`` (time of the sample, s)
Build-time constants: the plant's ``preset``, ``modes`` and ``family`` (default n5 interleaved); the
tracker's own model is the rigid preset, and ``model_signature`` is the plant's.
Parameters (derived from :class:`~flexrobot.controllers.docking.tracker.TrackerParams` and the
workspace fields of :class:`~flexrobot.blocks.target.TargetParams`; defaults Eq. 73, Case 1):
``period_s``, ``law`` (decoupled | original), ``case`` (1 | 2),
    ``beta``, ``eps``, ``ts``, ``delta[1..3]``, ``tf``, ``dtheta[1..3]``, ``alpha`` (sigma |
    per-component), ``phi`` (boundary layer; 0 = sgn), ``qdd_u`` (zero | previous | fd),
    ``fd_tau_s``, ``w`` (JTz | constant), ``w_const[1..6]``, ``singular_tol``, workspace box
    ``x_min``, ``x_max``, ``y_min``, ``y_max`` (m) checked on the received target, ``model_signature``.
Hidden state: σ, α_i, V0 (frozen at the first sample) and the q̈_u estimator.

Failures (error class, timed): a target outside the workspace
(:class:`~flexrobot.errors.TargetOutsideWorkspace`), zᵀJw -> 0 in the original law
(:class:`~flexrobot.errors.TrackerSingular`); the step is refused (fmi2Discard with an
fmi2Error log message naming the time, see :mod:`flexrobot.fmi`).
"""

from __future__ import annotations

import math

from flexrobot.fmi import (PERIOD_NAME, FlexrobotSlave, Port, params_from_slave, period_port, rate_units, energy_units, ports_from_params,
                           signature_port)
from flexrobot.blocks.target import WORKSPACE, TargetParams, check_workspace
from flexrobot.controllers.docking.tracker import LiapunovTracker, TrackerParams, rigid_dynamics_from

__all__ = ["TrackerFmu"]

_RIGID = ("x0 [m]", "y0 [m]", "theta0 [rad]", "theta1 [rad]", "theta2 [rad]", "theta3 [rad]")
_COMP = ("x", "y", "theta")
_POSE_UNITS = ("m", "m", "rad")
_RIGID_UNITS = ("m", "m", "rad", "rad", "rad", "rad")


class TrackerFmu(FlexrobotSlave):
    """Liapunov-like tracker of paper 2, original or decoupled law (flexrobot)."""

    PERIOD_PORT = PERIOD_NAME
    NEEDS_CONNECTED_INPUTS = True
    RENAMED = {"T": PERIOD_NAME}

    @classmethod
    def resolve_constants(cls, constants):
        from flexrobot.robot.factories import model_for

        c = {"preset": "chen1993", "modes": 5, "family": "interleaved", **dict(constants)}
        c["model"] = {"signature": str(model_for(c["preset"], c["modes"], c["family"]).signature)}
        return c

    def ports(self):
        return (
            Port("qr", "input", size=6, description=[f"rigid coordinate {c}" for c in _RIGID], unit=_RIGID_UNITS),
            Port("qdr", "input", size=6, description=[f"rate of {c} per s" for c in _RIGID], unit=rate_units(_RIGID_UNITS, 1)),
            Port("qu", "input", size=2, description=["tip deflection u12 of arm 1 [m]", "tip deflection u23 of arm 2 [m]"], unit="m"),
            Port("qdu", "input", size=2, description=["rate of u12 [m/s]", "rate of u23 [m/s]"], unit="m/s"),
            Port("qddu", "input", size=2, description=["acceleration of u12 [m/s2]", "acceleration of u23 [m/s2]"], unit="m/s2"),
            Port("yt", "input", size=3, description=[f"target {c} [m or rad]" for c in _COMP], unit=_POSE_UNITS),
            Port("ydt", "input", size=3, description=[f"target rate of {c}" for c in _COMP], unit=rate_units(_POSE_UNITS, 1)),
            Port("yddt", "input", size=3, description=[f"target acceleration of {c}" for c in _COMP], unit=rate_units(_POSE_UNITS, 2)),
            Port("Fx", "output", description="base thrust along inertial x [N] (paper 2, Eq. 18)", unit="N"),
            Port("Fy", "output", description="base thrust along inertial y [N]", unit="N"),
            Port("M0", "output", description="external torque on the base [N m]", unit="N.m"),
            Port("M1", "output", description="joint torque base-arm 1 [N m]", unit="N.m"),
            Port("M2", "output", description="joint torque arm 1-arm 2 [N m]", unit="N.m"),
            Port("M3", "output", description="joint torque arm 2-end-effector [N m]", unit="N.m"),
            Port("ur", "output", size=6, description=[f"u_r: commanded acceleration of {c} per s^2" for c in _RIGID], unit=rate_units(_RIGID_UNITS, 2)),
            Port("e", "output", size=3, description=[f"tracking error e = y_t - y_e, {c}" for c in _COMP], unit=rate_units(_POSE_UNITS, 0)),
            Port("ed", "output", size=3, description=[f"tracking error rate, {c}" for c in _COMP], unit=rate_units(_POSE_UNITS, 1)),
            Port("z", "output", size=3, description=[f"z = ed + beta e, {c}" for c in _COMP], unit=rate_units(_POSE_UNITS, 1)),
            Port("V", "output", size=3, description=[f"V_i = z_i^2/2, {c}" for c in _COMP],
                 unit=energy_units(rate_units(_POSE_UNITS, 1))),
            Port("zJw", "output", unit="1", description="denominator z^T J w of Eq. 32 (original law; NaN otherwise), "
                                                        "a number formed from components in mixed SI units"),
            Port("t_sample", "output", description="time of the sample the outputs were computed at, s", unit="s"),
            period_port(1e-3),
            *ports_from_params(TrackerParams),
            *ports_from_params(TargetParams, only=WORKSPACE),
            signature_port(self.constants.get("model", {}).get("signature", "")),
        )

    def _initialize(self):
        from flexrobot.robot.factories import model_for

        c = self.constants
        rigid = model_for(c["preset"], 0, None)   # the rigid model: the shape family plays no part
        L = rigid.params
        self._tp = params_from_slave(TrackerParams, self,
                                     lengths=(L.hinge_y, L.arm1_length, L.arm2_length, L.ee_length))
        self._ws = params_from_slave(TargetParams, self)
        self._trk = LiapunovTracker(self._tp, rigid_dynamics_from(rigid), self.period_s)
        self.zJw = float("nan")
        self.t_sample = float("nan")

    def _do_step(self, t, h):
        check_workspace(t, self.yt, self._ws, where=self.instance_name)
        out = self._trk.step(t, self.qr, self.qdr, self.qu, self.qdu, self.qddu, self.yt, self.ydt, self.yddt)
        self.Fx, self.Fy, self.M0, self.M1, self.M2, self.M3 = (float(v) for v in out["F"])
        self.ur[:] = out["ur"]
        self.e[:], self.ed[:], self.z[:], self.V[:] = out["e"], out["ed"], out["z"], out["V"]
        self.zJw = out["zJw"]
        self.t_sample = float(t)
        return True

    def _get_extra_state(self):
        return {"tracker": self._trk.get_state()}

    def _set_extra_state(self, state):
        self._trk.set_state(state["tracker"])
