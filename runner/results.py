"""Observers: results (CSV, JSON summary), plots, progress bar, the metrics hook.

- CSV: header ``time`` then ``<instance>.<variable>``, one row per base tick, written
  atomically (:func:`flexrobot.runner.outcome.atomic_write`: temporary name in the output
  folder, fsync, rename; the umask decides the mode) only after the run succeeded. A failed
  run leaves ``<scene>.csv.partial`` instead (:mod:`flexrobot.runner.outcome`).
- JSON summary (:meth:`Result.summary`): ``scene``, ``status`` (``ok``), ``wall_s``, ``steps``,
  ``final`` (last value of every recorded variable), ``files`` (written paths) and
  ``metrics``. Non-finite values are ``null``.
- Metrics hook: a scene may declare, in the ``ssd:System`` annotations of type
  ``org.flexrobot``::

      <flexrobot:Metrics module="flexrobot.controllers.metrics" function="maneuver"
                         record="plant.theta*,ctrl.u*"/>

  After the run the master calls ``module.function(result)`` with the :class:`Result`
  (``.time``, ``.series``, ``.parameters``...) and stores the returned dict under
  ``metrics``. ``record`` (optional, comma-separated patterns) adds variables to the default
  CSV selection. The generic master only calls the hook; it knows nothing of the metrics.
- Progress: a tqdm bar on stderr showing the simulated time, redrawn about every 0.2 s of wall
  time; it shows after about one second, only when stderr is a terminal and ``--quiet`` is
  not given.
"""

from __future__ import annotations

import fnmatch
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from flexrobot.errors import MetricsFailed
from flexrobot.runner.structure import SystemStructure


@dataclass
class Result:
    """The outcome of one run.

    Attributes
    ----------
    scene : str
        Scene name.
    time : numpy.ndarray
        ``t_k`` for k = 0..steps.
    series : dict of str to numpy.ndarray
        ``"<instance>.<variable>"`` -> values at every tick.
    steps : int
        Number of base steps.
    wall_s : float
        Wall-clock time of initialization + stepping.
    algorithm : str
        ``gauss-seidel`` or ``jacobi``.
    structure : SystemStructure
        The validated structure that ran.
    files : dict of str to str
        Written files (``csv``, ``json``, ``plot...``).
    recorded : dict
        With an explicit ``record`` selection: ``asked`` (the user's columns) and
        ``for_metrics`` (columns added for the metrics hook).
    metrics : dict
        What the scene's metrics hook returned (empty without a hook).
    """

    scene: str
    time: np.ndarray
    series: dict[str, np.ndarray]
    steps: int
    wall_s: float
    algorithm: str
    structure: SystemStructure
    files: dict[str, str] = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    #: with ``--record``: ``{"asked": [...], "for_metrics": [...]}``, the columns the user asked
    #: for and those added because the metrics hook reads them (empty without ``--record``)
    recorded: dict = field(default_factory=dict)

    @property
    def parameters(self) -> dict[str, object]:
        """Every value the master set: ``"<instance>.<variable>"`` -> value."""
        return {f"{c.name}.{k}": v for c in self.structure.components for k, v in c.parameters.items()}

    @property
    def final(self) -> dict[str, float]:
        """Last value of every recorded variable."""
        return {k: _jsonable(v[-1]) for k, v in self.series.items()}

    def __getitem__(self, name: str) -> np.ndarray:
        return self.series[name]

    def summary(self) -> dict:
        """The JSON summary (see the module docstring)."""
        return {
            "scene": self.scene,
            "status": "ok",
            "algorithm": self.algorithm,
            "start": float(self.time[0]),
            "stop": float(self.time[-1]),
            "step": self.structure.base_step,
            "wall_s": round(self.wall_s, 6),
            "steps": self.steps,
            "final": self.final,
            "files": dict(self.files),
            "metrics": self.metrics,
            **({"recorded": self.recorded} if self.recorded else {}),
        }


def _jsonable(v):
    """JSON-ready values: numpy scalars to Python, NaN and +-inf to None (JSON null)."""
    from flexrobot.runner.outcome import jsonable

    return jsonable(v)


def select(structure: SystemStructure, patterns: list[str] | None) -> list[tuple[str, str]]:
    """Choose the recorded variables.

    Parameters
    ----------
    structure : SystemStructure
    patterns : list of str or None
        fnmatch patterns over ``<instance>.<variable>``; None: every connected output, every
        declared output connector, plus the metrics hook's ``record`` patterns.

    Returns
    -------
    list of (component, variable)
    """
    allv = [(c.name, v.name) for c in structure.components for v in c.fmu.variables.values()
            if v.type in ("Real", "Integer", "Enumeration", "Boolean")]
    chosen: list[tuple[str, str]] = []
    if patterns is None:
        for con in structure.connections:
            if con.type != "String" and (con.start, con.start_var) not in chosen:
                chosen.append((con.start, con.start_var))
        for c in structure.components:
            for cname, kind in c.connectors:
                v = c.fmu.variables.get(cname)
                if kind == "output" and v is not None and v.type != "String" and (c.name, cname) not in chosen:
                    chosen.append((c.name, cname))
        patterns = list(structure.metrics.record) if structure.metrics else []
    for pat in patterns:
        for cv in allv:
            if matches(f"{cv[0]}.{cv[1]}", pat) and cv not in chosen:
                chosen.append(cv)
    return chosen


def write_csv(path: Path, time: np.ndarray, series: Mapping[str, np.ndarray]) -> Path:
    """Write ``time`` + series as CSV atomically (:func:`flexrobot.runner.outcome.atomic_write`)."""
    from flexrobot.runner.outcome import atomic_write

    path = Path(path)
    cols = [time] + [np.asarray(v, dtype=float) for v in series.values()]
    data = np.column_stack(cols) if cols else np.empty((0, 0))
    with atomic_write(path, newline="") as fh:
        fh.write(",".join(["time", *series.keys()]) + "\n")
        np.savetxt(fh, data, delimiter=",", fmt="%.17g")
    return path


def write_json(path: Path, obj: dict) -> Path:
    """Write a JSON file atomically (strict JSON: NaN -> null; see :mod:`flexrobot.runner.outcome`)."""
    from flexrobot.runner.outcome import write_json as _write

    return _write(path, obj)


def plot(path_stem: Path, result: Result, pattern: str = "*", per_figure: int = 8) -> list[Path]:
    """Plot time histories of the series matching ``pattern`` into PNG files.

    Returns
    -------
    list of pathlib.Path
        ``<stem>.png`` (or ``<stem>-2.png``, ... when more than ``per_figure`` series).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n in result.series if any(matches(n, p) for p in pattern.split(","))]
    units = variable_units(result.structure)
    out = []
    for i in range(0, len(names), per_figure):
        chunk = names[i:i + per_figure]
        fig, axes = plt.subplots(len(chunk), 1, sharex=True, squeeze=False,
                                 figsize=(8, 1.8 * len(chunk) + 0.8))
        for ax, name in zip(axes[:, 0], chunk):
            ax.plot(result.time, result.series[name], lw=1)
            unit = units.get(name)
            ax.set_ylabel(f"{name} [{unit}]" if unit else name, rotation=0, ha="right", fontsize=8)
            ax.grid(True, alpha=0.3)
        axes[-1, 0].set_xlabel("time [s]")
        fig.suptitle(f"{result.scene} ({result.algorithm})", fontsize=10)
        fig.tight_layout()
        p = Path(f"{path_stem}{'' if i == 0 else '-%d' % (i // per_figure + 1)}.png")
        p.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(p, dpi=110)
        plt.close(fig)
        out.append(p)
    return out


_UNIT = re.compile(r"\[([^\[\]]{1,20})\]\s*(?:\([^()]*\))?\s*$")


def variable_units(structure: SystemStructure) -> dict[str, str]:
    """``"<instance>.<variable>"`` -> unit, from each FMU's modelDescription: the ``unit``
    attribute of the type element, else a trailing ``[unit]`` in the description (the
    project's FMUs write ``"... [N m] (paper 1, Eq. 19)"``)."""
    import xml.etree.ElementTree as ET
    import zipfile

    out: dict[str, str] = {}
    cache: dict[str, dict[str, str]] = {}
    for c in structure.components:
        key = str(c.fmu.path)
        if key not in cache:
            found: dict[str, str] = {}
            try:
                with zipfile.ZipFile(c.fmu.path) as zf:
                    root = ET.fromstring(zf.read("modelDescription.xml"))
            except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
                root = None
            for sv in root.iter("ScalarVariable") if root is not None else ():
                unit = next((el.get("unit") for el in sv if el.get("unit")), None)
                if unit is None:
                    m = _UNIT.search(sv.get("description") or "")
                    unit = m.group(1) if m else None
                if unit:
                    found[sv.get("name")] = unit
            cache[key] = found
        out.update({f"{c.name}.{v}": u for v, u in cache[key].items()})
    return out


def matches(name: str, pattern: str) -> bool:
    """True if ``name`` is ``pattern`` itself or matches it as an fnmatch pattern.

    A variable's own name always selects it, so ``plant.q[11]`` means that variable (as a pure
    fnmatch pattern its ``[11]`` would be a character class and match ``plant.q1``).
    """
    return name == pattern or fnmatch.fnmatchcase(name, pattern)


def hook_attribute(structure: SystemStructure, name: str):
    """An attribute the scene's metrics hook function declares (``plot``, ``reads``, ...), or None.

    Parameters
    ----------
    structure : SystemStructure
        The scene (its ``flexrobot:Metrics`` reference).
    name : str
        The attribute.

    Returns
    -------
    object or None
        None when the scene has no hook, no resolver is installed, the hook cannot be loaded or
        it has no such attribute.
    """
    hook = structure.metrics
    if hook is None:
        return None
    from flexrobot.runner.extensions import current

    resolve = current().metrics_resolver
    try:
        return getattr(resolve(hook.module, hook.function), name, None) if resolve else None
    except (ImportError, AttributeError, LookupError):
        return None


def plot_patterns(structure: SystemStructure, pattern: str | None) -> str | None:
    """The plot patterns to use: ``pattern`` as given, or for ``"@default"`` (``--plot`` without
    a pattern) the scene's curated list (the metrics hook function's ``plot`` attribute), else
    the first 8 recorded series."""
    if pattern != "@default":
        return pattern
    if structure.metrics is not None:
        curated = hook_attribute(structure, "plot")
        allv = [f"{c.name}.{v.name}" for c in structure.components for v in c.fmu.variables.values()]
        kept = [q for q in (curated or "").split(",")
                if q.strip() and any(matches(n, q.strip()) for n in allv)]
        if kept:  # a replaced component may lack some: the curated list is a default, not a demand
            return ",".join(kept)
    names = [f"{c}.{v}" for c, v in select(structure, None)][:8]
    return ",".join(names) or "*"


def check_patterns(structure: SystemStructure, patterns: str, flag: str) -> None:
    """Raise :class:`~flexrobot.errors.UsageError` naming every pattern that matches no variable."""
    from flexrobot.errors import UsageError

    allv = [f"{c.name}.{v.name}" for c in structure.components for v in c.fmu.variables.values()
            if v.type in ("Real", "Integer", "Enumeration", "Boolean")]
    bad = [p for p in patterns.split(",") if p.strip() and not any(matches(n, p.strip()) for n in allv)]
    if bad:
        import difflib

        hints = []
        for b in bad:
            near = difflib.get_close_matches(b, allv, n=1)
            hints.append(f"{b!r}" + (f" (did you mean {near[0]!r}?)" if near else ""))
        raise UsageError(f"{flag}: {', '.join(hints)} matches no variable of {structure.name} "
                         f"(a variable's own name, or fnmatch patterns over instance.variable, e.g. plant.*)")


def call_metrics(result: Result) -> dict:
    """Call the scene's metrics hook, if any (see the module docstring)."""
    hook = result.structure.metrics
    if hook is None:
        return {}
    from flexrobot.runner.extensions import current

    resolve = current().metrics_resolver
    if resolve is None:
        raise MetricsFailed(f"{result.scene}: metrics hook {hook.module}:{hook.function}: no metrics "
                            f"resolver is installed (run through the flexrobot CLI or flexrobot.app.install())")
    try:
        fn = resolve(hook.module, hook.function)
    except (ImportError, AttributeError, LookupError) as exc:
        raise MetricsFailed(f"{result.scene}: metrics hook {hook.module}:{hook.function} "
                            f"cannot be loaded: {exc}") from None
    try:
        out = fn(result)
    except (ArithmeticError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise MetricsFailed(f"{result.scene}: metrics hook {hook.module}:{hook.function} failed: "
                            f"{type(exc).__name__}: {exc}") from None
    if not isinstance(out, Mapping):
        raise MetricsFailed(f"{result.scene}: metrics hook returned {type(out).__name__}, not a dict")
    return _jsonable(dict(out))


class Progress:
    """A progress bar on stderr showing the simulated time, redrawn by wall time.

    Silent when ``quiet``, when stderr is no terminal, or for runs shorter than ``delay``.
    The master calls it with the tick count every few steps (:func:`progress_chunk`); tqdm
    redraws at most every ``interval`` seconds, so the cost is a counter update per call.

    Parameters
    ----------
    total : int
        Number of base steps.
    quiet : bool
        No bar.
    desc : str
        Label (the scene).
    step : float, optional
        Base step, s: the bar then counts simulated seconds ("t = 1.2/4 s") instead of steps.
    start : float
        Start time, s.
    interval : float
        Redraw period, s of wall time.
    delay : float
        Show the bar only after this many seconds of wall time.
    file : file object, optional
        Where to draw (default ``sys.stderr``; must be a terminal unless ``force``).
    force : bool
        Draw even when ``file`` is no terminal (tests).
    """

    def __init__(self, total: int, quiet: bool = False, desc: str = "", *, step: float | None = None,
                 start: float = 0.0, interval: float = 0.2, delay: float = 1.0, file=None, force: bool = False):
        self.bar = None
        self.last = 0.0
        self.step, self.start = step, start
        file = sys.stderr if file is None else file
        if quiet or not (force or getattr(file, "isatty", lambda: False)()):
            return
        from tqdm import tqdm

        if step is None:
            self.bar = tqdm(total=total, file=file, delay=delay, unit="step", desc=desc, leave=False,
                            mininterval=interval, miniters=1)
        else:
            self.last = start
            # miniters is in the bar's unit, simulated seconds here: 1 would look at the clock
            # once per simulated second (a 4 s run showed nothing); one base step looks at
            # every call, and mininterval keeps the redraws to one per ``interval`` of wall time
            self.bar = tqdm(total=round(start + total * step, 12), initial=start, file=file, delay=delay,
                            desc=desc, leave=False,
                            mininterval=interval, miniters=step,
                            bar_format="{desc}: t = {n:.3g}/{total:.3g} s simulated |{bar}| "
                                       "{elapsed} elapsed, {remaining} left")

    def __call__(self, k: int) -> None:
        if self.bar is not None:
            x = self.start + k * self.step if self.step is not None else k
            self.bar.update(x - self.last)
            self.last = x

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def progress_chunk(n_steps: int) -> int:
    """Steps between progress calls: about 500 calls per run, at most every 2000 steps.

    Examples
    --------
    >>> progress_chunk(400), progress_chunk(10), progress_chunk(10**7)
    (1, 1, 2000)
    """
    return max(1, min(2000, n_steps // 500))
