"""Right-hand-side cost of the foreshortening option (numpy path), as a table.

    python -m flexrobot.studies.exact.bench_rhs [--calls 2000] [--repeats 7] [--modes 5]

Interleaved repeats of ``RobotModel.derivatives`` for the paper's model and the stiffened one
(chen1993 preset); medians of the per-call CPU and wall time, their ratio, the load average.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from ...robot.model import RobotModel
from ...robot.presets import preset


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--modes", type=int, default=5)
    a = ap.parse_args(argv)
    p = preset("chen1993", modes=a.modes)
    models = {s: RobotModel(p, stiffening=s) for s in ("none", "foreshortening")}
    n = models["none"].n
    x = np.concatenate([models["none"].q0, np.linspace(-0.1, 0.1, n)])
    u = np.zeros(len(models["none"].input_names))
    cpu = {s: [] for s in models}
    wall = {s: [] for s in models}
    for _ in range(a.repeats):
        for s, m in models.items():
            c0, w0 = time.process_time(), time.perf_counter()
            for _ in range(a.calls):
                m.derivatives(0.0, x, u)
            cpu[s].append((time.process_time() - c0) / a.calls)
            wall[s].append((time.perf_counter() - w0) / a.calls)
    print(f"chen1993, {a.modes} modes per arm, {a.repeats} interleaved repeats of {a.calls} calls; "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'stiffening':<16}{'CPU/call [us]':>15}{'wall/call [us]':>16}")
    for s in models:
        print(f"{s:<16}{np.median(cpu[s]) * 1e6:>15.1f}{np.median(wall[s]) * 1e6:>16.1f}")
    print(f"{'ratio':<16}{np.median(cpu['foreshortening']) / np.median(cpu['none']):>15.2f}"
          f"{np.median(wall['foreshortening']) / np.median(wall['none']):>16.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
