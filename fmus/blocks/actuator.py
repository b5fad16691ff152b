r"""Actuator dynamics: the core law (pure numpy), one independent channel per actuator.

Each channel turns a command ``u`` (from a controller) into the force or torque ``y`` the
plant receives. Paper 1, §8: "the actuator dynamics was also included in the computer
simulation, but the effect turned out to be small" -- the paper gives neither the model nor
the time constant; this block lets a study vary both.

Models (``order``)
------------------
``order = 0`` -- pass-through (also any channel with ``tau = 0`` when ``order = 1``)::

    y = sat(u)

``order = 1`` -- first-order lag with time constant ``tau`` (s)::

    tau * y' + y = sat(u)

``order = 2`` -- second-order, natural frequency ``wn`` (rad/s), damping ratio ``zeta``::

    y'' + 2 zeta wn y' + wn^2 y = wn^2 sat(u)

``sat(u) = clip(u, -u_max, u_max)`` (amplitude limit of the command; ``u_max = inf``: none).
For the lag this also bounds ``y``; a second-order channel may overshoot ``u_max`` by its
own dynamics. A rate limit ``|y'| <= rate_max`` (``inf``: none) applies to the output.

Discretization (exact for a command held over the step)
-------------------------------------------------------
- lag, no active rate limit: ``y(t+h) = s + (y(t) - s) e^{-h/tau}`` with ``s = sat(u)``;
- lag with rate limit: while ``|s - y| > rate_max * tau`` the lag would ask for more than the
  limit, so ``y`` ramps at ``rate_max`` until ``|s - y| = rate_max * tau`` (after
  ``t1 = (|s - y| - rate_max tau) / rate_max``) and decays exponentially from there: both
  pieces are closed-form, so the step is exact;
- pass-through with rate limit: ``y`` moves towards ``s`` by at most ``rate_max * h``;
- second order: the augmented matrix exponential ``expm([[A, B], [0, 0]] h) = [[Phi, Gam],
  [0, 1]]`` (DESIGN.md §5) gives ``x(t+h) = Phi x + Gam s`` with ``x = [y, y']`` (cached per
  ``h``). With a rate limit the step is split into ``ceil(20 wn h / 2pi)`` sub-steps (20 per
  natural period) of the exact map, with ``y'`` clipped to the limit and the change of ``y``
  to ``rate_max * dt`` after each (first order in the sub-step; a documented approximation,
  the only one in this module).

The step size is not restricted by the numerics (the maps are exact); the adapter requires
the communication step to be ``<= tau / 10`` (``<= 1 / (10 wn)``) so that the *plant* sees
the lag rather than the sampling (see :func:`max_comm_step`).

State
-----
``y`` (units of the command) and ``yd`` (units per s) per channel: for the lag and the
pass-through ``yd`` is the output rate at the end of the step (the mean rate over the step
for the pass-through).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from flexrobot.errors import InvalidParameter

__all__ = ["ActuatorSpec", "make_spec", "step", "max_comm_step", "lag_step_response",
           "second_order_step_response", "ORDERS"]

ORDERS = (0, 1, 2)


@dataclass(frozen=True)
class ActuatorSpec:
    """Frozen parameters of an actuator bank (``n`` channels).

    Attributes
    ----------
    order : int
        0 pass-through, 1 first-order lag, 2 second order (all channels).
    tau : float
        Lag time constant, s (order 1; 0 gives the pass-through).
    wn, zeta : float
        Natural frequency (rad/s) and damping ratio (order 2).
    u_max, rate_max : ndarray (n,)
        Command amplitude limit and output rate limit per channel (``inf``: none).
    """

    order: int
    tau: float
    wn: float
    zeta: float
    u_max: np.ndarray
    rate_max: np.ndarray

    @property
    def n(self) -> int:
        return int(self.u_max.size)

    @property
    def passthrough(self) -> bool:
        return self.order == 0 or (self.order == 1 and self.tau == 0.0)


def make_spec(n: int, order: int = 1, tau: float = 0.0, wn: float = 0.0, zeta: float = 1.0,
              u_max=math.inf, rate_max=math.inf, where: str = "actuator") -> ActuatorSpec:
    """Validate and freeze actuator parameters. ``u_max``/``rate_max``: scalar or per channel;
    ``0`` or ``inf`` means no limit.

    Parameters
    ----------
    n : int
        Number of channels.
    order : {0, 1, 2}
        0 pass-through, 1 first-order lag, 2 second order (see the module docstring).
    tau : float
        Lag time constant, s (order 1; 0: pass-through). Finite, >= 0.
    wn : float
        Natural frequency, rad/s (order 2: must be > 0). Finite, >= 0.
    zeta : float
        Damping ratio (order 2), dimensionless. Finite, >= 0.
    u_max : float or array_like (n,)
        Command amplitude limit per channel, units of the command (0 or inf: none).
    rate_max : float or array_like (n,)
        Output rate limit per channel, units of the command per s (0 or inf: none).
    where : str
        The component named in errors (default ``"actuator"``).

    Returns
    -------
    ActuatorSpec
        The frozen parameters, limits as arrays of ``n`` with ``inf`` for no limit.

    Raises
    ------
    InvalidParameter
        An order not in {0, 1, 2}; ``tau``, ``wn`` or ``zeta`` negative or not finite;
        order 2 with ``wn <= 0``; a limit that is NaN or negative.
    """
    if int(order) not in ORDERS:
        raise InvalidParameter("order", order, f"expected one of {ORDERS}", where)
    order = int(order)
    for name, v in (("tau", tau), ("wn", wn), ("zeta", zeta)):
        if not (math.isfinite(v) and v >= 0.0):
            raise InvalidParameter(name, v, "must be finite and >= 0", where)
    if order == 2 and not wn > 0.0:
        raise InvalidParameter("wn", wn, "a second-order actuator needs wn > 0 rad/s", where)
    limits = []
    for name, v in (("u_max", u_max), ("rate_max", rate_max)):
        a = np.array(np.broadcast_to(np.asarray(v, dtype=float), (n,)), dtype=float)
        if np.any(np.isnan(a)) or np.any(a < 0):
            raise InvalidParameter(name, a.tolist(), "must be >= 0 (0 or inf: no limit)", where)
        a[a == 0.0] = math.inf
        limits.append(a)
    return ActuatorSpec(order, float(tau), float(wn), float(zeta), limits[0], limits[1])


def max_comm_step(spec: ActuatorSpec) -> float:
    """Largest communication step at which the plant still sees the dynamics, s:
    ``tau / 10`` (lag), ``1 / (10 wn)`` (second order), ``inf`` (pass-through).

    Parameters
    ----------
    spec : ActuatorSpec
        The actuator parameters (:func:`make_spec`).

    Returns
    -------
    float
        The step limit, s.
    """
    if spec.passthrough:
        return math.inf
    if spec.order == 1:
        return spec.tau / 10.0
    return 1.0 / (10.0 * spec.wn)


def _lag(y0, s, tau, r, h):
    """Exact first-order lag step with output rate limit r (arrays; r may be inf)."""
    e = s - y0
    sgn = np.sign(e)
    ramp_len = np.abs(e) - r * tau  # > 0: the limit is active at the start
    limited = np.isfinite(r) & (ramp_len > 0.0)
    decay = math.exp(-h / tau)
    y = s - e * decay
    if np.any(limited):
        rl = np.where(limited, r, 0.0)
        t1 = np.where(limited, ramp_len / np.where(limited, rl, 1.0), 0.0)
        ramp_only = limited & (t1 >= h)
        y_ramp = y0 + sgn * rl * h
        y_mixed = s - sgn * rl * tau * np.exp(-(h - np.minimum(t1, h)) / tau)
        y = np.where(ramp_only, y_ramp, np.where(limited, y_mixed, y))
        yd = np.where(ramp_only, sgn * rl, (s - y) / tau)
    else:
        yd = (s - y) / tau
    return y, yd


_CACHE: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def _second_order_map(wn: float, zeta: float, h: float):
    key = (wn, zeta, h)
    if key not in _CACHE:
        M = np.zeros((3, 3))
        M[0, 1] = 1.0
        M[1, 0], M[1, 1], M[1, 2] = -wn * wn, -2.0 * zeta * wn, wn * wn
        E = expm(M * h)
        if len(_CACHE) > 64:
            _CACHE.clear()
        _CACHE[key] = (E[:2, :2].copy(), E[:2, 2].copy())
    return _CACHE[key]


def step(spec: ActuatorSpec, y, yd, u, h: float):
    """Advance every channel over ``h`` seconds with the command ``u`` held.

    Parameters
    ----------
    spec : ActuatorSpec
    y, yd : array_like (n,)
        Output and output rate at the start of the step.
    u : array_like (n,)
        Command, held over the step.
    h : float
        Step, s (> 0).

    Returns
    -------
    (y, yd) : ndarrays (n,) at the end of the step.
    """
    y = np.asarray(y, dtype=float)
    yd = np.asarray(yd, dtype=float)
    s = np.clip(np.asarray(u, dtype=float), -spec.u_max, spec.u_max)
    r = spec.rate_max
    if spec.passthrough:
        y1 = y + np.clip(s - y, -r * h, r * h) if np.any(np.isfinite(r)) else s.copy()
        return y1, (y1 - y) / h
    if spec.order == 1:
        return _lag(y, s, spec.tau, r, h)
    if not np.any(np.isfinite(r)):
        Phi, Gam = _second_order_map(spec.wn, spec.zeta, h)
        x = Phi @ np.vstack([y, yd]) + np.outer(Gam, s)
        return x[0].copy(), x[1].copy()
    nsub = max(1, math.ceil(20.0 * spec.wn * h / (2.0 * math.pi)))
    Phi, Gam = _second_order_map(spec.wn, spec.zeta, h / nsub)
    x = np.vstack([y, np.clip(yd, -r, r)])
    dt = h / nsub
    for _ in range(nsub):
        prev = x[0].copy()
        x = Phi @ x + np.outer(Gam, s)
        x[0] = prev + np.clip(x[0] - prev, -r * dt, r * dt)
        x[1] = np.clip(x[1], -r, r)
    return x[0].copy(), x[1].copy()


# ------------------------------------------------------------------ analytic references
def lag_step_response(t, tau: float, y0: float = 0.0, s: float = 1.0):
    """``y(t)`` of the lag for a step to ``s`` from ``y0`` (no limits).

    ``y(t) = s + (y0 - s) exp(-t / tau)``.

    Parameters
    ----------
    t : array_like
        Times since the step, s.
    tau : float
        Lag time constant, s (> 0).
    y0 : float
        Output at ``t = 0``, units of the command.
    s : float
        The commanded value the output approaches, units of the command.

    Returns
    -------
    numpy.ndarray
        ``y(t)``, shaped as ``t``.
    """
    t = np.asarray(t, dtype=float)
    return s + (y0 - s) * np.exp(-t / tau)


def second_order_step_response(t, wn: float, zeta: float):
    """Unit-step response of ``y'' + 2 zeta wn y' + wn^2 y = wn^2`` from rest (0 < zeta < 1).

    Parameters
    ----------
    t : array_like
        Times since the step, s.
    wn : float
        Natural frequency, rad/s.
    zeta : float
        Damping ratio, underdamped: 0 < zeta < 1 (zeta >= 1 raises ``ValueError`` or
        ``ZeroDivisionError``).

    Returns
    -------
    numpy.ndarray
        ``y(t)`` for a unit step, shaped as ``t``.
    """
    t = np.asarray(t, dtype=float)
    wd = wn * math.sqrt(1.0 - zeta * zeta)
    return 1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta * zeta) * np.sin(wd * t))
