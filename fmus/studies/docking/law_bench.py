"""``python -m flexrobot.studies.docking.law_bench [--stop S] [CONFIG ...]``: the planar vibration
law's CPU per sample on the docking-case2 scene's own inputs, configurations interleaved.

The scene is run once through its FMUs (:func:`flexrobot.runner.run_scene`) recording the
controller's inputs ``controller.{q, qd, qdd, ur, M2, M3}``; then one
:class:`~flexrobot.controllers.docking.vibration.VibrationController` per configuration replays
them in one process, every sample stepping each controller in turn (so a drift of the host's
speed falls on all of them alike), BLAS single-threaded. Each CONFIG is a comma-separated list
of ``VibrationParams`` fields, e.g. ``warm_start=nearest`` or ``warm_start=local,riccati_tol=1e-7``;
``kernel=numpy`` in a CONFIG runs that controller's Stein solves and local guesses on numpy. Printed per
configuration: mean and median CPU µs per sample, Newton steps per sample, rejected guesses, and
the largest relative difference of its torques from the first configuration's.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

__all__ = ["main"]


def _record(stop: float) -> dict:
    from flexrobot import app
    from flexrobot.runner import run_scene

    app.install()
    r = run_scene("docking-case2", stop=stop, record=["controller.*"])

    def vec(name):
        keys = sorted((k for k in r.series if k.startswith(f"controller.{name}[")),
                      key=lambda k: int(k.rsplit("[", 1)[1][:-1]))
        return np.column_stack([np.asarray(r[k], float) for k in keys])

    return {"t": np.asarray(r.time, float), "q": vec("q"), "qd": vec("qd"), "qdd": vec("qdd"), "ur": vec("ur"),
            "M2": np.asarray(r["controller.M2"], float), "M3": np.asarray(r["controller.M3"], float)}


def _config(text: str) -> tuple[dict, str]:
    from flexrobot.controllers.docking.vibration import VibrationParams

    kw, kernel = {}, "compiled"
    types = {f: type(getattr(VibrationParams(), f)) for f in VibrationParams.__dataclass_fields__}
    for item in filter(None, text.split(",")):
        key, _, value = item.partition("=")
        if key == "kernel":
            kernel = value
        elif key in types:
            kw[key] = types[key](value)
        else:
            raise SystemExit(f"law_bench: unknown field {key!r} in {text!r}")
    return kw, kernel


def main(argv=None) -> int:
    """Record, replay and print the table.

    Parameters
    ----------
    argv : list of str, optional
        The command line (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status.
    """
    ap = argparse.ArgumentParser(prog="python -m flexrobot.studies.docking.law_bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("configs", nargs="*", default=["warm_start=nearest", "warm_start=local", "warm_start=auto"])
    ap.add_argument("--stop", type=float, default=2.0, help="simulated seconds of the scene (default 2)")
    a = ap.parse_args(argv)
    d = _record(a.stop)
    from threadpoolctl import threadpool_limits

    from flexrobot.controllers.docking import vibration as V
    from flexrobot.robot.factories import model_for_docking

    model = model_for_docking()
    laws = []
    for text in a.configs:
        kw, kernel = _config(text)
        vc = V.VibrationController(model, V.VibrationParams(delay_compensation="predict", **kw), 1e-3)
        if kernel == "numpy":
            vc._law = None
        laws.append((text, vc))
    n = len(d["t"]) - 1                     # the last row is the stop time, not a sample
    cpu = np.zeros((len(laws), n))
    taus = np.zeros((len(laws), n, model.n - 6))
    clock = time.process_time_ns
    with threadpool_limits(1):
        for k in range(n):
            args = (d["t"][k], d["q"][k], d["qd"][k], d["qdd"][k], d["ur"][k], d["M2"][k], d["M3"][k])
            for i, (_, vc) in enumerate(laws):
                c = clock()
                taus[i, k] = vc.step(*args)["tau"]
                cpu[i, k] = clock() - c
    print(f"docking-case2 inputs, {n} samples, load average {os.getloadavg()[0]:.2f}")
    print(f"{'configuration':<40} {'mean µs':>8} {'median':>8} {'Newton/sample':>14} {'rejected':>9} {'Δτ rel':>9}")
    scale = float(np.abs(taus[0]).max())
    for i, (text, vc) in enumerate(laws):
        us = cpu[i, 1:] / 1e3                # the first sample is the exact solve
        dt = float(np.abs(taus[i] - taus[0]).max()) / scale
        print(f"{text:<40} {us.mean():8.1f} {np.median(us):8.1f} {vc.stats['newton_iterations'] / n:14.2f} "
              f"{vc.stats['predictions_rejected']:9d} {dt:9.1e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
