"""3-D docking target: paper 2's target (Eq. 71) extended to a 6-D pose, measured online.

Core law (pure functions; no pythonfmu). The FMU adapter is
:mod:`flexrobot.blocks.target3d_fmu`. The planar part is :mod:`.target` (imported, not
copied): the in-plane components are exactly :func:`.target.measure`'s, with its noise
sequence, so with the out-of-plane options at their defaults the 3-D target *is* the planar
one.

Pose (inertial), t in s::

    y_t = [x_t, y_t, z_t, ψ_t, θ_t, φ_t]
    x_t, y_t, ψ_t  = Eq. 71 (ψ_t is the planar θ_t = 3πt/20: the yaw)       [m, m, rad]
    z_t(t)         = z_amp sin(z_omega t)                                      [m]
    θ_t(t)         = pitch_amp sin(pitch_omega t)                              [rad]
    φ_t(t)         = roll_amp sin(roll_omega t)                                [rad]

The attitude (ψ, θ, φ) is the Z-Y-X (yaw-pitch-roll) sequence R = R_z(ψ) R_y(θ) R_x(φ) of
:mod:`.tracker3d`. Defaults: z_amp = pitch_amp = roll_amp = 0 (the planar target);
z_omega = pitch_omega = roll_omega = π/10 rad/s, so that ``z_amp = 2`` gives the issue's
z_t = 2 sin(πt/10) m. The seed gives no 3-D target: every value here is ours.

Measurement model: as :func:`.target.measure` (transport delay ``delay_s``, held before the
first delayed sample; Gaussian noise ``noise_std``, ``noise_std_rate``, ``noise_std_acc``).
The out-of-plane components (z, θ, φ) draw their noise from a second PCG64 generator seeded
with ``seed + OOP_SEED_OFFSET`` (9 variates per call when noise is on), so the in-plane noise
sequence is the planar target's.

Workspace: the planar box of :func:`.target.check_workspace` and ``[z_min, z_max]``
(default ±50 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexrobot.errors import InvalidParameter, TargetOutsideWorkspace
from flexrobot.params import param
from flexrobot.blocks.target import TargetParams, check_workspace, make_rng, measure

__all__ = ["Target3DParams", "WORKSPACE3D", "out_of_plane", "measure3d", "make_rngs", "check_workspace3d", "OOP_SEED_OFFSET",
           "POSE_NAMES"]

#: seed offset of the generator of the out-of-plane noise
OOP_SEED_OFFSET = 1_000_003
POSE_NAMES = ("x", "y", "z", "yaw", "pitch", "roll")
#: the 3-D workspace box fields
WORKSPACE3D = ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")
_W = math.pi / 10.0


@dataclass(frozen=True)
class Target3DParams:
    """Planar measurement parameters (:class:`.target.TargetParams`) plus the out-of-plane
    motion and its workspace bound. Defaults: the planar target, z_t = 0."""

    planar: TargetParams = field(default_factory=TargetParams)
    offset_z: float = param(0.0, "m", "offset added to z_t, m")
    z_amp: float = param(0.0, "m", "z_t = z_amp sin(z_omega t): amplitude, m")
    z_omega: float = param(_W, "rad/s", "z_t angular frequency, rad/s")
    pitch_amp: float = param(0.0, "rad", "pitch_t = pitch_amp sin(pitch_omega t), rad (< pi/2)")
    pitch_omega: float = param(_W, "rad/s", "pitch_t angular frequency, rad/s")
    roll_amp: float = param(0.0, "rad", "roll_t = roll_amp sin(roll_omega t), rad")
    roll_omega: float = param(_W, "rad/s", "roll_t angular frequency, rad/s")
    z_min: float = param(-50.0, "m", "workspace box, m")
    z_max: float = param(50.0, "m", "workspace box, m")

    def __post_init__(self):
        for n in ("z_amp", "z_omega", "pitch_amp", "pitch_omega", "roll_amp", "roll_omega", "offset_z",
                  "z_min", "z_max"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise InvalidParameter(n, v, "must be a finite number", "target3d")
        if abs(self.pitch_amp) >= 0.5 * math.pi:
            raise InvalidParameter("pitch_amp", self.pitch_amp,
                                   "|pitch| must stay below pi/2 (the Z-Y-X attitude is singular there)", "target3d")


def out_of_plane(t: float, p: Target3DParams):
    """(z, θ, φ), their rates and accelerations at time t (each (3,))."""
    amp = np.array([p.z_amp, p.pitch_amp, p.roll_amp])
    om = np.array([p.z_omega, p.pitch_omega, p.roll_omega])
    s, c = np.sin(om * t), np.cos(om * t)
    return amp * s, amp * om * c, -amp * om * om * s


def make_rngs(seed: int):
    """(in-plane generator, out-of-plane generator)."""
    return make_rng(seed), make_rng(int(seed) + OOP_SEED_OFFSET)


def measure3d(t: float, p: Target3DParams, rngs=None):
    """Measured 6-D target pose, rate and acceleration at time t, each (6,) in the order
    :data:`POSE_NAMES`. ``rngs`` = :func:`make_rngs` (or None: no noise)."""
    rng_in, rng_oop = rngs if rngs is not None else (None, None)
    y3, yd3, ydd3 = measure(t, p.planar, rng_in)
    g = p.planar
    td = max(0.0, t - g.delay_s)
    yo, ydo, yddo = out_of_plane(td, p)
    if t < g.delay_s:
        ydo = np.zeros(3)
        yddo = np.zeros(3)
    yo = yo + np.array([p.offset_z, 0.0, 0.0])
    if rng_oop is not None and (g.noise_std > 0 or g.noise_std_rate > 0 or g.noise_std_acc > 0):
        n = rng_oop.standard_normal(9)
        yo = yo + g.noise_std * n[0:3]
        ydo = ydo + g.noise_std_rate * n[3:6]
        yddo = yddo + g.noise_std_acc * n[6:9]
    order = lambda a, b: np.array([a[0], a[1], b[0], a[2], b[1], b[2]])  # noqa: E731
    return order(y3, yo), order(yd3, ydo), order(ydd3, yddo)


def check_workspace3d(t: float, y, p: Target3DParams, where: str = "target") -> None:
    """The planar box (x, y) and [z_min, z_max]; raises :class:`TargetOutsideWorkspace`."""
    check_workspace(t, y, p.planar, where)
    z = float(y[2])
    if not p.z_min <= z <= p.z_max:
        raise TargetOutsideWorkspace(f"{where}: target z = {z:.6g} m is outside the workspace "
                                     f"[{p.z_min:g}, {p.z_max:g}] m", t)
