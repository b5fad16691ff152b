"""Sub-commands ``run``, ``scenes``, ``validate`` and ``pack`` of the ``flexrobot`` CLI.

::

    flexrobot run SCENE [--stop S] [--step S] [--algorithm gauss-seidel|jacobi] [--order a,b,c]
                        [--set comp.var=value ...] [--parameter-set NAME] [--replace comp=path/to.fmu]
                        [--out DIR] [--plot [PATTERN]] [--json] [--record PATTERN] [--quiet]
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
import json
import sys
from pathlib import Path

from flexrobot.errors import FlexrobotError, InvalidSystemStructure, UsageError  # noqa: F401 (re-exported)


def _kv(items, flag: str, sep: str = "=") -> dict[str, str]:
    out = {}
    for item in items or []:
        key, s, value = item.partition(sep)
        if not s or not key.strip():
            raise UsageError(f"{flag} {item!r}: expected {'comp.var=value' if flag == '--set' else 'comp=path/to.fmu'}")
        out[key.strip()] = value.strip()
    return out


def cmd_run(ns) -> int:
    from flexrobot.runner.api import load_scene, open_scene, run_structure

    sets = _kv(ns.set, "--set")
    replace = _kv(ns.replace, "--replace")
    order = [s.strip() for s in ns.order.split(",") if s.strip()] if ns.order else None
    record = [s.strip() for s in ns.record.split(",") if s.strip()] if ns.record else None
    with open_scene(ns.scene) as ref:
        structure = load_scene(ref, params=sets, parameter_set=ns.parameter_set, replace=replace,
                               stop=ns.stop, step=ns.step, order=order)
        out = Path(ns.out) if ns.out else Path("results") / structure.name
        result = run_structure(structure, algorithm=ns.algorithm, record=record, out_dir=out,
                               plot_pattern=ns.plot, quiet=ns.quiet or ns.json)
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
        rows.append((key, text, _unit(key)))
    if not rows:
        return []
    wk = max(len(k) for k, _, _ in rows)
    wv = max(len(v) for _, v, _ in rows)
    return [f"{indent}{k:<{wk}}  {v:>{wv}} {u}".rstrip() for k, v, u in rows]


def cmd_scenes(ns) -> int:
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
    from flexrobot.runner.api import pack_scene

    from flexrobot.runner.api import scene_notes

    out = pack_scene(ns.scene, ns.output)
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
    p.set_defaults(func=cmd_run)

    p = subparsers.add_parser("scenes", help="list the runnable scenes")
    p.set_defaults(func=cmd_scenes)

    p = subparsers.add_parser("validate", help="validate an FMU or a scene")
    p.add_argument("path", metavar="PATH")
    p.set_defaults(func=cmd_validate)

    p = subparsers.add_parser("pack", help="write a self-contained .ssp archive of a scene")
    p.add_argument("scene", metavar="SCENE")
    p.add_argument("-o", "--output", required=True, metavar="scene.ssp", help="the archive to write")
    p.set_defaults(func=cmd_pack)
