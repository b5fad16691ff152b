"""Target FMU: the docking target of paper 2 (Eq. 71) as measured online.

Thin adapter over :mod:`flexrobot.blocks.target`. Sampled with period ``period_s`` (T; the old
name ``T`` stays declared, deprecated), a pure time source: it publishes the measurement *at
t_0* after initialization and *at t_k + T* after ``do_step(t_k, T)`` (the FMI output semantics
of a value that depends on time only), so that in every master the tracker reads y_t(t_k)
together with the plant state at t_k (in a zero-delay Gauss-Seidel order the target steps after
the tracker: tracker -> vibration -> plant -> target).

Ports
-----
Outputs: ``yt[1..3]`` (x_t [m], y_t [m], θ_t [rad]), ``ydt[1..3]`` (rates), ``yddt[1..3]``
(accelerations), ``t_sample`` (time of the sample, s).
Parameters (derived from the law's parameter dataclass): ``period_s`` (s), ``delay_s``, ``noise_std`` (m, rad), ``noise_std_rate``,
``noise_std_acc``, ``seed`` (Integer), ``offset_x``, ``offset_y`` (m, added to the trajectory).
Hidden state: the PCG64 noise generator's state (part of get/set FMU state).
"""

from __future__ import annotations

from flexrobot.fmi import PERIOD_NAME, FlexrobotSlave, Port, params_from_slave, period_port, ports_from_params, rate_units
from flexrobot.blocks.target import WORKSPACE, TargetParams, make_rng, measure, rng_state, set_rng_state

__all__ = ["TargetFmu"]

_POSE_UNITS = ("m", "m", "rad")


class TargetFmu(FlexrobotSlave):
    """Docking target, paper 2 Eq. 71, with seeded measurement noise and delay (flexrobot)."""

    PERIOD_PORT = PERIOD_NAME
    RENAMED = {"T": PERIOD_NAME}

    def ports(self):
        comp = ("x (inertial) [m]", "y (inertial) [m]", "theta (absolute) [rad]")
        return (
            Port("yt", "output", size=3, description=[f"measured target pose: {c}" for c in comp], unit=rate_units(_POSE_UNITS, 0)),
            Port("ydt", "output", size=3, description=[f"measured target rate of {c} per s" for c in comp], unit=rate_units(_POSE_UNITS, 1)),
            Port("yddt", "output", size=3, description=[f"measured target acceleration of {c} per s^2" for c in comp], unit=rate_units(_POSE_UNITS, 2)),
            Port("t_sample", "output", description="time of the published sample, s", unit="s"),
            period_port(1e-3),
            *ports_from_params(TargetParams, exclude=WORKSPACE),
        )

    def _params(self) -> TargetParams:
        return params_from_slave(TargetParams, self)

    def _initialize(self):
        self._p = self._params()
        self._rng = make_rng(self._p.seed)
        self._publish(self.start_time)

    def _publish(self, t):
        y, yd, ydd = measure(t, self._p, self._rng)
        self.yt[:], self.ydt[:], self.yddt[:] = y, yd, ydd
        self.t_sample = float(t)

    def _do_step(self, t, h):
        self._publish(t + h)  # for the master's next point (see the generator's _do_step)
        return True

    def _get_extra_state(self):
        return {"rng": rng_state(self._rng)}

    def _set_extra_state(self, state):
        set_rng_state(self._rng, state["rng"])
