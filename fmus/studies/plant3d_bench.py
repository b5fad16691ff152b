"""``flexrobot bench plant3d [--json] [--quick] [--duration S] [--kernel] [--budget S]``: cost of the 3-D chain model.

"Model only what a scene needs": for the chen1993 robot as a 3-D chain (3 functions per bending
field, spatial hinges, quaternion base) in four variants — Euler–Bernoulli or Timoshenko, torsion
off or on (2 functions) — the command reports

1. ``rhs_us``: median µs of one right-hand-side evaluation (kinematics, M, h, E u, K q_e,
   Cholesky solve, q̇ = B v) at the benchmark state;
2. for a 4 s free run (zero input) from the benchmark state: wall time and the largest
   end-effector position error against a tight reference, for a few integrators. Stiffness
   grows with the model: torsion adds ~500 rad/s, Timoshenko shear ~10⁵ rad/s, so the explicit
   DOP853 is shown where it is affordable and Radau/BDF (with the model's approximate
   Jacobian [[0, B], [−M⁻¹K, 0]]) where it is not (``skipped`` rows say why);
3. the planar-equivalent configuration (planar hinges, Euler–Bernoulli, torsion off, no
   out-of-plane functions) against the planar plant :class:`flexrobot.robot.model.RobotModel`
   with the same functions: RHS cost ratio and 4 s run cost ratio, with the largest
   end-effector difference between the two (they are the same physics).

Benchmark state: the preset's initial configuration (paper 2, Eq. 72) at rest with every
elastic coordinate 1e-3 (Timoshenko: u coordinates 1e-3, ψ statically condensed from them, so
that the shear modes start at rest). Reference: DOP853 at rtol 1e-12 (Euler–Bernoulli, torsion off and on)
or Radau at rtol 1e-10 (Timoshenko). Nothing here asserts timings; it is a command, not a test.

``--kernel`` prints instead the numpy reference beside the compiled kernel
(:mod:`flexrobot.kernel.chain3d`) on the docking-3d plant and its rigid tracker model, CPU and
wall µs per call, medians of interleaved rounds, with the load average (:func:`kernel_bench`);
``--budget S`` the per-sample CPU budget of ``docking-3d`` run in-process for S simulated
seconds, by a sampling profiler (:func:`budget`).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
import timeit

import numpy as np
from scipy.integrate import solve_ivp

MODES = 3
ELASTIC0 = 1e-3


def _median_us(fn, number=50, repeat=5):
    return statistics.median(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def _variants(quick):
    return [("euler-bernoulli", 0), ("euler-bernoulli", 2), ("timoshenko", 0), ("timoshenko", 2)]


def _chain_model(theory, torsion, hinges="spatial", modes_z=None):
    from flexrobot.robot.presets import preset
    from flexrobot.robot3d.model import ChainModel
    from flexrobot.robot3d.presets import chain_from_planar

    p = preset("chen1993", modes=MODES)
    ch = chain_from_planar(p, theory=theory, torsion=torsion, hinges=hinges, attitude="quaternion", modes_z=modes_z)
    if theory == "timoshenko":
        import dataclasses

        from flexrobot.robot3d.spec import FlexibleBody3D
        ch = dataclasses.replace(ch, bodies=tuple(dataclasses.replace(b, family="legendre")
                                                  if isinstance(b, FlexibleBody3D) else b for b in ch.bodies))
    return p, ChainModel(ch)


def _state(p, m):
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot3d.presets import planar_state

    pm = RobotModel(p)
    q = pm.q0.copy()
    q[6:] = 0.0
    x = planar_state(m, p, q, np.zeros(pm.n)) if m.chain.hinges[0].axes == "z" else None
    if x is None:                                  # spatial hinges: first rotation of each hinge is z
        from flexrobot.robot3d.model import ChainModel
        from flexrobot.robot3d.presets import chain_from_planar
        mp = ChainModel(chain_from_planar(p, hinges="planar", attitude="quaternion"))
        xp = planar_state(mp, p, q, np.zeros(pm.n))
        x = np.concatenate([m.q0, np.zeros(m.nv)])
        x[:7] = xp[:7]
        for k in range(3):
            x[m.hq[k].start] = xp[mp.hq[k].start]
    for i, s in m.eq.items():
        x[s] = ELASTIC0
        fd = m.flex[i]
        if fd.body.timoshenko:
            # ψ statically condensed from u (no initial shear transient at ~1e5 rad/s)
            K = fd.stiffness()
            qe = x[s].copy()
            ps = np.r_[np.arange(fd.sl["py"].start, fd.sl["py"].stop), np.arange(fd.sl["pz"].start, fd.sl["pz"].stop)]
            us = np.setdiff1d(np.arange(fd.n), ps)
            qe[ps] = -np.linalg.solve(K[np.ix_(ps, ps)], K[np.ix_(ps, us)] @ qe[us])
            x[s] = qe
    return x


def _run(m, x0, duration, method, rtol, atol=1e-12):
    u = np.zeros(m.nu)
    ts = np.linspace(0.0, duration, 41)
    t0 = time.perf_counter()
    kw = {"jac": lambda t, x: m.jacobian(t, x, u)} if method in ("Radau", "BDF") else {}
    sol = solve_ivp(lambda t, x: m.derivatives(t, x, u), (0.0, duration), x0, method=method, rtol=rtol, atol=atol,
                    t_eval=ts, **kw)
    wall = time.perf_counter() - t0
    ee = np.array([m.end_effector(sol.y[:m.nq, k])[0] for k in range(sol.y.shape[1])])
    return wall, ee, sol.nfev, sol.success


def bench(quick=False, duration=4.0, timoshenko_runs=False):
    rows = []
    for theory, torsion in _variants(quick):
        p, m = _chain_model(theory, torsion)
        x0 = _state(p, m)
        u = np.zeros(m.nu)
        rhs = _median_us(lambda: m.derivatives(0.0, x0, u))
        stiff = theory == "timoshenko"
        if stiff and not timoshenko_runs:
            rows.append(dict(theory=theory, torsion=torsion, nq=m.nq, nv=m.nv, rhs_us=round(rhs, 1), reference="-",
                             runs=[dict(method="Radau/BDF", rtol=1e-6, skipped=(
                                 "not run by default: with the chen1993 tube (shear modes ~1e5 rad/s) Radau at "
                                 "rtol 1e-6 took 3713 steps (~5e-7 s each, 13 s wall) for 0.002 s here; pass "
                                 "--timoshenko-runs"))]))
            continue
        ref_cfg = ("Radau", 1e-10) if stiff else ("DOP853", 1e-12)
        _, ref, _, _ = _run(m, x0, duration, *ref_cfg)
        configs = [("Radau", 1e-6), ("BDF", 1e-6)] if stiff else [("DOP853", 1e-6), ("DOP853", 1e-8), ("Radau", 1e-6)]
        runs = []
        for method, rtol in configs:
            wall, ee, nfev, ok = _run(m, x0, duration, method, rtol)
            err = float(np.max(np.linalg.norm(ee - ref, axis=1))) if ok else float("nan")
            runs.append(dict(method=method, rtol=rtol, wall_s=round(wall, 3), nfev=int(nfev), ee_error_m=err))
        if stiff:
            runs.append(dict(method="DOP853", rtol=1e-8, skipped="explicit: shear modes ~1e5 rad/s need ~1e5 "
                                                                 "steps per second"))
        rows.append(dict(theory=theory, torsion=torsion, nq=m.nq, nv=m.nv, rhs_us=round(rhs, 1),
                         reference=f"{ref_cfg[0]} rtol {ref_cfg[1]:g}", runs=runs))
    # planar-equivalent configuration against the planar plant
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot3d.presets import planar_state

    p, m = _chain_model("euler-bernoulli", 0, hinges="planar", modes_z=0)
    pm = RobotModel(p)
    q = pm.q0.copy()
    q[6:] = ELASTIC0
    xp = np.concatenate([q, np.zeros(pm.n)])
    x3 = planar_state(m, p, q, np.zeros(pm.n))
    F = np.zeros(len(pm.input_names))
    u = np.zeros(m.nu)
    rhs3 = _median_us(lambda: m.derivatives(0.0, x3, u))
    rhs2 = _median_us(lambda: pm.derivatives(0.0, xp, F), number=200)
    ts = np.linspace(0.0, duration, 41)
    t0 = time.perf_counter()
    s2 = solve_ivp(lambda t, x: pm.derivatives(t, x, F), (0, duration), xp, method="DOP853", rtol=1e-8, atol=1e-10,
                   t_eval=ts)
    w2 = time.perf_counter() - t0
    t0 = time.perf_counter()
    s3 = solve_ivp(lambda t, x: m.derivatives(t, x, u), (0, duration), x3, method="DOP853", rtol=1e-8, atol=1e-10,
                   t_eval=ts)
    w3 = time.perf_counter() - t0
    d = max(float(np.linalg.norm(pm.end_effector(s2.y[:pm.n, k])[:2] - m.end_effector(s3.y[:m.nq, k])[0][:2]))
            for k in range(len(ts)))
    planar = dict(rhs_us_3d=round(rhs3, 1), rhs_us_planar=round(rhs2, 1), rhs_ratio=round(rhs3 / rhs2, 2),
                  run_s_3d=round(w3, 3), run_s_planar=round(w2, 3), run_ratio=round(w3 / w2, 2),
                  nfev_3d=int(s3.nfev), nfev_planar=int(s2.nfev), max_ee_difference_m=d)
    return dict(preset="chen1993", modes=MODES, duration_s=duration, variants=rows, planar_equivalent=planar)


# ------------------------------------------------------------------------------------------
# the compiled kernel beside numpy (flexrobot.kernel.chain3d)
# ------------------------------------------------------------------------------------------
def _interleaved(fns: dict, number: int, repeat: int) -> dict:
    """{name: (CPU µs, wall µs)}: medians over ``repeat`` interleaved rounds of ``number`` calls."""
    cpu = {k: [] for k in fns}
    wall = {k: [] for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            n = number[k] if isinstance(number, dict) else number
            c0, w0 = time.process_time(), time.perf_counter()
            for _ in range(n):
                fn()
            cpu[k].append((time.process_time() - c0) / n * 1e6)
            wall[k].append((time.perf_counter() - w0) / n * 1e6)
    return {k: (statistics.median(cpu[k]), statistics.median(wall[k])) for k in fns}


def kernel_bench(repeat: int = 5) -> dict:
    """numpy reference against the compiled kernel on the docking-3d plant (chen1993, 5
    functions per field, interleaved family, spatial hinges, quaternion base) and its rigid
    tracker model: µs per call of the right-hand side, M and h, the plant outputs, the
    end-effector kinematics and a DOP853-fixed step of 1 ms, CPU and wall, medians of
    ``repeat`` interleaved rounds (BLAS limited to one thread), with the load average.

    Parameters
    ----------
    repeat : int
        Interleaved rounds.

    Returns
    -------
    dict
        ``rows`` [{model, what, numpy_cpu_us, numpy_wall_us, compiled_cpu_us, compiled_wall_us,
        ratio}], ``load_average`` (before, after), ``kernel`` (chain3d status).
    """
    import scipy.linalg  # noqa: F401  -- scipy's wheels carry their own OpenBLAS: load it before the limit
    from threadpoolctl import threadpool_limits

    from flexrobot.kernel import chain3d
    from flexrobot.numerics.integrator import Stepper
    from flexrobot.robot3d.factories import docking3d_models

    load0 = os.getloadavg()
    plant, x0, rigid = docking3d_models()
    rows = []
    rng = np.random.default_rng(0)
    with threadpool_limits(limits=1, user_api="blas"):
        for label, comp in (("docking-3d plant", plant), ("tracker3d rigid model", rigid)):
            if comp.kernel != "compiled":
                return {"rows": [], "load_average": [load0, os.getloadavg()], "kernel": chain3d.status()}
            ref = comp.reference()
            x = (x0 if comp is plant else np.concatenate([comp.q0, np.zeros(comp.nv)])).copy()
            x[comp.nq:] = 0.1 * rng.standard_normal(comp.nv)
            q, v = x[:comp.nq], x[comp.nq:]
            u = rng.standard_normal(comp.nu)
            cases = {"rhs": lambda m: (lambda: m.derivatives(0.0, x, u)),
                     "mass_and_h": lambda m: (lambda: m.mass_and_h(q, v)),
                     "ee_kinematics": lambda m: (lambda: m.ee_kinematics(q, v))}
            if comp is plant:
                cases["outputs"] = lambda m: (lambda: m.outputs(0.0, x, u))

                def step_of(m):
                    st = Stepper(m.derivatives, method="DOP853-fixed", max_step=1e-3, whole_step=m.whole_step)

                    def one():
                        st.reset(0.0, x)
                        st.step(1e-3, u)
                    return one
                cases["DOP853-fixed step, 1 ms"] = step_of
            for what, make in cases.items():
                fns = {"numpy": make(ref), "compiled": make(comp)}
                slow = what.startswith("DOP853")
                res = _interleaved(fns, {"numpy": 3 if slow else 40, "compiled": 40 if slow else 400}, repeat)
                rows.append(dict(model=label, what=what, numpy_cpu_us=round(res["numpy"][0], 1),
                                 numpy_wall_us=round(res["numpy"][1], 1), compiled_cpu_us=round(res["compiled"][0], 2),
                                 compiled_wall_us=round(res["compiled"][1], 2),
                                 ratio=round(res["numpy"][0] / res["compiled"][0], 1)))
    return {"rows": rows, "load_average": [list(load0), list(os.getloadavg())], "kernel": chain3d.status()}


#: budget categories, from the innermost matching frame outwards (co_qualname or (file, name))
_BUDGET_RULES = (
    ("out-of-plane law", lambda f, c: c.co_qualname == "OutOfPlaneVibration.step"),
    ("in-plane law", lambda f, c: c.co_qualname == "InPlaneVibration.step"),
    ("tracker3d", lambda f, c: c.co_qualname == "LiapunovTracker3D.step"),
    ("plant", lambda f, c: c.co_name == "_do_step" and f.endswith(os.path.join("fmi", "continuous.py"))),
    ("FMI, adapters and master", lambda f, c: c.co_name == "run" and f.endswith(os.path.join("runner", "algorithm.py"))),
)


def _category(frame) -> str:
    fr = frame
    while fr is not None:                      # innermost first: the first frame a rule names
        code = fr.f_code
        for name, rule in _BUDGET_RULES:
            if rule(code.co_filename, code):
                return name
        fr = fr.f_back
    return "start-up, build check and teardown"


def budget(stop: float = 1.0, scene: str = "docking-3d", interval: float = 1e-3) -> dict:
    """The per-sample CPU budget of a scene run in-process, by a sampling profiler: every
    ``interval`` s of process CPU time (``ITIMER_PROF``; the kernel rounds it up to its scheduler
    tick, so each sample is weighted by total CPU / samples) the Python stack is attributed to the
    plant's step, the in-plane law, the out-of-plane law, tracker3d, or FMI, adapters and the
    master (the rest of the stepping loop); start-up and teardown are counted apart. Unlike
    cProfile it adds no per-call cost, so the split is that of a normal run. Linux/macOS only.

    Parameters
    ----------
    stop : float
        Simulated time, s.
    scene : str
        The scene (``docking-3d``).
    interval : float
        Sampling interval of CPU time, s.

    Returns
    -------
    dict
        ``per_sample_ms`` {category: ms of CPU per 1 ms sample}, ``total_cpu_s``, ``wall_s``,
        ``samples``, ``load_average``.
    """
    import collections
    import signal

    import scipy.linalg  # noqa: F401  -- scipy's wheels carry their own OpenBLAS: load it before the limit
    from threadpoolctl import threadpool_limits

    from flexrobot import app
    from flexrobot.runner import run_scene

    app.install()
    counts = collections.Counter()

    def on_tick(sig, frame):
        counts[_category(frame)] += 1

    load0 = os.getloadavg()
    old = signal.signal(signal.SIGPROF, on_tick)
    c0, w0 = time.process_time(), time.perf_counter()
    signal.setitimer(signal.ITIMER_PROF, interval, interval)
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            res = run_scene(scene, stop=stop)
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0.0, 0.0)
        signal.signal(signal.SIGPROF, old)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    n = int(round(stop / 1e-3))
    total = sum(counts.values())
    # the profiling timer advances with the scheduler's tick (4 ms at HZ = 250, whatever the
    # interval asked for): each tick stands for total CPU / ticks
    tick = cpu / max(total, 1)
    per = {k: round(counts[k] * tick / n * 1e3, 3) for k, _ in _BUDGET_RULES}
    loop = sum(per.values())
    return {"scene": scene, "stop_s": stop, "steps": n, "status": getattr(res, "status", None),
            "per_sample_ms": per, "stepping_loop_ms_per_sample": round(loop, 3),
            "start_up_and_teardown_s": round(counts["start-up, build check and teardown"] * tick, 3),
            "total_cpu_s": round(cpu, 3), "wall_s": round(wall, 3), "ticks": total, "tick_ms": round(tick * 1e3, 3),
            "load_average": [list(load0), list(os.getloadavg())]}


def main(argv=None) -> int:
    from flexrobot.runner.cli import PlainHelpFormatter
    ap = argparse.ArgumentParser(prog="flexrobot bench plant3d", description=__doc__.split("\n")[0], formatter_class=PlainHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--quick", action="store_true", help="1 s runs")
    ap.add_argument("--duration", type=float, default=None, help="run length, s (default 4; --quick: 1)")
    ap.add_argument("--timoshenko-runs", action="store_true", help="also time runs of the Timoshenko variants "
                                                                   "(very stiff: slow)")
    ap.add_argument("--kernel", action="store_true", help="only the numpy-vs-compiled kernel table (RHS, M and h, "
                                                           "outputs, end-effector kinematics, a 1 ms step)")
    ap.add_argument("--budget", type=float, default=None, metavar="S",
                    help="only the per-sample CPU budget of docking-3d run in-process for S simulated seconds "
                         "(sampling profiler)")
    a = ap.parse_args(argv)
    if a.kernel or a.budget is not None:
        res = {}
        if a.kernel:
            res["kernel"] = kernel_bench()
        if a.budget is not None:
            res["budget"] = budget(a.budget)
        if a.json:
            print(json.dumps(res, indent=2))
            return 0
        if "kernel" in res:
            k = res["kernel"]
            print(f"3-D chain kernel ({'compiled' if k['kernel']['compiled'] else 'unavailable: ' + str(k['kernel']['reason'])}),"
                  f" us per call, medians of interleaved rounds, BLAS 1 thread; load average "
                  f"{k['load_average'][0][0]:.2f} -> {k['load_average'][1][0]:.2f}")
            print(f"  {'model':22s} {'call':24s} {'numpy CPU':>10s} {'wall':>9s} {'compiled CPU':>13s} {'wall':>9s} "
                  f"{'ratio':>6s}")
            for r in k["rows"]:
                print(f"  {r['model']:22s} {r['what']:24s} {r['numpy_cpu_us']:10.1f} {r['numpy_wall_us']:9.1f} "
                      f"{r['compiled_cpu_us']:13.2f} {r['compiled_wall_us']:9.2f} {r['ratio']:6.1f}")
        if "budget" in res:
            b = res["budget"]
            print(f"\n{b['scene']}, {b['stop_s']:g} s in-process ({b['steps']} samples): CPU per 1 ms sample "
                  f"(sampling profiler); load average {b['load_average'][0][0]:.2f} -> {b['load_average'][1][0]:.2f}")
            for k, ms in b["per_sample_ms"].items():
                print(f"  {k:28s} {ms:7.3f} ms")
            print(f"  {'stepping loop':28s} {b['stepping_loop_ms_per_sample']:7.3f} ms; start-up and teardown "
                  f"{b['start_up_and_teardown_s']:.2f} s; total CPU {b['total_cpu_s']:.2f} s, wall {b['wall_s']:.2f} s")
        return 0
    duration = a.duration if a.duration is not None else (1.0 if a.quick else 4.0)
    res = bench(quick=a.quick, duration=duration, timoshenko_runs=a.timoshenko_runs)
    if a.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"3-D chain, chen1993, {MODES} functions per bending field, spatial hinges, quaternion base; "
          f"{duration:g} s free runs")
    for r in res["variants"]:
        print(f"\n{r['theory']}, torsion {'off' if not r['torsion'] else str(r['torsion']) + ' functions'}: "
              f"nq={r['nq']} nv={r['nv']}, RHS {r['rhs_us']:.0f} us (reference {r['reference']})")
        for run in r["runs"]:
            if "skipped" in run:
                print(f"  {run['method']:7s} rtol {run['rtol']:<6g} skipped: {run['skipped']}")
            else:
                print(f"  {run['method']:7s} rtol {run['rtol']:<6g} {run['wall_s']:8.2f} s  nfev {run['nfev']:7d}  "
                      f"ee error {run['ee_error_m']:.2e} m")
    pe = res["planar_equivalent"]
    print(f"\nplanar-equivalent 3-D configuration vs planar plant: RHS {pe['rhs_us_3d']:.0f} us vs "
          f"{pe['rhs_us_planar']:.0f} us (x{pe['rhs_ratio']}); {duration:g} s DOP853 rtol 1e-8 run "
          f"{pe['run_s_3d']:.2f} s vs {pe['run_s_planar']:.2f} s (x{pe['run_ratio']}); "
          f"largest end-effector difference {pe['max_ee_difference_m']:.2e} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
