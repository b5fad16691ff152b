"""Metrics hook of the ``docking-3d`` scene (``flexrobot:Metrics``): settling times of the six
pose components (V_i = ½z_i² <= ε to the end of the run), the chattering detector of
:mod:`.docking` on the base thrusts Fx, Fy, and the peak tip deflections in and out of the
plane. Sample times are taken from ``tracker.t_sample`` (as in :mod:`.docking_metrics`).
"""

from __future__ import annotations

import numpy as np

from flexrobot.studies.docking.loop import SimResult, force_chattering
from flexrobot.studies.docking3d.loop import COMPONENTS6, settling_times6

__all__ = ["scene_metrics", "series6"]


def series6(result):
    """(t, dict of arrays e, ed, z, V (k x 6), F (k x 2: Fx, Fy), tip_uy, tip_uz (k x 2)) from a
    runner Result of the docking-3d scene, all at the tracker's sample times t_k.

    Parameters
    ----------
    result : flexrobot.runner.results.Result
        A run of the docking-3d scene, recording ``tracker.t_sample``, ``tracker.e[1..6]``,
        ``ed``, ``z``, ``V``, ``tracker.Fx``, ``tracker.Fy`` (``plant.tip_uy[1..2]``,
        ``plant.tip_uz[1..2]`` optional: taken one row before each sample, the plant's state
        at t_k).

    Returns
    -------
    (numpy.ndarray, dict)
        The sample times (s) and the series.
    """
    s = result.series
    ts = np.asarray(s["tracker.t_sample"], float)
    ok = np.isfinite(ts)
    out = {k: np.stack([np.asarray(s[f"tracker.{k}[{i}]"], float)[ok] for i in range(1, 7)], axis=1)
           for k in ("e", "ed", "z", "V")}
    out["F"] = np.stack([np.asarray(s[f"tracker.{k}"], float)[ok] for k in ("Fx", "Fy")], axis=1)
    # the runner records every output at the end of the step: the tracker's row k holds its
    # sample at t_k (t_sample), the plant's the state at t_k + T; the plant's state at t_k is
    # the previous row
    prev = np.flatnonzero(ok) - 1
    for k in ("tip_uy", "tip_uz"):
        if f"plant.{k}[1]" in s:
            out[k] = np.stack([np.asarray(s[f"plant.{k}[{i}]"], float)[prev] for i in (1, 2)], axis=1)
    return ts[ok], out


def scene_metrics(result, eps: float = 1e-3) -> dict:
    """The docking-3d scene's metrics hook: settling times, chattering, peak tip deflections.

    Parameters
    ----------
    result : flexrobot.runner.results.Result
        A run of the docking-3d scene (see :func:`series6`).
    eps : float
        ε of the settling test on V_i.

    Returns
    -------
    dict
        ``settle_time_s`` (per pose component, s or None), ``all_settled``, ``chattering``
        (of Fx, Fy) and, when recorded, ``peak_tip_uy_m``, ``peak_tip_uz_m`` (m).
    """
    t, s = series6(result)
    st = settling_times6(t, s["V"], eps)
    ch = force_chattering(SimResult(t, {"F": s["F"]}, params={"T": float(t[1] - t[0]) if len(t) > 1 else 1e-3}))
    out = {"settle_time_s": st, "all_settled": all(st[k] is not None for k in COMPONENTS6),
           "chattering": {k: v for k, v in ch.items() if k != "per_channel"}}
    for k in ("tip_uy", "tip_uz"):
        if k in s:
            out[f"peak_{k}_m"] = float(np.max(np.abs(s[k])))
    return out


#: ``flexrobot sweep``'s PNG panels: how fast each pose error settles, the tip deflections
scene_metrics.headline = (*(f"settle_time_s.{k}" for k in COMPONENTS6), "peak_tip_uy_m", "peak_tip_uz_m")
