"""3-D target FMU: paper 2's docking target (Eq. 71) extended to a 6-D pose (z_t and the
pitch and roll of the target, :mod:`flexrobot.blocks.target3d`), measured online.

Thin adapter over :func:`flexrobot.blocks.target3d.measure3d`, sampled like the planar
:mod:`.target_fmu` (publishes the measurement at t_k and holds it over the step).

Ports
-----
Outputs: ``yt[1..6]`` (x_t, y_t, z_t [m], yaw ψ_t, pitch θ_t, roll φ_t [rad], Z-Y-X angles),
``ydt[1..6]`` (rates), ``yddt[1..6]`` (accelerations), ``t_sample`` (s).
Parameters: ``T`` (s), ``delay_s``, ``noise_std``, ``noise_std_rate``, ``noise_std_acc``,
``seed`` (Integer), ``offset_x``, ``offset_y``, ``offset_z`` (m), ``z_amp`` (m), ``z_omega``
(rad/s), ``pitch_amp`` (rad), ``pitch_omega`` (rad/s), ``roll_amp`` (rad), ``roll_omega``
(rad/s). Defaults: the planar target (z_t = 0, no pitch or roll), ω = π/10 rad/s.
Hidden state: the two PCG64 noise generators (part of get/set FMU state).

Failures: ``|pitch_amp| >= π/2`` (the Z-Y-X singularity) is refused at initialization with a
timed, logged message (fmi2Discard at every step).
"""

from __future__ import annotations

import math

from flexrobot.fmi import FlexrobotSlave, Port
from flexrobot.blocks.target import TargetParams, rng_state, set_rng_state
from flexrobot.blocks.target3d import POSE_NAMES, Target3DParams, make_rngs, measure3d

__all__ = ["Target3dFmu"]

_UNITS = ("m", "m", "m", "rad", "rad", "rad")


class Target3dFmu(FlexrobotSlave):
    """Docking target in 3-D: Eq. 71 plus z_t, pitch and roll, measured online (flexrobot)."""

    PERIOD_PORT = "T"

    def ports(self):
        comp = [f"{n} [{u}] (inertial; angles Z-Y-X)" for n, u in zip(POSE_NAMES, _UNITS)]
        w = math.pi / 10
        return (
            Port("yt", "output", size=6, description=[f"measured target pose: {c}" for c in comp]),
            Port("ydt", "output", size=6, description=[f"measured target rate of {c} per s" for c in comp]),
            Port("yddt", "output", size=6, description=[f"measured target acceleration of {c} per s^2" for c in comp]),
            Port("t_sample", "output", description="time of the published sample, s"),
            Port("T", "parameter", start=1e-3, description="sampling period, s"),
            Port("delay_s", "parameter", start=0.0, description="measurement transport delay, s"),
            Port("noise_std", "parameter", start=0.0, description="std of the pose noise, m and rad"),
            Port("noise_std_rate", "parameter", start=0.0, description="std of the rate noise, m/s and rad/s"),
            Port("noise_std_acc", "parameter", start=0.0, description="std of the acceleration noise"),
            Port("seed", "parameter", type="Integer", start=0, description="seed of the PCG64 noise generators"),
            Port("offset_x", "parameter", start=0.0, description="offset added to x_t, m"),
            Port("offset_y", "parameter", start=0.0, description="offset added to y_t, m"),
            Port("offset_z", "parameter", start=0.0, description="offset added to z_t, m"),
            Port("z_amp", "parameter", start=0.0, description="z_t = z_amp sin(z_omega t): amplitude, m"),
            Port("z_omega", "parameter", start=w, description="z_t angular frequency, rad/s"),
            Port("pitch_amp", "parameter", start=0.0, description="pitch_t = pitch_amp sin(pitch_omega t), rad (< pi/2)"),
            Port("pitch_omega", "parameter", start=w, description="pitch_t angular frequency, rad/s"),
            Port("roll_amp", "parameter", start=0.0, description="roll_t = roll_amp sin(roll_omega t), rad"),
            Port("roll_omega", "parameter", start=w, description="roll_t angular frequency, rad/s"),
        )

    def _params(self) -> Target3DParams:
        planar = TargetParams(delay_s=self.delay_s, noise_std=self.noise_std, noise_std_rate=self.noise_std_rate,
                              noise_std_acc=self.noise_std_acc, seed=int(self.seed),
                              offset_x=self.offset_x, offset_y=self.offset_y)
        return Target3DParams(planar=planar, z_amp=self.z_amp, z_omega=self.z_omega, pitch_amp=self.pitch_amp,
                              pitch_omega=self.pitch_omega, roll_amp=self.roll_amp, roll_omega=self.roll_omega,
                              offset_z=self.offset_z)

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
