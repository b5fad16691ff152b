"""A generic command-line dispatcher for the master's commands.

The application composes its command line from *registrars* (``register(subparsers)``
functions that add sub-commands and set ``func``, a callable taking the parsed namespace and
returning an exit code) and *target tables* (``flexrobot bench TARGET [args]``: a name mapped to
``main(argv) -> int``). The runner's own registrars are :func:`flexrobot.runner.commands.register`
(run, scenes, validate, pack) and :func:`flexrobot.runner.sweep.register` (sweep); the
``flexrobot`` CLI (:mod:`flexrobot.cli`) adds the robotics commands.

:func:`dispatch` applies the outcome contract (:mod:`flexrobot.runner.outcome`): an error is
printed as one clear line (no traceback) and gives exit status 1 for a run failure (a
simulation, sweep point or build that failed), 2 for a usage or input error found before any
simulation starts, 130 for SIGINT and 143 for SIGTERM. With ``--json`` the command's JSON
object, or on an error the status object ``{"status": ..., "error": ..., "component": ...,
"t_fail_s": ...}``, is the only thing on stdout; argparse errors give that object too.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import traceback
from typing import Callable, Mapping, Sequence

from flexrobot.errors import FlexrobotError
from flexrobot.runner import outcome

__all__ = ["build_parser", "dispatch", "RUNNER_REGISTRARS", "ArgumentError", "Parser", "LazyCommand",
           "command_of", "PlainHelpFormatter", "plain"]


class ArgumentError(FlexrobotError, ValueError):
    """An argparse usage error (exit 2); ``usage`` is the parser's usage line.

    Parameters
    ----------
    message : str
        The error message argparse produced (the exception's text).
    usage : str
        The parser's usage line(s), printed on stderr before the message ("" for none).
    """

    def __init__(self, message: str, usage: str = ""):
        self.usage = usage
        super().__init__(message)


_ROLE = re.compile(r":(?:class|func|meth|mod|attr|data|exc|obj|ref):`~?([^`]+)`")


def plain(text: str) -> str:
    """Strip reST inline markup for the terminal: ````x```` -> ``x``, ``:func:`~a.b``` -> ``b``.

    Examples
    --------
    >>> plain("``flexrobot sweep``: see :func:`~flexrobot.runner.sweep.sweep` and :mod:`flexrobot.cli`")
    'flexrobot sweep: see sweep and flexrobot.cli'

    Parameters
    ----------
    text : str
        Text with reST inline markup (a docstring used as a help description).

    Returns
    -------
    str
        ``text`` with double back-quotes removed and each ``:role:`target``` replaced by its
        target (only the last dotted part for ``~target``).
    """
    def role(m):
        name = m.group(1)
        return name.rsplit(".", 1)[-1] if m.group(0).split("`")[1].startswith("~") else name

    return _ROLE.sub(role, text).replace("``", "")


class PlainHelpFormatter(argparse.HelpFormatter):
    """Help as plain text: reST markup of docstrings used as descriptions is removed (:func:`plain`).

    Parameters
    ----------
    prog : str
        The program name shown in the usage line.
    indent_increment : int
        Spaces per nesting level of the help (argparse's default 2).
    max_help_position : int
        Largest column at which the help text of an argument starts (default 24).
    width : int, optional
        Line width, in characters (None: the terminal's width minus 2).
    """

    def format_help(self) -> str:
        return plain(super().format_help())


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors raise :class:`ArgumentError` instead of exiting,
    so that :func:`dispatch` reports them by the outcome contract, and whose help is plain text
    (:class:`PlainHelpFormatter`). Sub-parsers inherit both.

    Parameters
    ----------
    *args, **kwargs
        As for :class:`argparse.ArgumentParser`; ``formatter_class`` defaults to
        :class:`PlainHelpFormatter`.
    """

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", PlainHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # noqa: D401 - argparse API
        raise ArgumentError(_did_you_mean_choice(message), self.format_usage())


_INVALID_CHOICE = re.compile(r"invalid choice: '([^']*)' \(choose from (.*)\)$")


def _did_you_mean_choice(message: str) -> str:
    """argparse's "invalid choice: 'rn' (choose from 'run', ...)" with "; did you mean 'run'?"."""
    m = _INVALID_CHOICE.search(message)
    if m:
        import difflib

        near = difflib.get_close_matches(m.group(1), re.findall(r"'([^']*)'", m.group(2)), n=1)
        if near:
            message += f"; did you mean {near[0]!r}?"
    return message


class LazyCommand:
    """A sub-command whose module is imported only when that command runs.

    ``flexrobot --help`` lists it from ``name`` and ``help`` alone; the real ``register(sub)``
    (returned by ``load()``) is called only when ``name`` is the command being run, so the help
    and ``--version`` import nothing heavy (scipy, matplotlib, fmpy, lxml).

    Parameters
    ----------
    name : str
        The sub-command.
    help : str
        Its one-line help in the command list.
    load : callable
        ``load() -> register(subparsers)``.
    """

    def __init__(self, name: str, help: str, load: Callable[[], Callable]):
        self.name, self.help, self.load = name, help, load

    def __call__(self, sub, command: str | None = None) -> None:
        if command == self.name:
            self.load()(sub)
        else:
            sub.add_parser(self.name, help=self.help, add_help=False)


def command_of(argv: Sequence[str] | None) -> str | None:
    """The sub-command named in ``argv`` (its first non-option word), or None.

    Parameters
    ----------
    argv : sequence of str or None
        The command-line arguments without the program name (None: ``sys.argv[1:]``).

    Returns
    -------
    str or None
        The first word not starting with ``-``; None if there is none or a ``--`` comes first.
        An option's value is not told apart from a command (``--out x run`` gives ``x``).
    """
    for a in (sys.argv[1:] if argv is None else argv):
        if a == "--":
            return None
        if not a.startswith("-"):
            return a
    return None


def _runner_commands(sub) -> None:
    from flexrobot.runner.commands import register

    register(sub)


def _load_sweep():
    from flexrobot.runner.sweep import register

    return register


_runner_sweep = LazyCommand("sweep", "run a scene over a Cartesian parameter grid (CSV + PNG)", _load_sweep)


#: the master's own sub-commands: run, scenes, validate, pack; sweep
RUNNER_REGISTRARS: tuple[Callable, ...] = (_runner_commands, _runner_sweep)


class UnknownTarget(FlexrobotError, ValueError):
    """``flexrobot bench|report TARGET`` with an unknown TARGET (a usage error, exit 2)."""


def _targets_command(table: Mapping[str, Callable[[list], int]], kind: str, parser):
    def run(ns) -> int:
        if ns.help or ns.target is None:
            parser.print_help()
            return 0 if ns.help else outcome.EXIT_USAGE
        if ns.target not in table:
            import difflib

            near = difflib.get_close_matches(ns.target, list(table), n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise UnknownTarget(f"unknown {kind} target {ns.target!r}{hint} (choose from {', '.join(sorted(table))})")
        return int(table[ns.target](ns.rest) or 0)
    return run


def build_parser(prog: str, description: str, version: str, registrars: Sequence[Callable],
                 targets: Mapping[str, Mapping[str, Callable]] | None = None,
                 command: str | None = None) -> argparse.ArgumentParser:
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
    command : str, optional
        The sub-command about to run (:func:`command_of`); a :class:`LazyCommand` registrar
        registers its full parser only for that command (None: stubs for the command list).

    Returns
    -------
    argparse.ArgumentParser
    """
    p = Parser(prog=prog, description=description)
    p.add_argument("--version", action="version", version=f"{prog} {version}")
    p.add_argument("--debug", action="store_true",
                   help="on an error, also print the Python traceback (accepted anywhere on the line; "
                        "or FLEXROBOT_DEBUG=1)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for register in registrars:
        if isinstance(register, LazyCommand):
            register(sub, command)
        else:
            register(sub)
    for kind, table in (targets or {}).items():
        names = ", ".join(sorted(table)) or "(none yet)"
        sp = sub.add_parser(kind, help=f"{kind} targets: {names}", add_help=False,
                            description=f"Run a {kind} target: flexrobot {kind} TARGET [ARGS...]; "
                                        f"flexrobot {kind} TARGET --help shows the target's options.")
        sp.add_argument("-h", "--help", action="store_true", help="show this help message and exit")
        sp.add_argument("target", nargs="?", metavar="TARGET", help=f"one of: {names}")
        sp.add_argument("rest", nargs=argparse.REMAINDER, metavar="ARGS", help="the target's own arguments")
        sp.set_defaults(func=_targets_command(table, kind, sp))
    return p


def _wants_json(argv: Sequence[str]) -> bool:
    args = list(argv)
    if "--" in args:
        args = args[:args.index("--")]
    return "--json" in args


class _Uncaught(Exception):
    """An exception of a type the commands do not raise themselves (an FMU's or a metrics
    hook's own), reported as ``Type: message`` on one line (the traceback with ``--debug``)."""

    def __init__(self, exc: BaseException):
        first = (str(exc).strip().splitlines() or [""])[0]
        super().__init__(f"{type(exc).__name__}: {first}" if first else type(exc).__name__)
        for attr in ("component", "t", "_outcome"):
            if hasattr(exc, attr):
                setattr(self, attr, getattr(exc, attr))


def _one_line(msg: str) -> str:
    """A failure message on one line: an embedded Python traceback is cut to its last line."""
    lines = msg.splitlines()
    for i, ln in enumerate(lines):
        if ln.strip().startswith("Traceback (most recent call last)"):
            tail = [x for x in lines[i + 1:] if x.strip() and not x.startswith((" ", "\t"))]
            lines = lines[:i] + tail[-1:]
            break
    return " ".join(" ".join(lines).split())


def _take_debug(argv: list[str]) -> tuple[list[str], bool]:
    """Remove ``--debug`` (anywhere before ``--``); also on with ``FLEXROBOT_DEBUG=1``."""
    end = argv.index("--") if "--" in argv else len(argv)
    debug = "--debug" in argv[:end]
    kept = [a for a in argv[:end] if a != "--debug"] + argv[end:]
    return kept, debug or os.environ.get("FLEXROBOT_DEBUG", "") not in ("", "0")


def dispatch(parser: argparse.ArgumentParser, argv: list[str] | None = None,
             around: Callable | None = None) -> int:
    """Parse ``argv``, run the chosen command and apply the outcome contract.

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
        The exit status (:mod:`flexrobot.runner.outcome`): the command's own, 1 for a run
        failure, 2 for a usage or input error, 130 for SIGINT, 143 for SIGTERM. An error is
        printed on stderr as ``PROG: error: MESSAGE``; with ``--json`` the status object is
        printed on stdout as well. Any other exception (an FMU's or a metrics hook's own type)
        is caught here too and printed as one line ``Type: message`` (exit 1); ``--debug``
        anywhere on the command line (or ``FLEXROBOT_DEBUG=1``) prints the traceback as well.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    argv, debug = _take_debug(argv)
    as_json = _wants_json(argv)
    prog = parser.prog

    def report(code: int, status: str, exc: BaseException, usage: str = "") -> int:
        return _report(prog, as_json, code, status, exc, usage)

    with outcome.terminate_on_sigterm():
        try:
            ns = parser.parse_args(argv)
        except ArgumentError as exc:
            return report(outcome.EXIT_USAGE, outcome.USAGE_ERROR, exc, exc.usage)
        except SystemExit as exc:  # --help, --version
            return exc.code if isinstance(exc.code, int) else 0
        except (FlexrobotError, KeyboardInterrupt, outcome.Terminated) as exc:
            code, status = outcome.classify(exc)
            return report(code, status, exc)
        if not getattr(ns, "func", None):
            parser.print_help()
            return outcome.EXIT_USAGE
        # what a command that runs itself in a child process (run) hands on to it
        ns._context = (prog, as_json, debug, around)
        return execute(ns, prog, as_json=as_json, debug=debug, around=around)


def _report(prog: str, as_json: bool, code: int, status: str, exc: BaseException, usage: str = "") -> int:
    """Print a failure by the outcome contract (one line on stderr, the status object with --json)."""
    if usage:
        sys.stderr.write(usage)
    first, *more = str(outcome.failure_fields(exc)["error"]).split("\n")
    if isinstance(exc, (*outcome.RUN_FAILURES, _Uncaught)) and more:
        first, more = _one_line("\n".join([first, *more])), []  # an FMU's log: one line
    print(f"{prog}: {first}" if status == outcome.INTERRUPTED else f"{prog}: error: {first}",
          file=sys.stderr)
    for line in more:
        print(line, file=sys.stderr)
    files = outcome.failure_fields(exc).get("files") or {}
    if files:  # what the failed run left to look at (the partial rows, the failed summary)
        print(f"{prog}: wrote {', '.join(str(f) for f in files.values())}", file=sys.stderr)
    if as_json:
        print(outcome.dumps(outcome.status_object(status, exc)))
    sys.stdout.flush()
    return code


def execute(ns: argparse.Namespace, prog: str, *, as_json: bool = False, debug: bool = False,
            around: Callable | None = None) -> int:
    """Run a parsed command and apply the outcome contract (the second half of :func:`dispatch`).

    Also the entry point of the isolated ``run`` child (:mod:`flexrobot.runner.isolation`),
    which receives the parsed arguments of its parent.

    Parameters
    ----------
    ns : argparse.Namespace
        The parsed arguments (``ns.func(ns)`` runs the command). When ``ns.parent`` is set, it
        is called first, without ``around``: a result other than None is the exit status (it
        ran the command in a child process, e.g. :func:`flexrobot.runner.commands.run_parent`).
    prog : str
        The program name that prefixes every message.
    as_json : bool
        ``--json`` was given: print the status object of a failure on stdout.
    debug : bool
        Print the traceback of a failure too.
    around : callable, optional
        ``around(func, ns) -> int`` wrapping the command call.

    Returns
    -------
    int
        The exit status (see :func:`dispatch`).
    """
    def report(code: int, status: str, exc: BaseException, usage: str = "") -> int:
        return _report(prog, as_json, code, status, exc, usage)

    with outcome.terminate_on_sigterm():
        try:
            try:
                parent = getattr(ns, "parent", None)  # a command that may run itself in a child
                if parent is not None:
                    rc = parent(ns)  # without `around`: the parent runs none of the command's work
                    if rc is not None:
                        return int(rc)
                if around is None:
                    return int(ns.func(ns) or 0)
                return int(around(ns.func, ns) or 0)
            except ArgumentError as exc:
                return report(outcome.EXIT_USAGE, outcome.USAGE_ERROR, exc, exc.usage)
            except SystemExit as exc:  # a target's own argparse (bench/report mains)
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
                if code == outcome.EXIT_USAGE and as_json:
                    print(outcome.dumps(outcome.status_object(outcome.USAGE_ERROR, error="usage error (see stderr)",
                                                              component=None, t_fail_s=None)))
                return code
        except (FlexrobotError, KeyboardInterrupt, outcome.Terminated) as exc:
            code, status = outcome.classify(exc)
            if debug:
                traceback.print_exc()
            return report(code, status, exc)
        except Exception as exc:  # noqa: BLE001 - the CLI boundary: one line, not a traceback
            if debug:
                traceback.print_exc()
            code, status = outcome.classify(exc)
            return report(code, status, _Uncaught(exc))
