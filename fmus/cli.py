"""The ``flexrobot`` command line: the master's commands composed with the robotics commands.

The runner (:mod:`flexrobot.runner`) contributes ``run``, ``scenes``, ``validate``, ``pack``
and ``sweep``; this module adds ``modes`` and ``build`` and the ``bench`` and ``report``
targets, installs the application's extensions (:func:`flexrobot.app.install`) and runs every
command with BLAS limited to one thread (``threadpoolctl``): the matrices here are small
(N <= ~70), and OpenBLAS threads made a 42x42 expm about 100x slower on a loaded 2-core
machine (19 ms against 0.18 ms, measured).
"""

from __future__ import annotations

import os
import sys

from flexrobot import __version__

__all__ = ["main", "console", "build_parser", "BENCH_TARGETS", "REPORT_TARGETS"]


def _load_modes():
    from flexrobot.studies.modes import register

    return register


def _load_build():
    from flexrobot.build import register

    return register


def _bench_plant(argv):
    """Cost of the planar plant model and its FMU (``flexrobot bench plant``).

    The module :mod:`flexrobot.studies.plant_bench` is imported only when the target runs.

    Parameters
    ----------
    argv : list of str
        The target's own arguments (after ``flexrobot bench plant``); ``--help`` lists them.

    Returns
    -------
    int
        The exit status of ``flexrobot.studies.plant_bench.main``.
    """
    from flexrobot.studies.plant_bench import main as run

    return run(argv)


def _bench_plant3d(argv):
    """Cost of the 3-D chain model (``flexrobot bench plant3d``).

    The module :mod:`flexrobot.studies.plant3d_bench` is imported only when the target runs.

    Parameters
    ----------
    argv : list of str
        The target's own arguments (after ``flexrobot bench plant3d``); ``--help`` lists them.

    Returns
    -------
    int
        The exit status of ``flexrobot.studies.plant3d_bench.main``.
    """
    from flexrobot.studies.plant3d_bench import main as run

    return run(argv)


def _bench_runner(argv):
    """Master overhead per FMU step against other masters (``flexrobot bench runner``).

    The module :mod:`flexrobot.runner.bench` is imported only when the target runs.

    Parameters
    ----------
    argv : list of str
        The target's own arguments (after ``flexrobot bench runner``); ``--help`` lists them.

    Returns
    -------
    int
        The exit status of ``flexrobot.runner.bench.main``.
    """
    from flexrobot.runner.bench import main as run

    return run(argv)


def _bench_budget(argv):
    """CPU per component and per FMI call of one scene (``flexrobot bench budget``).

    The module :mod:`flexrobot.runner.budget` is imported only when the target runs.

    Parameters
    ----------
    argv : list of str
        The target's own arguments (after ``flexrobot bench budget``); ``--help`` lists them.

    Returns
    -------
    int
        The exit status of ``flexrobot.runner.budget.main``.
    """
    from flexrobot.runner.budget import main as run

    return run(argv)


def _bench_docking(argv):
    """Wall time against error of the ``docking-case2`` scene (``flexrobot bench docking``).

    The module :mod:`flexrobot.studies.docking.bench` is imported only when the target runs.

    Parameters
    ----------
    argv : list of str
        The target's own arguments (after ``flexrobot bench docking``); ``--help`` lists them.

    Returns
    -------
    int
        The exit status of ``flexrobot.studies.docking.bench.main``.
    """
    from flexrobot.studies.docking.bench import main as run

    return run(argv)


def _bench_maneuver(argv):
    """Wall time beside error of the ``maneuver`` scene (``flexrobot bench maneuver``).

    The module :mod:`flexrobot.studies.maneuver.bench` is imported only when the target runs.

    Parameters
    ----------
    argv : list of str
        The target's own arguments (after ``flexrobot bench maneuver``); ``--help`` lists them.

    Returns
    -------
    int
        The exit status of ``flexrobot.studies.maneuver.bench.main``.
    """
    from flexrobot.studies.maneuver.bench import main as run

    return run(argv)


def _bench_all(argv):
    """Work-precision table of the four paper scenes (``flexrobot bench all``).

    The module :mod:`flexrobot.studies.bench_all` is imported only when the target runs.

    Parameters
    ----------
    argv : list of str
        The target's own arguments (after ``flexrobot bench all``); ``--help`` lists them.

    Returns
    -------
    int
        The exit status of ``flexrobot.studies.bench_all.main``.
    """
    from flexrobot.studies.bench_all import main as run

    return run(argv)


def _report_docking(argv):
    """Paper 2 reproduced side by side (``flexrobot report docking``).

    The module :mod:`flexrobot.studies.docking.report` is imported only when the target runs.

    Parameters
    ----------
    argv : list of str
        The target's own arguments (after ``flexrobot report docking``); ``--help`` lists them.

    Returns
    -------
    int
        The exit status of ``flexrobot.studies.docking.report.main``.
    """
    from flexrobot.studies.docking.report import main as run

    return run(argv)


def _report_maneuver(argv):
    """Paper 1 §8 reproduced side by side (``flexrobot report maneuver``).

    The module :mod:`flexrobot.studies.maneuver.report` is imported only when the target runs.

    Parameters
    ----------
    argv : list of str
        The target's own arguments (after ``flexrobot report maneuver``); ``--help`` lists them.

    Returns
    -------
    int
        The exit status of ``flexrobot.studies.maneuver.report.main``.
    """
    from flexrobot.studies.maneuver.report import main as run

    return run(argv)


def _report_all(argv):
    """The results pages and the README's numbers (``flexrobot report all``).

    The module :mod:`flexrobot.studies.docs` is imported only when the target runs.

    Parameters
    ----------
    argv : list of str
        The target's own arguments (after ``flexrobot report all``); ``--help`` lists them.

    Returns
    -------
    int
        The exit status of ``flexrobot.studies.docs.main``.
    """
    from flexrobot.studies.docs import main as run

    return run(argv)


#: ``flexrobot bench TARGET [args]``
def _bench_isolation(argv):
    """Cost of ``flexrobot run``'s child process and call monitor (``flexrobot bench isolation``).

    The module :mod:`flexrobot.runner.isolation_bench` is imported only when the target runs.

    Parameters
    ----------
    argv : list of str
        The target's own arguments (after ``flexrobot bench isolation``); ``--help`` lists them.

    Returns
    -------
    int
        The exit status of ``flexrobot.runner.isolation_bench.main``.
    """
    from flexrobot.runner.isolation_bench import main as run

    return run(argv)


def _bench_soak(argv):
    """Memory of the plant FMU over many steps and instance cycles (``flexrobot bench soak``).

    The generic soak is :mod:`flexrobot.runner.soak`; this composes in the plant FMU
    (``plant_lim1992_n5_quasi-comparison``, built on demand) as its default ``--fmu``.

    Parameters
    ----------
    argv : list of str
        The target's own arguments (after ``flexrobot bench soak``); ``--help`` lists them.

    Returns
    -------
    int
        The exit status of ``flexrobot.runner.soak.main``.
    """
    from flexrobot.runner.soak import main as run

    plant = "plant_lim1992_n5_quasi-comparison"

    def default_fmu():
        from flexrobot.app import announce_build
        from flexrobot.build import ensure_built

        return ensure_built(plant, announce=announce_build)

    return run(argv, default_fmu=default_fmu, default_label=f"the plant FMU {plant}")


BENCH_TARGETS = {"plant": _bench_plant, "plant3d": _bench_plant3d, "runner": _bench_runner,
                 "budget": _bench_budget,
                 "docking": _bench_docking, "maneuver": _bench_maneuver, "isolation": _bench_isolation,
                 "soak": _bench_soak, "all": _bench_all}
#: ``flexrobot report SCENE [args]``
REPORT_TARGETS = {"docking": _report_docking, "maneuver": _report_maneuver, "all": _report_all}


def build_parser(command: str | None = None):
    """Return the ``flexrobot`` argument parser.

    Parameters
    ----------
    command : str, optional
        The sub-command about to run: only its own module is imported to build its options
        (the others are listed by name and help). None: the full parser of every command.

    Returns
    -------
    argparse.ArgumentParser
    """
    from flexrobot.runner.cli import RUNNER_REGISTRARS, LazyCommand, build_parser as _build_parser

    registrars = [*RUNNER_REGISTRARS,
                  LazyCommand("modes", "free-floating elastic natural frequencies (rad/s) of the linearized robot",
                              _load_modes),
                  LazyCommand("build", "build FMUs (into build/fmus/ of a checkout, else ~/.cache/flexrobot/fmus)",
                             _load_build)]
    if command is None:  # the full parser (documentation, tests): every command's options
        registrars = [(lambda sub, r=r: r.load()(sub)) if isinstance(r, LazyCommand) else r for r in registrars]
    return _build_parser("flexrobot", "FMI 2.0 co-simulation components for the flexible space robots of "
                         "NASA CR-195910, and their master.", __version__, registrars,
                         {"bench": BENCH_TARGETS, "report": REPORT_TARGETS}, command=command)


def _single_blas_thread(func, ns):
    import numpy  # noqa: F401  -- threadpoolctl limits the libraries loaded when it is entered
    import scipy.linalg  # noqa: F401  -- scipy's wheels carry their own OpenBLAS
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return func(ns)


def main(argv: list[str] | None = None) -> int:
    """Run the ``flexrobot`` command line.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status.
    """
    from flexrobot.app import install
    from flexrobot.runner.cli import command_of, dispatch

    install()
    # "" (not None) when no command is named: --help and --version list the commands without
    # importing their modules
    return dispatch(build_parser(command_of(argv) or ""), argv, around=_single_blas_thread)


def _fmu_libraries_loaded() -> bool:
    """True if this process has loaded an FMU's binary (``.../binaries/linux64/*.so``)."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as fh:
            return any("/binaries/linux64/" in line for line in fh)
    except OSError:  # not Linux: no such teardown problem known
        return False


def console() -> None:
    """The ``flexrobot`` console script and ``python -m flexrobot``: :func:`main`, then exit.

    Once an FMU's binary is loaded, the process ends with ``os._exit`` after flushing its
    streams and logging, without interpreter finalization. pythonfmu 0.7's export library,
    which FMUs built by other tools carry (the tests' mock FMUs; ours when no C++ compiler
    built flexrobot's patched copy), can corrupt the heap while the interpreter shuts down
    (``corrupted double-linked list``, SIGABRT, exit -6: 1 of 4 runs of a resumed sweep on a
    loaded machine, and issue 13's measurements). By then every result file is complete and
    closed, so only the exit status was at stake: it stays the command's.
    """
    code = main()
    if _fmu_libraries_loaded():
        _exit_without_finalization(code if isinstance(code, int) else 1)
    sys.exit(code)


def _exit_without_finalization(code: int) -> None:
    """Flush the streams and logging, then ``os._exit(code)`` (see :func:`console`)."""
    import logging

    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    logging.shutdown()
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    console()
