"""Liapunov tracker FMU (paper 2, Eqs. 29-33 original, Eqs. 39-53 decoupled).

Thin adapter over :class:`flexrobot.controllers.docking.tracker.LiapunovTracker`. Sampled with
period ``T``: ``do_step(t_k, T)`` computes the control from its inputs at t_k (the plant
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
Parameters (defaults Eq. 73, Case 1): ``T``, ``law`` (decoupled | original), ``case`` (1 | 2),
    ``beta``, ``eps``, ``ts``, ``delta[1..3]``, ``tf``, ``dtheta[1..3]``, ``alpha`` (sigma |
    per-component), ``phi`` (boundary layer; 0 = sgn), ``qdd_u`` (zero | previous | fd),
    ``fd_tau_s``, ``w`` (JTz | constant), ``w_const[1..6]``, ``singular_tol``, workspace box
    ``x_min``, ``x_max``, ``y_min``, ``y_max`` (m) checked on the received target.
Hidden state: σ, α_i, V0 (frozen at the first sample) and the q̈_u estimator.

Failures (error class, timed): a target outside the workspace
(:class:`~flexrobot.errors.TargetOutsideWorkspace`), zᵀJw -> 0 in the original law
(:class:`~flexrobot.errors.TrackerSingular`); the step is refused (fmi2Discard with an
fmi2Error log message naming the time, see :mod:`flexrobot.fmi`).
"""

from __future__ import annotations

import math

from flexrobot.fmi import FlexrobotSlave, Port
from flexrobot.blocks.target import TargetParams, check_workspace
from flexrobot.controllers.docking.tracker import LiapunovTracker, TrackerParams, rigid_dynamics_from

__all__ = ["TrackerFmu"]

_RIGID = ("x0 [m]", "y0 [m]", "theta0 [rad]", "theta1 [rad]", "theta2 [rad]", "theta3 [rad]")
_COMP = ("x", "y", "theta")


class TrackerFmu(FlexrobotSlave):
    """Liapunov-like tracker of paper 2, original or decoupled law (flexrobot)."""

    PERIOD_PORT = "T"

    def ports(self):
        return (
            Port("qr", "input", size=6, description=[f"rigid coordinate {c}" for c in _RIGID]),
            Port("qdr", "input", size=6, description=[f"rate of {c} per s" for c in _RIGID]),
            Port("qu", "input", size=2, description=["tip deflection u12 of arm 1 [m]", "tip deflection u23 of arm 2 [m]"]),
            Port("qdu", "input", size=2, description=["rate of u12 [m/s]", "rate of u23 [m/s]"]),
            Port("qddu", "input", size=2, description=["acceleration of u12 [m/s2]", "acceleration of u23 [m/s2]"]),
            Port("yt", "input", size=3, description=[f"target {c} [m or rad]" for c in _COMP]),
            Port("ydt", "input", size=3, description=[f"target rate of {c}" for c in _COMP]),
            Port("yddt", "input", size=3, description=[f"target acceleration of {c}" for c in _COMP]),
            Port("Fx", "output", description="base thrust along inertial x [N] (paper 2, Eq. 18)"),
            Port("Fy", "output", description="base thrust along inertial y [N]"),
            Port("M0", "output", description="external torque on the base [N m]"),
            Port("M1", "output", description="joint torque base-arm 1 [N m]"),
            Port("M2", "output", description="joint torque arm 1-arm 2 [N m]"),
            Port("M3", "output", description="joint torque arm 2-end-effector [N m]"),
            Port("ur", "output", size=6, description=[f"u_r: commanded acceleration of {c} per s^2" for c in _RIGID]),
            Port("e", "output", size=3, description=[f"tracking error e = y_t - y_e, {c}" for c in _COMP]),
            Port("ed", "output", size=3, description=[f"tracking error rate, {c}" for c in _COMP]),
            Port("z", "output", size=3, description=[f"z = ed + beta e, {c}" for c in _COMP]),
            Port("V", "output", size=3, description=[f"V_i = z_i^2/2, {c}" for c in _COMP]),
            Port("zJw", "output", description="denominator z^T J w of Eq. 32 (original law; NaN otherwise)"),
            Port("t_sample", "output", description="time of the sample the outputs were computed at, s"),
            Port("T", "parameter", start=1e-3, description="sampling period, s"),
            Port("law", "parameter", type="String", start="decoupled", description="decoupled (Eqs. 39-53) | original (Eqs. 29-33)"),
            Port("case", "parameter", type="Integer", start=1, description="redundancy: 1 = Eq. 74, 2 = Eq. 75"),
            Port("beta", "parameter", start=20.0, description="beta of Eq. 29b, 1/s"),
            Port("eps", "parameter", start=1e-3, description="epsilon of Eq. 30b"),
            Port("ts", "parameter", start=2.5, description="t_s of Eq. 30b, s"),
            Port("delta", "parameter", size=3, start=20.0, description="delta_i of Eq. 44-50"),
            Port("tf", "parameter", start=4.0, description="t_f of Eq. 75, s"),
            Port("dtheta", "parameter", size=3, start=[math.pi / 6, math.pi / 4, -math.pi / 6],
                 description=["Delta theta0 of Eq. 75 [rad]", "Delta theta1 [rad]", "Delta theta2 [rad]"]),
            Port("alpha", "parameter", type="String", start="sigma", description="alpha_i of Eq. 46: sigma | per-component"),
            Port("phi", "parameter", start=0.0, description="boundary layer sat(z/phi); 0 = sgn (the paper)"),
            Port("qdd_u", "parameter", type="String", start="zero", description="q_u'' in Eq. 43: zero | previous | fd"),
            Port("fd_tau_s", "parameter", start=0.005, description="time constant of the fd filter, s"),
            Port("w", "parameter", type="String", start="JTz", description="w of Eq. 32: JTz | constant"),
            Port("w_const", "parameter", size=6, start=[1.0, 0, 0, 0, 0, 0], description="constant w of Eq. 32"),
            Port("singular_tol", "parameter", start=1e-9, description="zJw singularity tolerance (cosine)"),
            Port("x_min", "parameter", start=-50.0, description="workspace box, m"),
            Port("x_max", "parameter", start=50.0, description="workspace box, m"),
            Port("y_min", "parameter", start=-50.0, description="workspace box, m"),
            Port("y_max", "parameter", start=50.0, description="workspace box, m"),
        )

    def _initialize(self):
        from flexrobot.robot.model import RobotModel
        from flexrobot.robot.presets import preset

        model = RobotModel(preset("chen1993", modes=0))
        L = model.params
        self._tp = TrackerParams(
            law=self.law, beta=self.beta, eps=self.eps, ts=self.ts, delta=tuple(self.delta), case=int(self.case),
            tf=self.tf, dtheta=tuple(self.dtheta), alpha=self.alpha, phi=self.phi, qdd_u=self.qdd_u,
            fd_tau_s=self.fd_tau_s, w=self.w, w_const=tuple(self.w_const), singular_tol=self.singular_tol,
            lengths=(L.hinge_y, L.arm1_length, L.arm2_length, L.ee_length))
        self._ws = TargetParams(x_min=self.x_min, x_max=self.x_max, y_min=self.y_min, y_max=self.y_max)
        self._trk = LiapunovTracker(self._tp, rigid_dynamics_from(model), self.T)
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
