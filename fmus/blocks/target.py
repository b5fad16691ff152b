"""Target motion of paper 2 (Chen & Meirovitch), with optional seeded measurement noise and delay.

Core law (pure functions; no pythonfmu). The FMU adapter is
:mod:`flexrobot.blocks.target_fmu`.

Trajectory (paper 2, Eq. 71), t in s::

    x_t(t) = 10 sin(pi t / 10)            [m]
    y_t(t) = 10 + 10 sin(pi t / 10)       [m]
    theta_t(t) = 3 pi t / 20              [rad]

Measurement model (the controller may only see what is measured online):

    y_meas(t) = y_t(t - delay) + n_y,   n ~ N(0, noise_std^2) per component,

and the same for the rates and accelerations (``noise_std_rate``, ``noise_std_acc``). The
delay is a pure transport delay of the analytic signal (before t = delay the trajectory is
held at its t = 0 value). The noise comes from a numpy ``PCG64`` generator seeded with
``seed``; its state is plain JSON data (:func:`rng_state`), so the FMU can snapshot it.

Workspace: :func:`check_workspace` raises :class:`flexrobot.errors.TargetOutsideWorkspace`
when the target position leaves the box ``[x_min, x_max] x [y_min, y_max]`` (inertial, m).
The robot's base is free to translate, so reach alone does not bound the workspace; the box
is the declared operating region of the scene (default +-50 m about the origin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexrobot.errors import TargetOutsideWorkspace
from flexrobot.params import param

__all__ = ["eq71", "TargetParams", "measure", "make_rng", "rng_state", "set_rng_state", "check_workspace", "WORKSPACE"]

_W = math.pi / 10.0
_WTH = 3.0 * math.pi / 20.0


def eq71(t: float):
    """Target pose y_t, rate and acceleration at time t (paper 2, Eq. 71).

    Returns
    -------
    y, yd, ydd : ndarray (3,)
        (x_t [m], y_t [m], theta_t [rad]) and its first and second time derivatives.
    """
    s, c = math.sin(_W * t), math.cos(_W * t)
    y = np.array([10.0 * s, 10.0 + 10.0 * s, _WTH * t])
    yd = np.array([10.0 * _W * c, 10.0 * _W * c, _WTH])
    ydd = np.array([-10.0 * _W * _W * s, -10.0 * _W * _W * s, 0.0])
    return y, yd, ydd


@dataclass(frozen=True)
class TargetParams:
    """Measurement parameters (all defaults: the exact Eq. 71 signal) and the workspace box.
    Each field's unit and meaning are its metadata (:func:`flexrobot.params.param`)."""

    delay_s: float = param(0.0, "s", "measurement transport delay, s")
    noise_std: float = param(0.0, "m", "std of the pose noise, m (rad for the angle)")
    noise_std_rate: float = param(0.0, "m/s", "std of the rate noise, m/s (rad/s for the angle)")
    noise_std_acc: float = param(0.0, "m/s2", "std of the acceleration noise, m/s^2 (rad/s^2 for the angle)")
    seed: int = param(0, None, "seed of the PCG64 noise generator")
    x_min: float = param(-50.0, "m", "workspace box, m")
    x_max: float = param(50.0, "m", "workspace box, m")
    y_min: float = param(-50.0, "m", "workspace box, m")
    y_max: float = param(50.0, "m", "workspace box, m")
    #: extra offset added to the trajectory (for tests: move the target out of the workspace)
    offset_x: float = param(0.0, "m", "offset added to x_t, m")
    offset_y: float = param(0.0, "m", "offset added to y_t, m")


#: the workspace box fields (checked by the trackers on the received target)
WORKSPACE = ("x_min", "x_max", "y_min", "y_max")


def make_rng(seed: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(int(seed)))


def rng_state(rng: np.random.Generator) -> dict:
    """JSON-compatible generator state (PCG64 integers are Python ints)."""
    st = rng.bit_generator.state
    return {"state": {"state": int(st["state"]["state"]), "inc": int(st["state"]["inc"])},
            "has_uint32": int(st["has_uint32"]), "uinteger": int(st["uinteger"])}


def set_rng_state(rng: np.random.Generator, state: dict) -> None:
    rng.bit_generator.state = {"bit_generator": "PCG64", "state": dict(state["state"]),
                               "has_uint32": state["has_uint32"], "uinteger": state["uinteger"]}


def measure(t: float, p: TargetParams, rng: np.random.Generator | None = None):
    """The measured target signals at time t: (y, yd, ydd), each (3,).

    Draws 9 normal variates from ``rng`` per call when any noise level is non-zero (so the
    sequence depends only on the seed and the number of samples).
    """
    td = max(0.0, t - p.delay_s)
    y, yd, ydd = eq71(td)
    if t < p.delay_s:       # hold the initial pose until the first delayed sample arrives
        yd = np.zeros(3)
        ydd = np.zeros(3)
    y = y + np.array([p.offset_x, p.offset_y, 0.0])
    if rng is not None and (p.noise_std > 0 or p.noise_std_rate > 0 or p.noise_std_acc > 0):
        n = rng.standard_normal(9)
        y = y + p.noise_std * n[0:3]
        yd = yd + p.noise_std_rate * n[3:6]
        ydd = ydd + p.noise_std_acc * n[6:9]
    return y, yd, ydd


def check_workspace(t: float, y, p: TargetParams, where: str = "target") -> None:
    """Raise :class:`TargetOutsideWorkspace` if the target position is outside the box."""
    x, yy = float(y[0]), float(y[1])
    if not (p.x_min <= x <= p.x_max and p.y_min <= yy <= p.y_max):
        raise TargetOutsideWorkspace(
            f"{where}: target position ({x:.6g}, {yy:.6g}) m is outside the workspace "
            f"[{p.x_min:g}, {p.x_max:g}] x [{p.y_min:g}, {p.y_max:g}] m", t)
