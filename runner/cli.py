"""A generic command-line dispatcher for the master's commands.

The application composes its command line from *registrars* (``register(subparsers)``
functions that add sub-commands and set ``func``, a callable taking the parsed namespace and
returning an exit code) and *target tables* (``flexrobot bench TARGET [args]``: a name mapped to
``main(argv) -> int``). The runner's own registrars are :func:`flexrobot.runner.commands.register`
(run, scenes, validate, pack) and :func:`flexrobot.runner.sweep.register` (sweep); the
``flexrobot`` CLI (:mod:`flexrobot.cli`) adds the robotics commands.

Errors derived from :class:`flexrobot.errors.FlexrobotError` are printed as one clear message
(no traceback) and give exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable, Mapping, Sequence

from flexrobot.errors import FlexrobotError

__all__ = ["build_parser", "dispatch", "RUNNER_REGISTRARS"]


def _runner_commands(sub) -> None:
    from flexrobot.runner.commands import register

    register(sub)


def _runner_sweep(sub) -> None:
    from flexrobot.runner.sweep import register

    register(sub)


#: the master's own sub-commands: run, scenes, validate, pack; sweep
RUNNER_REGISTRARS: tuple[Callable, ...] = (_runner_commands, _runner_sweep)


def _targets_command(table: Mapping[str, Callable[[list], int]], kind: str):
    def run(ns) -> int:
        if ns.target not in table:
            raise FlexrobotError(f"unknown {kind} target {ns.target!r}; choose from {sorted(table)}")
        return int(table[ns.target](ns.rest) or 0)
    return run


def build_parser(prog: str, description: str, version: str, registrars: Sequence[Callable],
                 targets: Mapping[str, Mapping[str, Callable]] | None = None) -> argparse.ArgumentParser:
    """Build the argument parser from registrars and target tables.

    Parameters
    ----------
    prog : str
        Program name.
    description : str
        One-line description shown by ``--help``.
    version : str
        Version string shown by ``--version``.
    registrars : sequence of callable
        ``register(subparsers)`` functions, called in order.
    targets : mapping, optional
        ``{kind: {target: main(argv) -> int}}``, e.g. ``{"bench": {...}, "report": {...}}``.

    Returns
    -------
    argparse.ArgumentParser
    """
    p = argparse.ArgumentParser(prog=prog, description=description)
    p.add_argument("--version", action="version", version=f"{prog} {version}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for register in registrars:
        register(sub)
    for kind, table in (targets or {}).items():
        sp = sub.add_parser(kind, help=f"{kind} targets: {', '.join(sorted(table)) or '(none yet)'}",
                            add_help=False)
        sp.add_argument("target")
        sp.add_argument("rest", nargs=argparse.REMAINDER)
        sp.set_defaults(func=_targets_command(table, kind))
    return p


def dispatch(parser: argparse.ArgumentParser, argv: list[str] | None = None,
             around: Callable | None = None) -> int:
    """Parse ``argv`` and run the chosen command.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        From :func:`build_parser`.
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).
    around : callable, optional
        ``around(func, ns) -> int`` wrapping the command call (e.g. scoped thread limits).

    Returns
    -------
    int
        The exit status: the command's, 2 for a :class:`~flexrobot.errors.FlexrobotError`,
        130 for an interrupt.
    """
    ns = parser.parse_args(argv)
    if not getattr(ns, "func", None):
        parser.print_help()
        return 1
    try:
        if around is None:
            return int(ns.func(ns) or 0)
        return int(around(ns.func, ns) or 0)
    except FlexrobotError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return 130
