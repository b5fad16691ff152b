"""``python -m flexrobot.studies.plant_overhead [--repeats R] [--steps N] [--fmu [FMU ...]]``: what
the planar plant FMU costs per step beyond the compiled dynamics.

In-process (always): the plant adapter (:class:`flexrobot.plant.plant_fmu.PlantFmu`) is
instantiated with the docking scenes' settings (chen1993, 5 modes per arm, DOP853-fixed, one
1 ms sub-step per 1 ms communication step, inputs at zero) and stepped through ``do_step``, the
call the FMI export layer makes for ``fmi2DoStep``: the input gather, the non-finite input
check, the stepper, the outputs (``_publish``). Beside it, interleaved, the compiled whole step
alone (``PlanarKernel.whole_step`` of the same step). Their difference is the adapter's
per-step overhead.

``--fmu``: the built FMU as a C master drives it (the docking plant, built first if stale, or
the FMUs named; several are compared in one process): ``fmi2DoStep``, ``fmi2SetReal`` of its
16 inputs and ``fmi2GetReal`` of the 54 outputs the docking scenes connect (q, q̇, q̈ and the
tip deflections), each through ctypes with prepared arrays, fmpy only loading the binary.
fmi2DoStep + fmi2SetReal + fmi2GetReal − the whole step alone is the FMU's per-step overhead:
checks, outputs and FMI, as a master sees it. The host's own cost of one ctypes call (a
3-argument ``memcpy`` of nothing) is printed beside it, not subtracted.

CPU time, medians of ``--repeats`` interleaved repeats of ``--steps`` steps, BLAS
single-threaded, load average printed. Nothing here asserts a timing.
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
    ap.add_argument("--fmu", nargs="*", default=None, metavar="FMU",
                    help="also the built plant FMU through raw FMI calls (default: the docking plant, "
                         "built if stale; several FMUs are compared in one process)")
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
    print(f"  adapter overhead per step    {d - w:7.1f} µs CPU  (plus the FMI calls: --fmu)")
    if a.fmu is not None:
        _fmi_table(a.fmu, a.repeats, a.steps, kern, x, u, h)
    return 0


#: the plant outputs the docking scenes connect (their controller's and tracker's inputs)
SCENE_OUTPUTS = tuple(f"{v}[{i}]" for v in ("q", "qd", "qdd") for i in range(1, 17)) + (
    "u12", "u23", "u12_dot", "u23_dot", "u12_ddot", "u23_ddot")


class _Driven:
    """One plant FMU instance driven through its raw FMI functions (ctypes, prepared arrays)."""

    def __init__(self, path: str, name: str):
        import ctypes

        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(path)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        missing = [n for n in ("method", "max_step") + SCENE_OUTPUTS if n not in vr]
        if missing:
            raise SystemExit(f"plant_overhead: {path} is not the planar plant FMU (no {missing[0]!r})")
        self.label = os.path.basename(path)
        self.slave = s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                                   modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.setString([vr["method"]], ["DOP853-fixed"])
        s.setReal([vr["max_step"]], [1e-3])
        s.enterInitializationMode()
        s.exitInitializationMode()
        ins = [v.valueReference for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
        outs = [vr[n] for n in SCENE_OUTPUTS]
        self.n_in, self.n_out = len(ins), len(outs)
        self.ivr = (ctypes.c_uint * len(ins))(*ins)
        self.ival = (ctypes.c_double * len(ins))()
        self.ovr = (ctypes.c_uint * len(outs))(*outs)
        self.oval = (ctypes.c_double * len(outs))()
        lib = s.dll
        self.do_step, self.set_real, self.get_real = lib.fmi2DoStep, lib.fmi2SetReal, lib.fmi2GetReal
        self.comp = s.component
        self.t = 0.0
        self.times = {"doStep": [], "setReal": [], "getReal": []}

    def run(self, steps: int, h: float) -> None:
        import ctypes

        comp, hc, t = self.comp, ctypes.c_double(h), self.t
        do_step, set_real, get_real = self.do_step, self.set_real, self.get_real
        c = time.process_time()
        for _ in range(steps):
            if do_step(comp, ctypes.c_double(t), hc, 1) != 0:
                raise SystemExit(f"plant_overhead: fmi2DoStep of {self.label} failed at t = {t} s")
            t += h
        self.times["doStep"].append((time.process_time() - c) / steps * 1e6)
        self.t = t
        ivr, ival, n_in = self.ivr, self.ival, self.n_in
        c = time.process_time()
        for _ in range(steps):
            set_real(comp, ivr, n_in, ival)
        self.times["setReal"].append((time.process_time() - c) / steps * 1e6)
        ovr, oval, n_out = self.ovr, self.oval, self.n_out
        c = time.process_time()
        for _ in range(steps):
            get_real(comp, ovr, n_out, oval)
        self.times["getReal"].append((time.process_time() - c) / steps * 1e6)


def _fmi_table(paths, repeats: int, steps: int, kern, x, u, h) -> None:
    import ctypes

    from threadpoolctl import threadpool_limits

    if not paths:
        from flexrobot.build import ensure_built

        paths = [str(ensure_built("plant_chen1993_n5_interleaved"))]
    driven = [_Driven(p, f"plant{i}") for i, p in enumerate(paths)]
    memcpy = ctypes.CDLL(None).memcpy
    buf = (ctypes.c_double * 4)()
    alone, floor = [], []
    with threadpool_limits(1):
        for _ in range(repeats):
            for d in driven:
                c = time.process_time()
                for _ in range(steps):
                    kern.whole_step("DOP853-fixed", 0.0, x, h, 1, u)
                alone.append((time.process_time() - c) / steps * 1e6)
                d.run(steps, h)
            c = time.process_time()
            for _ in range(steps):
                memcpy(buf, buf, 0)
            floor.append((time.process_time() - c) / steps * 1e6)
    med = statistics.median
    w = med(alone)
    print(f"\nthe plant FMU through raw FMI calls (ctypes, prepared arrays), the same repeats; "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"  {'FMU':<40} {'doStep':>8} {'setReal':>8} {'getReal':>8} {'overhead':>9}  µs CPU")
    for d in driven:
        ds, sr, gr = (med(d.times[k]) for k in ("doStep", "setReal", "getReal"))
        print(f"  {d.label:<40} {ds:8.1f} {sr:8.1f} {gr:8.1f} {ds + sr + gr - w:9.1f}")
    print(f"  setReal: {driven[0].n_in} inputs; getReal: {driven[0].n_out} outputs; overhead = doStep + setReal "
          f"+ getReal - the compiled whole step alone ({w:.1f} µs)")
    print(f"  the host's cost of one ctypes call (memcpy of nothing): {med(floor):.2f} µs, included above")


if __name__ == "__main__":
    raise SystemExit(main())
