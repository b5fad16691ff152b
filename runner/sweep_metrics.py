"""Generic metrics hook for sweeps over any scene (knows nothing of robotics).

``<flexrobot:Metrics module="flexrobot.runner.sweep_metrics" function="summary" record="..."/>``
gives, for every recorded series ``s``: ``s:final`` (last value), ``s:max_abs`` (peak |s|)
and ``s:rms`` (root mean square over the ticks).
"""

from __future__ import annotations

import numpy as np

__all__ = ["summary"]


def summary(result) -> dict:
    """Final value, peak magnitude and RMS of every recorded series of a run.

    Parameters
    ----------
    result : flexrobot.runner.results.Result
        The finished run; only its ``series`` (``{"comp.var": values}``) is read.

    Returns
    -------
    dict
        ``{"<name>:final": float, "<name>:max_abs": float, "<name>:rms": float}`` for each
        series, names sorted, in the series' own units; empty series are skipped.
    """
    out = {}
    for name, values in sorted(result.series.items()):
        v = np.asarray(values, dtype=float)
        if v.size == 0:
            continue
        out[f"{name}:final"] = float(v[-1])
        out[f"{name}:max_abs"] = float(np.max(np.abs(v)))
        out[f"{name}:rms"] = float(np.sqrt(np.mean(v * v)))
    return out
