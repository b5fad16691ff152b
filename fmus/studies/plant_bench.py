"""``flexrobot bench plant [--json] [--quick] [--repeats R] [--case torque [--exudyn]]``: cost of the plant model and FMU.

Two parts, for both presets (``lim1992`` n5 quasi-comparison, ``chen1993`` n5 interleaved):

1. **Model evaluations**: median µs per evaluation of M(q), h(q, q̇) and the full right-hand
   side (M, h, E F, K q and the Cholesky solve for q̈), at the benchmark state.
2. **Plant-FMU runs** through fmpy (``FMU2Slave``; every step sets all inputs to 0, calls
   ``doStep`` and reads ``xe``, ``ye``), driven at T = 0.01 s and T = 0.001 s for 4 s, for
   several integrators and tolerances. ``wall_s`` and ``cpu_s`` are the median wall and CPU
   (``time.process_time``) times of the stepping loop over ``--repeats`` runs; the table
   prints the load average before and after; ``ee_error_m`` is the largest end-effector
   position error ``|(xe, ye) - reference|`` over the communication points.

The benchmark case is one where a reference means something: start at rest in the preset's
initial configuration (lim1992: paper 1 §8; chen1993: the rigid part of paper 2 Eq. 72) with
every elastic coordinate at 1e-3, zero input. With 1e-2 the free motion is chaotic (a 1e-10
perturbation grows ~10x every 0.5 s). The reference is the model integrated monolithically by
DOP853 at rtol 1e-12, atol 1e-13 (dense output at the communication points).

``--quick`` (under a minute on the 2-core machine: 6.9 s wall, 5.4 s CPU for the whole
process at load average 1.9, FMUs already built; 12.7 s wall when they are built first):
DOP853 at rtol 1e-6 (the fastest adaptive setting meeting 1e-6 m) and RK4 at
max_step 5e-4 (the compiled fixed-step path), at T = 0.01 s only, for both presets: 4 runs
instead of 24 (the plant's default DOP853 1e-8, the period 1 ms, RK45, Radau and LSODA are in
the full bench; they cost more and are never the fastest).

``--case torque --quick`` runs the short ladders :data:`TORQUE_QUICK_LADDER` and
:data:`TORQUE_QUICK_STIFFENED_LADDER` (the cost of ``input_hold = first`` against ``zero``),
with the full bench's keys.

``--case torque`` (issue 14, item 6) is the side-by-side bench against the anchor instead, see
:func:`torque_bench`: the torque case of paper 2's robot (chen1993 n5 interleaved) through the
plant FMU (fmpy) and in-process (the compiled kernel), over a ladder of integrator settings,
CPU time per simulated second beside the end-effector error against a converged run of the
same model (the integration error) and against the geometrically exact reference (the model
error, issue 15: :mod:`flexrobot.studies.exact.references`), for the paper's model and, on a
shorter ladder, the stiffened plant (``plant_chen1993_n5_interleaved_stiffened``, numpy).

``--case models`` is the "which model does my scene need" table
(:mod:`flexrobot.studies.exact.models_bench`): rigid arms, linear elastic, stiffened, with
their right-hand-side cost and their error on the torque case against the exact reference.

Nothing here asserts timings; it is a command, not a test.
"""

from __future__ import annotations

import argparse
import json
import math
import os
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
#: --quick: the fastest adaptive setting meeting 1e-6 m (DOP853 1e-6, scipy's step loop over the
#: compiled right-hand side) and the fixed-step method (RK4, 5e-4 s: compiled whole steps), at
#: T = 0.01 s only (QUICK_PERIODS)
QUICK_CONFIGS = (("DOP853", 1e-6, 0.0), ("RK4", None, 5e-4))
PERIODS = (0.01, 0.001)
QUICK_PERIODS = (0.01,)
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
    _, wall, ee, failure = fmu_run_timed(path, model, method, rtol, max_step, T)
    return wall, ee, failure


def fmu_run_timed(path, model, method: str, rtol: float | None, max_step: float, T: float):
    """:func:`fmu_run` with the stepping loop's CPU time (``time.process_time``) too.

    Parameters
    ----------
    path : str or pathlib.Path
        The plant FMU.
    model : RobotModel
        Its model (input names, benchmark state).
    method : str
        The FMU's ``method``.
    rtol : float or None
        Its ``rtol`` (atol = rtol / 100); None keeps the FMU's defaults.
    max_step : float
        Its ``max_step``, s.
    T : float
        Communication step, s.

    Returns
    -------
    cpu_s, wall_s : float
        CPU and wall time of the stepping loop, s.
    ee : ndarray (K, 2) or None
        (xe, ye) at t = T, 2T, ..., m; None if the run failed.
    failure : str or None
        The failure, with its time.
    """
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
        c0, t0 = time.process_time(), time.perf_counter()
        k = 0
        try:
            for k in range(n_steps):
                fmu.setReal(inputs, zeros)
                fmu.doStep(k * T, T)
                ee[k] = fmu.getReal(out_vrs)
        except FMICallException as exc:
            failure = f"{exc} at t = {k * T:.4g} s"
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
        fmu.terminate()
    finally:
        fmu.freeInstance()
    return cpu, wall, (None if failure else ee), failure


def run(quick: bool = False, repeat: int = 1, progress=None) -> dict:
    from flexrobot.build import ensure_built
    from flexrobot.robot.factories import model_for

    result = {"rhs_us": {}, "model_us": {}, "runs": []}
    load0 = _loadavg()
    configs = QUICK_CONFIGS if quick else CONFIGS
    for preset, fmu_name, modes, family in VARIANTS:
        model = model_for(preset, modes, family)
        timings = model_timings(model)
        result["rhs_us"][preset] = timings["rhs_us"]
        result["model_us"][preset] = timings
        path = ensure_built(fmu_name)
        sol = reference(model)
        for T in (QUICK_PERIODS if quick else PERIODS):
            ref = reference_ee(model, sol, T)
            for method, rtol, max_step in configs:
                walls, cpus, err, failure = [], [], None, None
                for _ in range(max(1, repeat)):
                    cpu, wall, ee, failure = fmu_run_timed(path, model, method, rtol, max_step, T)
                    walls.append(wall)
                    cpus.append(cpu)
                    if ee is not None:
                        err = float(np.max(np.hypot(*(ee - ref).T)))
                    if failure:
                        break
                row = {"preset": preset, "method": method, "rtol": rtol, "max_step": max_step, "T": T,
                       "wall_s": statistics.median(walls), "cpu_s": statistics.median(cpus), "sim_s": DURATION,
                       "ee_error_m": err, "failure": failure}
                result["runs"].append(row)
                if progress:
                    progress(row)
    result["fastest_meeting_target"] = fastest(result["runs"])
    result["loadavg"] = [load0, _loadavg()]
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
    cpu = f"{r['cpu_s']:8.2f}" if r.get("cpu_s") is not None else f"{'-':>8s}"
    return (f"{r['preset']:9s} {r['method']:7s} {tol:>9s} {r['T']:>6g} {r['wall_s']:8.2f} {rt:7.2f} {cpu} {err:>10s}"
            + (f"  ({r['failure']})" if r["failure"] else ""))


def format_table(result) -> str:
    lines = ["model evaluations (median us per call, benchmark state):",
             f"{'preset':9s} {'M(q)':>8s} {'h(q,qd)':>8s} {'RHS':>8s}"]
    for preset, t in result["model_us"].items():
        lines.append(f"{preset:9s} {t['M_us']:8.1f} {t['h_us']:8.1f} {t['rhs_us']:8.1f}")
    lines += ["", f"plant FMU through fmpy, {DURATION:g} s, zero input, elastic coordinates {ELASTIC0:g} at t = 0:",
              f"{'preset':9s} {'method':7s} {'tol':>9s} {'T':>6s} {'wall_s':>8s} {'wall/sim':>7s} {'cpu_s':>8s} "
              f"{'ee_err_m':>10s}"]
    lines += [_fmt_row(r) for r in result["runs"]]
    if result.get("loadavg") is not None:
        lines.append(f"load average (1, 5, 15 min) before, after: {result['loadavg']}")
    lines.append("")
    for preset, r in result["fastest_meeting_target"].items():
        lines.append(f"fastest at T = 0.01 s with ee error <= 1e-6 m, {preset}: "
                     + (_fmt_row(r).split(None, 1)[1] if r else "none"))
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# --case torque: the side-by-side bench of issue 14 (item 6)

TORQUE_FMU = "plant_chen1993_n5_interleaved"
TORQUE_MODEL = ("chen1993", 5, "interleaved")
#: the same plant with stiffening = foreshortening as its default (issue 15)
TORQUE_FMU_STIFFENED = TORQUE_FMU + "_stiffened"
#: the models of the bench: name -> (FMU, RobotModel stiffening)
TORQUE_MODELS = {"linear": (TORQUE_FMU, "none"), "stiffened": (TORQUE_FMU_STIFFENED, "foreshortening")}
#: the ladder: (method, T, max_step, rtol or None); every setting runs in-process and through the
#: FMU with input_hold = zero, and through the FMU with input_hold = first. The explicit methods'
#: stability limit is about h = 3.5 ms (RK4) for the stiffest elastic mode (~800 rad/s)
TORQUE_LADDER = (
    ("RK4", 1e-2, 2.5e-3, None),
    ("RK4", 5e-3, 2.5e-3, None),
    ("RK4", 2.5e-3, 0.0, None),
    ("RK4", 1e-3, 0.0, None),
    ("RK4", 5e-4, 0.0, None),
    ("DOP853-fixed", 5e-3, 0.0, None),
    ("DOP853-fixed", 2e-3, 0.0, None),
    ("DOP853", 1e-2, 0.0, 1e-6),
)
TORQUE_HOLDS = ("zero", "first")
#: in-process: M1 held at each communication point (as the FMU's zero hold), and the continuous
#: M1(t) at every stage (the integration error alone; how Exudyn applies its load)
TORQUE_INPROCESS_HOLDS = ("zero", "exact")
#: simulated time of the bench, s (the torque case's 5 s)
TORQUE_BENCH_DURATION = 5.0
#: the converged reference: the continuous input M1(t), DOP853 at these tolerances, restarted at
#: t = 2 s (the torque's kink); checked against a run at TORQUE_CHECK_RTOL
TORQUE_REF_RTOL, TORQUE_REF_ATOL = 1e-12, 1e-13
TORQUE_CHECK_RTOL = 1e-11
#: the 1e-4 m target of issue 14
TORQUE_TARGET_M = 1e-4
#: the stiffened model's ladder (a shorter one: the stiffened plant ran on numpy when it was
#: written; the compiled kernel now serves it too): the cheapest settings of the linear ladder
#: that meet the target there
TORQUE_STIFFENED_LADDER = (
    ("RK4", 1e-3, 0.0, None),
    ("DOP853-fixed", 2e-3, 0.0, None),
    ("DOP853", 1e-2, 0.0, 1e-6),
)
#: ``--case torque --quick``: what ``input_hold = first`` costs against ``zero`` on the compiled
#: whole steps, at the settings where the hold error matters (T = 10 ms, 2.5 ms) and at the
#: cheapest one meeting 1e-4 m (RK4 1 ms); the stiffened plant at RK4 1 ms; same keys as the full bench
TORQUE_QUICK_LADDER = (
    ("RK4", 1e-2, 2.5e-3, None),
    ("RK4", 2.5e-3, 0.0, None),
    ("RK4", 1e-3, 0.0, None),
)
TORQUE_QUICK_STIFFENED_LADDER = (("RK4", 1e-3, 0.0, None),)


def _loadavg() -> list | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:  # pragma: no cover
        return None


def torque_reference(model, duration: float | None = None, rtol: float = TORQUE_REF_RTOL,
                     atol: float = TORQUE_REF_ATOL):
    """The converged run of the torque case: the model under the continuous input.

    Parameters
    ----------
    model : RobotModel
        The chen1993 model (paper 2's robot; any kernel).
    duration : float, optional
        End time, s (default: the torque case's 5 s).
    rtol, atol : float
        DOP853's tolerances (the default 1e-12, 1e-13 is converged to about 1e-10 m here, see
        ``reference_check_m`` in the bench's JSON).

    Returns
    -------
    callable
        ``ee(t) -> (K, 2) ndarray``: the end-effector position (xe, ye) in m (paper 2,
        Eq. 34) at the times ``t`` (s), from the dense output.
    """
    from scipy.integrate import solve_ivp

    from flexrobot.kernel.bench import TORQUE_DURATION, TORQUE_END, torque_input
    from flexrobot.robot.configs import configuration

    duration = TORQUE_DURATION if duration is None else duration
    N = model.n
    x = np.concatenate([configuration(model, "initial"), np.zeros(N)])
    pieces = []
    for a, b in ((0.0, min(TORQUE_END, duration)), (TORQUE_END, duration)):
        if b <= a:
            continue
        sol = solve_ivp(lambda t, y: model.derivatives(t, y, torque_input(model, t)), (a, b), x,
                        method="DOP853", rtol=rtol, atol=atol, dense_output=True)
        if not sol.success:  # pragma: no cover
            raise RuntimeError(f"torque reference failed: {sol.message}")
        pieces.append((a, b, sol.sol))
        x = sol.y[:, -1]

    def ee(times):
        out = np.empty((len(times), 2))
        for i, t in enumerate(times):
            f = next(s for a, b, s in pieces if t <= b + 1e-12) if t <= pieces[-1][1] + 1e-12 else None
            if f is None:
                raise ValueError(f"t = {t} s is beyond the reference's {duration} s")
            out[i] = model.end_effector(f(t)[:N])[:2]
        return out

    return ee


def torque_fmu_run(path, model, method: str, T: float, max_step: float, rtol: float | None,
                   hold: str = "zero", duration: float | None = None):
    """The torque case through the plant FMU in fmpy, M1 set at each communication point.

    Parameters
    ----------
    path : path-like
        The built ``plant_chen1993_n5_interleaved`` FMU.
    model : RobotModel
        The same model in-process (input names, initial configuration).
    method : str
        The FMU's ``method`` parameter.
    T : float
        Communication step, s.
    max_step : float
        The FMU's ``max_step``, s (0: one sub-step per communication step for RK4).
    rtol : float or None
        ``rtol`` (and ``atol`` = rtol / 100) of an adaptive method; None keeps the defaults.
    hold : str
        The FMU's ``input_hold``: ``zero`` or ``first``.
    duration : float, optional
        Simulated time, s (default 5 s).

    Returns
    -------
    cpu_s, wall_s : float
        Process and wall time of the stepping loop (set M1, doStep, get xe, ye), s.
    ee : ndarray (K, 2) or None
        (xe, ye) at t = T, 2T, ..., m; None when a step failed.
    failure : str or None
        The failing call and time.
    """
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    from flexrobot.kernel.bench import TORQUE_DURATION, torque_input
    from flexrobot.robot.configs import configuration

    duration = TORQUE_DURATION if duration is None else duration
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="plant")
    fmu.instantiate()
    i1 = model.input_names.index("M1")
    m1 = [vr["M1"]]
    out_vrs = [vr["xe"], vr["ye"]]
    n_steps = round(duration / T)
    inputs = [float(torque_input(model, k * T)[i1]) for k in range(n_steps)]
    ee = np.empty((n_steps, 2))
    failure = None
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setString([vr["method"], vr["input_hold"]], [method, hold])
        if rtol is not None:
            fmu.setReal([vr["rtol"], vr["atol"]], [rtol, rtol * 1e-2])
        fmu.setReal([vr["max_step"]], [max_step])
        q0 = configuration(model, "initial")
        fmu.setReal([vr[f"q0[{i + 1}]"] for i in range(model.n)], [float(v) for v in q0])
        fmu.exitInitializationMode()
        set_real, do_step, get_real = fmu.setReal, fmu.doStep, fmu.getReal
        c0, w0 = time.process_time(), time.perf_counter()
        k = 0
        try:
            for k in range(n_steps):
                set_real(m1, [inputs[k]])
                do_step(k * T, T)
                ee[k] = get_real(out_vrs)
        except FMICallException as exc:
            failure = f"{exc} at t = {k * T:.4g} s"
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        fmu.terminate()
    finally:
        fmu.freeInstance()
    return cpu, wall, (None if failure else ee), failure


def torque_inprocess_run(model, method: str, T: float, max_step: float, rtol: float | None,
                         duration: float | None = None, hold: str = "zero"):
    """The torque case in-process: the plant's :class:`~flexrobot.numerics.integrator.Stepper`
    on ``model`` (the compiled kernel's whole steps when it is selected), M1 held at its value
    at each communication point as the FMU's ``input_hold = zero`` holds it, or (``hold =
    "exact"``) the continuous M1(t) at every stage (no hold error; the fixed-step methods then
    run their Python loop over the compiled right-hand side).

    Parameters
    ----------
    model : RobotModel
        The chen1993 model.
    method : str
        Stepper method.
    T : float
        Communication (hold) step, s.
    max_step : float
        Largest sub-step, s.
    rtol : float or None
        Tolerance of an adaptive method (atol = rtol / 100); None: the plant's defaults.
    duration : float, optional
        Simulated time, s (default 5 s).
    hold : {"zero", "exact"}
        M1 held at each communication point, or evaluated at every stage.

    Returns
    -------
    cpu_s, wall_s : float
        Process and wall time of the stepping loop, s (the end-effector is computed after it).
    ee : ndarray (K, 2)
        (xe, ye) at t = T, 2T, ..., m.
    failure : None
        Always None (a failure raises).
    """
    from flexrobot.kernel.bench import TORQUE_DURATION, torque_input
    from flexrobot.numerics.integrator import Stepper
    from flexrobot.robot.configs import configuration

    duration = TORQUE_DURATION if duration is None else duration
    N = model.n
    rt, at = (1e-8, 1e-10) if rtol is None else (rtol, rtol * 1e-2)
    if hold == "exact":
        fun = lambda t, x, _u: model.derivatives(t, x, torque_input(model, t))   # noqa: E731
        jac = lambda t, x, _u: model.jacobian(t, x, torque_input(model, t))      # noqa: E731
        whole = None
    elif hold == "zero":
        fun, jac, whole = model.derivatives, model.jacobian, model.whole_step
    else:
        raise ValueError(f"hold must be 'zero' or 'exact', not {hold!r}")
    st = Stepper(fun, method=method, rtol=rt, atol=at, max_step=max_step, jac=jac,
                 name="torque case", whole_step=whole)
    st.reset(0.0, np.concatenate([configuration(model, "initial"), np.zeros(N)]))
    n_steps = round(duration / T)
    inputs = [torque_input(model, k * T) for k in range(n_steps)]
    X = np.empty((n_steps, 2 * N))
    c0, w0 = time.process_time(), time.perf_counter()
    for k in range(n_steps):
        st.t = k * T
        X[k] = st.step(T, inputs[k])
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    ee = np.array([model.end_effector(x[:N])[:2] for x in X])
    return cpu, wall, ee, None


def exudyn_rows(repeats: int) -> dict:
    """The optional Exudyn row(s) beside ours (issue 14, item 6), through the stiffening issue's
    model module :mod:`flexrobot.studies.exact.exudyn_planar` (owned there).

    Parameters
    ----------
    repeats : int
        Repeats (median of CPU time).

    Returns
    -------
    dict
        ``{"available": False, "reason": ...}`` while that module (or exudyn) is missing;
        otherwise ``{"available": True, "runs": [...]}`` with the anchor's settings (ANCF, 8
        elements per arm, h = 2 ms, modified Newton) and ``ee_error_m`` against the same
        model at h = 0.25 ms.
    """
    setup = _exudyn_setup()
    if not setup["available"]:
        return setup
    cpus = []
    for _ in range(max(1, repeats)):
        cpu = _exudyn_once(setup)
        if isinstance(cpu, dict):
            return cpu
        cpus.append(cpu)
    return _exudyn_result(setup, cpus)


def _exudyn_setup() -> dict:
    """Exudyn's reference run (h = 0.25 ms) for the error of the timed runs, or why not."""
    try:
        from flexrobot.studies.exact import exudyn_planar as ex   # lands with the stiffening issue
    except ImportError as exc:
        return {"available": False, "reason": f"flexrobot.studies.exact.exudyn_planar: {exc}"}
    try:
        ref = ex.simulate_torque_case(n_el=8, h=2.5e-4, sample=1e-2)
    except Exception as exc:     # an optional extra: report, never break the bench
        return {"available": False, "reason": f"exudyn run failed: {type(exc).__name__}: {exc}"}
    return {"available": True, "module": ex, "ref": ref, "run": None}


def _exudyn_once(setup: dict):
    """One timed Exudyn run at the anchor's settings: its CPU s, or a failure dict."""
    try:
        run = setup["module"].simulate_torque_case(n_el=8, h=2e-3, sample=1e-2, modified_newton=True)
    except Exception as exc:     # an optional extra: report, never break the bench
        return {"available": False, "reason": f"exudyn run failed: {type(exc).__name__}: {exc}"}
    setup["run"] = run
    return float(run["cpu"])


def _exudyn_result(setup: dict, cpus: list) -> dict:
    ref, run = setup["ref"], setup["run"]
    n = min(len(ref["t"]), len(run["t"]))
    err = float(np.max(np.hypot(np.asarray(run["ee_x"][:n]) - ref["ee_x"][:n],
                                np.asarray(run["ee_y"][:n]) - ref["ee_y"][:n])))
    return {"available": True, "interleaved": True,
            "runs": [{"mode": "exudyn", "method": "ANCF n_el 8, generalized-alpha, modified Newton", "T": 2e-3,
                      "max_step": 2e-3, "cpu_s_per_sim_s": statistics.median(cpus) / float(run["t"][-1]),
                      "ee_error_m": err}]}


def _exact_error(exact, model, T, ee):
    """The model error of a run (:func:`flexrobot.studies.exact.references.model_error`), or None."""
    if exact is None or ee is None:
        return None
    from flexrobot.robot.configs import configuration
    from flexrobot.studies.exact.references import model_error

    q0 = configuration(model, "initial")
    return model_error(np.arange(1, len(ee) + 1) * T, ee, exact, base0=(float(q0[0]), float(q0[1])))


def torque_bench(repeats: int = 3, ladder=None, holds=None, duration: float | None = None,
                 exudyn: bool = False, progress=None, stiffened_ladder=None) -> dict:
    """``flexrobot bench plant --case torque``: issue 14's side-by-side bench.

    The torque case (:mod:`flexrobot.kernel.bench`: paper 2's robot from rest at Eq. 72's rigid
    configuration, M1 = 100 sin(πt) N·m for t ≤ 2 s, then 0) over ``ladder``, each setting
    in-process (the compiled kernel; input held, and continuous: :data:`TORQUE_INPROCESS_HOLDS`)
    and through the plant FMU in fmpy, once per ``input_hold`` in ``holds``. ``ee_error_m`` is the largest end-effector distance from the
    converged run (:func:`torque_reference`, continuous input) over the communication points:
    it holds the hold error and the integration error. Times are medians of ``repeats``
    interleaved repeats (every run once, then again), CPU (``time.process_time``) beside wall.

    Parameters
    ----------
    repeats : int
        Interleaved repeats.
    ladder : sequence of (method, T, max_step, rtol or None), optional
        The integrator settings (default :data:`TORQUE_LADDER`).
    holds : sequence of str, optional
        The FMU's ``input_hold`` values to run (default :data:`TORQUE_HOLDS`).
    duration : float, optional
        Simulated time, s (default :data:`TORQUE_BENCH_DURATION`, the torque case's 5 s).
    exudyn : bool
        Add the Exudyn row(s) (:func:`exudyn_rows`).
    progress : callable, optional
        Called with each finished row.
    stiffened_ladder : sequence, optional
        The stiffened plant's settings (default :data:`TORQUE_STIFFENED_LADDER`; empty: none).

    Returns
    -------
    dict
        ``case``, ``model``, ``fmu``, ``kernel``, ``duration_s``, ``repeats``,
        ``loadavg_before`` / ``loadavg_after`` (1, 5, 15 min), ``reference`` (its tolerances and
        ``reference_check_m``), ``runs`` (``mode`` fmu | inprocess, ``method``, ``T``,
        ``max_step``, ``rtol``, ``input_hold``, ``model`` (linear | stiffened),
        ``cpu_s_per_sim_s``, ``wall_s_per_sim_s``, ``ee_error_m`` (against the same model's
        converged run), ``model_error_m`` (against the exact reference; None without one),
        ``failure``), ``fastest_at_target`` (per model, mode and hold, the cheapest run with
        ee_error_m ≤ 1e-4 m), ``exact`` (the reference file, or None, and each model's converged
        run against it: ``model_error_converged_m``) and ``exudyn``.
    """
    from flexrobot.build import ensure_built
    from flexrobot.robot.factories import model_for

    from flexrobot.studies.exact.references import torque_exact, torque_exact_path

    duration = TORQUE_BENCH_DURATION if duration is None else duration
    ladder = TORQUE_LADDER if ladder is None else ladder
    holds = TORQUE_HOLDS if holds is None else holds
    ladders = {"linear": ladder, "stiffened": TORQUE_STIFFENED_LADDER if stiffened_ladder is None
               else stiffened_ladder}
    load0 = _loadavg()
    exact = torque_exact()
    grid = np.arange(1, round(duration / 1e-2) + 1) * 1e-2
    models, paths, refs, ref_checks, converged = {}, {}, {}, {}, {}
    for name, (fmu, stiffening) in TORQUE_MODELS.items():
        if not ladders[name]:
            continue
        m = models[name] = model_for(*TORQUE_MODEL, stiffening=stiffening)
        paths[name] = ensure_built(fmu)
        refs[name] = torque_reference(m, duration)
        check = torque_reference(m, duration, rtol=TORQUE_CHECK_RTOL, atol=TORQUE_CHECK_RTOL * 0.1)
        ref_checks[name] = float(np.max(np.hypot(*(refs[name](grid) - check(grid)).T)))
        converged[name] = _exact_error(exact, m, 1e-2, refs[name](grid))
    jobs = []
    for name, lad in ladders.items():
        for method, T, max_step, rtol in lad:
            jobs.extend((name, "inprocess", method, T, max_step, rtol, hold) for hold in TORQUE_INPROCESS_HOLDS)
            jobs.extend((name, "fmu", method, T, max_step, rtol, hold) for hold in holds)
    times = {j: ([], []) for j in jobs}
    errors, model_errors, failures = {}, {}, {}
    ex_setup = _exudyn_setup() if exudyn else {"available": False, "reason": "not asked (--exudyn)"}
    ex_cpus: list = []
    for _ in range(max(1, repeats)):                     # interleaved: every job, then again
        if ex_setup["available"]:                        # Exudyn in the same rounds, under the same load
            cpu = _exudyn_once(ex_setup)
            if isinstance(cpu, dict):
                ex_setup = cpu
            else:
                ex_cpus.append(cpu)
        for job in jobs:
            name, mode, method, T, max_step, rtol, hold = job
            model = models[name]
            if failures.get(job):
                continue
            if mode == "fmu":
                cpu, wall, ee, failure = torque_fmu_run(paths[name], model, method, T, max_step, rtol, hold,
                                                        duration)
            else:
                cpu, wall, ee, failure = torque_inprocess_run(model, method, T, max_step, rtol, duration, hold)
            times[job][0].append(cpu)
            times[job][1].append(wall)
            failures[job] = failure
            if ee is not None:
                t = np.arange(1, len(ee) + 1) * T
                errors[job] = float(np.max(np.hypot(*(ee - refs[name](t)).T)))
                model_errors[job] = _exact_error(exact, model, T, ee)
    runs = []
    for job in jobs:
        name, mode, method, T, max_step, rtol, hold = job
        cpu, wall = times[job]
        row = {"mode": mode, "method": method, "T": T, "max_step": max_step, "rtol": rtol, "input_hold": hold,
               "model": name, "cpu_s_per_sim_s": statistics.median(cpu) / duration,
               "wall_s_per_sim_s": statistics.median(wall) / duration,
               "ee_error_m": errors.get(job), "model_error_m": model_errors.get(job),
               "failure": failures.get(job)}
        runs.append(row)
        if progress:
            progress(row)
    fastest_ok = {}
    for key in sorted({(r["model"], r["mode"], r["input_hold"]) for r in runs}):
        ok = [r for r in runs if (r["model"], r["mode"], r["input_hold"]) == key and r["ee_error_m"] is not None
              and r["ee_error_m"] <= TORQUE_TARGET_M]
        label = f"{key[1]}/{key[2]}" if key[0] == "linear" else f"{key[0]}/{key[1]}/{key[2]}"
        fastest_ok[label] = min(ok, key=lambda r: r["cpu_s_per_sim_s"]) if ok else None
    lin = models.get("linear") or next(iter(models.values()))
    return {
        "case": "torque", "model": "chen1993 n5 interleaved", "fmu": TORQUE_FMU, "kernel": lin.kernel,
        "fmu_stiffened": TORQUE_FMU_STIFFENED if "stiffened" in models else None,
        "duration_s": duration, "repeats": max(1, repeats), "loadavg_before": load0,
        "reference": {"method": "DOP853, continuous input, restarted at t = 2 s", "rtol": TORQUE_REF_RTOL,
                      "atol": TORQUE_REF_ATOL, "reference_check_m": ref_checks.get("linear"),
                      "reference_check_stiffened_m": ref_checks.get("stiffened"),
                      "check_rtol": TORQUE_CHECK_RTOL},
        "exact": {"path": exact["path"] if exact else None,
                  "missing": None if exact else f"{torque_exact_path()} (absent in this install)",
                  "what": "Exudyn ANCF, 32 elements per arm, EA = 1e9 N (flexrobot.studies.exact.make_reference); "
                          "model_error_m: max end-effector distance over the common 10 ms samples",
                  "model_error_converged_m": converged},
        "runs": runs, "target_m": TORQUE_TARGET_M, "fastest_at_target": fastest_ok,
        "exudyn": _exudyn_result(ex_setup, ex_cpus) if ex_setup["available"] else ex_setup,
        "loadavg_after": _loadavg(),
    }


def _fmt_torque_row(r) -> str:
    err = f"{r['ee_error_m']:.2e}" if r.get("ee_error_m") is not None else "failed"
    merr = f"{r['model_error_m']:.2e}" if r.get("model_error_m") is not None else "-"
    wall = r.get("wall_s_per_sim_s")
    return (f"{r.get('model', '-'):9s} {r['mode']:9s} {r.get('input_hold', '-'):5s} {r['method']:13s} {r['T']:>7g} "
            f"{r['max_step']:>8g} {r['cpu_s_per_sim_s']:9.4f} {wall if wall is not None else float('nan'):9.4f} "
            f"{err:>10s} {merr:>11s}" + (f"  ({r['failure']})" if r.get("failure") else ""))


def format_torque_table(result) -> str:
    """The torque bench as a text table (CPU and wall s per simulated s, end-effector error)."""
    lines = [f"torque case, {result['model']} ({result['kernel']} kernel), {result['duration_s']:g} s; "
             f"medians of {result['repeats']} interleaved repeats; load average before {result['loadavg_before']}, "
             f"after {result['loadavg_after']}",
             f"reference: {result['reference']['method']}, rtol {result['reference']['rtol']:g}; against rtol "
             f"{result['reference']['check_rtol']:g}: " + ", ".join(
                 f"{k} {v:.1e} m" for k, v in (("linear", result["reference"]["reference_check_m"]),
                                              ("stiffened", result["reference"].get("reference_check_stiffened_m")))
                 if v is not None),
             "ee_err_m: against the same model's converged run (integration and hold error); model_err_m: against "
             "the geometrically exact reference, " + (
                 f"{result['exact']['path']} (" + ", ".join(
                     f"converged {k} model {v:.2e} m" for k, v in result["exact"]["model_error_converged_m"].items()
                     if v is not None) + ")" if result.get("exact", {}).get("path")
                 else f"none: {result.get('exact', {}).get('missing')}"),
             f"{'model':9s} {'mode':9s} {'hold':5s} {'method':13s} {'T':>7s} {'max_step':>8s} {'cpu s/s':>9s} "
             f"{'wall s/s':>9s} {'ee_err_m':>10s} {'model_err_m':>11s}"]
    lines += [_fmt_torque_row(r) for r in result["runs"]]
    ex = result.get("exudyn") or {}
    lines += [_fmt_torque_row({**r, "input_hold": "-", "wall_s_per_sim_s": None}) for r in ex.get("runs", [])]
    if not ex.get("available"):
        lines.append(f"exudyn: not run ({ex.get('reason')})")
    lines.append("")
    for key, r in result["fastest_at_target"].items():
        lines.append(f"cheapest with ee error <= {result['target_m']:g} m, {key}: "
                     + (_fmt_torque_row(r) if r else "none"))
    return "\n".join(lines)


def main(argv=None) -> int:
    from flexrobot.runner.cli import PlainHelpFormatter
    p = argparse.ArgumentParser(prog="flexrobot bench plant", description=__doc__.split("\n\n")[0], formatter_class=PlainHelpFormatter)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="fewer integrator configurations")
    p.add_argument("--repeats", "--repeat", dest="repeat", type=int, default=None,
                   help="runs per configuration (median time; default 1, --case torque: 3 interleaved); "
                        "--repeat is an old alias")
    p.add_argument("--case", choices=("torque", "models"), default=None,
                   help="torque: issue 14's side-by-side bench (FMU and in-process over an integrator "
                        "ladder, CPU s per simulated s against the end-effector error and the model error "
                        "against the exact reference); models: rigid arms, linear elastic and stiffened, "
                        "right-hand-side cost and model error on the torque case")
    p.add_argument("--exudyn", action="store_true",
                   help="with --case torque: add the Exudyn row (flexrobot.studies.exact.exudyn_planar)")
    ns = p.parse_args(argv)
    if ns.case == "models":
        from flexrobot.studies.exact import models_bench
        result = models_bench.run(repeats=7 if ns.repeat is None else ns.repeat)
        print(json.dumps(result, allow_nan=False) if ns.json else models_bench.format_table(result))
        return 0
    if ns.case == "torque":
        progress = None if ns.json else (lambda r: print(_fmt_torque_row(r), file=sys.stderr, flush=True))
        quick = dict(ladder=TORQUE_QUICK_LADDER, stiffened_ladder=TORQUE_QUICK_STIFFENED_LADDER) if ns.quick else {}
        result = torque_bench(repeats=3 if ns.repeat is None else ns.repeat, exudyn=ns.exudyn, progress=progress,
                              **quick)
        print(json.dumps(result, allow_nan=False) if ns.json else format_torque_table(result))
        return 0
    if ns.exudyn:
        p.error("--exudyn needs --case torque")
    ns.repeat = 1 if ns.repeat is None else ns.repeat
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
