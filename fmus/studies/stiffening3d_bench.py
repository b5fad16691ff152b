"""Cost of the 3-D chain's geometric-stiffening option: right-hand-side time with
``stiffening="foreshortening"`` against the linear (paper) model, per case, as a table.

    python -m flexrobot.studies.stiffening3d_bench [--repeats 7] [--calls 200]

Medians of interleaved repeats (linear, stiffened, linear, …), CPU time beside wall time, and
the load average, so that a busy host shows. Timings only, no assertions.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np

from flexrobot.robot3d.model import ChainModel
from flexrobot.robot3d.prescribed import SpinUp
from flexrobot.robot3d.presets import preset3d
from flexrobot.robot3d.spec import Chain3D, FlexibleBody3D, Hinge3D, RigidBody3D


def _stiffened(ch):
    return dataclasses.replace(ch, bodies=tuple(
        dataclasses.replace(b, stiffening="foreshortening") if isinstance(b, FlexibleBody3D) else b
        for b in ch.bodies))


def cases():
    """(name, linear model, stiffened model, state, input, t) of the benchmark cases."""
    out = []
    beam = FlexibleBody3D("beam", 10.0, 1.2, 14000.0, 14000.0, modes_y=5, modes_z=0, family="clamped-free")
    ch = Chain3D("spinup", (RigidBody3D("hub", 1.0, second_moments=(1, 1, 1)), beam), (Hinge3D("z"),))
    kw = dict(locked=["Vx", "Vy", "Vz", "wx", "wy", "wz"], prescribed={"theta2_z_dot": SpinUp(6.0, 15.0)})
    out.append(("spin-up beam, 5 functions", ChainModel(ch, **kw), ChainModel(_stiffened(ch), **kw)))
    for kwp in (dict(name="chen1993", hinges="spatial"), dict(name="chen1993", hinges="spatial", theory="timoshenko",
                                                              torsion=1)):
        ch = preset3d(**kwp)
        out.append((f"{ch.name} {kwp.get('theory', 'euler-bernoulli')}", ChainModel(ch), ChainModel(_stiffened(ch))))
    res = []
    rng = np.random.default_rng(0)
    for name, a, b in out:
        x = a.impose(1.0, a.x0() + 1e-2 * rng.standard_normal(a.nx))
        res.append((name, a, b, x, np.zeros(a.nu), 1.0))
    return res


def run(repeats: int = 7, calls: int = 200) -> list:
    """Median CPU and wall time per right-hand side [µs] of both models, per case; prints a table."""
    rows = []
    for name, a, b, x, u, t in cases():
        tc = {0: [], 1: []}
        tw = {0: [], 1: []}
        for _ in range(repeats):
            for k, m in enumerate((a, b)):
                c0, w0 = time.process_time(), time.perf_counter()
                for _ in range(calls):
                    m.derivatives(t, x, u)
                tc[k].append((time.process_time() - c0) / calls * 1e6)
                tw[k].append((time.perf_counter() - w0) / calls * 1e6)
        r = dict(case=name, nv=a.nv, lin_cpu=float(np.median(tc[0])), st_cpu=float(np.median(tc[1])),
                 lin_wall=float(np.median(tw[0])), st_wall=float(np.median(tw[1])))
        r["ratio_cpu"] = r["st_cpu"] / r["lin_cpu"]
        rows.append(r)
    la = os.getloadavg()
    print(f"RHS time per call, median of {repeats} interleaved repeats of {calls} calls; "
          f"load average {la[0]:.2f} {la[1]:.2f} {la[2]:.2f} on {os.cpu_count()} CPUs")
    print(f"{'case':<38} {'nv':>3} {'linear CPU/wall [us]':>21} {'stiffened CPU/wall [us]':>24} {'ratio (CPU)':>11}")
    for r in rows:
        print(f"{r['case']:<38} {r['nv']:3d} {r['lin_cpu']:10.0f} /{r['lin_wall']:9.0f} {r['st_cpu']:12.0f} /"
              f"{r['st_wall']:10.0f} {r['ratio_cpu']:11.3f}")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--calls", type=int, default=200)
    a = ap.parse_args(argv)
    run(a.repeats, a.calls)


if __name__ == "__main__":
    main()
