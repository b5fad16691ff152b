"""3-D target FMU: paper 2's docking target (Eq. 71) extended to a 6-D pose (z_t and the
pitch and roll of the target, :mod:`flexrobot.blocks.target3d`), measured online.

Thin adapter over :func:`flexrobot.blocks.target3d.measure3d`, sampled like the planar
:mod:`.target_fmu` (publishes the measurement at t_k and holds it over the step).

Ports
-----
Outputs: ``yt[1..6]`` (x_t, y_t, z_t [m], yaw ψ_t, pitch θ_t, roll φ_t [rad], Z-Y-X angles),
``ydt[1..6]`` (rates), ``yddt[1..6]`` (accelerations), ``t_sample`` (s).
Parameters (derived from the law's parameter dataclass): ``period_s`` (s), ``delay_s``, ``noise_std``, ``noise_std_rate``, ``noise_std_acc``,
``seed`` (Integer), ``offset_x``, ``offset_y``, ``offset_z`` (m), ``z_amp`` (m), ``z_omega``
(rad/s), ``pitch_amp`` (rad), ``pitch_omega`` (rad/s), ``roll_amp`` (rad), ``roll_omega``
(rad/s). Defaults: the planar target (z_t = 0, no pitch or roll), ω = π/10 rad/s.
Hidden state: the two PCG64 noise generators (part of get/set FMU state).

Failures: ``|pitch_amp| >= π/2`` (the Z-Y-X singularity) is refused at initialization with a
timed, logged message (fmi2Discard at every step).
"""

from __future__ import annotations

import math

from flexrobot.fmi import PERIOD_NAME, FlexrobotSlave, Port, params_from_slave, period_port, ports_from_params, rate_units
from flexrobot.blocks.target import TargetParams, rng_state, set_rng_state
from flexrobot.blocks.target3d import POSE_NAMES, WORKSPACE3D, Target3DParams, make_rngs, measure3d

__all__ = ["Target3dFmu"]

_UNITS = ("m", "m", "m", "rad", "rad", "rad")


class Target3dFmu(FlexrobotSlave):
    """Docking target in 3-D: Eq. 71 plus z_t, pitch and roll, measured online (flexrobot)."""

    PERIOD_PORT = PERIOD_NAME
    RENAMED = {"T": PERIOD_NAME}

    def ports(self):
        comp = [f"{n} [{u}] (inertial; angles Z-Y-X)" for n, u in zip(POSE_NAMES, _UNITS)]
        w = math.pi / 10
        return (
            Port("yt", "output", size=6, description=[f"measured target pose: {c}" for c in comp], unit=rate_units(_UNITS, 0)),
            Port("ydt", "output", size=6, description=[f"measured target rate of {c} per s" for c in comp], unit=rate_units(_UNITS, 1)),
            Port("yddt", "output", size=6, description=[f"measured target acceleration of {c} per s^2" for c in comp], unit=rate_units(_UNITS, 2)),
            Port("t_sample", "output", description="time of the published sample, s", unit="s"),
            period_port(1e-3),
            *ports_from_params(Target3DParams, exclude=WORKSPACE3D),
        )

    def _params(self) -> Target3DParams:
        return params_from_slave(Target3DParams, self)

    def _initialize(self):
        self._p = self._params()
        self._rngs = make_rngs(self._p.planar.seed)
        self._publish(self.start_time)

    def _publish(self, t):
        y, yd, ydd = measure3d(t, self._p, self._rngs)
        self.yt[:], self.ydt[:], self.yddt[:] = y, yd, ydd
        self.t_sample = float(t)

    def _do_step(self, t, h):
        if t != self.start_time:
            self._publish(t)
        return True

    def _get_extra_state(self):
        return {"rng": [rng_state(r) for r in self._rngs]}

    def _set_extra_state(self, state):
        for r, s in zip(self._rngs, state["rng"]):
            set_rng_state(r, s)
