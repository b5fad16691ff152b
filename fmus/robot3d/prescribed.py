"""Motion profiles for the prescribed-motion mode of :class:`flexrobot.robot3d.model.ChainModel`.

A profile is a callable ``profile(t) -> (θ [rad], θ̇ [rad/s], θ̈ [rad/s²])``; pass it as
``ChainModel(chain, prescribed={"theta2_z_dot": profile})``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flexrobot.errors import InvalidParameter


@dataclass(frozen=True)
class ConstantRate:
    """θ(t) = θ0 + Ω t: a steady spin.

    Parameters
    ----------
    rate : float     Ω [rad/s]
    angle0 : float   θ0 [rad]
    """

    rate: float
    angle0: float = 0.0

    def __call__(self, t):
        return self.angle0 + self.rate * t, self.rate, 0.0


@dataclass(frozen=True)
class SpinUp:
    """The spin-up manoeuvre of Kane, Ryan & Banerjee (1987):

        Ω(t) = (Ω_s/T_s) (t − (T_s/2π) sin(2πt/T_s))     for t ≤ T_s,   Ω(t) = Ω_s after,

    so θ(t) = (Ω_s/T_s) (t²/2 + (T_s/2π)² (cos(2πt/T_s) − 1)) for t ≤ T_s and
    θ(T_s) + Ω_s (t − T_s) after; θ̈ = (Ω_s/T_s)(1 − cos(2πt/T_s)) is continuous.

    Parameters
    ----------
    rate : float       Ω_s [rad/s]
    duration : float   T_s [s]
    """

    rate: float
    duration: float

    def __post_init__(self):
        if not (isinstance(self.duration, (int, float)) and self.duration > 0):
            raise InvalidParameter("duration", self.duration, "must be a positive number of seconds", "SpinUp")

    def __call__(self, t):
        W, T = self.rate, self.duration
        c = T / (2.0 * math.pi)
        if t <= T:
            a = 2.0 * math.pi * t / T
            th = W / T * (0.5 * t * t + c * c * (math.cos(a) - 1.0))
            return th, W / T * (t - c * math.sin(a)), W / T * (1.0 - math.cos(a))
        return W / T * 0.5 * T * T + W * (t - T), W, 0.0
