"""``flexrobot bench soak``: the memory of one FMU over many steps and many instance cycles.

Two phases, both in this one process, on any FMI 2.0 co-simulation FMU driven through fmpy's
:class:`fmpy.fmi2.FMU2Slave` (the top-level CLI passes the plant FMU; ``--fmu`` names another):

1. **Steps**: one instance, ``--steps N`` calls of ``fmi2DoStep(t_k, h)`` with ``t_k = k h``
   (inputs left at their start values). The resident set size (RSS, from ``/proc/self/statm``)
   is sampled every ``N / --samples`` steps.
2. **Instance cycles**: ``--cycles C`` times instantiate, set up, initialize, ``--cycle-steps``
   steps, terminate and free (fmpy loads and unloads the binary each time), RSS sampled every
   ``C / --samples`` cycles.

Growth is the least-squares slope of RSS against steps (KB per 1,000 steps) or cycles
(KB per cycle) over the samples after the first ``--warmup`` fraction (allocator pools,
caches and lazily imported modules fill first; a leak grows on after them). CPU time
(``time.process_time``) and wall time of each phase and the load average are printed beside.
``--trim`` calls glibc's ``malloc_trim(0)`` before each sample, so that pages the allocator
keeps after a burst of temporary arrays do not count as growth.
``--json`` prints one object.

A benchmark, not a test: RSS depends on the allocator and the load. The tests count objects
(``tests/integration/test_soak.py``).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time
from pathlib import Path

__all__ = ["rss_kb", "slope", "soak_steps", "soak_cycles", "main"]


_TRIM = [False]


def _trim() -> None:
    """glibc ``malloc_trim(0)``: give the allocator's free pages back before a sample (``--trim``)."""
    if _TRIM[0]:
        import ctypes

        try:
            ctypes.CDLL(None).malloc_trim(0)
        except (OSError, AttributeError):  # not glibc
            pass


def rss_kb() -> float:
    """Resident set size of this process, KB (Linux ``/proc/self/statm``; elsewhere the peak from
    ``getrusage``).

    Returns
    -------
    float
        RSS, KB (1 KB = 1024 bytes).
    """
    _trim()
    try:
        with open("/proc/self/statm", encoding="ascii") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1024.0
    except (OSError, ValueError, IndexError):
        import resource

        return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


def slope(samples: list[tuple[float, float]], warmup: float) -> float:
    """Least-squares slope dy/dx of ``(x, y)`` samples after the first ``warmup`` fraction of x.

    Parameters
    ----------
    samples : list of (float, float)
        ``(x, y)`` pairs in increasing x (steps or cycles, RSS KB).
    warmup : float
        Fraction in [0, 1) of the x range left out at the start.

    Returns
    -------
    float
        The slope (NaN with fewer than two samples kept).
    """
    if not samples:
        return float("nan")
    x0, x1 = samples[0][0], samples[-1][0]
    kept = [(x, y) for x, y in samples if x >= x0 + warmup * (x1 - x0)]
    if len(kept) < 2:
        return float("nan")
    mx = sum(x for x, _ in kept) / len(kept)
    my = sum(y for _, y in kept) / len(kept)
    sxx = sum((x - mx) ** 2 for x, _ in kept)
    return sum((x - mx) * (y - my) for x, y in kept) / sxx if sxx > 0 else float("nan")


class _Fmu:
    def __init__(self, path: Path):
        from fmpy import extract, read_model_description

        self.md = read_model_description(str(path))
        if self.md.coSimulation is None:
            raise ValueError(f"{path}: not a co-simulation FMU (modelDescription has no CoSimulation)")
        self.dir = extract(str(path))
        self.path = path

    def open(self, name: str):
        from fmpy.fmi2 import FMU2Slave

        s = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                      modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        return s

    def close(self, s) -> None:
        s.terminate()
        s.freeInstance()

    def cleanup(self) -> None:
        import shutil

        shutil.rmtree(self.dir, ignore_errors=True)


def soak_steps(fmu: _Fmu, steps: int, h: float, samples: int) -> dict:
    """Phase 1: one instance, ``steps`` macro steps of ``h`` s; RSS every ``steps / samples`` steps.

    Parameters
    ----------
    fmu : _Fmu
        The extracted FMU.
    steps : int
        Macro steps.
    h : float
        Macro step, s.
    samples : int
        RSS samples over the phase.

    Returns
    -------
    dict
        ``series`` (``[(steps done, RSS KB), ...]``), ``wall_s`` and ``cpu_s``.
    """
    s = fmu.open("soak")
    every = max(1, steps // max(1, samples))
    series = [(0, rss_kb())]
    w, c = time.perf_counter(), time.process_time()
    try:
        do_step = s.doStep
        for k in range(steps):
            do_step(k * h, h)
            if (k + 1) % every == 0:
                series.append((k + 1, rss_kb()))
    finally:
        fmu.close(s)
    return {"series": series, "wall_s": time.perf_counter() - w, "cpu_s": time.process_time() - c}


def soak_cycles(fmu: _Fmu, cycles: int, cycle_steps: int, h: float, samples: int) -> dict:
    """Phase 2: ``cycles`` instance cycles of ``cycle_steps`` steps; RSS every ``cycles / samples``.

    Parameters
    ----------
    fmu : _Fmu
        The extracted FMU.
    cycles : int
        Instance cycles (instantiate ... free).
    cycle_steps : int
        Macro steps per cycle.
    h : float
        Macro step, s.
    samples : int
        RSS samples over the phase.

    Returns
    -------
    dict
        ``series`` (``[(cycles done, RSS KB), ...]``), ``wall_s`` and ``cpu_s``.
    """
    every = max(1, cycles // max(1, samples))
    gc.collect()
    series = [(0, rss_kb())]
    w, c = time.perf_counter(), time.process_time()
    for i in range(cycles):
        s = fmu.open(f"cycle{i}")
        try:
            for k in range(cycle_steps):
                s.doStep(k * h, h)
        finally:
            fmu.close(s)
        if (i + 1) % every == 0:
            gc.collect()
            series.append((i + 1, rss_kb()))
    return {"series": series, "wall_s": time.perf_counter() - w, "cpu_s": time.process_time() - c}


def main(argv: list[str] | None = None, *, default_fmu=None, default_label: str = "") -> int:
    """``flexrobot bench soak``: run both phases and print the table (or ``--json``).

    Parameters
    ----------
    argv : list of str, optional
        The target's own arguments (``--help`` lists them).
    default_fmu : callable, optional
        Returns the FMU to soak when ``--fmu`` is not given (the top-level CLI passes the
        plant's builder); None: ``--fmu`` is required.
    default_label : str
        The name shown for the default FMU.

    Returns
    -------
    int
        0, or 2 for bad arguments or an FMU that cannot be read.
    """
    from flexrobot.runner.cli import PlainHelpFormatter

    p = argparse.ArgumentParser(prog="flexrobot bench soak", description=__doc__.split("\n\n")[0],
                                formatter_class=PlainHelpFormatter)
    p.add_argument("--fmu", help=f"the FMU to soak (default: {default_label or 'none: required'})")
    p.add_argument("--steps", type=int, default=20000, help="macro steps of phase 1 (default 20000)")
    p.add_argument("--cycles", type=int, default=300, help="instance cycles of phase 2 (default 300)")
    p.add_argument("--cycle-steps", type=int, default=10, help="steps per instance cycle (default 10)")
    p.add_argument("--step", type=float, default=0.01, help="macro step h, s (default 0.01)")
    p.add_argument("--samples", type=int, default=20, help="RSS samples per phase (default 20)")
    p.add_argument("--warmup", type=float, default=0.25,
                   help="fraction of each phase left out of the growth fit (default 0.25)")
    p.add_argument("--trim", action="store_true",
                   help="call glibc's malloc_trim(0) before each RSS sample: growth that remains is live "
                        "memory, not pages the allocator keeps")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    ns = p.parse_args(argv)
    _TRIM[0] = bool(ns.trim)
    problems = [f"--{k.replace('_', '-')} {getattr(ns, k)!r} must be >= {lo}"
                for k, lo in (("steps", 0), ("cycles", 0), ("cycle_steps", 0), ("samples", 2))
                if getattr(ns, k) < lo]
    if not (ns.step > 0 and ns.step < float("inf")):
        problems.append(f"--step {ns.step!r} must be a finite number > 0 (s)")
    if not 0 <= ns.warmup < 1:
        problems.append(f"--warmup {ns.warmup!r} must be in [0, 1)")
    if problems:
        p.error("; ".join(problems))
    if ns.fmu is None and default_fmu is None:
        p.error("--fmu is required")
    path = Path(ns.fmu) if ns.fmu else Path(default_fmu())
    try:
        fmu = _Fmu(path)
    except Exception as exc:  # noqa: BLE001 -- any unreadable FMU is one line
        print(f"flexrobot bench soak: error: {path}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    load0 = os.getloadavg()
    try:
        rss0 = rss_kb()
        st = soak_steps(fmu, ns.steps, ns.step, ns.samples) if ns.steps else None
        cy = soak_cycles(fmu, ns.cycles, ns.cycle_steps, ns.step, ns.samples) if ns.cycles else None
    finally:
        fmu.cleanup()
    load1 = os.getloadavg()
    out = {"fmu": str(path), "trim": bool(ns.trim), "rss_start_kb": round(rss0, 1), "load_average": [round(load0[0], 2), round(load1[0], 2)],
           "steps": None, "cycles": None}
    if st is not None:
        s = st["series"]
        out["steps"] = {"n": ns.steps, "h_s": ns.step, "rss_kb": [[x, round(y, 1)] for x, y in s],
                        "growth_kb_per_1000_steps": round(1000 * slope(s, ns.warmup), 4),
                        "rss_first_last_kb": [round(s[0][1], 1), round(s[-1][1], 1)],
                        "wall_s": round(st["wall_s"], 3), "cpu_s": round(st["cpu_s"], 3)}
    if cy is not None:
        s = cy["series"]
        out["cycles"] = {"n": ns.cycles, "steps_per_cycle": ns.cycle_steps, "rss_kb": [[x, round(y, 1)] for x, y in s],
                         "growth_kb_per_cycle": round(slope(s, ns.warmup), 4),
                         "rss_first_last_kb": [round(s[0][1], 1), round(s[-1][1], 1)],
                         "wall_s": round(cy["wall_s"], 3), "cpu_s": round(cy["cpu_s"], 3)}
    if ns.json:
        print(json.dumps(out))
        return 0
    print(f"flexrobot bench soak: {path.name}; load average {load0[0]:.2f} -> {load1[0]:.2f}")
    print(f"{'phase':<8} {'n':>8} {'RSS first KB':>13} {'RSS last KB':>12} {'growth':>22} {'wall s':>8} {'CPU s':>8}")
    for name, key, unit in (("steps", "growth_kb_per_1000_steps", "KB / 1000 steps"),
                            ("cycles", "growth_kb_per_cycle", "KB / cycle")):
        r = out[name]
        if r is None:
            continue
        print(f"{name:<8} {r['n']:>8} {r['rss_first_last_kb'][0]:>13.0f} {r['rss_first_last_kb'][1]:>12.0f} "
              f"{r[key]:>8.3f} {unit:<13} {r['wall_s']:>8.2f} {r['cpu_s']:>8.2f}")
    print(f"(growth: least-squares slope after the first {ns.warmup:.0%} of each phase)")
    return 0
