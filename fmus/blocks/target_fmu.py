"""Target FMU: the docking target of paper 2 (Eq. 71) as measured online.

Thin adapter over :mod:`flexrobot.blocks.target`. Sampled with period ``T``, a pure time
source: it publishes the measurement *at t_0* after initialization and *at t_k + T* after
``do_step(t_k, T)`` (the FMI output semantics of a value that depends on time only), so that in
every master the tracker reads y_t(t_k) together with the plant state at t_k (in a zero-delay
Gauss-Seidel order the target steps after the tracker: tracker -> vibration -> plant -> target).

Ports
-----
Outputs: ``yt[1..3]`` (x_t [m], y_t [m], θ_t [rad]), ``ydt[1..3]`` (rates), ``yddt[1..3]``
(accelerations), ``t_sample`` (time of the sample, s).
Parameters: ``T`` (s), ``delay_s``, ``noise_std`` (m, rad), ``noise_std_rate``,
``noise_std_acc``, ``seed`` (Integer), ``offset_x``, ``offset_y`` (m, added to the trajectory).
Hidden state: the PCG64 noise generator's state (part of get/set FMU state).
"""

from __future__ import annotations

from flexrobot.fmi import FlexrobotSlave, Port
from flexrobot.blocks.target import TargetParams, make_rng, measure, rng_state, set_rng_state

__all__ = ["TargetFmu"]


class TargetFmu(FlexrobotSlave):
    """Docking target, paper 2 Eq. 71, with seeded measurement noise and delay (flexrobot)."""

    PERIOD_PORT = "T"

    def ports(self):
        comp = ("x (inertial) [m]", "y (inertial) [m]", "theta (absolute) [rad]")
        return (
            Port("yt", "output", size=3, description=[f"measured target pose: {c}" for c in comp]),
            Port("ydt", "output", size=3, description=[f"measured target rate of {c} per s" for c in comp]),
            Port("yddt", "output", size=3, description=[f"measured target acceleration of {c} per s^2" for c in comp]),
            Port("t_sample", "output", description="time of the published sample, s"),
            Port("T", "parameter", start=1e-3, description="sampling period, s"),
            Port("delay_s", "parameter", start=0.0, description="measurement transport delay, s"),
            Port("noise_std", "parameter", start=0.0, description="std of the pose noise, m and rad"),
            Port("noise_std_rate", "parameter", start=0.0, description="std of the rate noise, m/s and rad/s"),
            Port("noise_std_acc", "parameter", start=0.0, description="std of the acceleration noise, m/s^2, rad/s^2"),
            Port("seed", "parameter", type="Integer", start=0, description="seed of the PCG64 noise generator"),
            Port("offset_x", "parameter", start=0.0, description="offset added to x_t, m"),
            Port("offset_y", "parameter", start=0.0, description="offset added to y_t, m"),
        )

    def _params(self) -> TargetParams:
        return TargetParams(delay_s=self.delay_s, noise_std=self.noise_std, noise_std_rate=self.noise_std_rate,
                            noise_std_acc=self.noise_std_acc, seed=int(self.seed),
                            offset_x=self.offset_x, offset_y=self.offset_y)

    def _initialize(self):
        self._p = self._params()
        self._rng = make_rng(self._p.seed)
        self._publish(self.start_time)

    def _publish(self, t):
        y, yd, ydd = measure(t, self._p, self._rng)
        self.yt[:], self.ydt[:], self.yddt[:] = y, yd, ydd
        self.t_sample = float(t)

    def _do_step(self, t, h):
        self._publish((self.tick + self.step_ticks) * float(self.T))
        return True

    def _get_extra_state(self):
        return {"rng": rng_state(self._rng)}

    def _set_extra_state(self, state):
        set_rng_state(self._rng, state["rng"])
