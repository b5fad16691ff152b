r"""Sampler / delay: zero-order hold at its own period plus an integer number of samples of delay.

Core law (pure numpy). With period ``Ts`` and delay ``d`` (samples), for every channel::

    y(t) = u(t_{j - d})   for t in [t_j, t_{j+1}),  t_j = j * Ts        (ZOH + d samples of delay)

Before ``d`` samples exist the output holds the first sample, ``u(t_0)`` (the system is taken
to be at rest before the start, so a delay adds no artificial kick at ``t_0``).

The buffer (the last ``d`` samples, oldest first) is the block's state: :func:`push` is a pure
function ``(buffer, u) -> (buffer', y)``.
"""

from __future__ import annotations

import numpy as np

from flexrobot.errors import InvalidParameter

__all__ = ["initial_buffer", "push", "delayed_zoh"]


def initial_buffer(u0, delay: int) -> np.ndarray:
    """The buffer after the first sample ``u0``: ``delay`` copies of it, shape ``(delay, n)``.

    Parameters
    ----------
    u0 : array_like (n,)
        The first sample (flattened), units of the signal.
    delay : int
        Delay in samples (>= 0; 0 gives an empty buffer).

    Returns
    -------
    numpy.ndarray (delay, n)
        The buffer, oldest sample first.

    Raises
    ------
    InvalidParameter
        ``delay`` negative or not a whole number.
    """
    if int(delay) != delay or delay < 0:
        raise InvalidParameter("delay", delay, "must be a non-negative integer number of samples", "sampler")
    u0 = np.asarray(u0, dtype=float).reshape(-1)
    return np.tile(u0, (int(delay), 1))


def push(buffer: np.ndarray, u):
    """Take one sample ``u``; return ``(new buffer, output)``.

    The output is the sample taken ``delay = len(buffer)`` periods ago (``u`` itself for no delay).

    Parameters
    ----------
    buffer : numpy.ndarray (delay, n)
        The last ``delay`` samples, oldest first (:func:`initial_buffer`); not modified.
    u : array_like (n,)
        The new sample (flattened).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        The new buffer (``u`` appended, the oldest sample dropped) and the output ``(n,)``.
    """
    u = np.asarray(u, dtype=float).reshape(-1)
    if buffer.shape[0] == 0:
        return buffer, u.copy()
    y = buffer[0].copy()
    return np.vstack([buffer[1:], u[None, :]]), y


def delayed_zoh(t, t_samples, u_samples, period: float, delay: int, t0: float = 0.0):
    """Reference: the sampler's output at times ``t`` for a signal known at ``t_samples``.

    ``u_samples[i]`` is the input at ``t_samples[i]`` (which must contain every sampling
    instant ``t0 + j*period`` up to ``max(t)``); returns ``u(t_{j-d})`` with ``j = floor``.

    Parameters
    ----------
    t : array_like
        Times at which the output is wanted, s.
    t_samples : array_like, sorted
        Times at which the input is known, s.
    u_samples : array_like
        The input at ``t_samples`` (first axis along time).
    period : float
        Sampling period ``Ts``, s.
    delay : int
        Delay ``d`` in samples; before ``d`` samples exist the first sample is held.
    t0 : float
        The first sampling instant, s.

    Returns
    -------
    numpy.ndarray
        ``u(t0 + max(j - d, 0) Ts)`` with ``j = floor((t - t0) / Ts)`` (a 1e-9 tolerance
        rounds ``t`` just below a sampling instant up to it).
    """
    t = np.asarray(t, dtype=float)
    j = np.floor((t - t0) / period + 1e-9).astype(int)
    jd = np.maximum(j - int(delay), 0)
    ts = t0 + jd * period
    idx = np.searchsorted(np.asarray(t_samples, float), ts - 1e-12 * period)
    return np.asarray(u_samples)[idx]
