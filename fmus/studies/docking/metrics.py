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
scene_metrics.plot = "tracker.e[[]*,tracker.Fx,tracker.Fy,tracker.M*,plant.u12,plant.u23"
