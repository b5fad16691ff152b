"""The ``flexrobot`` command line.

Sub-commands are registered by modules listed in :data:`COMMAND_MODULES`; each module
exposes ``register(subparsers)`` that adds its parser(s) and sets ``func`` (a callable
taking the parsed namespace and returning an exit code). ``bench`` and ``report`` take a
target name resolved through :data:`BENCH_TARGETS` / :data:`REPORT_TARGETS`, whose entry
points receive the remaining argv. The dispatcher itself is generic: the robotics lives in
the modules it names.

Errors derived from :class:`flexrobot.errors.FlexrobotError` are printed as one clear
message (no traceback) and give exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from flexrobot import __version__
from flexrobot.errors import FlexrobotError

#: modules that add sub-commands (each has ``register(subparsers)``)
COMMAND_MODULES = [
    "flexrobot.runner.commands",   # run, scenes, validate, pack
    "flexrobot.robot.commands",    # modes
    "flexrobot.build",             # build
    "flexrobot.runner.sweep",      # sweep
]

#: ``flexrobot bench TARGET [args]`` -> "module:function(argv) -> int"
BENCH_TARGETS = {
    "plant": "flexrobot.plant.bench:main",
    "plant3d": "flexrobot.plant.bench3d:main",
    "runner": "flexrobot.runner.bench:main",
    "docking": "flexrobot.controllers.docking_bench:main",
    "maneuver": "flexrobot.controllers.maneuver_bench:main",
    "all": "flexrobot.bench_all:main",
}

#: ``flexrobot report SCENE [args]`` -> "module:function(argv) -> int"
REPORT_TARGETS: dict[str, str] = {
    "docking": "flexrobot.controllers.docking_report:main",
    "maneuver": "flexrobot.controllers.maneuver_report:main",
}


def _load(entry: str):
    mod, func = entry.split(":")
    return getattr(importlib.import_module(mod), func)


def _targets_command(table: dict[str, str], kind: str):
    def run(ns) -> int:
        if ns.target not in table:
            raise FlexrobotError(f"unknown {kind} target {ns.target!r}; choose from {sorted(table)}")
        return int(_load(table[ns.target])(ns.rest) or 0)
    return run


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="flexrobot", description=__doc__.split("\n\n")[0])
    p.add_argument("--version", action="version", version=f"flexrobot {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # a module not written yet must not break the CLI
            if exc.name != name:
                raise
            continue
        mod.register(sub)
    for kind, table in (("bench", BENCH_TARGETS), ("report", REPORT_TARGETS)):
        sp = sub.add_parser(kind, help=f"{kind} targets: {', '.join(sorted(table)) or '(none yet)'}",
                            add_help=False)
        sp.add_argument("target")
        sp.add_argument("rest", nargs=argparse.REMAINDER)
        sp.set_defaults(func=_targets_command(table, kind))
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    ns = parser.parse_args(argv)
    if not getattr(ns, "func", None):
        parser.print_help()
        return 1
    try:
        return int(ns.func(ns) or 0)
    except FlexrobotError as exc:
        print(f"flexrobot: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("flexrobot: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
