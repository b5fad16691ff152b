"""Which model does my scene need: rigid arms, linear elastic (the paper's), stiffened.

    flexrobot bench plant --case models [--repeats 7] [--json]

For paper 2's robot (``chen1993``, 5 interleaved functions per arm; rigid arms: 0 functions):

* **cost**: the right-hand side ``RobotModel.derivatives`` (M, h, E F, K q and the solve for
  q̈) per call, CPU (``time.process_time``) beside wall, medians of ``repeats`` interleaved
  repeats of ``calls`` calls each, at a bent, moving state; the numpy path for every model and
  the compiled kernel where it serves the model (the paper's model only); the load average
  before and after;
* **model error** on the torque case of issue 15 against the geometrically exact reference
  (:mod:`flexrobot.studies.exact.references`): the largest end-effector distance and tip
  deflection differences over 0–5 s of a converged in-process run (DOP853, rtol 1e-8: its
  integration error is below 1e-6 m, far below every model error here), at the torque scale
  s = 1 and, where its reference is committed, s = 0.1;
* **the s² law**: the ratio of the s = 1 to the s = 0.1 end-effector error. A model error that
  comes from the missing second-order (geometric) terms falls like s² (ratio ~100); one from
  a missing first-order effect (rigid arms: no elastic deflection at all) falls like s (~10).

Nothing here asserts timings; it is a command, not a test.
"""

from __future__ import annotations

import os
import statistics
import time

import numpy as np

__all__ = ["MODELS", "run", "format_table"]

#: name -> (modes per arm, stiffening)
MODELS = {"rigid arms": (0, "none"), "linear elastic (paper)": (5, "none"), "stiffened": (5, "foreshortening")}
SCALES = (1.0, 0.1)


def _loadavg():
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:  # pragma: no cover
        return None


def _state(model) -> np.ndarray:
    """A bent, moving state: Eq. 72's rigid configuration, elastic coordinates 0.05, rates 0.1."""
    from flexrobot.robot.configs import configuration

    q = configuration(model, "initial")
    q[6:] = 0.05
    return np.concatenate([q, np.full(model.n, 0.1)])


def rhs_costs(repeats: int = 7, calls: int = 500) -> dict:
    """Per-call cost of ``derivatives`` for every model and kernel, medians of interleaved repeats.

    Parameters
    ----------
    repeats : int
        Interleaved repeats (every model and kernel once, then again).
    calls : int
        Calls per repeat.

    Returns
    -------
    dict
        ``{model: {kernel: {"cpu_us": float, "wall_us": float}}}``, kernel ``numpy`` or
        ``compiled`` (absent where the compiled kernel does not serve the model or did not load).
    """
    from flexrobot.kernel import KernelUnavailable
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset

    cases = []
    for name, (modes, stiffening) in MODELS.items():
        p = preset("chen1993", modes=modes)
        for kernel in ("numpy", "compiled"):
            try:
                m = RobotModel(p, kernel=kernel, stiffening=stiffening)
            except KernelUnavailable:       # the compiled kernel is optional
                continue
            if m.kernel != kernel:
                continue
            cases.append((name, kernel, m, _state(m), np.zeros(len(m.input_names))))
    cpu = {(n, k): [] for n, k, *_ in cases}
    wall = {(n, k): [] for n, k, *_ in cases}
    for _ in range(max(1, repeats)):
        for name, kernel, m, x, u in cases:
            f = m.derivatives
            c0, w0 = time.process_time(), time.perf_counter()
            for _ in range(calls):
                f(0.0, x, u)
            cpu[(name, kernel)].append((time.process_time() - c0) / calls)
            wall[(name, kernel)].append((time.perf_counter() - w0) / calls)
    out: dict = {}
    for name, kernel, *_ in cases:
        out.setdefault(name, {})[kernel] = {"cpu_us": statistics.median(cpu[(name, kernel)]) * 1e6,
                                            "wall_us": statistics.median(wall[(name, kernel)]) * 1e6}
    return out


def model_errors() -> dict:
    """Each model's error on the torque case against the exact reference, at every committed scale.

    Returns
    -------
    dict
        ``{"references": {scale: path or None}, "errors": {model: {scale: {"ee", "u12", "u23"} [m]}},
        "stiffened_minus_linear": {scale: {...}}}`` (a scale without a committed reference is
        left out; the last entry is the stiffened model's difference from the linear one, the
        geometric part alone, free of the five-function truncation both share).
    """
    from .make_reference import max_diff
    from .references import torque_exact, torque_exact_path
    from .torque_case import simulate_plant_torque_case

    refs = {s: torque_exact(s) for s in SCALES}
    out = {"references": {f"{s:g}": (r["path"] if r else f"{torque_exact_path(s)} (absent)") for s, r in refs.items()},
           "errors": {}, "stiffened_minus_linear": {}}
    runs = {}
    for name, (modes, stiffening) in MODELS.items():
        errs = {}
        for s, ref in refs.items():
            if ref is None:
                continue
            run = runs[(name, s)] = simulate_plant_torque_case(ref["t"], stiffening, modes=modes, torque_scale=s,
                                                               rtol=1e-8, atol=1e-10)
            errs[f"{s:g}"] = max_diff(run, ref)
        out["errors"][name] = errs
    for s in SCALES:       # the geometric part alone: the two elastic models' difference (same basis)
        if ("stiffened", s) in runs:
            out["stiffened_minus_linear"][f"{s:g}"] = max_diff(runs[("stiffened", s)],
                                                                runs[("linear elastic (paper)", s)])
    return out


def run(repeats: int = 7, calls: int = 500) -> dict:
    """The table's data: costs (:func:`rhs_costs`), model errors (:func:`model_errors`), the s² ratios.

    Parameters
    ----------
    repeats : int
        Interleaved repeats of the cost measurement.
    calls : int
        Calls per repeat.

    Returns
    -------
    dict
        ``loadavg_before``, ``cost``, ``model_error``, ``s2_ratio`` (per model: the s = 1 over the
        s = 0.1 end-effector error, None without both references), ``loadavg_after``.
    """
    load0 = _loadavg()
    cost = rhs_costs(repeats, calls)
    load1 = _loadavg()
    err = model_errors()
    ratio = {}
    for name, e in err["errors"].items():
        ratio[name] = (e["1"]["ee"] / e["0.1"]["ee"]) if ("1" in e and "0.1" in e and e["0.1"]["ee"] > 0) else None
    return {"case": "models", "robot": "chen1993, interleaved functions", "repeats": repeats, "calls": calls,
            "loadavg_before": load0, "cost": cost, "loadavg_after_cost": load1, "model_error": err,
            "s2_ratio": ratio, "loadavg_after": _loadavg()}


def format_table(result: dict) -> str:
    """The models table as text (µs per right-hand side; model errors in mm).

    Parameters
    ----------
    result : dict
        :func:`run`.

    Returns
    -------
    str
    """
    lines = [f"which model: {result['robot']}; right-hand side per call, medians of {result['repeats']} "
             f"interleaved repeats of {result['calls']} calls; load average before {result['loadavg_before']}, "
             f"after {result['loadavg_after_cost']}",
             "model error: torque case (M1 = s 100 sin(pi t) N m, t <= 2 s; 0-5 s) against the exact reference: "
             + "; ".join(f"s = {s}: {p}" for s, p in result["model_error"]["references"].items()),
             f"{'model':24s} {'numpy CPU/wall us':>18s} {'compiled CPU/wall us':>21s} "
             f"{'ee s=1 mm':>10s} {'u12 s=1 mm':>11s} {'ee s=0.1 mm':>12s} {'ratio':>7s}"]
    for name in MODELS:
        c = result["cost"].get(name, {})

        def cw(k):
            return f"{c[k]['cpu_us']:.1f} / {c[k]['wall_us']:.1f}" if k in c else "-"

        e = result["model_error"]["errors"].get(name, {})
        e1, e01 = e.get("1"), e.get("0.1")
        r = result["s2_ratio"].get(name)
        ee1 = "%.3f" % (e1["ee"] * 1e3) if e1 else "-"
        u1 = "%.3f" % (e1["u12"] * 1e3) if e1 else "-"
        ee01 = "%.4f" % (e01["ee"] * 1e3) if e01 else "-"
        rr = "%.1f" % r if r else "-"
        lines.append(f"{name:24s} {cw('numpy'):>18s} {cw('compiled'):>21s} {ee1:>10s} {u1:>11s} {ee01:>12s} {rr:>7s}")
    g = result["model_error"].get("stiffened_minus_linear", {})
    if "1" in g and "0.1" in g:
        lines.append("geometric part alone (stiffened minus linear): " + ", ".join(
            f"{k} {g['1'][k] * 1e3:.4f} -> {g['0.1'][k] * 1e3:.5f} mm (ratio {g['1'][k] / g['0.1'][k]:.1f})"
            for k in ("ee", "u12", "u23")))
    lines.append("ratio: ee error at s = 1 over s = 0.1 (100: the error falls like s^2; 10: like s)")
    return "\n".join(lines)
