"""``flexrobot bench docking [--stop S] [--repeats N] [--json] [--boundary]``: wall time of the
``docking-case2`` scene against its error, both against a reference run.

- **Reference**: the in-process loop (:func:`flexrobot.studies.docking.loop.simulate`, equal to
  the scene to round-off) with a tight plant (DOP853, rtol 1e-11, atol 1e-12) and the exact
  ``scipy.linalg.solve_discrete_are`` at every sample.
- **Measured**: the scene through the built FMUs and the runner (Gauss-Seidel, T = 1 ms), as
  shipped (plant ``DOP853-fixed``: one step of the 8th-order Dormand-Prince tableau per 1 ms
  sample, 12 right-hand sides; warm-started Newton-Kleinman DARE), with the adaptive DOP853 at
  rtol 1e-6 (about 13.6 right-hand sides per sample), and with RK4 at 0.25 ms and 0.5 ms
  sub-steps (16 and 8); the in-process loop with the shipped settings; the exact DARE alone.
- **Error**: max |e - e_ref| and |ė - ė_ref| over x, y, θ (m, m/s, rad, rad/s). The paper's
  sgn(z_i) δ_i switches every sample once z is near zero; from then on trajectories that
  differ by round-off separate (the switching amplifies any difference). The errors are
  therefore compared **up to the onset of that switching** (the reference's first
  chattering sample, detector of :mod:`.docking`); the whole-run error is printed beside it,
  and the paper's law stays the default. ``--boundary`` also compares both with the boundary
  layer sat(z/φ), φ = 0.05, over the whole run.
- **Riccati speed-up error**: the Newton-Kleinman P and gain against the exact solve, audited
  every 50 samples along the shipped run.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from flexrobot.studies.docking import loop as D
from flexrobot.studies.docking.metrics import as_simresult
from flexrobot.controllers.docking.tracker import TrackerParams
from flexrobot.controllers.docking.vibration import VibrationParams


def _err(a_t, a_e, a_ed, ref, t_max=None):
    k = len(a_t)
    k = min(k, len(ref.t))
    sel = np.ones(k, bool) if t_max is None else (a_t[:k] <= t_max + 1e-12)
    return (float(np.max(np.abs(a_e[:k][sel] - ref.series["e"][:k][sel]))),
            float(np.max(np.abs(a_ed[:k][sel] - ref.series["ed"][:k][sel]))))


#: the paper's zero-delay idealization (Gauss-Seidel in this order, delay_compensation = none)
ZERO_DELAY = ("controller", "plant", "target")


def main(argv=None) -> int:
    from flexrobot.runner.cli import PlainHelpFormatter
    ap = argparse.ArgumentParser(prog="flexrobot bench docking", description=__doc__.split("\n\n")[0], formatter_class=PlainHelpFormatter)
    ap.add_argument("--stop", type=float, default=5.0, help="stop time, s (default %(default)s)")
    ap.add_argument("--json", action="store_true", help="print the results as one JSON object")
    ap.add_argument("--boundary", action="store_true", help="also compare with sat(z/0.05) over the whole run")
    ap.add_argument("--repeats", "--repeat", type=int, default=1,
                    help="runs per scene configuration; the wall time is their median (default %(default)s)")
    ns = ap.parse_args(list(argv or []))
    from flexrobot.runner import run_scene

    res = {"stop_s": ns.stop, "T_s": 1e-3, "samples": int(round(ns.stop / 1e-3)),
           "load_average_1min": os.getloadavg()[0]}

    def say(msg):
        if not ns.json:
            print(msg, flush=True)

    say(f"reference (DOP853 rtol 1e-11, exact DARE), {ns.stop} s ...")
    ref = D.simulate(case=2, stop=ns.stop, plant_method="DOP853", plant_max_step=0.0, plant_rtol=1e-11,
                     plant_atol=1e-12, vibration_params=VibrationParams(riccati="exact"))
    onset = D.force_chattering(ref)["first_s"]
    res["reference_wall_s"] = ref.wall_s
    res["switching_onset_s"] = onset
    say(f"  {ref.wall_s:.1f} s; onset of sgn switching at {onset} s")

    rows = []
    for label, params in (("scene, plant DOP853-fixed 1 ms (shipped)", {}),
                          ("scene, plant DOP853 rtol 1e-6", {"plant.method": "DOP853", "plant.rtol": 1e-6,
                                                             "plant.atol": 1e-8, "plant.max_step": 0.0}),
                          ("scene, plant RK4 0.25 ms", {"plant.method": "RK4", "plant.max_step": 2.5e-4}),
                          ("scene, plant RK4 0.5 ms", {"plant.method": "RK4", "plant.max_step": 5e-4})):
        # the scene under the zero-delay override (the reference loop has no delay either)
        run_scene("docking-case2", stop=0.002, params=params, order=ZERO_DELAY)   # build + warm up
        walls = []
        for _ in range(max(1, ns.repeats)):
            t0 = time.perf_counter()
            r = run_scene("docking-case2", stop=ns.stop, params=params, order=ZERO_DELAY)
            walls.append(time.perf_counter() - t0)
        wall = float(np.median(walls))
        s = as_simresult(r)
        e_w, ed_w = _err(s.t, s.series["e"], s.series["ed"], ref, onset)
        e_all, ed_all = _err(s.t, s.series["e"], s.series["ed"], ref)
        rows.append({"run": label, "wall_s": wall, "wall_s_all": walls, "max_e_err_window": e_w,
                     "max_ed_err_window": ed_w, "max_e_err_whole_run": e_all, "max_ed_err_whole_run": ed_all})
        say(f"  {label}: {wall:.1f} s wall (median of {len(walls)}), max|e-e_ref| {e_w:.2e} (to onset), "
            f"{e_all:.2e} (whole run)")
    audit = D.simulate(case=2, stop=ns.stop, vibration_params=VibrationParams(audit_every=50))
    e_w, ed_w = _err(audit.t, audit.series["e"], audit.series["ed"], ref, onset)
    e_all, ed_all = _err(audit.t, audit.series["e"], audit.series["ed"], ref)
    rows.append({"run": "in-process loop (shipped settings, +exact DARE audit every 50 samples)",
                 "wall_s": audit.wall_s, "max_e_err_window": e_w, "max_ed_err_window": ed_w,
                 "max_e_err_whole_run": e_all, "max_ed_err_whole_run": ed_all})
    res["runs"] = rows
    st = audit.riccati_stats
    res["riccati"] = {"newton_solves": st["newton"], "exact_solves": st["exact"], "fallbacks": st["fallbacks"],
                      "mean_newton_iterations": st["newton_iterations"] / max(1, st["newton"]),
                      "audits": st["audits"], "max_rel_err_P": st["audit_max_rel_err_P"],
                      "max_rel_err_gain": st["audit_max_rel_err_gain"]}
    # cost of the exact DARE alone at this size, per sample
    from flexrobot.controllers.docking.vibration import (dare_exact, discretize_zoh, lqr_model, partition, q_r_eq76, dare_newton)
    from flexrobot.robot.factories import model_for_docking

    m = model_for_docking()
    part = partition(m, m.q0[:6], np.zeros(6), np.zeros(6))
    A, B = discretize_zoh(*lqr_model(part, "eq67"), 1e-3)
    Q, R = q_r_eq76(5, 5)
    P = dare_exact(A, B, Q, R)
    t0 = time.perf_counter()
    for _ in range(20):
        dare_exact(A, B, Q, R)
    res["exact_dare_ms"] = (time.perf_counter() - t0) / 20 * 1e3
    A2, B2 = discretize_zoh(*lqr_model(partition(m, m.q0[:6], 0.01 * np.ones(6), 0.1 * np.ones(6)), "eq67"), 1e-3)
    t0 = time.perf_counter()
    for _ in range(20):
        dare_newton(A2, B2, Q, R, P, tol=1e-6)
    res["newton_dare_ms"] = (time.perf_counter() - t0) / 20 * 1e3
    if ns.boundary:
        tp = TrackerParams(phi=0.05)
        refb = D.simulate(case=2, stop=ns.stop, plant_method="DOP853", plant_max_step=0.0, plant_rtol=1e-11,
                          plant_atol=1e-12, vibration_params=VibrationParams(riccati="exact"), tracker_params=tp)
        t0 = time.perf_counter()
        r = run_scene("docking-case2", stop=ns.stop, parameter_set="boundary")
        wall = time.perf_counter() - t0
        s = as_simresult(r)
        e_all, ed_all = _err(s.t, s.series["e"], s.series["ed"], refb)
        res["boundary_layer"] = {"wall_s": wall, "max_e_err_whole_run": e_all, "max_ed_err_whole_run": ed_all,
                                 "reference_wall_s": refb.wall_s}
    if ns.json:
        print(json.dumps(res, default=float))
    else:
        print(json.dumps(res, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
