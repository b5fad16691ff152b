"""``python -m flexrobot.studies.plant_overhead [--repeats R] [--steps N]``: what the planar plant
FMU's adapter costs per step beyond the compiled dynamics.

The plant adapter (:class:`flexrobot.plant.plant_fmu.PlantFmu`) is instantiated in-process with
the docking scenes' settings (chen1993, 5 modes per arm, DOP853-fixed, one 1 ms sub-step per
1 ms communication step, inputs at zero) and stepped through ``do_step``, the call the FMI
export layer makes for ``fmi2DoStep``: the input gather, the non-finite input check, the
stepper, the outputs (``_publish``). Beside it, interleaved, the compiled whole step alone
(``PlanarKernel.whole_step`` of the same step). Their difference is the adapter's per-step
overhead; the FMI layer's ``fmi2SetReal`` / ``fmi2GetReal`` come on top and are measured per
call by ``flexrobot bench budget SCENE`` (columns ``set µs``, ``get µs``). CPU time, medians of
``--repeats`` interleaved repeats of ``--steps`` steps, BLAS single-threaded, load average
printed. Nothing here asserts a timing.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

__all__ = ["main"]


def main(argv=None) -> int:
    """Measure and print the table.

    Parameters
    ----------
    argv : list of str, optional
        The command line (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status.
    """
    ap = argparse.ArgumentParser(prog="python -m flexrobot.studies.plant_overhead",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--steps", type=int, default=1000)
    a = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    from flexrobot.fmi import instantiate
    from flexrobot.plant.plant_fmu import PlantFmu

    constants = PlantFmu.resolve_constants({"preset": "chen1993", "modes": 5, "family": "interleaved"})
    s = instantiate(PlantFmu, constants, instance_name="plant")
    s.method, s.max_step = "DOP853-fixed", 1e-3
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    if s.failure is not None:
        raise SystemExit(f"plant_overhead: the plant did not initialize: {s.failure}")
    kern = s.model._kernel
    if kern is None:
        raise SystemExit("plant_overhead: the plant runs on the numpy model (no compiled kernel to compare with)")
    x, u, h = s.stepper.x.copy(), s._input_vector(), 1e-3
    t = 0.0
    full, alone = [], []
    with threadpool_limits(1):
        for _ in range(a.repeats):
            c = time.process_time()
            for _ in range(a.steps):
                if not s.do_step(t, h):
                    raise SystemExit(f"plant_overhead: do_step failed at t = {t}: {s.failure}")
                t += h
            full.append((time.process_time() - c) / a.steps * 1e6)
            c = time.process_time()
            for _ in range(a.steps):
                kern.whole_step("DOP853-fixed", 0.0, x, h, 1, u)
            alone.append((time.process_time() - c) / a.steps * 1e6)
    d, w = statistics.median(full), statistics.median(alone)
    print(f"planar plant adapter, chen1993 N = 16, DOP853-fixed 1 ms; medians of {a.repeats} interleaved "
          f"repeats of {a.steps} steps; load average {os.getloadavg()[0]:.2f}")
    print(f"  do_step                      {d:7.1f} µs CPU")
    print(f"  compiled whole step alone    {w:7.1f} µs CPU")
    print(f"  adapter overhead per step    {d - w:7.1f} µs CPU  (plus fmi2SetReal / fmi2GetReal: flexrobot bench budget)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
