r"""The communication points ``t_k = start + k h``, correctly rounded.

A scene gives its start time and base step as decimal numbers (``0.0``, ``0.01``). The true
communication point of tick ``k`` is the exact decimal ``start + k h``; the master passes the
double nearest to it to ``fmi2DoStep``. Evaluating ``start + k * h`` in floating point does
not give that double: ``35 * 0.01`` is ``0.35000000000000003``, one unit in the last place
above ``0.35`` (129 of the first 1000 ticks of a 0.01-s grid are off by one ulp). libcosim
keeps time as an integer count of nanoseconds and converts it with one division, which *is*
correctly rounded, so a master stepping by ``start + k * h`` calls its FMUs at times one ulp
away from libcosim's at those ticks, and a time source (the maneuver generator) publishes
values that differ in their last bits.

:class:`TimeGrid` recovers the decimal values from the doubles (``Fraction(repr(x))`` is the
shortest decimal that reads back as ``x``, which is what the scene file wrote), puts them on
one denominator ``D``, and evaluates ``t_k = (A + k B) / D`` as one integer division, which
Python and IEEE 754 round correctly. The same holds for a step of ``d`` ticks,
``d h = d B / D``.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

__all__ = ["TimeGrid"]

_EXACT = 2 ** 53  # integers below this are exact in a double


class TimeGrid:
    """Correctly rounded communication points of a fixed-step master.

    Parameters
    ----------
    start : float
        Start time, s.
    step : float
        Base step ``h``, s (positive, finite).

    Examples
    --------
    >>> g = TimeGrid(0.0, 0.01)
    >>> g.time(35), 0.0 + 35 * 0.01
    (0.35, 0.35000000000000003)
    >>> g.step(5)
    0.05
    """

    def __init__(self, start: float, step: float):
        if not (math.isfinite(start) and math.isfinite(step) and step > 0):
            raise ValueError(f"start {start!r} and step {step!r} must be finite, step > 0")
        s, h = Fraction(repr(float(start))), Fraction(repr(float(step)))
        d = math.lcm(s.denominator, h.denominator)
        self._a = s.numerator * (d // s.denominator)
        self._b = h.numerator * (d // h.denominator)
        self._d = d
        self.start = float(start)
        self.base_step = float(step)

    def time(self, k: int) -> float:
        """``t_k``, the double nearest to ``start + k h`` (s)."""
        return (self._a + k * self._b) / self._d

    def step(self, d: int) -> float:
        """The communication step of ``d`` ticks, the double nearest to ``d h`` (s)."""
        return (d * self._b) / self._d

    def times(self, n: int) -> np.ndarray:
        """``t_0 .. t_{n-1}`` as an array (s)."""
        k = np.arange(n, dtype=np.int64)
        a, b, d = self._a, self._b, self._d
        if d < _EXACT and max(abs(a), abs(a + (n - 1) * b)) < _EXACT:
            # A + k B and D are exact doubles: one IEEE division, correctly rounded
            return (a + k.astype(np.float64) * b) / d
        return np.array([self.time(int(i)) for i in k], dtype=np.float64)

    def tick(self, t: float) -> int:
        """The tick nearest to time ``t`` (s)."""
        return int(round((Fraction(repr(float(t))) * self._d - self._a) / self._b))
