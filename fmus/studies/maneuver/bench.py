"""``flexrobot bench maneuver``: wall time of the ``maneuver`` scene beside its error.

For several plant integrators and tolerances, the scene (4 s at T = 0.01 s, generator → LQR →
plant, Gauss–Seidel) runs through the runner and the FMUs; its end-effector error is the
largest |(xe, ye) − reference| over the run, the reference being the same scene with the
plant at DOP853, rtol 1e-12. Beside it, the monolithic run of the same equations and control
law without FMI (:mod:`flexrobot.studies.maneuver.loop`), at the same tolerance, in the
same process: ``ratio`` = scene wall time / monolithic wall time. Wall times include the LQR
design at initialization in both. Medians over ``--repeats``. Every run sets the plant's
``max_step`` to 0 (unlimited): the shipped scene binds DOP853-fixed with 2.5 ms sub-steps
(issue 14), which would otherwise cap the adaptive steps.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

CONFIGS = (("DOP853", 1e-6), ("DOP853", 1e-8), ("DOP853", 1e-10), ("RK45", 1e-6), ("RK45", 1e-8),
           ("Radau", 1e-6))


def _ee(result):
    s = result.series
    return np.column_stack([s["plant.xe"], s["plant.ye"]])


def main(argv=None) -> int:
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset
    from flexrobot.runner import run_scene
    from flexrobot.controllers.maneuver.plan import Maneuver
    from flexrobot.controllers.maneuver.lqr_design import design
    from flexrobot.studies.maneuver.loop import simulate

    from flexrobot.runner.cli import PlainHelpFormatter
    p = argparse.ArgumentParser(prog="flexrobot bench maneuver", description=__doc__.split("\n\n")[0], formatter_class=PlainHelpFormatter)
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")
    p.add_argument("--repeats", "--repeat", type=int, default=3, help="runs per configuration (median wall time)")
    p.add_argument("--quick", action="store_true", help="two configurations only")
    ns = p.parse_args(argv)

    ref = run_scene("maneuver", params={"plant.method": "DOP853", "plant.rtol": 1e-12, "plant.atol": 1e-14,
                                            "plant.max_step": 0.0})
    ref_ee = _ee(ref)
    model = RobotModel(preset("lim1992"))
    rows = []
    for method, rtol in (CONFIGS[1:2] + CONFIGS[3:4] if ns.quick else CONFIGS):
        atol = rtol * 1e-2
        walls, mono = [], []
        err = None
        for _ in range(ns.repeats):
            t0 = time.perf_counter()
            r = run_scene("maneuver", params={"plant.method": method, "plant.rtol": rtol, "plant.atol": atol,
                                               "plant.max_step": 0.0})
            walls.append(time.perf_counter() - t0)
            err = float(np.abs(_ee(r) - ref_ee).max())
            t0 = time.perf_counter()
            d = design(model, Maneuver())
            simulate(model, d, t_end=4.0, method=method, rtol=rtol, atol=atol)
            mono.append(time.perf_counter() - t0)
        w, m = float(np.median(walls)), float(np.median(mono))
        rows.append({"scene": "maneuver", "method": method, "rtol": rtol, "T": 0.01, "wall_s": w, "sim_s": 4.0,
                     "ee_error_m": err, "monolithic_wall_s": m, "ratio": w / m})
    if ns.json:
        print(json.dumps({"reference": {"method": "DOP853", "rtol": 1e-12}, "runs": rows}))
        return 0
    print("maneuver scene, 4 s at T = 0.01 s; error: max |(xe, ye) - reference (DOP853, rtol 1e-12)|")
    print(f"{'method':<8} {'rtol':>7} {'wall [s]':>9} {'ee error [m]':>13} {'monolithic [s]':>15} {'ratio':>6}")
    for r in rows:
        print(f"{r['method']:<8} {r['rtol']:>7.0e} {r['wall_s']:>9.3f} {r['ee_error_m']:>13.2e} "
              f"{r['monolithic_wall_s']:>15.3f} {r['ratio']:>6.2f}")
    ok = [r for r in rows if r["ee_error_m"] < 1e-6]
    if ok:
        best = min(ok, key=lambda r: r["wall_s"])
        print(f"fastest with ee error < 1e-6 m: {best['method']} rtol {best['rtol']:.0e}, {best['wall_s']:.3f} s wall "
              f"({'under' if best['wall_s'] < 4.0 else 'over'} the 4 s target)")
    return 0
