"""``flexrobot bench isolation``: what running ``flexrobot run`` in a child process costs.

Three measurements, each as the median of interleaved repeats (in-process, isolated,
in-process, ...), with CPU time beside wall time and the load average before and after:

0. **Per FMI call**: a get/set wrapper of the call monitor around a stand-in call (a Python
   function calling libc ``labs`` through ctypes), against the stand-in alone; process CPU, ns.
1. **Per FMU step, in one process**: the call monitor's wrappers
   (:func:`flexrobot.runner.isolation.wrap_instance`) on the runner benchmark's gain chain
   (4 pythonfmu gains, ``flexrobot bench runner``), as the difference of a long and a short
   run divided by the extra FMU steps, with and without the monitor, and with each FMU in its
   own worker process (``flexrobot run --isolate-fmus``, :mod:`flexrobot.runner.remote`: one
   pipe round trip per FMI call). Wall (``time.perf_counter``) and CPU (``time.process_time``,
   plus the reaped workers' for the per-FMU mode).
2. **End to end**: ``flexrobot run SCENE --json --quiet`` (default ``maneuver``) as a
   subprocess, ``--in-process`` against the default (a child process). Wall of the command,
   CPU of the command and its children (``RUSAGE_CHILDREN``: parent + child), and the
   simulation's own ``wall_s`` from the summary; the per-step figure is the difference of the
   medians of ``wall_s`` divided by the macro steps.

``--json`` prints the figures as one object.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _cpu_with_children() -> float:
    """Process CPU of this process and its reaped children (the per-FMU workers), s."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + r.ru_utime + r.ru_stime


def _chain_cost(ssp: Path, short: int, long: int, monitored: bool, tmp: Path,
                per_fmu: bool = False) -> tuple[float, float]:
    """(wall, CPU) µs per FMU step of the gain chain, from a long and a short run.

    ``per_fmu``: each FMU in its own worker process (``--isolate-fmus``,
    :mod:`flexrobot.runner.remote`); the CPU then includes the workers' (reaped when each run ends).
    """
    from flexrobot.runner import execution, isolation, remote
    from flexrobot.runner.api import load_scene, open_scene, run_structure
    from flexrobot.runner.bench import H, N_FMUS

    mon = isolation.CallMonitor(tmp / "monitor", create=True) if monitored else None
    isolation._ChildState.monitor = mon
    execution.CALL_MONITOR = isolation.wrap_instance if monitored else None
    remote.install(per_fmu)
    try:
        out = []
        with open_scene(ssp) as ref:
            for steps in (short, long):
                s = load_scene(ref, stop=steps * H)
                w, c = time.perf_counter(), _cpu_with_children()
                run_structure(s, quiet=True)
                out.append((time.perf_counter() - w, _cpu_with_children() - c))
    finally:
        remote.install(False)
        execution.CALL_MONITOR = None
        isolation._ChildState.monitor = None
        isolation._ChildState.instances = {}
        if mon is not None:
            mon.close()
    n = (long - short) * N_FMUS
    return (out[1][0] - out[0][0]) / n * 1e6, (out[1][1] - out[0][1]) / n * 1e6


def _call_cost(tmp: Path, n: int = 200_000) -> tuple[float, float]:
    """(plain, wrapped) CPU ns per call of a stand-in FMI function."""
    import ctypes

    from flexrobot.runner import isolation

    f = ctypes.CDLL(None).labs
    f.restype, f.argtypes = ctypes.c_long, [ctypes.c_long]

    def plain(c, vr, k, buf):
        return f(c)

    class _Inst:
        worst = 0

    mon = isolation.CallMonitor(tmp / "monitor-calls", create=True)
    wrapped = isolation._wrap_io(plain, mon.slots, 65.0, [0.0], _Inst())
    out = []
    for fn in (plain, wrapped):
        t = time.process_time()
        for _ in range(n):
            fn(1, None, 0, None)
        out.append((time.process_time() - t) / n * 1e9)
    mon.close()
    return out[0], out[1]


def _cli(scene: str, out: Path, in_process: bool) -> dict:
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    w = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "flexrobot", "run", scene, "--out", str(out), "--json", "--quiet",
                        *(["--in-process"] if in_process else [])], capture_output=True, text=True)
    wall = time.perf_counter() - w
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise SystemExit(f"flexrobot run {scene} failed ({p.returncode}): {p.stderr.strip()}")
    summary = json.loads(p.stdout)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "sim_wall_s": summary["wall_s"], "steps": summary["steps"]}


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``flexrobot bench isolation`` (``--help`` lists the options).

    Parameters
    ----------
    argv : list of str, optional
        The target's own arguments.

    Returns
    -------
    int
        0.
    """
    from flexrobot.runner.cli import PlainHelpFormatter

    p = argparse.ArgumentParser(prog="flexrobot bench isolation", description=__doc__.split("\n\n")[0],
                                formatter_class=PlainHelpFormatter)
    p.add_argument("--repeats", type=int, default=5, help="interleaved repeats per configuration (medians)")
    p.add_argument("--steps", type=int, default=3000, help="extra macro steps of the gain chain's long run")
    p.add_argument("--scene", default="maneuver", help="scene of the end-to-end runs (default %(default)s)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    ns = p.parse_args(argv)
    from flexrobot.runner.bench import _build, _scenes

    load0 = os.getloadavg()
    chain = {"in-process": [], "monitored": [], "per-FMU": []}
    runs = {"in-process": [], "isolated": []}
    with tempfile.TemporaryDirectory(prefix=f"flexrobot-bench-{os.getpid()}-") as tmp:
        tmp = Path(tmp)
        ssp = _scenes(tmp, _build(tmp))["gain-chain"]
        calls = [_call_cost(tmp) for _ in range(ns.repeats)]
        for _ in range(ns.repeats):
            chain["in-process"].append(_chain_cost(ssp, 200, 200 + ns.steps, False, tmp))
            chain["monitored"].append(_chain_cost(ssp, 200, 200 + ns.steps, True, tmp))
            chain["per-FMU"].append(_chain_cost(ssp, 200, 200 + ns.steps, False, tmp, per_fmu=True))
        for _ in range(ns.repeats):
            runs["in-process"].append(_cli(ns.scene, tmp / "a", True))
            runs["isolated"].append(_cli(ns.scene, tmp / "b", False))
    load1 = os.getloadavg()
    med = statistics.median
    fig = {
        "load_average_before": [round(x, 2) for x in load0], "load_average_after": [round(x, 2) for x in load1],
        "repeats": ns.repeats,
        "chain_us_per_fmu_step": {k: {"wall": round(med(w for w, _ in v), 3), "cpu": round(med(c for _, c in v), 3)}
                                  for k, v in chain.items()},
        "run": {k: {f: round(med(r[f] for r in v), 4) for f in ("wall_s", "cpu_s", "sim_wall_s")}
                for k, v in runs.items()},
        "steps": runs["isolated"][0]["steps"],
    }
    fig["call_ns_cpu"] = {"plain": round(med(a for a, _ in calls), 1), "wrapped": round(med(b for _, b in calls), 1)}
    fig["call_ns_cpu"]["monitor"] = round(fig["call_ns_cpu"]["wrapped"] - fig["call_ns_cpu"]["plain"], 1)
    c = fig["chain_us_per_fmu_step"]
    fig["monitor_us_per_fmu_step"] = {k: round(c["monitored"][k] - c["in-process"][k], 3) for k in ("wall", "cpu")}
    fig["per_fmu_us_per_fmu_step"] = {k: round(c["per-FMU"][k] - c["in-process"][k], 3) for k in ("wall", "cpu")}
    r = fig["run"]
    fig["isolated_extra"] = {"wall_s": round(r["isolated"]["wall_s"] - r["in-process"]["wall_s"], 4),
                             "cpu_s": round(r["isolated"]["cpu_s"] - r["in-process"]["cpu_s"], 4),
                             "sim_us_per_step": round((r["isolated"]["sim_wall_s"] - r["in-process"]["sim_wall_s"])
                                                      / fig["steps"] * 1e6, 1)}
    if ns.json:
        print(json.dumps(fig, indent=2))
        return 0
    print(f"load average before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, "
          f"after {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}; medians of {ns.repeats} interleaved repeats")
    k = fig["call_ns_cpu"]
    print(f"\n0. one FMI get/set call (stand-in), ns CPU: plain {k['plain']:.1f}, wrapped {k['wrapped']:.1f}, "
          f"monitor {k['monitor']:+.1f}")
    print(f"\n1. gain chain (4 FMUs, {ns.steps} extra steps), µs per FMU step")
    print(f"{'':<14}{'wall':>10}{'cpu':>10}")
    for k in ("in-process", "monitored", "per-FMU"):
        print(f"{k:<14}{c[k]['wall']:>10.3f}{c[k]['cpu']:>10.3f}")
    m = fig["monitor_us_per_fmu_step"]
    print(f"{'monitor cost':<14}{m['wall']:>10.3f}{m['cpu']:>10.3f}")
    m = fig["per_fmu_us_per_fmu_step"]
    print(f"{'per-FMU cost':<14}{m['wall']:>10.3f}{m['cpu']:>10.3f}  (--isolate-fmus; CPU with the workers')")
    print(f"\n2. flexrobot run {ns.scene} ({fig['steps']} macro steps), s")
    print(f"{'':<14}{'wall':>10}{'cpu':>10}{'sim wall':>10}")
    for k in ("in-process", "isolated"):
        print(f"{k:<14}{r[k]['wall_s']:>10.3f}{r[k]['cpu_s']:>10.3f}{r[k]['sim_wall_s']:>10.3f}")
    x = fig["isolated_extra"]
    print(f"{'extra':<14}{x['wall_s']:>10.3f}{x['cpu_s']:>10.3f}{'':>10}"
          f"  ({x['sim_us_per_step']:+.1f} µs per macro step in the simulation's wall)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
