"""``flexrobot bench plant [--json] [--quick] [--repeats R]``: cost of the plant model and FMU.

Two parts, for both presets (``lim1992`` n5 quasi-comparison, ``chen1993`` n5 interleaved):

1. **Model evaluations**: median µs per evaluation of M(q), h(q, q̇) and the full right-hand
   side (M, h, E F, K q and the Cholesky solve for q̈), at the benchmark state.
2. **Plant-FMU runs** through fmpy (``FMU2Slave``; every step sets all inputs to 0, calls
   ``doStep`` and reads ``xe``, ``ye``), driven at T = 0.01 s and T = 0.001 s for 4 s, for
   several integrators and tolerances. ``wall_s`` is the median wall time of the stepping
   loop over ``--repeats`` runs; ``ee_error_m`` is the largest end-effector position error
   ``|(xe, ye) - reference|`` over the communication points.

The benchmark case is one where a reference means something: start at rest in the preset's
initial configuration (lim1992: paper 1 §8; chen1993: the rigid part of paper 2 Eq. 72) with
every elastic coordinate at 1e-3, zero input. With 1e-2 the free motion is chaotic (a 1e-10
perturbation grows ~10x every 0.5 s). The reference is the model integrated monolithically by
DOP853 at rtol 1e-12, atol 1e-13 (dense output at the communication points).

Nothing here asserts timings; it is a command, not a test.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
import timeit

import numpy as np

VARIANTS = (
    ("lim1992", "plant_lim1992_n5_quasi-comparison", 5, "quasi-comparison"),
    ("chen1993", "plant_chen1993_n5_interleaved", 5, "interleaved"),
)
#: (method, rtol, max_step) configurations; RK4 is fixed-step: rtol is unused, max_step the sub-step
CONFIGS = (
    ("RK45", 1e-6, 0.0), ("RK45", 1e-8, 0.0), ("RK45", 1e-10, 0.0),
    ("DOP853", 1e-6, 0.0), ("DOP853", 1e-8, 0.0), ("DOP853", 1e-10, 0.0),
    ("Radau", 1e-6, 0.0), ("Radau", 1e-8, 0.0),
    ("LSODA", 1e-6, 0.0), ("LSODA", 1e-8, 0.0),
    ("RK4", None, 1e-3), ("RK4", None, 5e-4),
)
QUICK_CONFIGS = (("RK45", 1e-6, 0.0), ("DOP853", 1e-6, 0.0), ("DOP853", 1e-8, 0.0), ("Radau", 1e-6, 0.0),
                 ("LSODA", 1e-6, 0.0), ("RK4", None, 5e-4))
PERIODS = (0.01, 0.001)
DURATION = 4.0
ELASTIC0 = 1e-3


def benchmark_state(model) -> np.ndarray:
    q0 = np.array(model.q0, dtype=float)
    q0[6:] = ELASTIC0
    return np.concatenate([q0, np.zeros(model.n)])


def _median_us(fn, number: int = 200, repeat: int = 7) -> float:
    return statistics.median(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def model_timings(model) -> dict:
    x = benchmark_state(model)
    q, qd = x[:model.n], x[model.n:]
    u = np.zeros(len(model.input_names))
    return {
        "M_us": _median_us(lambda: model.mass_matrix(q)),
        "h_us": _median_us(lambda: model.h(q, qd)),
        "rhs_us": _median_us(lambda: model.derivatives(0.0, x, u)),
    }


REF_RTOL, REF_ATOL = 1e-12, 1e-13


def reference(model):
    """Dense reference solution (DOP853, rtol 1e-12, atol 1e-13, monolithic over 4 s).

    rtol 1e-13 would sit on the round-off floor: for chen1993 (elastic modes up to ~800
    rad/s) DOP853 then needs ~4.5e5 evaluations per 0.1 s.
    """
    from scipy.integrate import solve_ivp

    u = np.zeros(len(model.input_names))
    sol = solve_ivp(lambda t, x: model.derivatives(t, x, u), (0.0, DURATION), benchmark_state(model),
                    method="DOP853", rtol=REF_RTOL, atol=REF_ATOL, dense_output=True)
    if not sol.success:  # pragma: no cover
        raise RuntimeError(f"reference integration failed: {sol.message}")
    return sol


def reference_ee(model, sol, T: float) -> np.ndarray:
    times = np.arange(1, round(DURATION / T) + 1) * T
    return np.array([model.end_effector(sol.sol(t)[:model.n])[:2] for t in times])


def fmu_run(path, model, method: str, rtol: float | None, max_step: float, T: float):
    """One plant-FMU run through fmpy; returns (wall_s, xe_ye array or None, failure or None)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="plant")
    fmu.instantiate()
    inputs = [vr[n] for n in model.input_names]
    zeros = [0.0] * len(inputs)
    out_vrs = [vr["xe"], vr["ye"]]
    x0 = benchmark_state(model)
    n_steps = round(DURATION / T)
    ee = np.empty((n_steps, 2))
    failure = None
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setString([vr["method"]], [method])
        if rtol is not None:
            fmu.setReal([vr["rtol"], vr["atol"]], [rtol, rtol * 1e-2])
        fmu.setReal([vr["max_step"]], [max_step])
        fmu.setReal([vr[f"q0[{i + 1}]"] for i in range(model.n)], list(x0[:model.n]))
        fmu.exitInitializationMode()
        t0 = time.perf_counter()
        k = 0
        try:
            for k in range(n_steps):
                fmu.setReal(inputs, zeros)
                fmu.doStep(k * T, T)
                ee[k] = fmu.getReal(out_vrs)
        except FMICallException as exc:
            failure = f"{exc} at t = {k * T:.4g} s"
        wall = time.perf_counter() - t0
        fmu.terminate()
    finally:
        fmu.freeInstance()
    return wall, (None if failure else ee), failure


def run(quick: bool = False, repeat: int = 1, progress=None) -> dict:
    from flexrobot.build import ensure_built
    from flexrobot.robot.factories import model_for

    result = {"rhs_us": {}, "model_us": {}, "runs": []}
    configs = QUICK_CONFIGS if quick else CONFIGS
    for preset, fmu_name, modes, family in VARIANTS:
        model = model_for(preset, modes, family)
        timings = model_timings(model)
        result["rhs_us"][preset] = timings["rhs_us"]
        result["model_us"][preset] = timings
        path = ensure_built(fmu_name)
        sol = reference(model)
        for T in PERIODS:
            ref = reference_ee(model, sol, T)
            for method, rtol, max_step in configs:
                walls, err, failure = [], None, None
                for _ in range(max(1, repeat)):
                    wall, ee, failure = fmu_run(path, model, method, rtol, max_step, T)
                    walls.append(wall)
                    if ee is not None:
                        err = float(np.max(np.hypot(*(ee - ref).T)))
                    if failure:
                        break
                row = {"preset": preset, "method": method, "rtol": rtol, "max_step": max_step, "T": T,
                       "wall_s": statistics.median(walls), "sim_s": DURATION,
                       "ee_error_m": err, "failure": failure}
                result["runs"].append(row)
                if progress:
                    progress(row)
    result["fastest_meeting_target"] = fastest(result["runs"])
    return result


def fastest(runs, T: float = 0.01, max_error: float = 1e-6) -> dict:
    """Per preset, the fastest run at period T with error <= max_error (or None)."""
    out = {}
    for preset in sorted({r["preset"] for r in runs}):
        ok = [r for r in runs if r["preset"] == preset and r["T"] == T and r["ee_error_m"] is not None
              and r["ee_error_m"] <= max_error]
        out[preset] = min(ok, key=lambda r: r["wall_s"]) if ok else None
    return out


def _fmt_row(r) -> str:
    tol = f"{r['rtol']:.0e}" if r["rtol"] is not None else f"h<={r['max_step']:g}"
    err = f"{r['ee_error_m']:.2e}" if r["ee_error_m"] is not None else "failed"
    rt = r["wall_s"] / r["sim_s"]
    return (f"{r['preset']:9s} {r['method']:7s} {tol:>9s} {r['T']:>6g} {r['wall_s']:8.2f} {rt:7.2f} {err:>10s}"
            + (f"  ({r['failure']})" if r["failure"] else ""))


def format_table(result) -> str:
    lines = ["model evaluations (median us per call, benchmark state):",
             f"{'preset':9s} {'M(q)':>8s} {'h(q,qd)':>8s} {'RHS':>8s}"]
    for preset, t in result["model_us"].items():
        lines.append(f"{preset:9s} {t['M_us']:8.1f} {t['h_us']:8.1f} {t['rhs_us']:8.1f}")
    lines += ["", f"plant FMU through fmpy, {DURATION:g} s, zero input, elastic coordinates {ELASTIC0:g} at t = 0:",
              f"{'preset':9s} {'method':7s} {'tol':>9s} {'T':>6s} {'wall_s':>8s} {'wall/sim':>7s} {'ee_err_m':>10s}"]
    lines += [_fmt_row(r) for r in result["runs"]]
    lines.append("")
    for preset, r in result["fastest_meeting_target"].items():
        lines.append(f"fastest at T = 0.01 s with ee error <= 1e-6 m, {preset}: "
                     + (_fmt_row(r).split(None, 1)[1] if r else "none"))
    return "\n".join(lines)


def main(argv=None) -> int:
    from flexrobot.runner.cli import PlainHelpFormatter
    p = argparse.ArgumentParser(prog="flexrobot bench plant", description=__doc__.split("\n\n")[0], formatter_class=PlainHelpFormatter)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="fewer integrator configurations")
    p.add_argument("--repeats", "--repeat", dest="repeat", type=int, default=1,
                   help="runs per configuration (median wall time); --repeat is an old alias")
    ns = p.parse_args(argv)
    progress = None if ns.json else (lambda r: print(_fmt_row(r), file=sys.stderr, flush=True))
    result = run(quick=ns.quick, repeat=ns.repeat, progress=progress)
    if ns.json:
        print(json.dumps({"rhs_us": result["rhs_us"], "runs": result["runs"],
                          "model_us": result["model_us"], "fastest_meeting_target": result["fastest_meeting_target"]},
                         allow_nan=False))
    else:
        print(format_table(result))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
