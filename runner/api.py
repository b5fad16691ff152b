"""The runner's Python API: :func:`run_scene`, :func:`load_scene`, :func:`validate_path`, :func:`pack_scene`.

Examples
--------
A two-component scene on the runner benchmark's gain FMU (``y = k u + 1``, built with
pythonfmu): ``a`` feeds ``b``; under Gauss--Seidel ``b`` sees ``a``'s output of the same
macro step, so from row 1 on ``b.y = k_b (k_a 0 + 1) + 1``; row 0 holds the values after
initialization.

>>> import shutil, tempfile
>>> from pathlib import Path
>>> from pythonfmu.builder import FmuBuilder
>>> from flexrobot.runner import load_scene, open_scene, run_scene, run_structure, validate_path
>>> from flexrobot.runner.bench import GAIN_SRC
>>> from flexrobot.runner.sspwriter import Comp, write_scene
>>> tmp = Path(tempfile.mkdtemp())
>>> _ = (tmp / "flexrobot_bench_gain.py").write_text(GAIN_SRC)
>>> fmu = FmuBuilder.build_FMU(tmp / "flexrobot_bench_gain.py", dest=tmp)
>>> _ = write_scene(tmp / "chain", "chain", fmus={"resources/gain.fmu": fmu}, base_step=0.1, stop=1.0,
...                 components=[Comp("a", "resources/gain.fmu", outputs={"y": "Real"}),
...                             Comp("b", "resources/gain.fmu", inputs={"u": "Real"},
...                                  outputs={"y": "Real"}, params={"k": 2.0})],
...                 connections=[("a", "y", "b", "u")])
>>> r = run_scene(tmp / "chain", params={"b.k": 4.0})        # --set b.k=4 overrides the SSD's 2
>>> r.steps, float(r.time[-1]), r.final["b.y"]
(10, 1.0, 5.0)
>>> r["b.y"][:3].tolist()
[0.0, 5.0, 5.0]

A scene loaded once (validated, no FMU instantiated) and run twice, once under Jacobi, where
every connection carries one step of delay:

>>> with open_scene(tmp / "chain") as ref:
...     s = load_scene(ref, stop=0.3)
>>> [c.name for c in s.components], s.n_steps, dict(s.component("b").parameters)
(['a', 'b'], 3, {'k': 2.0})
>>> run_structure(s)["b.y"].tolist(), run_structure(s, algorithm="jacobi")["b.y"].tolist()
([0.0, 3.0, 3.0, 3.0], [0.0, 1.0, 3.0, 3.0])

Bad input is reported, every problem at once:

>>> validate_path(tmp / "chain")
[]
>>> (tmp / "chain" / "resources" / "gain.fmu").unlink()
>>> validate_path(tmp / "chain")                              # doctest: +ELLIPSIS
["component 'a': FMU 'resources/gain.fmu' not found ...", "component 'b': FMU ...not found ..."]
>>> shutil.rmtree(tmp)
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import time as _time
from pathlib import Path
from typing import Iterator, Mapping, Sequence

from flexrobot.errors import FlexrobotError, InvalidSystemStructure
from flexrobot.runner.algorithm import simulate
from flexrobot.runner.execution import Execution
from flexrobot.runner.results import (Progress, Result, call_metrics, check_patterns, hook_attribute, plot,
                                      plot_patterns, progress_chunk, select, write_csv, write_json)
from flexrobot.runner.scenes import SceneRef, resolve_scene
from flexrobot.runner.structure import Resolver, SystemStructure, load_structure, parse_ssd, read_fmu


@contextlib.contextmanager
def open_scene(scene: str | os.PathLike | SceneRef) -> Iterator[SceneRef]:
    """Resolve a scene reference; an ``.ssp`` is extracted to a temporary folder for the block.

    Parameters
    ----------
    scene : str, path-like or SceneRef
        A scene name (from the scene folder), a folder holding ``SystemStructure.ssd``, an
        ``.ssd`` file or an ``.ssp`` archive (see :func:`flexrobot.runner.scenes.resolve_scene`);
        a :class:`~flexrobot.runner.scenes.SceneRef` is passed through unchanged.

    Yields
    ------
    SceneRef
        The resolved scene; an archive's extracted files are removed when the block ends.

    Raises
    ------
    InvalidSystemStructure
        Nothing of that name exists, or the folder or archive holds no ``SystemStructure.ssd``.
    """
    if isinstance(scene, SceneRef):
        yield scene
        return
    # named with our pid: a later run removes it if this process dies (SIGKILL)
    with tempfile.TemporaryDirectory(prefix=f"flexrobot-ssp-{os.getpid()}-") as tmp:
        yield resolve_scene(scene, extract_dir=Path(tmp))


def load_scene(ref: SceneRef, *, params: Mapping[str, object] | None = None,
               parameter_set: str | None = None, replace: Mapping[str, str | os.PathLike] | None = None,
               stop: float | None = None, step: float | None = None,
               order: Sequence[str] | None = None, resolver: Resolver | None = None) -> SystemStructure:
    """Load and validate a resolved scene (see :func:`flexrobot.runner.structure.load_structure`).

    No FMU is instantiated; the result can be run with :func:`run_structure`.

    Parameters
    ----------
    ref : SceneRef
        The scene, from :func:`open_scene` (its files must exist while this runs).
    params : Mapping[str, object], optional
        ``{"comp.var": value}`` overrides, as ``--set``; a str is passed as is, a float as its
        ``repr`` (so no digits are lost), anything else as ``str(value)``.
    parameter_set : str, optional
        Named parameter set (overrides the one implied by the scene name).
    replace : Mapping[str, path-like], optional
        ``{"comp": "path/to.fmu"}``: run another FMU for a component, as ``--replace``.
    stop, step : float, optional
        Stop time and base (communication) step, s, instead of the scene's DefaultExperiment.
    order : sequence of str, optional
        Gauss--Seidel order of the component names (overrides the scene's ``flexrobot:StepOrder``).
    resolver : callable, optional
        ``resolver(source, root) -> Path | None`` finding a component's FMU (default:
        :func:`flexrobot.runner.structure.default_resolver`).

    Returns
    -------
    SystemStructure
        The validated scene: components with resolved parameters, connections, times.

    Raises
    ------
    InvalidSystemStructure
        Listing every problem found (unknown variables, invalid values, missing FMUs...).
    SignatureMismatch
        Connected components carry different ``model_signature`` values.
    """
    overrides = {k: (v if isinstance(v, str) else repr(v) if isinstance(v, float) else str(v))
                 for k, v in (params or {}).items()}
    return load_structure(ref, parameter_set=parameter_set, overrides=overrides, replace=replace,
                          resolver=resolver, stop=stop, step=step,
                          order=list(order) if order is not None else None)


def _rows_so_far(exc: BaseException, chosen: Sequence[tuple[str, str]]):
    """The rows a failed :func:`~flexrobot.runner.algorithm.simulate` had recorded, or None.

    A failing ``simulate`` attaches ``exc.partial``, a ``RawSeries`` of the rows ``0..k``
    completed before the failing macro step ``k``.

    Parameters
    ----------
    exc : BaseException
        The exception ``simulate`` raised.
    chosen : sequence of (component, variable)
        The recorded variables (unused: the series names them).

    Returns
    -------
    (time, names, columns) or None
    """
    partial = getattr(exc, "partial", None)
    if partial is None:
        return None
    return partial.time, list(partial.names), list(partial.columns)


def zero_delay(structure: SystemStructure, algorithm: str) -> SystemStructure:
    """Under the zero-delay override (Gauss--Seidel in an explicit order: the scene's
    ``flexrobot:StepOrder`` or ``--order``), every transfer happens at once, so a controller's
    command acts in the sample it was computed for: set ``delay_compensation = "none"`` on
    every component that has that parameter and was not given a value. Master-specific: no
    other master knows the order. Otherwise the structure is returned unchanged."""
    import dataclasses
    from types import MappingProxyType

    if algorithm != "gauss-seidel" or structure.order_origin is None:
        return structure
    comps = []
    for c in structure.components:
        v = c.fmu.variables.get("delay_compensation")
        if v is not None and v.causality == "parameter" and "delay_compensation" not in c.parameters:
            c = dataclasses.replace(
                c, parameters=MappingProxyType({**c.parameters, "delay_compensation": "none"}),
                origins=MappingProxyType({**c.origins, "delay_compensation": f"zero-delay {structure.order_origin}"}))
        comps.append(c)
    return dataclasses.replace(structure, components=tuple(comps))


def run_structure(structure: SystemStructure, *, algorithm: str = "gauss-seidel",
                  record: Sequence[str] | None = None, out_dir: str | os.PathLike | None = None,
                  plot_pattern: str | None = None, quiet: bool = True,
                  write_summary: bool = True) -> Result:
    """Run a validated structure; write results if ``out_dir`` is given.

    Parameters
    ----------
    structure : SystemStructure
    algorithm : {"gauss-seidel", "jacobi"}
    record : sequence of str, optional
        fnmatch patterns over ``<instance>.<variable>`` (default: connected outputs + metrics).
        With a metrics hook, the columns it reads are recorded too; ``Result.recorded`` says
        which were asked for and which were added. A pattern matching nothing is an error.
    out_dir : path-like, optional
        Folder for ``<scene>.csv``, ``<scene>.json`` and plots; nothing is written if None.
        The folder is locked for the run (:class:`~flexrobot.runner.outcome.FolderLock`):
        a second run into it fails at once with :class:`~flexrobot.runner.outcome.OutputLocked`.
    plot_pattern : str, optional
        Comma-separated patterns of the series to plot (also recorded); ``"@default"``: the
        scene's curated list (:func:`~flexrobot.runner.results.plot_patterns`). A pattern that
        matches no variable is a :class:`~flexrobot.errors.UsageError` before the run.
    quiet : bool
        Suppress the progress bar.
    write_summary : bool
        Also write ``<scene>.json``.

    Returns
    -------
    Result

    Raises
    ------
    StepFailed, MetricsFailed
        The run failed (exit 1). With ``out_dir``, the rows so far are in
        ``<scene>.csv.partial`` (first line ``# partial: failed at t = ... s: <cause>``) and
        ``<scene>.json`` says ``"status": "failed"`` with ``error``, ``component`` and
        ``t_fail_s``; a stale ``<scene>.csv`` of an earlier run is removed. The exception carries
        the written files (:func:`flexrobot.runner.outcome.annotate`). An interrupt
        (``KeyboardInterrupt``, :class:`~flexrobot.runner.outcome.Terminated`) is handled the
        same way with ``"status": "interrupted"``.
    """
    from flexrobot.runner import outcome

    plot_pattern = plot_patterns(structure, plot_pattern)
    if plot_pattern:
        check_patterns(structure, plot_pattern, "--plot")  # before the run: exit 2
    structure = zero_delay(structure, algorithm)
    chosen = select(structure, list(record) if record is not None else None)
    if record is not None:
        check_patterns(structure, ",".join(record), "--record")
    if plot_pattern:
        for cv in select(structure, plot_pattern.split(",")):
            if cv not in chosen:
                chosen.append(cv)
    recorded = {}
    if record is not None and structure.metrics is not None:
        # the metrics hook reads the columns its function's ``reads`` patterns name, else the
        # default selection (connected outputs + its record patterns): record those too, and
        # say which columns were asked for and which the metrics need
        reads = hook_attribute(structure, "reads")
        need = select(structure, [p for p in reads.split(",") if p.strip()]) if reads else select(structure, None)
        extra = [cv for cv in need if cv not in chosen]
        recorded = {"asked": [f"{c}.{v}" for c, v in chosen], "for_metrics": [f"{c}.{v}" for c, v in extra]}
        chosen += extra
    out = Path(out_dir) if out_dir is not None else None
    with (outcome.FolderLock(out) if out is not None else contextlib.nullcontext()):
        csv_path = out / f"{structure.name}.csv" if out is not None else None
        bar = Progress(structure.n_steps, quiet=quiet, desc=structure.name, step=structure.base_step,
                       start=structure.start_time)
        t_start = _time.perf_counter()
        result = None
        try:
            try:
                with Execution(structure) as ex:
                    raw = simulate(structure, ex, algorithm=algorithm, record=chosen, progress=bar,
                                   chunk=progress_chunk(structure.n_steps))
            finally:
                bar.close()
            wall = _time.perf_counter() - t_start
            result = Result(structure.name, raw.time, dict(zip(raw.names, raw.columns)), raw.steps, wall,
                            algorithm, structure)
            result.recorded = recorded
            result.metrics = call_metrics(result)
        except (FlexrobotError, KeyboardInterrupt, outcome.Terminated) as exc:
            code, status = outcome.classify(exc)
            if out is not None and code != outcome.EXIT_USAGE:
                done = None  # the metrics hook failed after a complete run: every row is there
                if result is not None:
                    done = (result.time, list(result.series), list(result.series.values()))
                _write_failure(exc, status, structure, algorithm, chosen, csv_path,
                               _time.perf_counter() - t_start, write_summary, done)
            raise
        if out is not None:
            _write_results(result, out, csv_path, plot_pattern, write_summary)
    return result


def _write_results(result: Result, out: Path, csv_path: Path, plot_pattern: str | None,
                   write_summary: bool) -> None:
    """Write the plots, ``<scene>.csv`` and ``<scene>.json`` of a complete run.

    A write that fails (ENOSPC, EIO...) removes what this run wrote (every file is written
    through a temporary name, so nothing half-written remains) and raises
    :class:`~flexrobot.runner.outcome.OutputWriteFailed` naming the file (exit 1).
    """
    from flexrobot.runner import outcome

    name = result.scene
    target: Path = out / f"{name}.png"
    try:
        if plot_pattern:
            for i, p in enumerate(plot(out / f"{name}", result, plot_pattern)):
                result.files[f"plot{i + 1}" if i else "plot"] = str(p)
        target = csv_path
        result.files["csv"] = str(write_csv(csv_path, result.time, result.series))
        with contextlib.suppress(FileNotFoundError):
            os.unlink(outcome.partial_path(csv_path))  # a stale partial of an earlier run
        if write_summary:
            target = out / f"{name}.json"
            result.files["json"] = str(target)
            write_json(target, result.summary())
    except OSError as exc:
        for f in [*result.files.values(), csv_path, out / f"{name}.json"]:
            with contextlib.suppress(OSError):
                os.unlink(f)
        result.files.clear()
        raise outcome.OutputWriteFailed(target, exc) from None


def _write_failure(exc, status, structure, algorithm, chosen, csv_path, wall, write_summary,
                   done=None) -> None:
    """Write ``<scene>.csv.partial`` and the failed summary; annotate ``exc`` with the files."""
    from flexrobot.runner import outcome

    fields = outcome.failure_fields(exc)
    rows = done if done is not None else _rows_so_far(exc, chosen)
    files = {}
    if rows is not None:
        time, names, columns = rows
        files["partial"] = str(outcome.write_partial_csv(csv_path, time, dict(zip(names, columns)),
                                                        fields["t_fail_s"], fields["error"], status))
    with contextlib.suppress(FileNotFoundError):
        os.unlink(csv_path)  # a complete-looking result of an earlier run must not stay beside it
    if write_summary:
        json_path = csv_path.with_suffix(".json")
        files["json"] = str(json_path)
        summary = {"scene": structure.name, "status": status, **fields, "algorithm": algorithm,
                   "start": structure.start_time, "stop": structure.stop_time, "step": structure.base_step,
                   "steps_done": (len(rows[0]) - 1 if rows is not None and len(rows[0]) else 0),
                   "wall_s": round(wall, 6), "files": files}
        outcome.write_json(json_path, summary)
    outcome.annotate(exc, files=files)


def run_scene(scene: str | os.PathLike | SceneRef, *, stop: float | None = None,
              step: float | None = None, params: Mapping[str, object] | None = None,
              parameter_set: str | None = None, replace: Mapping[str, str | os.PathLike] | None = None,
              algorithm: str = "gauss-seidel", order: Sequence[str] | None = None,
              record: Sequence[str] | None = None, out_dir: str | os.PathLike | None = None,
              plot_pattern: str | None = None, quiet: bool = True,
              resolver: Resolver | None = None) -> Result:
    """Run a scene from Python.

    Parameters
    ----------
    scene : str, path-like or SceneRef
        Scene name under ``ssp/``, folder, ``.ssd`` or ``.ssp``.
    stop, step : float, optional
        Stop time and base step (default: the SSD's DefaultExperiment / OSP annotation).
    params : Mapping[str, object], optional
        ``{"comp.var": value}`` overrides (highest precedence, like ``--set``).
    parameter_set : str, optional
        Named parameter set (``.ssv`` in the scene folder).
    replace : Mapping[str, path], optional
        ``{"comp": "other.fmu"}`` swaps a component's FMU.
    algorithm : {"gauss-seidel", "jacobi"}
    order : sequence of str, optional
        Gauss--Seidel stepping order.
    record : sequence of str, optional
        Patterns of the recorded variables.
    out_dir : path-like, optional
        Write CSV/JSON/plots there (default: write nothing).
    plot_pattern : str, optional
    quiet : bool
    resolver : callable, optional
        ``resolver(source, root) -> Path | None`` for FMU lookup.

    Returns
    -------
    Result
        ``.time``, ``.series``, ``.final``, ``.metrics``, ``.summary()``.
    """
    with open_scene(scene) as ref:
        structure = load_scene(ref, params=params, parameter_set=parameter_set, replace=replace,
                               stop=stop, step=step, order=order, resolver=resolver)
        return run_structure(structure, algorithm=algorithm, record=record, out_dir=out_dir,
                             plot_pattern=plot_pattern, quiet=quiet)


# --------------------------------------------------------------------------- validate
def our_fmu_checks(path: Path) -> list[str]:
    """Project checks on an FMU beyond fmpy's validation."""
    info = read_fmu(path)
    if isinstance(info, str):
        return [info]
    problems = []
    for v in info.variables.values():
        if "." in v.name:
            problems.append(f"variable {v.name!r}: '.' in FMI names breaks pythonfmu (use q[1] style)")
        if v.type == "String" and v.causality == "output" and v.variability != "discrete":
            problems.append(f"variable {v.name!r}: a String output needs variability='discrete'")
    return problems


def validate_path(path: str | os.PathLike, resolver: Resolver | None = None) -> list[str]:
    """Validate an FMU (fmpy's validation + ours) or a scene; return the problems found.

    A scene is fully loaded (schema + all structural checks); its problems are returned
    rather than raised.

    Parameters
    ----------
    path : str or path-like
        An ``.fmu`` file, or a scene reference as for :func:`open_scene` (name, folder,
        ``.ssd`` or ``.ssp``).
    resolver : callable, optional
        ``resolver(source, root) -> Path | None`` finding a scene component's FMU (default:
        :func:`flexrobot.runner.structure.default_resolver`); unused for an ``.fmu``.

    Returns
    -------
    list of str
        One message per problem (fmpy's validation and the project's own checks for an FMU;
        the structural problems, or the one error, for a scene); empty when valid.
    """
    p = Path(path)
    if p.suffix == ".fmu" and p.is_file():
        from fmpy.validation import validate_fmu

        try:
            problems = list(validate_fmu(str(p)))
        except Exception as exc:  # fmpy raises bare exceptions on unreadable files
            problems = [f"cannot validate {p.name}: {exc}"]
        return [str(x) for x in problems] + our_fmu_checks(p)
    from flexrobot.runner.isolation import scene_step_timeout

    try:
        with open_scene(path) as ref:
            load_structure(ref, resolver=resolver)
            scene_step_timeout(ref.ssd)  # flexrobot:StepTimeout seconds: a number >= 0
    except InvalidSystemStructure as exc:
        return exc.problems
    except FlexrobotError as exc:
        return [str(exc)]
    return []


def master_specific(structure: SystemStructure) -> list[str]:
    """Notes on what only flexrobot's master honours in a scene (empty for a portable scene):
    today the zero-delay override of a declared ``flexrobot:StepOrder``."""
    if structure.order_origin == "flexrobot:StepOrder":
        return [f"declares flexrobot:StepOrder {','.join(structure.order)}: the zero-delay override, "
                f"master-specific (other masters, and flexrobot run --algorithm jacobi, transfer every "
                f"output in the next macro step)"]
    return []


def scene_notes(path: str | os.PathLike, resolver: Resolver | None = None) -> list[str]:
    """:func:`master_specific` notes of a scene (nothing for an FMU or a scene that fails to load)."""
    if Path(path).suffix == ".fmu":
        return []
    try:
        with open_scene(path) as ref:
            return master_specific(load_structure(ref, resolver=resolver))
    except FlexrobotError:
        return []


# --------------------------------------------------------------------------- pack
def pack_scene(scene: str | os.PathLike, out: str | os.PathLike, *,
               resolver: Resolver | None = None, parameter_set: str | None = None) -> Path:
    """Write a self-contained ``.ssp``: the SSD as ``SystemStructure.ssd``, the scene's
    ``.ssv``/``.ssm`` files, and every component's FMU at its ``source`` path.

    The scene is loaded and validated first; the archive is written atomically.

    A parameter set (named, or implied by the scene name as in ``maneuver-alpha1``) is bound
    into the packed SSD itself, in each component's first ParameterBinding with
    component-relative names (:func:`flexrobot.runner.archive.bind_parameter_set`), so that
    every host that reads the archive (libcosim included) runs the same scene.

    Parameters
    ----------
    scene : str or path-like
        The scene reference, as for :func:`open_scene`; every ``.ssv``, ``.ssm`` and ``.ssb``
        file under the scene's folder is packed too.
    out : str or path-like
        The ``.ssp`` file to write (its folder is created).
    resolver : callable, optional
        ``resolver(source, root) -> Path | None`` finding each component's FMU (default:
        :func:`flexrobot.runner.structure.default_resolver`).
    parameter_set : str, optional
        Named parameter set to bind (overrides the one implied by the scene name).

    Returns
    -------
    pathlib.Path
        The archive.

    Raises
    ------
    InvalidSystemStructure
        The scene is invalid, a component's ``source`` is not a relative path inside the
        archive (absolute, a URI, or starting with ``../``), or the parameter set is unknown
        (the message names it) or names something the scene lacks.
    """
    from flexrobot.runner.archive import bind_parameter_set, write_archive
    from flexrobot.runner.structure import _find_parameter_set

    with open_scene(scene) as ref:
        structure = load_structure(ref, resolver=resolver, parameter_set=parameter_set)
        ssd = Path(ref.ssd).read_bytes()
        if structure.parameter_set:
            ssv = _find_parameter_set(ref, structure.parameter_set)
            ssd = bind_parameter_set(ssd, ssv.read_bytes(), ref.root)
        members: dict[str, bytes | Path] = {"SystemStructure.ssd": ssd}
        root = Path(ref.root)
        for ext in ("*.ssv", "*.ssm", "*.ssb"):
            for f in sorted(root.rglob(ext)):
                members[f.relative_to(root).as_posix()] = f.read_bytes()
        problems = []
        for c in structure.components:
            arc = os.path.normpath(c.source).replace(os.sep, "/")
            if arc.startswith("../") or os.path.isabs(arc) or "://" in c.source:
                problems.append(f"component {c.name!r}: source {c.source!r} must be a relative path "
                                f"inside the archive, like resources/{c.fmu.path.name}")
                continue
            members[arc] = c.fmu.path.read_bytes()
        if problems:
            raise InvalidSystemStructure(str(ref.ssd), problems)
        parse_ssd(ref)
    path = write_archive(out, members)
    try:
        with open_scene(path) as packed:
            parse_ssd(packed)              # the bound SSD is schema-valid too
    except InvalidSystemStructure:
        path.unlink()
        raise
    return path
