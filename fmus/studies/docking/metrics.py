"""Metrics hook of the docking scenes (``flexrobot:Metrics``): the same definitions as
:mod:`flexrobot.studies.docking.loop` (settling times, chattering detector, peak tip
deflection, divergence), computed from a runner :class:`Result`.

The tracker publishes the sample it computed at t_k over [t_k, t_k + T); the runner records
it at t_k + T, so the sample times are taken from ``tracker.t_sample``. The plant's outputs in
the row recorded at t_k + T belong to t_k + T, so the plant's value at a sample t_k is taken from
the row before.

The tracker sees the end-effector through the paper's kinematics (Eq. 34: rigid coordinates
plus the transverse tip deflections). On a plant with geometric stiffening the arms also
shorten along their root tangents, which Eq. 34 does not contain; when the plant's q is
recorded and its model can be rebuilt from its ``model_signature`` (and ``stiffening``
parameter), the metrics add the end-effector position the controller cannot see and the true
tracking error (:func:`true_ee_error`).
"""

from __future__ import annotations

import numpy as np

from flexrobot.studies.docking.loop import COMPONENTS, SimResult, force_chattering, settling_times

__all__ = ["scene_metrics", "as_simresult", "true_ee_error"]

#: the window of the ``..._last1s_max_m`` metrics: the last second of the run, s
LAST_WINDOW_S = 1.0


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


def true_ee_error(result, T: float = 1e-3) -> dict:
    """The end-effector position error as the tracker sees it and as it is, at the tracker's samples.

    The tracker's e = y_t − y_e uses y_e of Eq. 34 (paper 2) on the plant's rigid coordinates and
    tip deflections. The plant's own end-effector (its model's :meth:`end_effector`, including
    the arms' shortening when ``stiffening`` is on) differs from it by the *unseen* part
    g = y_plant − y_Eq.34; the true error is e − g.

    Parameters
    ----------
    result : flexrobot.runner.results.Result
        A docking scene run recording ``plant.q[1..16]`` and the tracker's ``e``, ``t_sample``.
    T : float
        The tracker's sample period, s.

    Returns
    -------
    dict
        Empty when the plant's q is not recorded or its model cannot be rebuilt; else, in m
        (x, y only): ``ee_unseen_max_m`` (max |g|; 0 on the paper's plant),
        ``ee_error_final_m`` and ``ee_error_true_final_m`` (|e| and |e − g| at the last sample),
        ``ee_error_last1s_max_m`` and ``ee_error_true_last1s_max_m`` (their maxima over the last
        :data:`LAST_WINDOW_S`).
    """
    from flexrobot.studies.maneuver.metrics import plant_model

    s = result.series
    model = plant_model(result)
    if model is None or any(f"plant.q[{i}]" not in s for i in range(1, model.n + 1)):
        return {}
    from flexrobot.robot.model import RobotModel

    paper = model if model.stiffening == "none" else RobotModel(model.params)
    tr = tracker_name(s)
    ts = np.asarray(s[f"{tr}.t_sample"], float)
    ok = np.isfinite(ts)
    rows = np.nonzero(ok)[0] - 1                  # the plant's row at each tracker sample time
    keep = rows >= 0
    rows, t = rows[keep], ts[ok][keep]
    Q = np.stack([np.asarray(s[f"plant.q[{i}]"], float)[rows] for i in range(1, model.n + 1)], axis=1)
    e = np.stack([np.asarray(s[f"{tr}.e[{i}]"], float)[ok][keep] for i in (1, 2)], axis=1)
    if paper is model:                            # the paper's plant: Eq. 34 is its kinematics
        g = np.zeros((len(Q), 2))
    else:
        g = np.array([model.end_effector(q)[:2] - paper.end_effector(q)[:2] for q in Q])
    seen, true = np.hypot(*e.T), np.hypot(*(e - g).T)
    last = t >= t[-1] - LAST_WINDOW_S
    return {"ee_unseen_max_m": float(np.max(np.hypot(*g.T))),
            "ee_error_final_m": float(seen[-1]), "ee_error_true_final_m": float(true[-1]),
            "ee_error_last1s_max_m": float(seen[last].max()), "ee_error_true_last1s_max_m": float(true[last].max())}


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
        thrusts) and, when recorded, ``peak_tip_deflection_m`` (m),
        ``peak_elastic_energy_J`` (J), ``shortening_peak_m`` (peak |a12|, |a23|, m, when the
        plant's shortening is recorded) and the end-effector errors of :func:`true_ee_error`.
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
    if "plant.a12" in result.series:         # a plant with geometric stiffening (docking-case2-stiffened)
        out["shortening_peak_m"] = float(max(np.nanmax(np.abs(np.asarray(result.series[f"plant.{k}"], float)))
                                             for k in ("a12", "a23")))
    out.update(true_ee_error(result))
    return out


#: ``flexrobot run --plot`` without a pattern: tracking error, effort, tip deflections
#: (the shipped docking-case1/2 hold both laws in one FMU, component ``controller``)
scene_metrics.plot = "controller.e[[]*,controller.Fx,controller.Fy,controller.M*,plant.u12,plant.u23"
#: ``flexrobot sweep``'s PNG panels: how fast the end-effector error settles, the tip deflection
scene_metrics.headline = ("settle_time_s.x", "settle_time_s.y", "settle_time_s.theta", "peak_tip_deflection_m")
