"""``flexrobot bench budget SCENE [--stop S] [--repeats N] [--set C.V=X] [--json]``: where a
scene's CPU goes, per component and per FMI call.

The scene runs in this process (our Gauss--Seidel master, as ``flexrobot run --in-process``).
After instantiation every FMI function of every instance is wrapped in a closure that adds
its CPU time (``time.process_time``) and its call count to a table, so that the components'
own Python code, which pythonfmu runs in this process, is charged to the call that ran it:

- ``startup``: scene loading and validation, FMU extraction and ``fmi2Instantiate`` (the FMU
  script's imports happen here), and the initialization mode (parameters, connections pass);
- per component: ``fmi2DoStep``, ``fmi2SetReal``/``Integer``/``Boolean`` and ``fmi2Get...``,
  each as CPU µs per call and per *sample* (base step of the scene); the ``get`` calls include
  one read of the initial outputs after the initialization mode;
- ``master``: what the master loop costs beyond the FMI calls (transfers, recording);
- ``teardown``: ``fmi2Terminate``, ``fmi2FreeInstance`` and removing the extracted FMUs.

The wrapper itself costs about two ``process_time`` calls per FMI call (≈ 0.2 µs here); it is
charged to ``master``. ``--repeats N`` runs the scene N times and reports medians of each
figure; the load average is printed beside the table (CPU time is what counts on a shared
machine; wall time is given too).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

__all__ = ["measure", "main"]

_KIND_OF = {"fmi2DoStep": "do_step", "fmi2SetReal": "set", "fmi2SetInteger": "set", "fmi2SetBoolean": "set",
            "fmi2GetReal": "get", "fmi2GetInteger": "get", "fmi2GetBoolean": "get"}


def _wrap(fn, cell):
    """``fn`` with its CPU time and calls added to ``cell = [seconds, calls]``."""
    clock = time.process_time

    def timed(*args):
        c = clock()
        try:
            return fn(*args)
        finally:
            cell[0] += clock() - c
            cell[1] += 1

    return timed


def measure(scene, *, stop: float | None = None, params=None) -> dict:
    """Run ``scene`` once with every FMI call timed; return the budget.

    Parameters
    ----------
    scene : str or path-like
        A scene name, folder, ``.ssd`` or ``.ssp`` (as ``flexrobot run``).
    stop : float, optional
        Stop time, s (default: the scene's).
    params : mapping, optional
        ``{"component.variable": value}`` overrides (as ``--set``).

    Returns
    -------
    dict
        ``samples``, ``simulated_s``, ``cpu_s``, ``wall_s``, ``startup_cpu_s``,
        ``teardown_cpu_s``, ``master_cpu_s`` and ``components``:
        ``{name: {call kind: {"calls", "cpu_s", "us_per_call", "us_per_sample"}}}`` for the
        kinds ``do_step``, ``set``, ``get`` and their ``total``.
    """
    from flexrobot.runner.algorithm import simulate
    from flexrobot.runner.api import load_scene, open_scene
    from flexrobot.runner.execution import Execution
    from flexrobot.runner.results import select

    clock = time.process_time
    w0, c0 = time.perf_counter(), clock()
    with open_scene(scene) as ref:
        structure = load_scene(ref, stop=stop, params=params)
        cells: dict[str, dict[str, list]] = {}
        ex = Execution(structure)
        with ex:
            for name, inst in ex.instances.items():
                cells[name] = {k: [0.0, 0] for k in ("do_step", "set", "get", "init")}
                for fname in list(inst.fn):
                    kind = _KIND_OF.get(fname, "init")
                    inst.fn[fname] = _wrap(inst.fn[fname], cells[name][kind])
            c_inst = clock()
            initialize = ex.initialize

            def initialize_and_charge(**kw):
                """The initialization mode (its connection passes get and set too) is start-up."""
                initialize(**kw)
                for d in cells.values():
                    for kind in ("do_step", "set", "get"):
                        d["init"][0] += d[kind][0]
                        d["init"][1] += d[kind][1]
                        d[kind][0], d[kind][1] = 0.0, 0

            ex.initialize = initialize_and_charge
            simulate(structure, ex, record=select(structure, None))
            c_run = clock()
            init = {n: list(d["init"]) for n, d in cells.items()}
        c_end = clock()
    w_end = time.perf_counter()
    n = structure.n_steps
    comps = {}
    fmi_in_loop = 0.0
    for name, d in cells.items():
        row = {}
        tot_s, tot_n = 0.0, 0
        for kind in ("do_step", "set", "get"):
            s, k = d[kind]
            tot_s += s
            tot_n += k
            row[kind] = {"calls": k, "cpu_s": s, "us_per_call": 1e6 * s / k if k else 0.0,
                         "us_per_sample": 1e6 * s / n if n else 0.0}
        row["total"] = {"calls": tot_n, "cpu_s": tot_s, "us_per_call": 1e6 * tot_s / tot_n if tot_n else 0.0,
                        "us_per_sample": 1e6 * tot_s / n if n else 0.0}
        comps[name] = row
        fmi_in_loop += tot_s
    init_s = sum(v[0] for v in init.values())
    # the FMI calls of the initialization (fmi2Get after ExitInitializationMode too) are "init"
    startup = (c_inst - c0) + init_s
    master = (c_run - c_inst) - init_s - fmi_in_loop
    return {"scene": structure.name, "samples": n, "simulated_s": n * structure.base_step,
            "cpu_s": c_end - c0, "wall_s": w_end - w0, "startup_cpu_s": startup,
            "teardown_cpu_s": c_end - c_run, "master_cpu_s": master,
            "master_us_per_sample": 1e6 * master / n if n else 0.0, "components": comps}


def _median_budget(runs: list[dict]) -> dict:
    """Figure by figure, the median over runs of one scene."""
    med = statistics.median
    out = dict(runs[0])
    for k in ("cpu_s", "wall_s", "startup_cpu_s", "teardown_cpu_s", "master_cpu_s", "master_us_per_sample"):
        out[k] = med(r[k] for r in runs)
    out["components"] = {
        c: {kind: {f: (med(r["components"][c][kind][f] for r in runs) if f != "calls" else v[f])
                   for f in v} for kind, v in row.items()}
        for c, row in runs[0]["components"].items()}
    out["repeats"] = len(runs)
    return out


def _table(b: dict, load) -> str:
    lines = [f"{b['scene']}: {b['samples']} samples ({b['simulated_s']:g} s simulated), "
             f"median of {b.get('repeats', 1)}, load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}",
             f"{'component':<14}{'doStep µs':>11}{'set µs':>9}{'get µs':>9}{'µs/sample':>11}{'CPU s':>9}"]
    for c, row in b["components"].items():
        lines.append(f"{c:<14}{row['do_step']['us_per_call']:>11.1f}{row['set']['us_per_call']:>9.1f}"
                     f"{row['get']['us_per_call']:>9.1f}{row['total']['us_per_sample']:>11.1f}"
                     f"{row['total']['cpu_s']:>9.3f}")
    lines.append(f"{'master':<14}{'':>29}{b['master_us_per_sample']:>11.1f}{b['master_cpu_s']:>9.3f}")
    lines.append(f"start-up {b['startup_cpu_s']:.3f} s CPU, teardown {b['teardown_cpu_s']:.3f} s, "
                 f"whole run {b['cpu_s']:.3f} s CPU / {b['wall_s']:.3f} s wall "
                 f"({b['cpu_s'] / b['simulated_s']:.2f} s CPU per simulated s)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``flexrobot bench budget``.

    Parameters
    ----------
    argv : list of str, optional
        The target's arguments (default ``sys.argv[1:]``); ``--help`` lists them.

    Returns
    -------
    int
        0; a bad argument exits 2 through argparse.
    """
    from flexrobot.runner.cli import PlainHelpFormatter
    from flexrobot.runner.commands import _kv

    p = argparse.ArgumentParser(prog="flexrobot bench budget", description=__doc__.split("\n\n")[0],
                                formatter_class=PlainHelpFormatter)
    p.add_argument("scene", help="scene name, folder, .ssd or .ssp")
    p.add_argument("--stop", type=float, default=None, help="stop time, s (default: the scene's)")
    p.add_argument("--repeats", "--repeat", type=int, default=1, help="runs; every figure is their median")
    p.add_argument("--set", action="append", default=[], metavar="C.V=X", help="parameter override (repeatable)")
    p.add_argument("--json", action="store_true", help="print the budget as one JSON object")
    ns = p.parse_args(argv)
    if ns.repeats < 1:
        p.error(f"--repeats must be >= 1, not {ns.repeats}")
    params = _kv(ns.set, "--set") or None
    runs = [measure(ns.scene, stop=ns.stop, params=params) for _ in range(ns.repeats)]
    b = _median_budget(runs)
    load = os.getloadavg()
    if ns.json:
        print(json.dumps({**b, "load_average": list(load)}, indent=2))
    else:
        print(_table(b, load))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
