"""``flexrobot bench plant3d [--json] [--quick] [--duration S]``: cost of the 3-D chain model.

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
"""

from __future__ import annotations

import argparse
import json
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


def main(argv=None) -> int:
    from flexrobot.runner.cli import PlainHelpFormatter
    ap = argparse.ArgumentParser(prog="flexrobot bench plant3d", description=__doc__.split("\n")[0], formatter_class=PlainHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--quick", action="store_true", help="1 s runs")
    ap.add_argument("--duration", type=float, default=None, help="run length, s (default 4; --quick: 1)")
    ap.add_argument("--timoshenko-runs", action="store_true", help="also time runs of the Timoshenko variants "
                                                                   "(very stiff: slow)")
    a = ap.parse_args(argv)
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
