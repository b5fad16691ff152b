r"""One packed scene in four FMI masters: libcosimpy, ecospy, fmpy's ``simulate_ssp`` and ours.

Each adapter runs a packed ``.ssp`` to its stop time (or to the first failure) and returns a
:class:`MasterRun`: the recorded columns and, for every row, the **communication point at
which the values were read**, ``t_k = start + k h`` after the macro step ``[t_{k-1}, t_k]``,
``k = 1 .. n``. Row 0 (after initialization) is left out, because fmpy does not record it.
:func:`metrics` computes the scene's figures from those columns alone, whatever the master,
and :func:`compare` gives the agreement of two runs.

The masters' quirks, and what each adapter does about them
------------------------------------------------------------
``libcosimpy`` (0.0.6)
    Jacobi: every component steps from the values transferred after the previous macro
    step. Applies only component-level ParameterBindings, each component's *first* set,
    and skips a name it cannot apply with only a log warning. A refused step makes
    ``execution.step()`` return False; the message is
    ``libcosimpy._internal.get_last_error_message()``.
``ecospy`` (0.7.2)
    ``EcosSimulation(step_size=h, ssp_path=...)``, ``init(parameter_set=NAME)``,
    ``step(1)`` ``round(stop / h)`` times (``step_until`` accumulates time and stops one
    step short). Ecos ignores fmi2Discard and steps on: the adapter reports the first
    non-finite value as the failure. Values are read with ``get_real("comp::var")``.
``fmpy.ssp.simulate_ssp`` (0.3.32)
    Jacobi with *no* initial propagation: connected inputs read 0.0 at the first step,
    unconnected ones throughout. Never applies the SSD's ParameterBindings; the adapter
    passes the scene's bindings as ``parameter_set=`` (``component.variable`` names) except
    String ones, which fmpy cannot set (they are listed in ``MasterRun.skipped``).
    Ignores DefaultExperiment, so the adapter passes ``stop_time`` and ``step_size``. Stamps
    each row with the step's *start* time and accumulates ``t += h``: the adapter rebuilds
    ``t_k = start + k h``. Records only declared SSD connectors.
``flexrobot`` (ours)
    :func:`flexrobot.runner.run_scene` with ``algorithm`` = ``gauss-seidel`` (the declared
    step order) or ``jacobi``; row 0 is dropped.
"""

from __future__ import annotations

import glob
import math
import os
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from flexrobot.runner.timegrid import TimeGrid

__all__ = ["MasterRun", "MASTERS", "scene_info", "run_master", "run_libcosim", "run_ecos", "run_fmpy",
           "run_flexrobot", "metrics", "compare"]

MASTERS = ("libcosim", "ecos", "fmpy", "flexrobot-gs", "flexrobot-jacobi")

#: variables the docking metrics need (declared as SSD connectors so that fmpy records them)
DOCKING_NEEDS = ("controller.t_sample", *(f"controller.{v}[{i}]" for v in ("e", "ed", "V") for i in (1, 2, 3)),
                 "controller.Fx", "controller.Fy", "plant.u12", "plant.u23")
MANEUVER_NEEDS = ("plant.xe", "plant.ye", "plant.u12", "plant.u23")


@dataclass
class MasterRun:
    """The outcome of one scene in one master.

    Attributes
    ----------
    master : str
        One of :data:`MASTERS`.
    scene : str
        The SSD system's name.
    time : numpy.ndarray
        ``t_k`` [s], k = 1 .. steps_done: the communication point at which row k was read.
    series : dict of str to numpy.ndarray
        ``"component.variable"`` -> values, one per row.
    steps : int
        Macro steps to the stop time, ``round((stop - start) / h)``.
    steps_done : int
        Macro steps completed (and recorded).
    error : str or None
        Why the run stopped early (the master's message), None if it reached the stop time.
    parameters : dict
        ``"component.variable"`` -> value of the scene's bindings (used by the metrics).
    skipped : list of str
        Bindings the master could not apply.
    """

    master: str
    scene: str
    time: np.ndarray
    series: dict
    steps: int
    steps_done: int
    error: str | None = None
    parameters: dict = field(default_factory=dict)
    skipped: list = field(default_factory=list)

    @property
    def to_stop(self) -> bool:
        """True if every macro step to the stop time ran."""
        return self.error is None and self.steps_done == self.steps


@dataclass
class SceneInfo:
    name: str
    start: float
    stop: float
    step: float
    outputs: list          # declared SSD output connectors, "comp.var"
    parameters: dict       # "comp.var" -> value (SSD bindings as our loader resolves them)
    kinds: dict            # "comp.var" -> FMI type of the declared connectors


def scene_info(ssp: str | os.PathLike) -> SceneInfo:
    """Name, experiment, declared output connectors and bindings of a packed scene.

    Parameters
    ----------
    ssp : path-like
        The packed ``.ssp`` scene.

    Returns
    -------
    SceneInfo
    """
    from flexrobot.runner import load_scene, open_scene

    with open_scene(Path(ssp)) as ref:
        st = load_scene(ref)
        with zipfile.ZipFile(ssp) as zf:
            ssd = zf.read("SystemStructure.ssd").decode("utf-8")
        outputs, kinds = [], {}
        for m in re.finditer(r'<ssd:Component name="([^"]+)"(.*?)</ssd:Component>', ssd, re.S):
            for var, kind, typ in re.findall(r'<ssd:Connector name="([^"]+)" kind="(\w+)"><ssc:(\w+)', m.group(2)):
                kinds[f"{m.group(1)}.{var}"] = typ
                if kind == "output":
                    outputs.append(f"{m.group(1)}.{var}")
        params = {f"{c.name}.{k}": v for c in st.components for k, v in c.parameters.items()}
        return SceneInfo(st.name, float(st.start_time), float(st.start_time + st.n_steps * st.base_step),
                         float(st.base_step), outputs, params, kinds)


def _grid(info: SceneInfo, n: int) -> np.ndarray:
    """``t_1 .. t_n``, correctly rounded (the runner's and libcosim's communication points)."""
    return TimeGrid(info.start, info.step).times(n + 1)[1:]


def _wanted(info: SceneInfo, record: Sequence[str] | None) -> list[str]:
    names = list(info.outputs)
    for r in record or ():
        if r not in names:
            names.append(r)
    return names


# --------------------------------------------------------------------------- libcosim
def run_libcosim(ssp, record: Sequence[str] | None = None) -> MasterRun:
    """Run a packed scene in libcosim (libcosimpy's ``CosimExecution.from_ssp_file``).

    Parameters
    ----------
    ssp : path-like
        The packed ``.ssp`` scene.
    record : sequence of str, optional
        ``component.variable`` names to record besides the declared output connectors.

    Returns
    -------
    MasterRun
    """
    from libcosimpy import _internal
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    info = scene_info(ssp)
    names = _wanted(info, record)
    n = round((info.stop - info.start) / info.step)
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    dec = (lambda s: s.decode() if isinstance(s, bytes) else s)  # noqa: E731
    idx = {dec(i.name): i.index for i in ex.slave_infos()}
    per: dict[int, list] = {}
    order = []
    for name in names:
        comp, var = name.split(".", 1)
        vrs = {dec(v.name): v.reference for v in ex.slave_variables(idx[comp])}
        per.setdefault(idx[comp], []).append(vrs[var])
        order.append((idx[comp], len(per[idx[comp]]) - 1))
    rows, error = [], None
    for _ in range(n):
        if not ex.step():
            error = _internal.get_last_error_message()
            error = dec(error) if error is not None else "step() returned False"
            break
        vals = {i: obs.last_real_values(i, vr) for i, vr in per.items()}
        rows.append([vals[i][j] for i, j in order])
    arr = np.array(rows, float).reshape(len(rows), len(names))
    return MasterRun("libcosim", info.name, _grid(info, len(rows)), dict(zip(names, arr.T)), n, len(rows),
                     error, info.parameters)


# --------------------------------------------------------------------------- ecos
def run_ecos(ssp, record: Sequence[str] | None = None, parameter_set: str | None = None) -> MasterRun:
    """Run a packed scene in Ecos (ecospy); the first non-finite value counts as the failure.

    Parameters
    ----------
    ssp : path-like
        The packed ``.ssp`` scene.
    record : sequence of str, optional
        ``component.variable`` names to record besides the declared output connectors.
    parameter_set : str, optional
        Name of a parameter set of the scene (``init(parameter_set=NAME)``).

    Returns
    -------
    MasterRun
    """
    from ecospy import EcosSimulation

    info = scene_info(ssp)
    names = [nm for nm in _wanted(info, record) if info.kinds.get(nm, "Real") == "Real"]
    n = round((info.stop - info.start) / info.step)
    sim = EcosSimulation(step_size=info.step, ssp_path=str(ssp))
    rows, error = [], None
    try:
        sim.init(parameter_set=parameter_set)
        ids = [nm.replace(".", "::", 1) for nm in names]
        for k in range(n):
            sim.step(1)
            row = [sim.get_real(i) for i in ids]
            rows.append(row)
            if not all(math.isfinite(v) for v in row):
                bad = names[next(j for j, v in enumerate(row) if not math.isfinite(v))]
                error = f"non-finite {bad} after the step ending at {info.start + (k + 1) * info.step:.6g} s"
                break
    finally:
        sim.terminate()
        sim.free()
    arr = np.array(rows, float).reshape(len(rows), len(names))
    return MasterRun("ecos", info.name, _grid(info, len(rows)), dict(zip(names, arr.T)), n, len(rows),
                     error, info.parameters)


# --------------------------------------------------------------------------- fmpy
class _Param:
    def __init__(self, name, value):
        self.name, self.value = name, value


class _ParamSet:
    def __init__(self, params):
        self.parameters = [_Param(k, v) for k, v in params.items()]


def run_fmpy(ssp, record: Sequence[str] | None = None, pass_bindings: bool = True) -> MasterRun:
    """Run a packed scene in ``fmpy.ssp.simulate_ssp`` (only declared connectors are recorded).

    Parameters
    ----------
    ssp : path-like
        The packed ``.ssp`` scene.
    record : sequence of str, optional
        ``component.variable`` names to record besides the declared output connectors.
    pass_bindings : bool
        Pass the scene's non-String bindings as ``parameter_set=`` (fmpy ignores the SSD's own).

    Returns
    -------
    MasterRun
    """
    from fmpy.ssp.simulation import simulate_ssp

    info = scene_info(ssp)
    n = round((info.stop - info.start) / info.step)
    params, skipped = {}, []
    for k, v in info.parameters.items():
        if isinstance(v, str):
            skipped.append(f"{k}={v!r} (fmpy cannot set a String)")
        elif pass_bindings:
            params[k] = v
    error = None
    try:
        res = simulate_ssp(str(ssp), start_time=info.start, stop_time=info.stop, step_size=info.step,
                           parameter_set=_ParamSet(params) if params else None)
    except Exception as exc:  # fmpy raises FMICallException (and Exception) on a refused step
        return MasterRun("fmpy", info.name, np.empty(0), {}, n, 0, f"{type(exc).__name__}: {exc}",
                         info.parameters, skipped)
    rows = len(res)
    cols = {nm: np.asarray(res[nm], float) for nm in res.dtype.names if nm != "time"}
    want = [nm for nm in _wanted(info, record) if nm in cols]
    if rows < n:
        error = f"simulate_ssp made {rows} steps for {n}"
    elif rows > n:  # it accumulates t += h: 401 steps for 4.0 / 0.01; the extra row is dropped
        skipped.append(f"row {rows} (t = {info.start + rows * info.step:.6g} s) past the stop time")
        rows = n
    return MasterRun("fmpy", info.name, _grid(info, rows), {nm: cols[nm][:rows] for nm in want}, n, rows,
                     error, info.parameters, skipped)


# --------------------------------------------------------------------------- ours
def run_flexrobot(ssp, record: Sequence[str] | None = None, algorithm: str = "gauss-seidel",
                  order: Sequence[str] | None = None) -> MasterRun:
    """Run a packed scene in flexrobot's own master (row 0 after initialization dropped).

    Parameters
    ----------
    ssp : path-like
        The packed ``.ssp`` scene.
    record : sequence of str, optional
        ``component.variable`` names to record besides the declared output connectors.
    algorithm : {"gauss-seidel", "jacobi"}
        Our algorithm; without ``order`` the default derives the order (= Jacobi here).
    order : sequence of str, optional
        An explicit order: the zero-delay override.

    Returns
    -------
    MasterRun
    """
    from flexrobot.errors import FlexrobotError
    from flexrobot.runner import run_scene

    info = scene_info(ssp)
    names = _wanted(info, record)
    n = round((info.stop - info.start) / info.step)
    master = "flexrobot-gs" if algorithm == "gauss-seidel" else "flexrobot-jacobi"
    try:
        res = run_scene(Path(ssp), algorithm=algorithm, order=order,
                        record=[glob.escape(nm) for nm in names])  # fnmatch patterns: "F0[1]" is literal
    except FlexrobotError as exc:
        return MasterRun(master, info.name, np.empty(0), {}, n, 0, str(exc), info.parameters)
    series = {nm: np.asarray(res.series[nm], float)[1:] for nm in names if nm in res.series}
    return MasterRun(master, info.name, np.asarray(res.time, float)[1:], series, n, res.steps, None,
                     info.parameters)


def run_master(master: str, ssp, record: Sequence[str] | None = None) -> MasterRun:
    """Dispatch on a name of :data:`MASTERS`.

    Parameters
    ----------
    master : str
        One of :data:`MASTERS`.
    ssp : path-like
        The packed ``.ssp`` scene.
    record : sequence of str, optional
        ``component.variable`` names to record besides the declared output connectors.

    Returns
    -------
    MasterRun
    """
    if master == "libcosim":
        return run_libcosim(ssp, record)
    if master == "ecos":
        return run_ecos(ssp, record)
    if master == "fmpy":
        return run_fmpy(ssp, record)
    if master == "flexrobot-gs":
        return run_flexrobot(ssp, record, "gauss-seidel")
    if master == "flexrobot-jacobi":
        return run_flexrobot(ssp, record, "jacobi")
    raise ValueError(f"master must be one of {MASTERS}, not {master!r}")


# --------------------------------------------------------------------------- metrics
class _View:
    """What the scenes' metrics hooks read from a runner Result: time, series, parameters."""

    def __init__(self, run: MasterRun, time, series):
        self.time, self.series, self.parameters = time, series, run.parameters


def metrics(run: MasterRun) -> dict:
    """The scene's figures from the columns of a run, whatever the master.

    Maneuver scenes (``plant.xe``/``ye`` and a generator): ``ee_error_maneuver_m`` (max over
    0 < t <= t_f of the end-effector error against the planned X_E(t), paper 1 §8) and
    ``ee_error_final_m`` (max over t_f <= t <= 4 s), from
    :func:`flexrobot.studies.maneuver.metrics.maneuver`. Docking scenes (a tracker):
    ``settle_time_s`` per x, y, θ and ``peak_tip_deflection_m`` [m], from
    :func:`flexrobot.studies.docking.loop.settling_times`; the plant's deflection at a sample
    t_s is the row read at t_s. The metrics cover the rows recorded (a run that stopped early
    gives the figures of its part, flagged ``to_stop`` False).

    Parameters
    ----------
    run : MasterRun

    Returns
    -------
    dict
    """
    out = {"to_stop": run.to_stop, "t_end_s": float(run.time[-1]) if run.time.size else None}
    s = run.series
    if not run.time.size:
        return out
    if "plant.xe" in s and "generator.F0[1]" in s:
        from flexrobot.studies.maneuver.metrics import maneuver

        m = maneuver(_View(run, run.time, s))
        out.update({k: m[k] for k in ("ee_error_maneuver_m", "ee_error_final_m", "ee_error_max_m",
                                      "tip_deflection_peak_m")})
    elif "controller.t_sample" in s or "tracker.t_sample" in s:
        from flexrobot.studies.docking.loop import COMPONENTS, SimResult, settling_times
        from flexrobot.studies.docking.metrics import tracker_name

        tr = tracker_name(s)
        ts = np.asarray(s[f"{tr}.t_sample"], float)
        ok = np.isfinite(ts)
        ser = {v: np.stack([np.asarray(s[f"{tr}.{v}[{i}]"], float)[ok] for i in (1, 2, 3)], axis=1)
               for v in ("V", "e", "ed")}
        st = settling_times(SimResult(ts[ok], ser))
        out["settle_time_s"] = {k: st[k]["t"] for k in COMPONENTS}
        if "plant.u12" in s:
            # the plant's value at each sample time t_s: the row read at t_s (if recorded)
            pos = np.searchsorted(run.time, ts[ok] - 1e-9 * run.time[-1])
            have = (pos < run.time.size) & (np.abs(run.time[np.minimum(pos, run.time.size - 1)] - ts[ok])
                                            <= 1e-9 * max(1.0, run.time[-1]))
            rows = pos[have]
            qu = np.stack([np.asarray(s["plant.u12"], float)[rows], np.asarray(s["plant.u23"], float)[rows]],
                          axis=1)
            out["peak_tip_deflection_m"] = float(np.max(np.abs(qu))) if qu.size else float("nan")
    return out


def compare(a: MasterRun, b: MasterRun, rtol: float = 1e-9) -> dict:
    """Agreement of two runs on their common outputs and rows.

    Parameters
    ----------
    a, b : MasterRun
        The runs; ``b`` gives the scale max|y| of each output.
    rtol : float
        Relative threshold of the first difference reported.

    Returns ``max_rel`` (max over outputs of max_k |a - b| / max_k |b|), the output where
    it is largest, and the first time and output at which |a - b| > ``rtol`` * max|b|
    (None if they agree everywhere).
    """
    common = [nm for nm in a.series if nm in b.series]
    n = min(a.time.size, b.time.size)
    worst, worst_name, first = 0.0, None, None
    for nm in common:
        x, y = np.asarray(a.series[nm][:n], float), np.asarray(b.series[nm][:n], float)
        scale = max(float(np.nanmax(np.abs(y))) if n else 0.0, 1e-300)
        d = np.abs(x - y) / scale
        d = np.where(np.isnan(x) & np.isnan(y), 0.0, d)
        d = np.where(np.isnan(d), np.inf, d)
        r = float(d.max()) if n else 0.0
        if r > worst:
            worst, worst_name = r, nm
        bad = np.flatnonzero(d > rtol)
        if bad.size and (first is None or a.time[bad[0]] < first[0]):
            first = (float(a.time[bad[0]]), nm)
    return {"outputs": len(common), "rows": n, "max_rel": worst, "worst": worst_name, "first_diff": first}
