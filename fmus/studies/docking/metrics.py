"""Metrics hook of the docking scenes (``flexrobot:Metrics``): the same definitions as
:mod:`flexrobot.studies.docking.loop` (settling times, chattering detector, peak tip
deflection, divergence), computed from a runner :class:`Result`.

The tracker publishes the sample it computed at t_k over [t_k, t_k + T); the runner records
it at t_k + T, so the sample times are taken from ``tracker.t_sample``. The plant's outputs in
the row recorded at t_k + T belong to t_k + T, so the plant's value at a sample t_k is taken from
the row before.
"""

from __future__ import annotations

import numpy as np

from flexrobot.studies.docking.loop import COMPONENTS, SimResult, force_chattering, settling_times

__all__ = ["scene_metrics", "as_simresult"]


def tracker_name(series) -> str:
    """The component holding the tracker's outputs: ``controller`` (both laws in one FMU, the
    shipped scenes) or ``tracker`` (the two-FMU cascade)."""
    return "controller" if "controller.t_sample" in series else "tracker"


def as_simresult(result, T: float = 1e-3) -> SimResult:
    """A docking scene's run as a :class:`~flexrobot.studies.docking.loop.SimResult`.

    Keeps the rows at which the tracker sampled (finite ``tracker.t_sample``), so the loop's
    metrics apply to the scene.

    Parameters
    ----------
    result : flexrobot.runner.results.Result
        A run of a docking scene, recording ``tracker.t_sample``, ``tracker.V[1..3]``,
        ``tracker.e[1..3]``, ``tracker.ed[1..3]`` and the tracker's forces and torques
        (``plant.u12``, ``plant.u23`` optional).
    T : float
        The tracker's sample period, s (stored in ``params["T"]``).

    Returns
    -------
    SimResult
        Series ``V``, ``e``, ``ed``, ``F`` (Fx, Fy, M0..M3) and, when recorded, ``qu`` (the
        plant's tip deflections one row before each sample).
    """
    s = result.series
    tr = tracker_name(s)
    ts = np.asarray(s[f"{tr}.t_sample"], float)
    ok = np.isfinite(ts)
    series = {
        "V": np.stack([np.asarray(s[f"{tr}.V[{i}]"], float)[ok] for i in (1, 2, 3)], axis=1),
        "e": np.stack([np.asarray(s[f"{tr}.e[{i}]"], float)[ok] for i in (1, 2, 3)], axis=1),
        "ed": np.stack([np.asarray(s[f"{tr}.ed[{i}]"], float)[ok] for i in (1, 2, 3)], axis=1),
        "F": np.stack([np.asarray(s[f"{tr}.{k}"], float)[ok] for k in ("Fx", "Fy", "M0", "M1", "M2", "M3")], axis=1),
    }
    if "plant.u12" in s:
        rows = np.nonzero(ok)[0] - 1               # the plant's row at each tracker sample time
        series["qu"] = np.stack([np.asarray(s["plant.u12"], float)[rows],
                                 np.asarray(s["plant.u23"], float)[rows]], axis=1)
    return SimResult(ts[ok], series, params={"T": T})


def scene_metrics(result) -> dict:
    """The docking scenes' metrics hook (``flexrobot:Metrics``): settling, chattering, peaks.

    Parameters
    ----------
    result : flexrobot.runner.results.Result
        A run of a docking scene (see :func:`as_simresult`).

    Returns
    -------
    dict
        ``settle_time_s`` (per x, y, theta, s or None), ``settle_detail``
        (:func:`~flexrobot.studies.docking.loop.settling_times`), ``chattering`` (of the base
        thrusts) and, when recorded, ``peak_tip_deflection_m`` (m) and
        ``peak_elastic_energy_J`` (J).
    """
    r = as_simresult(result)
    st = settling_times(r)
    ch = force_chattering(r)
    out = {"settle_time_s": {k: st[k]["t"] for k in COMPONENTS},
           "settle_detail": st,
           "chattering": {k: v for k, v in ch.items() if k != "per_channel"}}
    if "qu" in r.series:
        out["peak_tip_deflection_m"] = float(np.max(np.abs(r.series["qu"])))
    vib = "controller" if "controller.elastic_energy" in result.series else "vibration"
    if f"{vib}.elastic_energy" in result.series:
        out["peak_elastic_energy_J"] = float(np.nanmax(np.asarray(result.series[f"{vib}.elastic_energy"], float)))
    return out


#: ``flexrobot run --plot`` without a pattern: tracking error, effort, tip deflections
#: (the shipped docking-case1/2 hold both laws in one FMU, component ``controller``)
scene_metrics.plot = "controller.e[[]*,controller.Fx,controller.Fy,controller.M*,plant.u12,plant.u23"
#: ``flexrobot sweep``'s PNG panels: how fast the end-effector error settles, the tip deflection
scene_metrics.headline = ("settle_time_s.x", "settle_time_s.y", "settle_time_s.theta", "peak_tip_deflection_m")
