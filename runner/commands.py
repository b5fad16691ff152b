"""Sub-commands ``run``, ``scenes``, ``validate`` and ``pack`` of the ``flexrobot`` CLI.

::

    flexrobot run SCENE [--stop S] [--step S] [--algorithm gauss-seidel|jacobi] [--order a,b,c]
                        [--set comp.var=value ...] [--parameter-set NAME] [--replace comp=path/to.fmu]
                        [--out DIR] [--plot [PATTERN]] [--json] [--record PATTERN] [--quiet]
                        [--step-timeout S] [--isolate-fmus] [--in-process]
    flexrobot scenes
    flexrobot validate PATH
    flexrobot pack SCENE -o scene.ssp

SCENE is a scene name under ``ssp/`` (see :mod:`flexrobot.runner.scenes`), a folder holding
``SystemStructure.ssd``, an ``.ssd`` file or an ``.ssp`` archive. Results go to
``results/<scene>/`` unless ``--out`` is given. Errors are raised as
:class:`~flexrobot.errors.FlexrobotError` subclasses; the dispatcher prints them on one
line and exits by the outcome contract (:mod:`flexrobot.runner.outcome`): 1 when the run
failed (``<scene>.csv.partial`` and a failed ``<scene>.json`` are left), 2 for bad input found
before the run; ``validate`` exits 1 when it found problems.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Iterator

from flexrobot.errors import FlexrobotError, InvalidSystemStructure, UsageError  # noqa: F401 (re-exported)


def _kv(items, flag: str, sep: str = "=") -> dict[str, str]:
    out = {}
    for item in items or []:
        key, s, value = item.partition(sep)
        if not s or not key.strip():
            raise UsageError(f"{flag} {item!r}: expected {'comp.var=value' if flag == '--set' else 'comp=path/to.fmu'}")
        out[key.strip()] = value.strip()
    return out


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM stop the simulation between macro steps.

    The first signal only records a stop request
    (:data:`flexrobot.runner.algorithm.STOP`), so that no exception is ever raised inside a
    component's own Python code (pythonfmu would turn it into ``fmi2Fatal``); the macro-step
    loop raises ``KeyboardInterrupt`` (exit 130) or
    :class:`~flexrobot.runner.outcome.Terminated` (exit 143) before its next step, and the run
    leaves ``<scene>.csv.partial`` and a summary with ``"status": "interrupted"``. A second
    signal raises at once, wherever the main thread is. A first signal after the last macro
    step lets the run finish (its results are complete). A signal the process ignores (a
    background job's SIGINT) stays ignored; outside the main thread the block runs unchanged.
    The previous handlers are restored on exit.
    """
    from flexrobot.runner.algorithm import STOP
    from flexrobot.runner.outcome import Terminated

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, _frame):
        exc = KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum)
        if STOP.exc is None:
            STOP.request(exc)
            name = "Ctrl-C" if signum == signal.SIGINT else "SIGTERM"
            # os.write, not print: the handler may run while the progress bar writes to stderr
            os.write(2, f"\n{name}: stopping before the next macro step ({name} again aborts at once)\n"
                        .encode())
            return
        STOP.forced = True
        raise exc

    STOP.clear()
    old = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(sig) is not signal.SIG_IGN:  # an ignored signal stays ignored
                old[sig] = signal.signal(sig, handler)
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        STOP.clear()


def probe_output_folder(folder: str | os.PathLike, names: tuple[str, ...] = ()) -> Path:
    """Check, before any simulation, that result files can be written into ``folder``.

    The folder is created if missing, then a small temporary file is created (with the
    longest of ``names`` as its prefix, so a name too long for the file system is caught too),
    written, flushed and removed.

    Parameters
    ----------
    folder : path-like
        The output folder (``--out``).
    names : tuple of str
        File names the run will write there (``<scene>.csv.partial``, ...).

    Returns
    -------
    pathlib.Path
        The folder.

    Raises
    ------
    OutputUnusable
        An existing file in the way, a folder that cannot be created or written (permissions,
        a read-only file system, a full disk) or a name too long; the message names the
        folder (or file) and the system's reason. Exit 2 (input error before the run).
    """
    import errno
    import tempfile

    from flexrobot.runner.outcome import OutputUnusable

    folder = Path(folder)
    try:
        if folder.exists() and not folder.is_dir():
            raise OutputUnusable(f"output folder {folder}: cannot be used (it is an existing file, "
                                 f"not a folder)")
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a name too long, no permission, a file in the path
        raise OutputUnusable(f"output folder {folder}: cannot be created ({exc.strerror or exc})") from None
    longest = max(names, key=len, default="")
    prefix = f".{longest}." if longest else ".flexrobot-probe."
    try:
        fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=".tmp", dir=folder)
    except OSError as exc:
        what = f"a file named {longest!r}" if exc.errno == errno.ENAMETOOLONG and longest else "files"
        raise OutputUnusable(f"output folder {folder}: cannot write {what} there "
                             f"({exc.strerror or exc})") from None
    try:
        os.write(fd, b"probe\n")
        os.fsync(fd)
    except OSError as exc:
        raise OutputUnusable(f"output folder {folder}: cannot write there ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    return folder


#: default of ``flexrobot run --max-steps``: a bound on the macro steps of one run
MAX_STEPS = 10_000_000

#: run every ``flexrobot run`` in-process, as ``--in-process`` does (the test suite sets it for
#: its in-process ``main([...])`` calls; a command line keeps the default, a child process)
IN_PROCESS = False


def check_run_length(structure, max_steps: int | None = MAX_STEPS) -> int:
    """Refuse, before the run, a run with more macro steps than ``max_steps``.

    The master records one row per macro step in memory, so ``--stop 1e12`` or ``--step
    1e-300`` would try to allocate the whole result buffer up front.

    Parameters
    ----------
    structure : SystemStructure
        The validated scene (its ``n_steps``, stop time and base step, s).
    max_steps : int or None
        The bound (``--max-steps``; None or 0: no bound).

    Returns
    -------
    int
        The number of macro steps.

    Raises
    ------
    UsageError
        More steps than ``max_steps``; the message gives the stop time, the base step, the
        step count and the memory the recorded rows would need (exit 2).
    """
    n = structure.n_steps
    if max_steps and n > max_steps:
        from flexrobot.runner.results import select

        cols = 1 + len(select(structure, None))
        need = (n + 1) * cols * 8
        raise UsageError(f"run length: stop {structure.stop_time:g} s - start {structure.start_time:g} s "
                         f"at base step {structure.base_step:g} s is {n:.4g} macro steps, more than "
                         f"--max-steps {max_steps} (the recorded rows alone would need about "
                         f"{need / 2**30:.3g} GiB); shorten --stop, enlarge --step or raise --max-steps")
    return n


def cmd_run(ns) -> int:
    """``flexrobot run SCENE``: load, validate and run a scene; write its CSV, JSON and plots.

    Parameters
    ----------
    ns : argparse.Namespace
        The parsed ``run`` arguments: ``scene`` (name, folder, ``.ssd`` or ``.ssp``);
        ``stop``, ``step`` (s, or None for the scene's); ``algorithm`` (``gauss-seidel`` or
        ``jacobi``); ``order`` (comma-separated component names, or None); ``set`` and
        ``replace`` (lists of ``comp.var=value`` and ``comp=path/to.fmu``, or None);
        ``parameter_set``; ``out`` (folder, default ``results/<scene>``); ``plot`` (pattern,
        ``"@default"`` or None); ``record`` (comma-separated patterns, or None); ``json``
        and ``quiet`` (bool); ``step_timeout`` (s, or None: the scene's
        ``flexrobot:StepTimeout``, else 30), ``isolate_fmus`` (bool: each FMU in its own worker
        process, :mod:`flexrobot.runner.remote`) and ``in_process`` (bool). Unless ``in_process``
        (or :data:`IN_PROCESS`), the dispatcher calls :func:`run_parent` instead, which runs
        this function in a child process (:func:`flexrobot.runner.isolation.supervise`) and
        reports a hung or crashed component on one line (exit 1).

    Returns
    -------
    int
        0 after a complete run (the summary is printed: one line and the scene's metrics,
        or the JSON summary with ``--json``).

    Raises
    ------
    UsageError
        A ``--set`` or ``--replace`` item without ``=`` or without a name before it.
    FlexrobotError
        An invalid scene (:class:`~flexrobot.errors.InvalidSystemStructure`) or a failed run;
        the dispatcher turns it into exit status 2 or 1.
    """
    from flexrobot.runner import isolation
    from flexrobot.runner.api import load_scene, open_scene, run_structure

    if not getattr(ns, "isolated_child", False):
        isolation.remove_stale()  # the child's parent did it already
    sets = _kv(ns.set, "--set")
    replace = _kv(ns.replace, "--replace")
    order = [s.strip() for s in ns.order.split(",") if s.strip()] if ns.order else None
    record = [s.strip() for s in ns.record.split(",") if s.strip()] if ns.record else None
    with open_scene(ns.scene) as ref:
        structure = load_scene(ref, params=sets, parameter_set=ns.parameter_set, replace=replace,
                               stop=ns.stop, step=ns.step, order=order)
        check_run_length(structure, ns.max_steps)
        if getattr(ns, "isolated_child", False):
            isolation.publish_timeout(ns, structure)  # --step-timeout, else the scene's, else 30 s
        out = Path(ns.out) if ns.out else Path("results") / structure.name
        probe_output_folder(out, (f"{structure.name}.csv.partial", f"{structure.name}.json"))
        from flexrobot.runner import remote

        isolate = bool(getattr(ns, "isolate_fmus", False))
        if isolate:
            remote.install()  # each FMU in its own worker process
        try:
            with deferred_interrupts():
                result = run_structure(structure, algorithm=ns.algorithm, record=record, out_dir=out,
                                       plot_pattern=ns.plot, quiet=ns.quiet or ns.json)
        finally:
            if isolate:
                remote.install(False)
    if ns.json:
        from flexrobot.runner.outcome import dumps

        print(dumps(result.summary()))
    elif not ns.quiet:
        print(f"{result.scene}: {result.steps} steps to t = {result.time[-1]:g} s in {result.wall_s:.3g} s "
              f"wall ({ns.algorithm}); wrote {', '.join(result.files.values())}")
        if result.recorded:
            asked, extra = result.recorded["asked"], result.recorded["for_metrics"]
            print(f"  recorded {len(asked)} column(s) asked for by --record"
                  + (f" and {len(extra)} more the metrics hook reads ({_shorten(extra)})" if extra else ""))
        # the scene's own metrics (computed by its post-processing hook), one per line
        for line in format_metrics(result.metrics or {}):
            print(line)
    return 0


def run_parent(ns) -> int | None:
    """``flexrobot run`` as the parent of a child process (the dispatcher calls it first).

    Parameters
    ----------
    ns : argparse.Namespace
        The parsed ``run`` arguments, with the dispatcher's ``_context``.

    Returns
    -------
    int or None
        None when the run is to happen in this process (``--in-process``, :data:`IN_PROCESS`,
        or no dispatcher context); else the exit status of
        :func:`flexrobot.runner.isolation.supervise`, which ran :func:`cmd_run` in a child
        process. The parent imports none of the master (numpy, fmpy, lxml) and runs without
        the dispatcher's ``around`` wrapper (the BLAS thread limit, which imports numpy and
        scipy: about 1 s of CPU); the child applies it.
    """
    if getattr(ns, "in_process", True) or IN_PROCESS or not hasattr(ns, "_context"):
        return None
    from flexrobot.runner import isolation

    return isolation.supervise(ns)


def _shorten(names, n: int = 4) -> str:
    return ", ".join(names[:n]) + (f", ... ({len(names) - n} more)" if len(names) > n else "")


#: unit of a metric, from the suffix of its name (longest first)
UNITS = (("_rad_s", "rad/s"), ("_Nm", "N m"), ("_Hz", "Hz"), ("_rad", "rad"), ("_m", "m"),
         ("_s", "s"), ("_N", "N"), ("_J", "J"), ("_W", "W"), ("_kg", "kg"))


def _unit(key: str) -> str:
    for suffix, unit in UNITS:
        if key.endswith(suffix):
            return unit
    return ""


def _flat(metrics, prefix: str = ""):
    for key, value in metrics.items():
        if isinstance(value, dict):
            yield from _flat(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def format_metrics(metrics, indent: str = "  ") -> list[str]:
    """Metrics as aligned ``name  value unit`` lines (nested dicts flattened with dots).

    The unit comes from the name's suffix (``_m`` m, ``_N`` N, ``_Nm`` N m, ``_J`` J, ``_s`` s,
    ...); a None (JSON null) value prints as ``unknown``, a bool as ``yes``/``no``, a list as
    its length.

    Examples
    --------
    >>> for line in format_metrics({"force_peak_N": 6.888, "stable": None, "x": {"t_s": 1.0}}):
    ...     print(line)
      force_peak_N    6.888 N
      stable        unknown
      x.t_s               1 s
    """
    rows = []
    for key, value in _flat(metrics):
        if value is None or (isinstance(value, float) and value != value):
            text = "unknown"
        elif isinstance(value, bool):
            text = "yes" if value else "no"
        elif isinstance(value, float):
            text = f"{value:.6g}"
        elif isinstance(value, (list, tuple)):
            text = f"[{len(value)} values]"
        else:
            text = str(value)
        rows.append((key, text, _unit(key) if text != "unknown" else ""))
    if not rows:
        return []
    wk = max(len(k) for k, _, _ in rows)
    wv = max(len(v) for _, v, _ in rows)
    return [f"{indent}{k:<{wk}}  {v:>{wv}} {u}".rstrip() for k, v, u in rows]


def cmd_scenes(ns) -> int:
    """``flexrobot scenes``: print the runnable scenes, one ``name  description`` line each.

    Parameters
    ----------
    ns : argparse.Namespace
        The parsed ``scenes`` arguments (none are read).

    Returns
    -------
    int
        0, also when no scene is found (then a message on stderr names the scene folder).
    """
    from flexrobot.runner.scenes import list_scenes, ssp_dir

    scenes = list_scenes()
    if not scenes:
        print(f"no scenes found in {ssp_dir()}", file=sys.stderr)
        return 0
    width = max(len(s.name) for s in scenes)
    for s in scenes:
        extra = f" [parameter set {s.parameter_set}]" if s.parameter_set else ""
        print(f"{s.name:<{width}}  {s.description or '(no description)'}{extra}")
    return 0


def cmd_validate(ns) -> int:
    """``flexrobot validate PATH``: validate an FMU or a scene and print the problems found.

    Parameters
    ----------
    ns : argparse.Namespace
        The parsed ``validate`` arguments: ``path`` (an ``.fmu`` file or a scene reference,
        see :func:`flexrobot.runner.api.validate_path`).

    Returns
    -------
    int
        0 (``PATH: OK``) or 1 when problems were found (each printed on its own line).
    """
    from flexrobot.runner.api import validate_path

    p = Path(ns.path)
    problems = validate_path(ns.path)
    if problems:
        print(f"{ns.path}: {len(problems)} problem(s):")
        for pr in problems:
            print(f"  - {pr}")
        return 1
    print(f"{ns.path}: OK")
    from flexrobot.runner.api import scene_notes
    for note in scene_notes(ns.path):
        print(f"  note: {note}")
    return 0


def cmd_pack(ns) -> int:
    """``flexrobot pack SCENE -o scene.ssp``: write a self-contained ``.ssp`` archive of a scene.

    Parameters
    ----------
    ns : argparse.Namespace
        The parsed ``pack`` arguments: ``scene`` (the scene reference) and ``output`` (the
        archive to write); see :func:`flexrobot.runner.api.pack_scene`.

    Returns
    -------
    int
        0 after ``wrote PATH`` is printed.

    Raises
    ------
    InvalidSystemStructure
        The scene is invalid or a component's FMU cannot be placed inside the archive.
    """
    from flexrobot.runner.api import pack_scene

    from flexrobot.runner.api import scene_notes

    out = pack_scene(ns.scene, ns.output, parameter_set=ns.parameter_set)
    print(f"wrote {out}")
    for note in scene_notes(ns.scene):
        print(f"  note: {note}")
    return 0


def _positive(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r} is not a number") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{s!r} must be positive and finite")
    return v


def _non_negative(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r} is not a number") from None
    if not v >= 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{s!r} must be a finite number >= 0")
    return v


def register(subparsers) -> None:
    """Add ``run``, ``scenes``, ``validate`` and ``pack`` to the CLI."""
    p = subparsers.add_parser("run", help="run a scene (name under ssp/, folder, .ssd or .ssp)")
    p.add_argument("scene", metavar="SCENE")
    p.add_argument("--stop", type=_positive, metavar="S", help="stop time [s] (default: DefaultExperiment)")
    p.add_argument("--step", type=_positive, metavar="S", help="base step [s] (default: OSP baseStepSize)")
    p.add_argument("--algorithm", choices=["gauss-seidel", "jacobi"], default="gauss-seidel",
                   help="gauss-seidel: each component sees the outputs already stepped (no delay); "
                        "jacobi: every component sees the previous step's outputs (default %(default)s)")
    p.add_argument("--order", metavar="a,b,c", help="Gauss-Seidel stepping order (others follow in SSD order)")
    p.add_argument("--set", action="append", metavar="comp.var=value", help="override a parameter (repeatable)")
    p.add_argument("--parameter-set", metavar="NAME", help="named parameter set (NAME.ssv in the scene folder)")
    p.add_argument("--replace", action="append", metavar="comp=path/to.fmu", help="swap a component's FMU")
    p.add_argument("--out", metavar="DIR", help="output folder (default results/<scene>/)")
    p.add_argument("--plot", nargs="?", const="@default", metavar="PATTERN",
                   help="PNG time histories of the series matching PATTERN (comma-separated fnmatch "
                        "patterns; a pattern matching nothing is an error); without PATTERN the scene's "
                        "curated set (error, effort, tip deflections)")
    p.add_argument("--json", action="store_true", help="print the JSON summary")
    p.add_argument("--record", metavar="PATTERN",
                   help="variables in the CSV (comma-separated fnmatch patterns); the columns the scene's "
                        "metrics need are added and listed as such")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no message")
    p.add_argument("--max-steps", type=int, default=MAX_STEPS, metavar="N",
                   help="refuse a run of more than N macro steps before it starts (0: no bound; "
                        "default %(default)s)")
    p.add_argument("--step-timeout", type=_non_negative, default=None, metavar="S",
                   help="fail the run when one FMI call of a component (initialization included) "
                        "takes longer than S seconds (0: no limit; default: the scene's "
                        "flexrobot:StepTimeout, else 30)")
    p.add_argument("--isolate-fmus", action="store_true",
                   help="run each FMU in its own worker process: a crashing component fails the run "
                        "with the rows so far (one pipe round trip per FMI call; flexrobot bench isolation)")
    p.add_argument("--in-process", action="store_true",
                   help="simulate in this process (no child process: a hung or crashing component "
                        "then hangs or kills the command, and --step-timeout is not enforced)")
    p.set_defaults(func=cmd_run, parent=run_parent)

    p = subparsers.add_parser("scenes", help="list the runnable scenes")
    p.set_defaults(func=cmd_scenes)

    p = subparsers.add_parser("validate", help="validate an FMU or a scene")
    p.add_argument("path", metavar="PATH")
    p.set_defaults(func=cmd_validate)

    p = subparsers.add_parser("pack", help="write a self-contained .ssp archive of a scene")
    p.add_argument("scene", metavar="SCENE")
    p.add_argument("-o", "--output", required=True, metavar="scene.ssp", help="the archive to write")
    p.add_argument("--parameter-set", metavar="NAME",
                   help="bind this parameter set into the components' ParameterBindings "
                        "(default: the one the scene name implies, e.g. maneuver-alpha1)")
    p.set_defaults(func=cmd_pack)
