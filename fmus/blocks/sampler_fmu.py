"""Sampler / delay FMU: ZOH at its own period plus ``delay`` samples (a slow sensor or computation time).

A thin adapter over :mod:`flexrobot.blocks.sampler`. Discrete-time component: it may be
stepped at any communication step ``h`` that divides its period ``period_s``; in the step
that starts on a sampling instant ``t_j = t_0 + j * period_s`` it samples ``u(t_j)`` and
publishes, over ``[t_j, t_{j+1})``, the sample taken ``delay`` periods earlier. Placed
between a plant and a controller it delays the measurement by ``delay * period_s`` (plus the
master's ordering delay: none with Gauss--Seidel in the order plant -> sampler -> controller).

Build-time constants: ``channels`` (``sampler_lim1992`` / ``sampler_chen1993`` have 32: the
16 coordinates and their 16 rates) and ``units`` (one FMI unit per channel, written as the
``unit=`` of ``u[i]`` and ``y[i]``; the registry rows give the plant's coordinate units).

Ports
-----
Inputs:
    ``u[i]``       sampled signal, in ``units[i]``
Outputs:
    ``y[i]``       held (and delayed) sample, units of u
Parameters:
    ``period_s`` (Real, s, 0.01)   sampling period (a multiple of the communication step)
    ``delay`` (Integer, 0)         samples of delay, >= 0
Hidden state:
    the delay buffer (last ``delay`` samples) and the index of the next sampling instant.
"""

from __future__ import annotations

import math

import numpy as np

from flexrobot.errors import InvalidParameter
from flexrobot.fmi import PERIOD_NAME, FlexrobotSlave, Port, channel_units, period_port
from flexrobot.blocks import sampler as law

__all__ = ["SamplerFmu"]


class SamplerFmu(FlexrobotSlave):
    """Zero-order hold at its own period plus an integer number of samples of delay (flexrobot)."""

    DEFAULT_STEP_PORT = PERIOD_NAME   # samples on its own grid, stepped at any base step

    @classmethod
    def resolve_constants(cls, constants):
        c = dict(constants)
        n = c.get("channels")
        if not isinstance(n, int) or n < 1:
            raise InvalidParameter("channels", n, "sampler FMU needs a positive integer build constant",
                                   "SamplerFmu")
        c["units"] = channel_units(c.get("units"), n, "SamplerFmu")
        return c

    def ports(self):
        n = int(self.constants.get("channels", 1))
        u = self.constants.get("units")
        return (
            Port("u", "input", size=n, unit=u, description="sampled signal (units: the build constant units)"),
            Port("y", "output", size=n, unit=u, description="held, delayed sample (units of u)"),
            period_port(0.01),
            Port("delay", "parameter", type="Integer", start=0, description="samples of delay, >= 0"),
        )

    def _check_parameters(self) -> None:
        super()._check_parameters()
        if not (math.isfinite(self.period_s) and self.period_s > 0.0):
            raise InvalidParameter("period_s", self.period_s, "must be finite and > 0 s", self.instance_name)
        if self.delay < 0:
            raise InvalidParameter("delay", self.delay, "must be >= 0 samples", self.instance_name)

    def _initialize(self) -> None:
        self._buffer = None  # filled at the first sample
        self._next = 0       # index j of the next sampling instant

    def _do_step(self, t: float, h: float) -> bool:
        Ts = float(self.period_s)
        m = Ts / h
        if abs(m - round(m)) > 1e-9 * max(1.0, m) or round(m) < 1:
            raise InvalidParameter("communication step", h, f"must divide period_s = {Ts!r} s",
                                   self.instance_name)
        x = (t - self.start_time) / Ts
        j = round(x)
        if abs(x - j) < 0.5 * h / Ts:  # steps lie on the grid k*h, so this is unambiguous
            if j != self._next:
                raise InvalidParameter("time", t, f"sampling instant {j} reached, expected {self._next} "
                                       "(steps skipped or repeated)", self.instance_name)
            if self._buffer is None:
                self._buffer = law.initial_buffer(self.u, int(self.delay))
            self._buffer, self.y = law.push(self._buffer, self.u)
            self._next = j + 1
        return True

    def _get_extra_state(self):
        return {"buffer": None if self._buffer is None else self._buffer.tolist(),
                "width": int(self.u.size), "next": self._next}

    def _set_extra_state(self, state) -> None:
        b = state["buffer"]
        self._buffer = None if b is None else np.array(b, dtype=float).reshape(-1, state["width"])
        self._next = int(state["next"])
