"""Actuator-dynamics FMU: a bank of independent actuator channels between a controller and a plant.

A thin adapter over :mod:`flexrobot.blocks.actuator` (the law, its exact discretization and
its analytic references live there). Continuous-time component: ``do_step(t, h)`` advances
every channel over ``[t, t + h]`` with the command held and publishes ``y(t + h)``.

Build-time constant: ``channels`` (number of actuators; the registry builds one FMU per
plant: ``actuator_lim1992`` with 10 channels for ``Fx1, Fy1, M1 ... M8``, ``actuator_chen1993``
with 16 for ``Fx, Fy, M0 ... M3, tau1[1..5], tau2[1..5]``) and ``units`` (one FMI unit per
channel, e.g. N for the thrusters and N.m for the torques: the ``unit=`` of ``u``, ``y``,
``u_max``, ``y0``, and per second of ``y_rate`` and ``rate_max``).

Ports
-----
Inputs:
    ``u[i]``          command of channel i (units of the plant input it feeds: N or N m)
Outputs:
    ``y[i]``          actuator output (force/torque applied to the plant), units of u
    ``y_rate[i]``     its rate of change at the end of the step, units of u per s
Parameters:
    ``order`` (Integer, 1)      0 pass-through, 1 first-order lag, 2 second order
    ``tau`` (Real, s, 0.01)     lag time constant (order 1; 0 = pass-through)
    ``wn`` (rad/s, 50), ``zeta`` (1, 0.7)   second-order natural frequency and damping
    ``u_max[i]`` (units of u, 0)      command amplitude limit per channel; 0 = none
    ``rate_max[i]`` (units of u/s, 0) output rate limit per channel; 0 = none
    ``y0[i]`` (units of u, 0)         initial output (initial rate 0)
    ``check_step`` (Boolean, true)    refuse a communication step above tau/10 (1/(10 wn)):
                                      at a longer step the plant would see the sampling, not
                                      the lag
State:
    ``y`` and ``y_rate`` (ports, part of the FMU state).

Failures: NaN/Inf command or parameter, an invalid parameter, or a communication step above
the limit -> error (logged, step refused). See :mod:`flexrobot.fmi`.
"""

from __future__ import annotations

import numpy as np

from flexrobot.errors import InvalidParameter
from flexrobot.fmi import STEP_REL_TOL, FlexrobotSlave, Port, channel_units, rate_units
from flexrobot.blocks import actuator as law

__all__ = ["ActuatorFmu"]


class ActuatorFmu(FlexrobotSlave):
    """Actuator dynamics: first/second-order lag per channel with saturation and rate limit (flexrobot)."""

    @classmethod
    def resolve_constants(cls, constants):
        c = dict(constants)
        n = c.get("channels")
        if not isinstance(n, int) or n < 1:
            raise InvalidParameter("channels", n, "actuator FMU needs a positive integer build constant",
                                   "ActuatorFmu")
        c["units"] = channel_units(c.get("units"), n, "ActuatorFmu")
        return c

    def ports(self):
        n = int(self.constants.get("channels", 1))
        u = self.constants.get("units")
        du = None if u is None else rate_units(u, 1)
        return (
            Port("u", "input", size=n, unit=u, description="command of this channel (units of the plant input it "
                                                             "feeds: N or N m), held over the step"),
            Port("y", "output", size=n, unit=u, description="actuator output applied to the plant, units of u"),
            Port("y_rate", "output", size=n, unit=du, description="rate of the actuator output at the end of the "
                                                                  "step, units of u per s"),
            Port("order", "parameter", type="Integer", start=1,
                 description="0 pass-through, 1 first-order lag (tau), 2 second order (wn, zeta)"),
            Port("tau", "parameter", start=0.01, unit="s", description="first-order time constant, s (0 = pass-through)"),
            Port("wn", "parameter", start=50.0, unit="rad/s", description="second-order natural frequency, rad/s"),
            Port("zeta", "parameter", start=0.7, unit="1", description="second-order damping ratio, 1"),
            Port("u_max", "parameter", size=n, start=0.0, unit=u,
                 description="command amplitude limit, units of u (0 = no limit)"),
            Port("rate_max", "parameter", size=n, start=0.0, unit=du,
                 description="output rate limit, units of u per s (0 = no limit)"),
            Port("y0", "parameter", size=n, start=0.0, unit=u, description="initial output, units of u"),
            Port("check_step", "parameter", type="Boolean", start=True,
                 description="refuse communication steps above tau/10 (second order: 1/(10 wn))"),
        )

    def _check_parameters(self) -> None:
        super()._check_parameters()
        self.spec = law.make_spec(self.y.size, order=int(self.order), tau=float(self.tau), wn=float(self.wn),
                                  zeta=float(self.zeta), u_max=self.u_max, rate_max=self.rate_max,
                                  where=self.instance_name)

    def _default_step_size(self) -> float | None:
        """tau/10 (1/(10 wn)) at the start values: the largest step the block accepts, so that a
        host's default experiment (``fmpy simulate``) runs it (none for a pass-through)."""
        spec = law.make_spec(self.y.size, order=int(self.order), tau=float(self.tau), wn=float(self.wn),
                             zeta=float(self.zeta), u_max=self.u_max, rate_max=self.rate_max,
                             where=self.instance_name)
        return law.max_comm_step(spec)

    def _initialize(self) -> None:
        self.y = np.array(np.clip(self.y0, -self.spec.u_max, self.spec.u_max), dtype=float)
        self.y_rate = np.zeros_like(self.y)

    def _do_step(self, t: float, h: float) -> bool:
        hmax = law.max_comm_step(self.spec)
        if self.check_step and h > hmax * (1.0 + STEP_REL_TOL):
            what = f"tau/10 = {hmax!r} s" if self.spec.order == 1 else f"1/(10 wn) = {hmax!r} s"
            raise InvalidParameter("communication step", h,
                                   f"exceeds {what}: the plant would see the sampling, not the actuator "
                                   f"(shorten the step or set check_step = false)", self.instance_name)
        self.y, self.y_rate = law.step(self.spec, self.y, self.y_rate, self.u, h)
        return True
