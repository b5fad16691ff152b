"""``flexrobot bench all``: one work-precision table (and one PNG per scene) for the four
paper scenes, wall time against error, scene beside the monolithic run.

Usage::

    flexrobot bench all [--scenes a,b] [--stop S] [--quick] [--repeats N] [--out DIR] [--json]

For every scene (``maneuver``, ``maneuver-uncontrolled``, ``docking-case1``,
``docking-case2``) the scene is run through the runner and the built FMUs once per plant
integrator configuration (method, tolerance, internal step limit). Only the plant's
``method``, ``rtol``, ``atol`` and ``max_step`` change; the communication step T is the
controller's sample period, part of the scene's physics, and is never varied here (that is
what ``flexrobot sweep`` is for).

Reference
    The same scene with the plant at DOP853, rtol 1e-12, atol 1e-14, no step limit. It is also
    a row of the table (``config`` ``DOP853:1e-12``, note ``reference``); its error is that of
    a repeat against the first run, 0 for these deterministic scenes.
Error (``error_kind``)
    ``ee_max``   maneuver scenes: max over the samples of |(xe, ye) − (xe, ye)_ref|, m
                 (the measure of ``flexrobot bench maneuver``).
    ``e_onset``  docking scenes: max over the samples and over x, y, θ of |e − e_ref| (m and
                 rad), up to the onset of sgn(z)·δ switching, i.e. the reference's first
                 chattering sample (detector of :mod:`flexrobot.studies.docking.loop`); after it,
                 runs differing by round-off separate (``flexrobot bench docking``'s measure).
                 ``error_ed`` is the same for |ė − ė_ref|; ``error_whole_run`` and
                 ``error_ed_whole_run`` are over the whole run.
    ``e_whole``  docking, when the reference shows no switching within the run: whole run.
Monolithic run
    The same equations without FMI, in the same process, interleaved with the scene runs:
    :func:`flexrobot.studies.maneuver.loop.simulate` (closed loop with the LQR design, or
    ``open_loop`` with the zero-order forces for ``maneuver-uncontrolled``; the model is built
    once outside the timer, the design is inside it, as the scene designs at
    initialization) and :func:`flexrobot.studies.docking.loop.simulate`. The maneuver's
    monolithic code integrates with ``scipy.integrate.solve_ivp``: it has no RK4 and no
    ``max_step``, so those rows have no monolithic run and a blank ratio (note
    ``mono n/a``). The docking loop uses the plant's own :class:`~flexrobot.numerics.integrator.Stepper`
    and supports every configuration. ``ratio_to_monolithic`` = scene wall / monolithic wall.
Wall and CPU times
    ``time.perf_counter`` (wall) and ``time.process_time`` (CPU of the process, all threads;
    ``cpu_s``, ``monolithic_cpu_s``) around ``run_scene`` (loading and instantiating the FMUs and the
    controller design included) and around the monolithic call; medians over ``--repeats``.
    Each scene is first run for one base step, untimed, so builds and imports are not timed.

Table columns (fixed layout; one row per scene and configuration)
-----------------------------------------------------------------
``scene  config  method  rtol  max_step  stop[s]  wall[s]  cpu[s]  error  kind  mono[s]  ratio  model_err  status  note``
where ``model_err`` is the model error (issue 15): the run's distance from a geometrically exact
reference of the scene, where one exists (:data:`EXACT_REFERENCES`; ``-`` where none does, today
every scene here: the exact reference of the torque case is in ``flexrobot bench plant --case
torque`` and the model table in ``--case models``), ``rtol`` is ``-`` for RK4, ``max_step`` 0 means unlimited (RK4: one sub-step per
communication step), ``mono[s]``/``ratio`` are blank where there is no monolithic run,
``status`` is ``ok`` or ``failed`` (the scene run), and ``note`` holds ``reference``, the
monolithic's absence or failure, or the error message of a failed run.

JSON (``--json`` on stdout, and ``rows.json`` in ``--out``): a list of row dicts, every key in
every row (``null`` where not applicable):

``scene, config, method, rtol, atol, max_step, stop_s, repeats, is_reference, wall_s, cpu_s,
error, error_kind, error_ed, error_whole_run, error_ed_whole_run, switching_onset_s,
monolithic_wall_s, monolithic_cpu_s, monolithic_error, monolithic_status, monolithic_message,
ratio_to_monolithic, model_error, model_error_reference, status, message``

``status`` ∈ {``ok``, ``failed``}; ``monolithic_status`` ∈ {``ok``, ``failed``, ``n/a``};
``monolithic_error`` is the monolithic run's error against the *scene's* reference, same
measure. Files in ``--out`` (default ``results/bench/all/``): ``table.txt`` (the table with
a header line: date, load averages before/after), ``rows.json``, ``<scene>.png`` (wall time,
log x, against error, log y; scene points labelled by config, monolithic runs as open squares
joined to their scene point; a zero error is drawn at the plot floor as a down triangle).

A configuration that fails (a diverging RK4, a plant discard) becomes a ``failed`` row with
its message; it does not stop the benchmark.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from types import SimpleNamespace

import numpy as np

__all__ = ["main", "run", "format_table", "Config", "SCENES", "ROW_KEYS"]

#: the stable keys of a row (``--json``)
ROW_KEYS = ("scene", "config", "method", "rtol", "atol", "max_step", "stop_s", "repeats", "is_reference",
            "wall_s", "cpu_s", "error", "error_kind", "error_ed", "error_whole_run", "error_ed_whole_run",
            "switching_onset_s", "monolithic_wall_s", "monolithic_cpu_s", "monolithic_error", "monolithic_status",
            "monolithic_message", "ratio_to_monolithic", "model_error", "model_error_reference", "status", "message")

#: scene -> (reference name, ``error(result) -> float``): the geometrically exact references of
#: the scenes, for the ``model_error`` column. None of the four paper scenes has one yet (the
#: closed loops would need an exact model of the controlled robot); the torque case's is
#: in ``flexrobot bench plant --case torque``
EXACT_REFERENCES: dict = {}

REF_RTOL, REF_ATOL = 1e-12, 1e-14


@dataclass(frozen=True)
class Config:
    """One plant integrator configuration. ``rtol`` is None for RK4; atol = rtol·1e-2 (the
    convention of ``flexrobot bench maneuver``), 1e-14 for the reference.

    Parameters
    ----------
    method : str
        The plant's integrator (``RK4``, ``DOP853``, ``DOP853-fixed``, ...).
    rtol : float, optional
        Its relative tolerance (None for RK4).
    max_step : float
        Its internal step limit, s (0: none; for RK4 the fixed sub-step, 0: T).
    """

    method: str
    rtol: float | None = None
    max_step: float = 0.0

    @property
    def atol(self) -> float | None:
        if self.rtol is None:
            return None
        return REF_ATOL if self.rtol == REF_RTOL else self.rtol * 1e-2

    @property
    def label(self) -> str:
        if self.method == "RK4":
            return "RK4:h=" + (f"{self.max_step:.1e}" if self.max_step else "T")
        s = f"{self.method}:{self.rtol:.0e}"
        return s + (f":h<={self.max_step:.1e}" if self.max_step else "")

    def params(self) -> dict:
        p = {"plant.method": self.method, "plant.max_step": float(self.max_step)}
        if self.rtol is not None:
            p["plant.rtol"] = float(self.rtol)
            p["plant.atol"] = float(self.atol)
        return p


REFERENCE = Config("DOP853", REF_RTOL)

MANEUVER_CONFIGS = (Config("DOP853", 1e-6), Config("DOP853", 1e-8), Config("DOP853", 1e-10),
                    Config("RK45", 1e-6), Config("RK45", 1e-8), Config("Radau", 1e-6),
                    Config("RK4", None, 1e-3), Config("RK4", None, 5e-4), Config("RK4", None, 0.0))
DOCKING_CONFIGS = (Config("DOP853", 1e-6), Config("DOP853", 1e-8), Config("DOP853", 1e-10),
                   Config("RK45", 1e-6),
                   Config("RK4", None, 1e-3 / 4), Config("RK4", None, 5e-4), Config("RK4", None, 0.0))
QUICK_MANEUVER = (Config("DOP853", 1e-8), Config("RK4", None, 1e-3), Config("RK4", None, 0.0))
QUICK_DOCKING = (Config("DOP853", 1e-8), Config("RK4", None, 0.0))


@dataclass(frozen=True)
class SceneSpec:
    kind: str                 # "maneuver" | "docking"
    configs: tuple
    quick_configs: tuple
    quick_stop: float
    controlled: bool = True   # maneuver: LQR (True) or pass-through F0 (False)
    case: int = 2             # docking: paper 2 case


SCENES = {
    "maneuver": SceneSpec("maneuver", MANEUVER_CONFIGS, QUICK_MANEUVER, 0.3),
    "maneuver-uncontrolled": SceneSpec("maneuver", MANEUVER_CONFIGS, QUICK_MANEUVER, 0.3, controlled=False),
    "docking-case1": SceneSpec("docking", DOCKING_CONFIGS, QUICK_DOCKING, 0.05, case=1),
    "docking-case2": SceneSpec("docking", DOCKING_CONFIGS, QUICK_DOCKING, 0.05, case=2),
}


class BenchInputError(ValueError):
    """Bad command-line input (exit status 2)."""


def _one_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}".replace("\n", " ")[:400]


#: the zero-delay override (an explicit Gauss-Seidel order, sources last) under which each scene
#: runs the same equations as its monolithic reference loop; the portable scenes declare no
#: order (issue 12), so the bench passes it, as ``report maneuver`` and ``bench docking`` do
def _zero_delay_orders() -> dict:
    from flexrobot.studies.docking.bench import ZERO_DELAY as DOCKING
    from flexrobot.studies.maneuver.scenes import ZERO_DELAY as MANEUVER

    return {"maneuver": tuple(MANEUVER), "docking-case1": tuple(DOCKING), "docking-case2": tuple(DOCKING)}


def _median(xs):
    return float(statistics.median(xs)) if xs else None


def _scene_timing(name: str):
    """(base step, default stop) of a scene, from its SSD."""
    from flexrobot.runner.api import load_scene, open_scene

    with open_scene(name) as ref:
        s = load_scene(ref)
    return s.base_step, s.stop_time - s.start_time


# ------------------------------------------------------------------------------ maneuver
class _ManeuverBench:
    error_kind = "ee_max"

    def __init__(self, name, spec, T):
        from flexrobot.robot.model import RobotModel
        from flexrobot.robot.presets import preset

        self.name, self.spec, self.T = name, spec, T
        self.model = RobotModel(preset("lim1992"))
        self.ref_ee = None

    def errors(self, result):
        from flexrobot.studies.maneuver.bench import _ee

        ee = _ee(result)
        k = min(len(ee), len(self.ref_ee))
        return {"error": float(np.max(np.abs(ee[:k] - self.ref_ee[:k])))}

    def set_reference(self, result):
        from flexrobot.studies.maneuver.bench import _ee

        self.ref_ee = _ee(result)
        return None

    def mono_supported(self, cfg):
        return cfg.method != "RK4" and not cfg.max_step

    def _open_loop_nominal(self, man):
        from flexrobot.controllers.maneuver.plan import nominal_state, zero_order_forces
        from flexrobot.controllers.maneuver.lqr_design import ticks

        kf = ticks(man.tf, self.T)
        N = self.model.n
        x0 = np.zeros((kf + 1, 2 * N))
        F0 = np.zeros((kf + 1, len(self.model.input_names)))
        for k in range(kf + 1):
            q, qd, qdd = nominal_state(self.model, man, k * self.T)
            x0[k, :N], x0[k, N:] = q, qd
            F0[k] = zero_order_forces(self.model, q, qd, qdd)[0]
        return SimpleNamespace(T=self.T, k_f=kf, x0=x0, F0=F0)

    def monolithic(self, cfg, stop):
        """(wall, end-effector (xe, ye) at the samples)."""
        from flexrobot.controllers.maneuver.plan import Maneuver
        from flexrobot.controllers.maneuver.lqr_design import design
        from flexrobot.studies.maneuver.loop import simulate

        t0 = time.perf_counter()
        man = Maneuver()
        d = design(self.model, man, T=self.T) if self.spec.controlled else self._open_loop_nominal(man)
        ts, X, _ = simulate(self.model, d, t_end=stop, method=cfg.method, rtol=cfg.rtol, atol=cfg.atol,
                            open_loop=not self.spec.controlled)
        wall = time.perf_counter() - t0
        N = self.model.n
        return wall, np.array([self.model.end_effector(x[:N])[:2] for x in X])

    def mono_error(self, ee):
        k = min(len(ee), len(self.ref_ee))
        return float(np.max(np.abs(ee[:k] - self.ref_ee[:k])))


# ------------------------------------------------------------------------------- docking
class _DockingBench:
    def __init__(self, name, spec, T):
        self.name, self.spec, self.T = name, spec, T
        self.ref = None
        self.onset = None

    @property
    def error_kind(self):
        return "e_onset" if self.onset is not None else "e_whole"

    def set_reference(self, result):
        from flexrobot.studies.docking import loop as D
        from flexrobot.studies.docking.metrics import as_simresult

        self.ref = as_simresult(result, T=self.T)
        self.onset = D.force_chattering(self.ref)["first_s"]
        return self.onset

    def _errs(self, t, e, ed):
        from flexrobot.studies.docking.bench import _err

        e_w, ed_w = _err(t, e, ed, self.ref, self.onset)
        e_a, ed_a = _err(t, e, ed, self.ref)
        return {"error": e_w, "error_ed": ed_w, "error_whole_run": e_a, "error_ed_whole_run": ed_a}

    def errors(self, result):
        from flexrobot.studies.docking.metrics import as_simresult

        s = as_simresult(result, T=self.T)
        return self._errs(s.t, s.series["e"], s.series["ed"])

    def mono_supported(self, cfg):
        return True

    def monolithic(self, cfg, stop):
        from flexrobot.studies.docking import loop as D

        kw = {"plant_method": cfg.method, "plant_max_step": float(cfg.max_step)}
        if cfg.rtol is not None:
            kw.update(plant_rtol=cfg.rtol, plant_atol=cfg.atol)
        t0 = time.perf_counter()
        r = D.simulate(case=self.spec.case, T=self.T, stop=stop, **kw)
        wall = time.perf_counter() - t0
        if r.failure is not None:
            raise RuntimeError(f"monolithic docking failed at t = {r.failure_time} s: {r.failure}")
        return wall, r

    def mono_error(self, r):
        return self._errs(r.t, r.series["e"], r.series["ed"])["error"]


# ---------------------------------------------------------------------------------- run
def _blank_row(scene, cfg, stop, repeats):
    row = dict.fromkeys(ROW_KEYS)
    row.update(scene=scene, config=cfg.label, method=cfg.method, rtol=cfg.rtol, atol=cfg.atol,
               max_step=float(cfg.max_step), stop_s=float(stop), repeats=repeats,
               is_reference=(cfg == REFERENCE), status="failed")
    return row


def _say(msg, quiet):
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


def bench_scene(name: str, stop: float | None = None, quick: bool = False, repeats: int = 1,
                quiet: bool = True) -> list[dict]:
    """Rows for one scene (see the module docstring)."""
    from flexrobot.runner import run_scene

    spec = SCENES[name]
    T, default_stop = _scene_timing(name)
    if stop is None:
        stop = spec.quick_stop if quick else default_stop
    configs = spec.quick_configs if quick else spec.configs
    b = (_ManeuverBench if spec.kind == "maneuver" else _DockingBench)(name, spec, T)

    order = _zero_delay_orders().get(name)
    run_scene(name, stop=T, order=order)                      # build + imports, untimed
    try:
        b.monolithic(Config("DOP853", 1e-6), T)               # imports, first-call costs, untimed
    except Exception:  # noqa: BLE001 - a real failure shows in the timed runs
        pass
    _say(f"[{name}] reference {REFERENCE.label}, {stop:g} s ...", quiet)
    ref_wall = None
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        ref_result = run_scene(name, stop=stop, params=REFERENCE.params(), order=order)
        ref_wall, ref_cpu = time.perf_counter() - t0, time.process_time() - c0
        onset = b.set_reference(ref_result)
        ref_error = None
    except Exception as exc:  # noqa: BLE001 - a failing reference fails the scene's rows
        ref_error = "reference failed: " + _one_line(exc)
        onset = None
    rows = []
    for cfg in (REFERENCE,) + tuple(configs):
        row = _blank_row(name, cfg, stop, repeats)
        if ref_error is not None:
            row["message"] = ref_error
            row["monolithic_status"] = "n/a"
            rows.append(row)
            continue
        row["error_kind"] = b.error_kind
        row["switching_onset_s"] = onset
        walls, mono_walls, cpus, mono_cpus = [], [], [], []
        errs, mono_err, mono_status, mono_msg, msg = None, None, None, None, None
        for rep in range(repeats):
            if msg is None:
                if cfg == REFERENCE and rep == 0:
                    walls.append(ref_wall)
                    cpus.append(ref_cpu)
                    errs = b.errors(ref_result)
                    if name in EXACT_REFERENCES:
                        row["model_error_reference"], fn = EXACT_REFERENCES[name]
                        row["model_error"] = float(fn(ref_result))
                else:
                    try:
                        t0, c0 = time.perf_counter(), time.process_time()
                        r = run_scene(name, stop=stop, params=cfg.params(), order=order)
                        walls.append(time.perf_counter() - t0)
                        cpus.append(time.process_time() - c0)
                        errs = b.errors(r)
                        if name in EXACT_REFERENCES:
                            row["model_error_reference"], fn = EXACT_REFERENCES[name]
                            row["model_error"] = float(fn(r))
                    except Exception as exc:  # noqa: BLE001 - a failing configuration is a row
                        msg = _one_line(exc)
            if not b.mono_supported(cfg):
                mono_status = "n/a"
                mono_msg = "monolithic code has no RK4 / max_step (solve_ivp)"
            elif mono_status != "failed":
                try:
                    c0 = time.process_time()
                    w, traj = b.monolithic(cfg, stop)
                    mono_cpus.append(time.process_time() - c0)
                    mono_walls.append(w)
                    mono_err = b.mono_error(traj)
                    mono_status = "ok"
                except Exception as exc:  # noqa: BLE001
                    mono_status, mono_msg = "failed", _one_line(exc)
            if msg is not None and mono_status != "ok":
                break
        row["monolithic_status"] = mono_status or ("n/a" if not b.mono_supported(cfg) else "failed")
        row["monolithic_message"] = mono_msg
        if msg is None and errs is not None:
            row.update(errs)
            row["status"] = "ok"
            row["wall_s"] = _median(walls)
            row["cpu_s"] = _median(cpus)
        else:
            row["message"] = msg
        if mono_status == "ok" and mono_walls and len(mono_walls) == repeats:
            row["monolithic_wall_s"] = _median(mono_walls)
            row["monolithic_cpu_s"] = _median(mono_cpus)
            row["monolithic_error"] = mono_err
            if row["status"] == "ok":
                row["ratio_to_monolithic"] = row["wall_s"] / row["monolithic_wall_s"]
        _say(f"[{name}] {cfg.label}: " + (f"scene {row['wall_s']:.3f} s, error {row['error']:.2e}"
                                            if row["status"] == "ok" else f"failed: {row['message']}")
             + (f"; monolithic {row['monolithic_wall_s']:.3f} s" if row["monolithic_wall_s"] else ""), quiet)
        rows.append(row)
    return rows


def run(scenes=tuple(SCENES), stop: float | None = None, quick: bool = False, repeats: int = 1,
        quiet: bool = True) -> list[dict]:
    """All rows, scene by scene, in a fixed order.

    Parameters
    ----------
    scenes : sequence of str
        The scenes (default all four of :data:`SCENES`).
    stop : float, optional
        Stop time of every scene, s (None: each scene's own, or its quick stop).
    quick : bool
        Short stops and fewer configurations.
    repeats : int
        Timed runs per configuration (the wall time is their median).
    quiet : bool
        No progress on stderr.

    Returns
    -------
    list of dict
        One row per scene and configuration (:func:`bench_scene`).
    """
    rows = []
    for name in scenes:
        rows.extend(bench_scene(name, stop=stop, quick=quick, repeats=repeats, quiet=quiet))
    return rows


# ------------------------------------------------------------------------------- output
_HEAD = (f"{'scene':<22} {'config':<14} {'method':<6} {'rtol':>6} {'max_step':>8} {'stop[s]':>7} "
         f"{'wall[s]':>8} {'cpu[s]':>8} {'error':>8} {'kind':<7} {'mono[s]':>8} {'ratio':>6} {'model_err':>9} {'status':<6} note")


def _f(v, fmt, width):
    return f"{'':>{width}}" if v is None else f"{v:>{width}{fmt}}"


def format_row(r: dict) -> str:
    note = []
    if r["is_reference"]:
        note.append("reference")
    if r["status"] != "ok" and r["message"]:
        note.append(r["message"])
    if r["monolithic_status"] == "n/a":
        note.append("mono n/a")
    elif r["monolithic_status"] == "failed":
        note.append("mono failed: " + (r["monolithic_message"] or ""))
    rtol = "-" if r["rtol"] is None else f"{r['rtol']:.0e}"
    return (f"{r['scene']:<22} {r['config']:<14} {r['method']:<6} {rtol:>6} {r['max_step']:>8.1e} "
            f"{r['stop_s']:>7g} {_f(r['wall_s'], '.3f', 8)} {_f(r.get('cpu_s'), '.3f', 8)} {_f(r['error'], '.1e', 8)} "
            f"{(r['error_kind'] or '-'):<7} {_f(r['monolithic_wall_s'], '.3f', 8)} "
            f"{_f(r['ratio_to_monolithic'], '.2f', 6)} "
            f"{('-' if r['model_error'] is None else format(r['model_error'], '.1e')):>9} "
            f"{r['status']:<6} {'; '.join(note)}").rstrip()


LEGEND = ("error: ee_max = max |(xe, ye) - ref| [m]; e_onset = max |e - e_ref| over x, y, theta [m, rad] up to "
          "the reference's sgn-switching onset; e_whole = the same over the whole run. ref = same scene, plant "
          "DOP853 rtol 1e-12 atol 1e-14. ratio = scene wall / monolithic wall (same config, same process). "
          "max_step 0 = unlimited (RK4: one sub-step per T). model_err = against a geometrically exact reference "
          "where the scene has one ('-': none; the torque case's model errors: flexrobot bench plant --case "
          "torque / --case models).")


def format_table(rows: list[dict], header: str | None = None) -> str:
    """The work-precision table as text: header, one line per row, per-scene notes, legend.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`run`.
    header : str, optional
        A first line (the command, time, load average).

    Returns
    -------
    str
    """
    lines = [header] if header else []
    lines += [_HEAD] + [format_row(r) for r in rows]
    onsets = {r["scene"]: r["switching_onset_s"] for r in rows if r["error_kind"] in ("e_onset", "e_whole")}
    for s, o in onsets.items():
        lines.append(f"{s}: sgn-switching onset in the reference at "
                     + (f"{o:g} s" if o is not None else "none within the run (whole-run error)")
                     + "; whole-run max|e-e_ref|: "
                     + ", ".join(f"{r['config']} {r['error_whole_run']:.1e}" for r in rows
                                 if r["scene"] == s and r["error_whole_run"] is not None))
    lines.append(LEGEND)
    return "\n".join(lines)


def plot_scene(rows: list[dict], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["status"] == "ok"]
    pos = [v for r in ok for v in (r["error"], r["monolithic_error"]) if v]
    floor = (min(pos) / 10.0) if pos else 1e-16
    methods = sorted({r["method"] for r in rows})
    colors = {m: plt.get_cmap("tab10")(i) for i, m in enumerate(methods)}
    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    for r in ok:
        c = colors[r["method"]]
        y = r["error"] if r["error"] else floor
        ax.scatter([r["wall_s"]], [y], color=c, marker="o" if r["error"] else "v", s=40, zorder=3)
        ax.annotate(r["config"] + (" (ref)" if r["is_reference"] else ""), (r["wall_s"], y), fontsize=7,
                    xytext=(4, 3), textcoords="offset points")
        if r["monolithic_wall_s"]:
            my = r["monolithic_error"] if r["monolithic_error"] else floor
            ax.scatter([r["monolithic_wall_s"]], [my], facecolors="none", edgecolors=c, marker="s", s=40, zorder=3)
            ax.plot([r["wall_s"], r["monolithic_wall_s"]], [y, my], color=c, lw=0.6, ls=":")
    ax.scatter([], [], color="k", marker="o", label="scene (FMUs + runner)")
    ax.scatter([], [], facecolors="none", edgecolors="k", marker="s", label="monolithic (no FMI)")
    ax.scatter([], [], color="k", marker="v", label="error 0, drawn at the floor")
    for m in methods:
        ax.scatter([], [], color=colors[m], label=m)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall time [s]")
    kind = next((r["error_kind"] for r in rows if r["error_kind"]), "")
    ax.set_ylabel({"ee_max": "max |ee - ee_ref| [m]", "e_onset": "max |e - e_ref| to switching onset [m, rad]",
                   "e_whole": "max |e - e_ref| [m, rad]"}.get(kind, "error"))
    failed = [r["config"] for r in rows if r["status"] != "ok"]
    ax.set_title(f"{rows[0]['scene']}, {rows[0]['stop_s']:g} s: work-precision (ref DOP853 rtol 1e-12)"
                 + (f"\nfailed: {', '.join(failed)}" if failed else ""), fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _json_safe(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _parse(argv):
    from flexrobot.runner.cli import PlainHelpFormatter
    p = argparse.ArgumentParser(prog="flexrobot bench all", description=__doc__.split("\n\n")[0], formatter_class=PlainHelpFormatter)
    p.add_argument("--scenes", default=",".join(SCENES), help="comma-separated scenes (default: all four)")
    p.add_argument("--stop", type=str, default=None, help="override every scene's stop time, s")
    p.add_argument("--quick", action="store_true", help="short stops and two or three configurations per scene")
    p.add_argument("--repeats", "--repeat", type=str, default="1", help="runs per configuration; medians are quoted")
    p.add_argument("--out", default="results/bench/all", help="folder for table.txt, rows.json, <scene>.png")
    p.add_argument("--json", action="store_true", help="print the rows as JSON instead of the table")
    ns = p.parse_args(list(argv or []))
    scenes = [s.strip() for s in ns.scenes.split(",") if s.strip()]
    if not scenes:
        raise BenchInputError(f"--scenes: no scene given in {ns.scenes!r}; choose from {list(SCENES)}")
    for s in scenes:
        if s not in SCENES:
            raise BenchInputError(f"--scenes: unknown scene {s!r}; choose from {list(SCENES)}")
    if len(set(scenes)) != len(scenes):
        raise BenchInputError(f"--scenes: a scene is listed twice in {ns.scenes!r}")
    try:
        repeats = int(ns.repeats)
    except ValueError:
        raise BenchInputError(f"--repeats: {ns.repeats!r} is not an integer") from None
    if repeats < 1:
        raise BenchInputError(f"--repeats: {repeats} must be >= 1")
    stop = None
    if ns.stop is not None:
        try:
            stop = float(ns.stop)
        except ValueError:
            raise BenchInputError(f"--stop: {ns.stop!r} is not a number") from None
        if not (math.isfinite(stop) and stop > 0):
            raise BenchInputError(f"--stop: {ns.stop!r} must be a positive finite time in s")
        for s in scenes:
            T, _ = _scene_timing(s)
            k = round(stop / T)
            if k < 1 or abs(k * T - stop) > 1e-9 * max(1.0, stop):
                raise BenchInputError(f"--stop: {stop:g} s is not a positive multiple of scene {s!r}'s "
                                      f"communication step T = {T:g} s")
    return ns, scenes, stop, repeats


def main(argv=None) -> int:
    """``flexrobot bench all``: run the benchmark, write ``table.txt``, ``rows.json`` and PNGs.

    Parameters
    ----------
    argv : list of str, optional
        The command's arguments (see the module docstring; None: none).

    Returns
    -------
    int
        0, or 2 for bad arguments.
    """
    try:
        ns, scenes, stop, repeats = _parse(argv)
    except BenchInputError as exc:
        print(f"flexrobot bench all: error: {exc}", file=sys.stderr)
        return 2
    load0 = os.getloadavg()
    started = datetime.now(timezone.utc)
    out = Path(ns.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for s in scenes:  # rows.json is rewritten after each scene, so a long run leaves partial results
        rows += bench_scene(s, stop=stop, quick=ns.quick, repeats=repeats, quiet=False)
        (out / "rows.json").write_text(json.dumps([{k: _json_safe(r[k]) for k in ROW_KEYS} for r in rows],
                                                  indent=1) + "\n")
    load1 = os.getloadavg()
    rows = [{k: _json_safe(r[k]) for k in ROW_KEYS} for r in rows]
    header = (f"flexrobot bench all{' --quick' if ns.quick else ''}{f' --stop {stop:g}' if stop else ''}: "
              f"{started:%Y-%m-%d %H:%M} UTC, "
              f"{(datetime.now(timezone.utc) - started).total_seconds():.0f} s, repeats {repeats} (medians), "
              f"load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} before, "
              f"{load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f} after, {os.cpu_count()} cpus")
    table = format_table(rows, header)
    (out / "table.txt").write_text(table + "\n")
    (out / "rows.json").write_text(json.dumps(rows, indent=1) + "\n")
    for s in scenes:
        plot_scene([r for r in rows if r["scene"] == s], out / f"{s}.png")
    if ns.json:
        print(json.dumps(rows))
    else:
        print(table)
        print(f"files: {out / 'table.txt'}, {out / 'rows.json'}, " + ", ".join(str(out / f'{s}.png') for s in scenes))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main(sys.argv[1:]))
