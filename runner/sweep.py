"""``flexrobot sweep``: run a scene over a Cartesian grid of parameters, locally or on Dask.

::

    flexrobot sweep SCENE --grid comp.var=v1,v2,... [--grid ...] [--set comp.var=v ...]
                    [--stop S] [--step S] [--metric NAME ...] [--workers N] [--scheduler ADDRESS] [--out DIR]
                    [--retry-failed] [--json] [--quiet]
    flexrobot sweep --study NAME [--workers N] [--scheduler ADDRESS] [--out DIR] [--json]

Grid keys
---------
``comp.var``        a parameter (or input) of a component, as ``--set`` in ``flexrobot run``;
                    values must be numbers (the variable's type decides the parsing)
``@step``           the base step, s
``@stop``           the stop time, s
``@algorithm``      ``gauss-seidel`` or ``jacobi`` (the zero or one-sample computational delay)
``comp.@period``    the communication step of ``comp``, s: its decimation becomes
                    ``period / base step`` (must be a whole number)
``study.KEY``       a key of a shipped study (``--study``), mapped by the study's expand
                    function to the settings above (its values may be words)

Every point is checked before any run starts (unknown component or variable, empty grid,
non-numeric value, a value the variable's type refuses, a period that is not a whole number
of base steps): a :class:`~flexrobot.errors.InvalidSystemStructure` lists every problem.

Outputs (in ``--out``, default ``results/sweeps/<scene>/``)
----------------------------------------------------------
- ``sweep.jsonl`` -- the journal: one JSON record per finished point (appended as one write and
  fsynced as each point finishes; a torn last record is cut off before appending). Re-running
  the same command skips the points already in the journal (failed points too, unless
  ``--retry-failed``). A record belongs to a *context* (scene, fixed
  ``--set`` values, study): points of another context are never reused.
- ``sweep.csv`` -- one row per point in grid order: the grid values, ``status`` (``ok`` /
  ``failed``), ``error`` (message), ``t_fail_s`` (simulated time at which a failed run
  stopped, from the component's message), ``wall_s``, then the metrics (the scene's metrics hook,
  :attr:`flexrobot.runner.Result.metrics`, filtered by ``--metric`` if given). Floats are
  written with ``repr`` (round-trip exact), so two engines give the same file bit for bit
  apart from ``wall_s``.
- ``sweep.png`` -- one heat map per metric for two swept keys (more keys: one figure per
  combination of the others, ``sweep-<i>.png``), or curves for one. The panels are the
  *headline* metrics, then ``wall_s``: those named by ``--metric``, else the study's
  ``headline``, else the scene's metrics hook's (an attribute of the hook function, e.g. the
  end-effector error, force and torque peaks and tip deflection of the maneuver); a hook that
  declares none gets its first five kept metrics (:func:`panel_metrics`).

Where points run
----------------
``--workers N`` local processes (``concurrent.futures.ProcessPoolExecutor``, spawned; default
the CPU count; ``--workers 1`` runs in this process). ``--scheduler ADDRESS`` submits the
points to an existing Dask distributed scheduler (``tcp://host:8786``; ``local`` starts a
``LocalCluster`` of ``--workers`` processes). A failing point (the run raised, a component
failed, the metrics hook failed) is recorded with its message and does not stop the sweep.
On the process pool (:mod:`flexrobot.runner.sweep_pool`) that includes a point whose worker
dies (a segfault in an FMU) or whose FMI call outlasts ``--step-timeout S`` (default: the
scene's ``flexrobot:StepTimeout``, else 30 s per call, as ``flexrobot run``): it is journalled
failed with one line naming the component, the call and the time, and a fresh worker takes
the next point. ``--scheduler`` connects first (``--connect-timeout S``, default 10 s): an
unreachable scheduler exits 2 with one line and writes nothing. Dask reschedules the points of
a lost worker; a point it gives up on is journalled failed, never lost or journalled twice.
A tqdm bar on stderr shows points done / total with an estimate of the time left.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import os
import re
import sys
import time as _time
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

from flexrobot.errors import FlexrobotError, InvalidSystemStructure
from flexrobot.runner.extensions import current

__all__ = ["Grid", "parse_grid", "points", "RunSpec", "run_point", "sweep", "register", "cmd_sweep",
           "write_csv", "read_journal", "repair_journal_tail", "append_journal_record", "panel_metrics",
           "headline_metrics"]

PSEUDO = ("@step", "@stop", "@algorithm")
#: called as ``POINT_LOADED(spec, structure)`` once a point's scene is loaded, before it runs
#: (a pool worker publishes the point's step timeout, :mod:`flexrobot.runner.sweep_pool`)
POINT_LOADED = None
ALGORITHMS = ("gauss-seidel", "jacobi")
JOURNAL, CSV_NAME, PNG_NAME = "sweep.jsonl", "sweep.csv", "sweep.png"


class GridError(InvalidSystemStructure):
    """Bad ``--grid`` / ``--set`` input (lists every problem)."""


# --------------------------------------------------------------------------- grid
@dataclasses.dataclass(frozen=True)
class Grid:
    """Swept keys and their values (strings, as given), in command-line order.

    Parameters
    ----------
    keys : tuple of str
        The swept keys (``comp.var``, ``@step``, ``@stop``, ``@algorithm``, ``comp.@period``
        or ``study.KEY``; see the module docstring).
    values : tuple of tuple of str
        The values of each key, in the same order as ``keys``, unparsed.
    """

    keys: tuple[str, ...]
    values: tuple[tuple[str, ...], ...]

    @property
    def size(self) -> int:
        return math.prod(len(v) for v in self.values) if self.keys else 0


def _split_kv(item: str, flag: str, problems: list[str]):
    key, eq, raw = item.partition("=")
    key = key.strip()
    if not eq or not key:
        problems.append(f"{flag} {item!r}: expected KEY=VALUE[,VALUE...]")
        return None, []
    return key, [v.strip() for v in raw.split(",")]


def _check_key_value(key: str, v: str, flag: str, problems: list[str]) -> None:
    if v == "":
        problems.append(f"{flag} {key}: empty value")
        return
    if key.startswith("study."):  # a study's own key: its expand function checks the value
        return
    if key == "@algorithm":
        if v not in ALGORITHMS:
            problems.append(f"{flag} {key}={v!r}: expected one of {list(ALGORITHMS)}")
        return
    try:
        x = float(v)
    except ValueError:
        problems.append(f"{flag} {key}={v!r}: not a number")
        return
    if not math.isfinite(x):
        problems.append(f"{flag} {key}={v!r}: not finite")
    elif key in ("@step", "@stop") or key.endswith(".@period"):
        if not x > 0:
            problems.append(f"{flag} {key}={v!r}: must be > 0")


def _check_key(key: str, flag: str, problems: list[str]) -> bool:
    if key.startswith("@"):
        if key not in PSEUDO:
            problems.append(f"{flag} {key!r}: unknown setting (have {list(PSEUDO)} and comp.@period)")
            return False
        return True
    comp, dot, var = key.partition(".")
    if not dot or not comp or not var:
        problems.append(f"{flag} {key!r}: expected comp.var")
        return False
    if var.startswith("@") and var != "@period":
        problems.append(f"{flag} {key!r}: unknown component setting {var!r} (have @period)")
        return False
    return True


def parse_grid(items: Sequence[str], source: str = "sweep") -> Grid:
    """Parse ``--grid`` items ``key=v1,v2,...`` (a key given twice is an error).

    Parameters
    ----------
    items : sequence of str
        The ``--grid`` items, ``KEY=v1,v2,...``; values are stripped, empty ones dropped.
    source : str
        What the error names as the source of the problems (default ``"sweep"``).

    Returns
    -------
    Grid
        The keys and values in the order given.

    Raises
    ------
    GridError
        Listing every problem: an empty grid, an item without ``=``, an unknown ``@`` setting,
        a key given twice, an empty or repeated value, a value that is not a finite number
        (``@algorithm`` and ``study.*`` keys excepted), a non-positive ``@step``, ``@stop`` or
        ``comp.@period``.
    """
    problems: list[str] = []
    keys, values = [], []
    if not items:
        problems.append("empty grid: give at least one --grid comp.var=v1,v2,...")
    for item in items:
        key, vals = _split_kv(item, "--grid", problems)
        if key is None:
            continue
        if not _check_key(key, "--grid", problems):
            continue
        if key in keys:
            problems.append(f"--grid {key}: given twice")
            continue
        vals = [v for v in vals if v != ""] if any(v != "" for v in vals) else []
        if not vals:
            problems.append(f"--grid {key}: empty list of values")
            continue
        for v in vals:
            _check_key_value(key, v, "--grid", problems)
        if len(set(vals)) != len(vals):
            problems.append(f"--grid {key}: repeated value in {vals}")
        keys.append(key)
        values.append(tuple(vals))
    if problems:
        raise GridError(source, problems)
    return Grid(tuple(keys), tuple(values))


def parse_fixed(items: Sequence[str] | None, grid: Grid, source: str = "sweep") -> dict[str, str]:
    """``--set`` items (any value the variable accepts; not also swept)."""
    problems: list[str] = []
    out: dict[str, str] = {}
    for item in items or ():
        key, vals = _split_kv(item, "--set", problems)
        if key is None or not _check_key(key, "--set", problems):
            continue
        if key in grid.keys:
            problems.append(f"--set {key}: also swept by --grid")
            continue
        v = ",".join(vals)
        if key.startswith("@") or key.endswith(".@period"):
            _check_key_value(key, v, "--set", problems)
        out[key] = v
    if problems:
        raise GridError(source, problems)
    return out


def points(grid: Grid) -> list[dict[str, str]]:
    """The Cartesian product in grid order (last key fastest).

    Parameters
    ----------
    grid : Grid
        The swept keys and values.

    Returns
    -------
    list of dict
        One ``{key: value}`` (strings) per point; ``grid.size`` of them.
    """
    return [dict(zip(grid.keys, combo)) for combo in itertools.product(*grid.values)]


# --------------------------------------------------------------------------- one point
@dataclasses.dataclass(frozen=True)
class RunSpec:
    """Everything one run needs (picklable: it travels to worker processes).

    Parameters
    ----------
    scene : str
        The scene reference (name, folder or ``.ssd``).
    point : Mapping[str, str]
        This point's ``{grid key: value}``.
    fixed : Mapping[str, str]
        The ``--set`` settings shared by every point (the point overrides them).
    metrics : tuple of str
        The metrics to keep (empty: all the scene's metrics hook returns).
    expand : callable, optional
        A study's ``expand(settings) -> settings``, a module-level function (it is pickled).
    extensions : object, optional
        The application's extensions, installed in the worker process before the point runs.
    """

    scene: str
    point: Mapping[str, str]
    fixed: Mapping[str, str] = dataclasses.field(default_factory=dict)
    metrics: tuple[str, ...] = ()
    #: a study's ``expand(settings) -> settings`` (a module-level function: it is pickled)
    expand: Callable[[dict], Mapping] | None = None
    #: the application's extensions, installed in the worker process before the point runs
    extensions: object | None = None

    def settings(self) -> dict[str, str]:
        """Fixed settings, then the point, then what the study's expand function derives."""
        s = dict(self.fixed)
        s.update(self.point)
        if self.expand:
            try:
                s = {k: str(v) for k, v in self.expand(dict(s)).items()}
            except (FlexrobotError, KeyError, ValueError) as exc:
                name = getattr(self.expand, "__qualname__", repr(self.expand))
                raise InvalidSystemStructure(f"study expand {name}",
                                             [f"point {dict(self.point)}: {type(exc).__name__}: {exc}"]) from None
        return s


_RESOLVED: dict[tuple[str, str], object] = {}


def _cached_resolver(source: str, root):
    """The runner's default resolver, memoized per process: a sweep loads the same scene many
    times, and each lookup checks the FMU build for staleness (about a second)."""
    from flexrobot.runner.structure import default_resolver

    key = (source, str(root))
    if key not in _RESOLVED:
        path = default_resolver(source, root)
        if path is None:
            return None
        _RESOLVED[key] = path
    return _RESOLVED[key]


def prepare(spec: RunSpec):
    """Load and validate the structure of one point; returns ``(structure, algorithm)``.

    Raises :class:`InvalidSystemStructure` (every problem of this point).
    """
    from flexrobot.runner.api import load_scene, open_scene

    s = spec.settings()
    params = {k: v for k, v in s.items() if not k.startswith("@") and ".@" not in k}
    step = float(s["@step"]) if "@step" in s else None
    stop = float(s["@stop"]) if "@stop" in s else None
    algorithm = s.get("@algorithm", "gauss-seidel")
    with open_scene(spec.scene) as ref:
        structure = load_scene(ref, params=params, step=step, stop=stop, resolver=_cached_resolver)
    periods = {k[: -len(".@period")]: float(v) for k, v in s.items() if k.endswith(".@period")}
    if periods:
        problems = []
        comps = list(structure.components)
        names = [c.name for c in comps]
        for comp, period in periods.items():
            if comp not in names:
                problems.append(f"{comp}.@period: no component {comp!r} (have {names})")
                continue
            q = period / structure.base_step
            if abs(q - round(q)) > 1e-9 * max(1.0, q) or round(q) < 1:
                problems.append(f"{comp}.@period = {period!r} s is not a whole number of base steps "
                                f"{structure.base_step!r} s")
                continue
            i = names.index(comp)
            comps[i] = dataclasses.replace(comps[i], decimation=int(round(q)))
        if problems:
            raise InvalidSystemStructure(str(structure.ssd), problems)
        structure = dataclasses.replace(structure, components=tuple(comps))
    return structure, algorithm


def _flatten(metrics: Mapping, prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for k, v in metrics.items():
        if isinstance(v, Mapping):
            out.update(_flatten(v, f"{prefix}{k}."))
        elif isinstance(v, (list, tuple)):
            continue  # series do not go into a table
        else:
            out[f"{prefix}{k}"] = v
    return out


def run_point(spec: RunSpec) -> dict:
    """Run one point; never raises: returns the journal record.

    Parameters
    ----------
    spec : RunSpec
        The point and its scene, settings and metrics.

    Returns
    -------
    dict
        ``{"point", "status": "ok" | "failed", "error": str, "wall_s": float (s), "metrics":
        dict}``; a failure (any ``Exception``, including metrics the hook did not produce)
        gives status ``failed`` and the error as ``TypeName: message`` on one line.
    """
    from flexrobot.runner.api import run_structure
    from flexrobot.runner.extensions import current, install

    if spec.extensions is not None and spec.extensions is not current():
        install(spec.extensions)

    rec = {"point": dict(spec.point), "status": "ok", "error": "", "wall_s": None, "metrics": {}}
    t0 = _time.perf_counter()
    try:
        structure, algorithm = prepare(spec)
        if POINT_LOADED is not None:
            POINT_LOADED(spec, structure)
        result = run_structure(structure, algorithm=algorithm, quiet=True)
        m = _flatten(result.metrics or {})
        if spec.metrics:
            missing = [k for k in spec.metrics if k not in m]
            if missing:
                raise FlexrobotError(f"metric(s) {missing} not produced by the scene's metrics hook "
                                     f"(have {sorted(m)})")
            m = {k: m[k] for k in spec.metrics}
        rec["metrics"] = m
        rec["wall_s"] = result.wall_s
    except Exception as exc:  # noqa: BLE001 -- a failing point is recorded, never fatal
        rec["status"] = "failed"
        rec["error"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        rec["wall_s"] = _time.perf_counter() - t0
    return rec


# --------------------------------------------------------------------------- journal / CSV
def _key(point: Mapping[str, str]) -> str:
    return json.dumps(sorted(point.items()))


def context_id(scene: str, fixed: Mapping[str, str], study: str | None, metrics: Sequence[str]) -> str:
    blob = json.dumps({"scene": scene, "fixed": sorted(fixed.items()), "study": study,
                       "metrics": list(metrics)}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def read_journal(path: Path, context: str) -> dict[str, dict]:
    """Records of ``context`` in a journal.

    Tolerant of a torn tail (a record cut short by a kill or a full disk) and of any line that
    is not a complete record (not JSON, not an object, no ``point``/``status``, bytes that are
    not UTF-8): such lines are skipped, so their points run again.

    Parameters
    ----------
    path : pathlib.Path
        The journal (``sweep.jsonl``); a missing file has no records.
    context : str
        The :func:`context_id` whose records are returned.

    Returns
    -------
    dict
        ``{point key: record}``, the last record of each point.
    """
    done: dict[str, dict] = {}
    if not path.is_file():
        return done
    for line in path.read_bytes().split(b"\n"):
        try:
            rec = json.loads(line.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            continue
        if not isinstance(rec, dict) or not isinstance(rec.get("point"), dict) or "status" not in rec:
            continue
        if rec.get("context") == context:
            done[_key(rec["point"])] = rec
    return done


def repair_journal_tail(path: Path) -> int:
    """Cut a torn last record (bytes after the last newline) off a journal before appending.

    Without this, the next record is appended to the torn line and both are lost.

    Parameters
    ----------
    path : pathlib.Path
        The journal; a missing or empty file is left alone.

    Returns
    -------
    int
        The number of bytes removed (0: the journal ended with a complete line).
    """
    if not path.is_file():
        return 0
    with open(path, "rb+") as fh:
        size = fh.seek(0, os.SEEK_END)
        keep, pos = 0, size
        while pos > 0:
            n = min(1 << 16, pos)
            pos -= n
            fh.seek(pos)
            i = fh.read(n).rfind(b"\n")
            if i >= 0:
                keep = pos + i + 1
                break
        if keep < size:
            fh.truncate(keep)
            fh.flush()
            os.fsync(fh.fileno())
        return size - keep


def append_journal_record(fd: int, rec: Mapping) -> None:
    """Append one record to a journal as a single ``write`` on an ``O_APPEND`` descriptor, then fsync.

    The line is encoded first and written whole (a short write is completed), so a record is
    either entirely in the journal or, after a kill mid-write, a torn tail that
    :func:`read_journal` skips and :func:`repair_journal_tail` removes.

    Parameters
    ----------
    fd : int
        A descriptor opened with ``os.O_WRONLY | os.O_APPEND``.
    rec : Mapping
        The JSON-able record (NaN written as ``NaN``, as before).
    """
    line = (json.dumps(rec, allow_nan=True) + "\n").encode("utf-8")
    view = memoryview(line)
    while view:
        view = view[os.write(fd, view):]
    os.fsync(fd)


#: "failed at t = ... s" (StepFailed), "crashed with ... in fmi2DoStep at t = ... s"
#: (ComponentCrashed), "did not return from fmi2DoStep at t = ... s" (StepTimeout)
_T_FAIL = re.compile(r"(?:failed|crashed with .*?|did not return from \S+) at t = ([-+0-9.eE]+) s")


def t_fail(rec: Mapping) -> float | None:
    """Time at which a failed point's run stopped (from the StepFailed message), s."""
    if rec.get("status") == "ok":
        return None
    m = _T_FAIL.search(rec.get("error") or "")
    return float(m.group(1)) if m else None


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def write_csv(path: Path, grid: Grid, records: Sequence[dict], metrics: Sequence[str] = ()) -> Path:
    """The table, rows in grid order (records of points not in the grid are left out).

    Parameters
    ----------
    path : pathlib.Path
        The CSV to write (atomically).
    grid : Grid
        The sweep's grid: its keys are the first columns and its points the row order.
    records : sequence of dict
        Journal records (:func:`run_point`); grid points without a record get no row.
    metrics : sequence of str
        The metric columns (empty: every metric name found in the records, sorted).

    Returns
    -------
    pathlib.Path
        ``path``. Columns: the grid keys, ``status``, ``error``, ``t_fail_s`` (s),
        ``wall_s`` (s), the metrics; floats written with ``repr``, None as empty.
    """
    by_key = {_key(r["point"]): r for r in records}
    names = list(metrics) if metrics else sorted({k for r in records for k in r.get("metrics", {})})
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*grid.keys, "status", "error", "t_fail_s", "wall_s", *names])
    for p in points(grid):
        r = by_key.get(_key(p))
        if r is None:
            continue
        w.writerow([*p.values(), r["status"], r["error"], _fmt(t_fail(r)), _fmt(r["wall_s"]),
                    *(_fmt(r["metrics"].get(n)) for n in names)])
    from flexrobot.runner.outcome import write_text

    return write_text(path, buf.getvalue())


# --------------------------------------------------------------------------- engines
def _engine_local(specs: list[RunSpec], workers: int, step_timeout: float | None = None):
    if workers <= 1:
        for s in specs:
            yield run_point(s)
        return
    from flexrobot.runner.sweep_pool import run_pool

    # supervised workers: a point whose worker dies or hangs fails alone (sweep_pool)
    yield from run_pool(specs, workers, step_timeout=step_timeout)


#: default of ``flexrobot sweep --connect-timeout`` (s to reach a Dask scheduler)
DEFAULT_CONNECT_TIMEOUT = 10.0


class SchedulerUnreachable(FlexrobotError):
    """``--scheduler ADDRESS``: no Dask scheduler answered within the connect timeout (exit 2:
    found before any point ran; nothing was written)."""


def connect_dask(address: str, workers: int, timeout: float = DEFAULT_CONNECT_TIMEOUT):
    """Connect to a Dask scheduler (or start a ``local`` cluster) before anything is written.

    Parameters
    ----------
    address : str
        ``tcp://host:port`` (or any address ``distributed.Client`` takes), or ``"local"``.
    workers : int
        Worker processes of a ``local`` cluster.
    timeout : float
        s to wait for the scheduler (``--connect-timeout``).

    Returns
    -------
    (distributed.Client, distributed.LocalCluster or None)
        The connected client and the cluster this call started (close both).

    Raises
    ------
    SchedulerUnreachable
        No scheduler answered within ``timeout`` s (the message names the address).
    FlexrobotError
        Dask distributed is not installed.
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - optional dependency
        raise FlexrobotError("--scheduler needs Dask distributed: pip install 'flexrobot[sweep]'") from exc
    if address == "local":
        cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True,
                               dashboard_address=None)
        try:
            return Client(cluster, timeout=timeout), cluster
        except BaseException:
            cluster.close()
            raise
    try:
        return Client(address, timeout=timeout), None
    except (OSError, TimeoutError, ValueError) as exc:
        why = " ".join(str(exc).split()) or type(exc).__name__
        raise SchedulerUnreachable(f"--scheduler {address}: no Dask scheduler answered within {timeout:g} s "
                                   f"(--connect-timeout; {why}); nothing was written") from None


def _engine_dask(specs: list[RunSpec], client):
    """Submit every point to ``client``; yield each record once, as its future finishes.

    Dask reschedules the points of a lost worker on the others (up to its
    ``distributed.scheduler.allowed-failures``); a point it gives up on (``KilledWorker``)
    comes back as one failed record, never twice and never lost.
    """
    from distributed import as_completed

    futs = {client.submit(run_point, s, pure=False): s for s in specs}
    try:
        for f in as_completed(list(futs)):
            try:
                yield f.result()
            except Exception as exc:  # noqa: BLE001 -- a lost worker is a failed point
                yield {"point": dict(futs[f].point), "status": "failed", "wall_s": None, "metrics": {},
                       "error": " ".join(f"dask: {type(exc).__name__}: {exc}".split())}
    finally:
        client.cancel(list(futs))


# --------------------------------------------------------------------------- driver
@dataclasses.dataclass
class SweepResult:
    scene: str
    out: Path
    total: int
    ran: int
    skipped: int
    failed: int
    csv: Path
    png: list[Path]
    records: list[dict]

    @property
    def failed_total(self) -> int:
        """Failed points in the table (this run's and those kept from the journal)."""
        return sum(r["status"] != "ok" for r in self.records)

    def summary(self) -> dict:
        """The ``--json`` object: ``status`` is ``ok``, or ``failed`` when any point of the table
        failed, in this run or a resumed one (exit 1)."""
        return {"status": "ok" if self.failed_total == 0 else "failed", "scene": self.scene, "out": str(self.out), "points": self.total, "ran": self.ran,
                "skipped": self.skipped, "failed": self.failed, "failed_total": self.failed_total, "csv": str(self.csv),
                "png": [str(p) for p in self.png]}


def validate(scene: str, grid: Grid, fixed: Mapping[str, str], expand: str | None = None):
    """Check every point (before any run): raises one error listing every problem.

    Returns the first point's metrics hook reference (``structure.metrics``, or None).
    """
    problems: list[str] = []
    seen: set[str] = set()
    hook = None
    for i, p in enumerate(points(grid)):
        try:
            structure, _ = prepare(RunSpec(scene, p, fixed, (), expand, current()))
            if i == 0:
                hook = structure.metrics
        except InvalidSystemStructure as exc:
            for prob in exc.problems:
                if prob not in seen:
                    seen.add(prob)
                    problems.append(prob)
    if problems:
        raise GridError(f"sweep {scene}", problems)
    return hook


def headline_metrics(hook) -> tuple[str, ...]:
    """The metrics a scene's hook declares worth a panel: its function's ``headline`` attribute.

    Parameters
    ----------
    hook : object or None
        The scene's ``flexrobot:Metrics`` reference (``module``, ``function``), as in
        :attr:`flexrobot.runner.structure.SystemStructure.metrics`.

    Returns
    -------
    tuple of str
        The hook function's ``headline`` (flattened metric names, e.g. ``settle_time_s.x``);
        empty when there is no hook, no resolver, or the hook declares none.
    """
    if hook is None:
        return ()
    resolve = current().metrics_resolver
    if resolve is None:
        return ()
    try:
        fn = resolve(hook.module, hook.function)
    except (ImportError, AttributeError, LookupError):
        return ()
    return tuple(getattr(fn, "headline", ()) or ())


def sweep(scene: str, grid: Grid, *, fixed: Mapping[str, str] | None = None,
          metrics: Sequence[str] = (), workers: int | None = None, scheduler: str | None = None,
          out: str | os.PathLike | None = None, retry_failed: bool = False, quiet: bool = True,
          expand: str | None = None, study: str | None = None, plot: bool = True,
          on_record: Callable[[dict], None] | None = None, headline: Sequence[str] = (),
          step_timeout: float | None = None, connect_timeout: float = DEFAULT_CONNECT_TIMEOUT) -> SweepResult:
    """Run (the missing points of) a sweep; see the module docstring.

    Every point is validated before any runs; the output folder is locked for the sweep
    (:class:`~flexrobot.runner.outcome.FolderLock`).

    Parameters
    ----------
    scene : str
        The scene reference (name, folder or ``.ssd``).
    grid : Grid
        The swept keys and values (:func:`parse_grid`).
    fixed : Mapping[str, str], optional
        Settings shared by every point (``--set``; the same keys as the grid's).
    metrics : sequence of str
        Metrics of the scene's hook to keep (empty: all).
    workers : int, optional
        Local processes (default: the CPU count; 1 runs in this process), or the size of a
        ``local`` Dask cluster.
    scheduler : str, optional
        A Dask distributed scheduler address, or ``"local"`` (None: local processes).
    out : path-like, optional
        Output folder (default ``results/sweeps/<study or scene>/``).
    retry_failed : bool
        Re-run points that failed in the journal (default: keep them).
    quiet : bool
        No progress bar on stderr (default True).
    expand : callable, optional
        A study's ``expand(settings) -> settings`` (see :class:`RunSpec`).
    study : str, optional
        The study's name: part of the journal context and of the default ``out``.
    plot : bool
        Write the PNG figures (default True).
    on_record : callable, optional
        Called with each new journal record as its point finishes.
    headline : sequence of str
        The metrics the PNG panels show, in order (``wall_s`` is added); default: the scene's
        metrics hook's ``headline`` (:func:`headline_metrics`); neither: the kept metrics
        (:func:`plot_sweep`).
    step_timeout : float, optional
        s per FMI call of a point on the process pool (``--step-timeout``; 0: none); None: the
        scene's ``flexrobot:StepTimeout`` or the default of ``flexrobot run``
        (:mod:`flexrobot.runner.sweep_pool`). Points in this process or on Dask have none.
    connect_timeout : float
        s to reach ``scheduler`` before anything is written (:func:`connect_dask`).

    Returns
    -------
    SweepResult
        Counts (total, ran, skipped, failed), the CSV, PNGs and all records.

    Raises
    ------
    GridError
        A point is invalid (every problem listed); nothing has run.
    OutputLocked
        Another process holds the output folder.
    SchedulerUnreachable
        ``scheduler`` did not answer within ``connect_timeout`` s; nothing was written.
    """
    fixed = dict(fixed or {})
    metrics = tuple(metrics)
    hook = validate(scene, grid, fixed, expand)
    headline = tuple(headline) or headline_metrics(hook)
    out_dir = Path(out) if out is not None else _default_out(scene, study)
    from flexrobot.runner.outcome import FolderLock

    workers = workers if workers is not None else (os.cpu_count() or 1)
    client = cluster = None
    if scheduler:  # connect first: an unreachable scheduler leaves no folder, journal or CSV
        client, cluster = connect_dask(scheduler, workers, connect_timeout)
    try:
        with FolderLock(out_dir):  # a second sweep into this folder fails at once, naming the first
            return _sweep_locked(scene, grid, fixed, metrics, workers, client, out_dir, retry_failed,
                                 quiet, expand, study, plot, on_record, headline, step_timeout)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def _sweep_locked(scene, grid, fixed, metrics, workers, client, out_dir, retry_failed, quiet, expand,
                  study, plot, on_record, headline=(), step_timeout=None) -> SweepResult:
    ctx = context_id(scene, fixed, study, metrics)
    journal = out_dir / JOURNAL
    done = read_journal(journal, ctx)
    todo, kept = [], []
    for p in points(grid):
        r = done.get(_key(p))
        if r is not None and (r["status"] == "ok" or not retry_failed):
            kept.append(r)
        else:
            todo.append(RunSpec(scene, p, fixed, metrics, expand, current()))
    records = list(kept)
    bar = None
    if not quiet:
        from tqdm import tqdm
        bar = tqdm(total=grid.size, initial=len(kept), unit="point", desc=f"sweep {scene}", file=sys.stderr,
                   dynamic_ncols=True)
    failed = 0
    try:
        engine = _engine_dask(todo, client) if client is not None else _engine_local(todo, workers, step_timeout)
        repair_journal_tail(journal)
        jfd = os.open(journal, os.O_WRONLY | os.O_APPEND | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o666)
        try:
            for rec in engine:
                rec["context"] = ctx
                append_journal_record(jfd, rec)
                records.append(rec)
                failed += rec["status"] != "ok"
                if on_record is not None:
                    on_record(rec)
                if bar is not None:
                    bar.update(1)
                    if rec["status"] != "ok":
                        bar.write(f"point {rec['point']} failed: {rec['error'][:200]}")
        finally:
            os.close(jfd)
    finally:
        if bar is not None:
            bar.close()
        csv_path = write_csv(out_dir / CSV_NAME, grid, records, metrics)
    pngs = plot_sweep(out_dir, grid, records, metrics, headline=headline) if plot else []
    return SweepResult(scene, out_dir, grid.size, len(todo), len(kept), failed, csv_path, pngs, records)


def _default_out(scene: str, study: str | None) -> Path:
    """``results/sweeps/<study or scene>`` under the current directory, as ``flexrobot run``'s
    ``results/<scene>`` (never beside the scene folder: in an installed package that is
    ``site-packages``)."""
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in (study or Path(scene).stem))
    return Path("results") / "sweeps" / safe


# --------------------------------------------------------------------------- plots
def panel_metrics(records: Sequence[dict], metrics: Sequence[str] = (), headline: Sequence[str] = (),
                  max_panels: int = 6) -> list[str]:
    """The metrics a sweep's figure shows, one panel each, ``wall_s`` last.

    Parameters
    ----------
    records : sequence of dict
        The sweep's records (their ``metrics``).
    metrics : sequence of str
        The metrics kept in the table (empty: all the hook returned).
    headline : sequence of str
        The declared headline metrics (``--metric``, the study's or the hook's ``headline``):
        those present in the records, in this order, up to 8 panels.
    max_panels : int
        Panels, ``wall_s`` included, when no headline metric is present: the first
        ``max_panels - 1`` of ``metrics`` (or of every numeric metric, sorted).

    Returns
    -------
    list of str
        Metric names, ending with ``wall_s``.
    """
    numeric = {k for r in records for k, v in r.get("metrics", {}).items()
               if isinstance(v, (int, float)) or v is None}
    chosen = [n for n in dict.fromkeys(headline) if n in numeric and n != "wall_s"][:8]
    if not chosen:
        names = list(metrics) if metrics else sorted(k for k in numeric
                                                     if any(isinstance(r.get("metrics", {}).get(k), (int, float))
                                                            for r in records))
        chosen = [n for n in names if n != "wall_s"][: max_panels - 1]
    return chosen + ["wall_s"]


def plot_sweep(out_dir: Path, grid: Grid, records: Sequence[dict], metrics: Sequence[str] = (),
               max_panels: int = 6, headline: Sequence[str] = ()) -> list[Path]:
    """Heat maps (two swept keys, per combination of the others) or curves (one key), one panel
    per metric of :func:`panel_metrics` (the headline metrics when declared)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    by_key = {_key(r["point"]): r for r in records}
    names = panel_metrics(records, metrics, headline, max_panels)

    def value(p, name):
        r = by_key.get(_key(p))
        if r is None or r["status"] != "ok":
            return math.nan
        v = r["wall_s"] if name == "wall_s" else r["metrics"].get(name)
        try:
            return float(v)
        except (TypeError, ValueError):
            return math.nan

    def axis_values(vals):
        try:
            return [float(v) for v in vals], True
        except ValueError:
            return list(range(len(vals))), False

    files: list[Path] = []
    ncol = min(3, len(names))
    nrow = math.ceil(len(names) / ncol)
    if len(grid.keys) == 1:
        k = grid.keys[0]
        xs, numeric = axis_values(grid.values[0])
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), squeeze=False)
        for ax, n in zip(axes.flat, names):
            ys = [value({k: v}, n) for v in grid.values[0]]
            ax.plot(xs, ys, "o-")
            ax.set_xlabel(k)
            ax.set_title(n, fontsize=9)
            if not numeric:
                ax.set_xticks(xs, grid.values[0])
            ax.grid(True, alpha=0.3)
        for ax in list(axes.flat)[len(names):]:
            ax.axis("off")
        fig.tight_layout()
        files.append(out_dir / PNG_NAME)
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)
        return files
    kx, ky = grid.keys[1], grid.keys[0]
    vx, vy = grid.values[1], grid.values[0]
    rest_keys, rest_vals = grid.keys[2:], grid.values[2:]
    combos = list(itertools.product(*rest_vals)) if rest_keys else [()]
    for ci, combo in enumerate(combos):
        fixed = dict(zip(rest_keys, combo))
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.6 * nrow), squeeze=False)
        for ax, n in zip(axes.flat, names):
            Z = np.array([[value({ky: y, kx: x, **fixed}, n) for x in vx] for y in vy])
            finite = Z[np.isfinite(Z)]
            norm = None
            if finite.size and finite.min() > 0 and finite.max() > 100 * finite.min():
                from matplotlib.colors import LogNorm
                norm = LogNorm(vmin=finite.min(), vmax=finite.max())  # errors span decades
            im = ax.imshow(Z, origin="lower", aspect="auto", cmap="viridis", norm=norm)
            ax.set_xticks(range(len(vx)), vx, fontsize=7, rotation=45)
            ax.set_yticks(range(len(vy)), vy, fontsize=7)
            ax.set_xlabel(kx, fontsize=8)
            ax.set_ylabel(ky, fontsize=8)
            ax.set_title(n, fontsize=9)
            fig.colorbar(im, ax=ax)
            for (i, j), z in np.ndenumerate(Z):
                r = by_key.get(_key({ky: vy[i], kx: vx[j], **fixed}))
                tf = t_fail(r) if r is not None else None
                ok = r is not None and r["status"] == "ok"
                txt = (f"{z:.3g}" if math.isfinite(z) else "n/a" if ok else
                       f"fail\n{tf:.3g} s" if tf is not None else "fail")
                ax.text(j, i, txt, ha="center", va="center", fontsize=6,
                        color="white" if math.isfinite(z) else "0.3" if ok else "red")
            if finite.size == 0:
                ax.set_facecolor("0.8")
        for ax in list(axes.flat)[len(names):]:
            ax.axis("off")
        if fixed:
            fig.suptitle(", ".join(f"{k} = {v}" for k, v in fixed.items()), fontsize=10)
        fig.tight_layout()
        name = PNG_NAME if len(combos) == 1 else f"sweep-{ci + 1}.png"
        files.append(out_dir / name)
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)
    return files


# --------------------------------------------------------------------------- CLI
def _study(name: str):
    from flexrobot.runner.extensions import current

    studies = current().studies
    if name not in studies:
        import difflib
        near = difflib.get_close_matches(name, list(studies), n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise GridError("--study", [f"unknown study {name!r}{hint} (known: {', '.join(sorted(studies)) or 'none'})"])
    return studies[name]


def _time_settings(ns) -> list[str]:
    """``--stop``/``--step`` as fixed ``@stop``/``@step`` settings (as in ``flexrobot run``)."""
    out = []
    for flag, key in (("stop", "@stop"), ("step", "@step")):
        v = getattr(ns, flag, None)
        if v is not None:
            if any(g.partition("=")[0].strip() == key for g in ns.grid or []):
                raise GridError("sweep", [f"--{flag} {v!r}: {key} is also swept by --grid"])
            out.append(f"{key}={v!r}")
    return out


def cmd_sweep(ns) -> int:
    """``flexrobot sweep``: run a scene (or a shipped study) over a grid; print the summary.

    Parameters
    ----------
    ns : argparse.Namespace
        The parsed ``sweep`` arguments (see the module docstring): ``scene``, ``grid``,
        ``set``, ``stop`` and ``step`` (s), ``metric``, ``workers``, ``scheduler``, ``out``,
        ``study``, ``retry_failed``, ``json``, ``quiet``. With ``study`` its grid is used,
        a ``--grid`` of the same key replacing the study's.

    Returns
    -------
    int
        0 when every point of the table succeeded, 1 when any failed (this run's or kept
        from the journal).

    Raises
    ------
    GridError
        No scene and no study, or bad grid or settings.
    """
    ns.set = [*_time_settings(ns), *(ns.set or [])]
    study = None
    if ns.study:
        study = _study(ns.study)
        scene = ns.scene or study.scene
        user = {g.partition("=")[0].strip(): g for g in ns.grid or []}  # --grid replaces a study key
        grid = parse_grid([user.pop(g.partition("=")[0].strip(), g) for g in study.grid] + list(user.values()))
        fixed = {**study.fixed, **parse_fixed(ns.set, grid)}
        metrics = list(ns.metric or study.metrics)
        headline = list(ns.metric or getattr(study, "headline", ()) or ())
        expand = study.expand
    else:
        if not ns.scene:
            raise GridError("sweep", ["give a SCENE (or --study NAME)"])
        scene = ns.scene
        grid = parse_grid(ns.grid or [])
        fixed = parse_fixed(ns.set, grid)
        metrics = list(ns.metric or [])
        headline = list(ns.metric or [])
        expand = None
    import contextlib

    from flexrobot.runner.commands import deferred_interrupts

    # in-process points (--workers 1, no scheduler): a signal stops the running point between
    # macro steps (exit 130/143); that point is not journalled, so a resume recomputes it
    in_process = ns.workers == 1 and not ns.scheduler
    with (deferred_interrupts() if in_process else contextlib.nullcontext()):
        res = sweep(scene, grid, fixed=fixed, metrics=metrics, workers=ns.workers, scheduler=ns.scheduler,
                    out=ns.out, retry_failed=ns.retry_failed, quiet=ns.quiet or ns.json, expand=expand,
                    study=ns.study, headline=headline, step_timeout=getattr(ns, "step_timeout", None),
                    connect_timeout=getattr(ns, "connect_timeout", DEFAULT_CONNECT_TIMEOUT))
    if ns.json:
        from flexrobot.runner.outcome import dumps

        print(dumps(res.summary()))
    elif not ns.quiet:
        print(f"{res.total} points ({res.skipped} already done, {res.ran} run, {res.failed} failed) -> "
              f"{res.csv}" + (f", {', '.join(str(p) for p in res.png)}" if res.png else ""))
    if res.failed_total:
        print(f"flexrobot: {res.failed_total} of {res.total} point(s) failed (status, error and t_fail_s "
              f"in {res.csv})", file=sys.stderr)
    return 0 if res.failed_total == 0 else 1


def _positive_float(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r} is not a number") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"{s!r} must be positive and finite")
    return v


def _nonneg_float(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r} is not a number") from None
    if not (v >= 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"{s!r} must be >= 0 and finite (s; 0: no timeout)")
    return v


def _positive_int(s: str) -> int:
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{s!r} must be >= 1")
    return v


def register(subparsers) -> None:
    """Add ``sweep`` to the CLI.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``flexrobot`` sub-parsers, from ``ArgumentParser.add_subparsers``.
    """
    from flexrobot.runner.extensions import current

    p = subparsers.add_parser("sweep", help="run a scene over a Cartesian parameter grid (CSV + PNG)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("scene", nargs="?", metavar="SCENE", help="scene name under ssp/, folder or .ssd")
    p.add_argument("--grid", action="append", metavar="KEY=v1,v2,...",
                   help="swept key: comp.var, @step, @stop, @algorithm or comp.@period (repeatable)")
    p.add_argument("--set", action="append", metavar="KEY=value", help="fixed override (repeatable)")
    p.add_argument("--stop", type=_positive_float, metavar="S",
                   help="stop time [s] of every point (default: the scene's; same as --set @stop=S)")
    p.add_argument("--step", type=_positive_float, metavar="S",
                   help="base step [s] of every point (default: the scene's; same as --set @step=S)")
    p.add_argument("--metric", action="append", metavar="NAME",
                   help="metric of the scene's metrics hook to keep (repeatable; default all)")
    p.add_argument("--workers", type=_positive_int, metavar="N", help="local processes (default: CPU count)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask distributed scheduler address (or 'local' for a LocalCluster)")
    p.add_argument("--connect-timeout", type=_positive_float, default=DEFAULT_CONNECT_TIMEOUT, metavar="S",
                   help=f"s to reach the --scheduler before anything is written (default {DEFAULT_CONNECT_TIMEOUT:g})")
    p.add_argument("--step-timeout", type=_nonneg_float, metavar="S",
                   help="s per FMI call of a point on the process pool (0: none; default: the scene's "
                        "flexrobot:StepTimeout, else 30); a point that outlasts it fails, the sweep goes on")
    p.add_argument("--out", metavar="DIR", help="output folder (default results/sweeps/<scene or study>/)")
    p.add_argument("--study", metavar="NAME",
                   help=f"a shipped study (grid, settings, metrics): {', '.join(sorted(current().studies))}")
    p.add_argument("--retry-failed", action="store_true", help="re-run points that failed before")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
