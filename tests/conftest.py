"""Test-wide set-up: the application's extensions installed in the runner, BLAS limited to one
thread for the whole session (scoped with threadpoolctl; importing flexrobot changes nothing)."""

import os

import numpy  # noqa: F401  -- threadpoolctl limits the libraries loaded when it is entered
import pythonfmu  # noqa: F401  -- the installed copy first: an FMU loaded in-process before it would
#   put its own embedded copy (no resources/binaries) in sys.modules, and the mock FMUs built
#   with that have no binaries (tests/integration/test_build_after_a_run.py)
import pytest
import scipy.linalg  # noqa: F401  -- scipy's wheels carry their own OpenBLAS
from threadpoolctl import threadpool_limits

import flexrobot.app
import pythonfmu  # noqa: F401  -- the installed one, before any FMU puts its bundled copy on sys.path

flexrobot.app.install()

# in-process ``main(["run", ...])`` calls of the tests run in-process (as ``--in-process``): they
# monkeypatch the runner and capture its output; a ``flexrobot run`` command line started by a
# test (a subprocess) keeps the default, the simulation in a child process (issue 17)
import flexrobot.runner.commands  # noqa: E402

flexrobot.runner.commands.IN_PROCESS = True

# a suite started as a background job (``cmd &`` in a non-interactive shell) or under nohup
# inherits SIGINT ignored, and every process it starts would ignore it too: the Ctrl-C tests
# (tests/runner/test_reliability.py, test_isolation.py, test_signal_matrix.py, ...) would then see
# their commands sail through the interrupt. A Python handler is reset to the default at exec,
# so the commands the tests start get Python's usual KeyboardInterrupt, as from a terminal.
import signal  # noqa: E402

if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(autouse=True, scope="session")
def _single_blas_thread():
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def pytest_collection_modifyitems(config, items):
    """Tests marked ``slow`` run only with ``FLEXROBOT_SLOW=1`` (as the long runs' docstrings say)."""
    import os

    if os.environ.get("FLEXROBOT_SLOW"):
        return
    skip = pytest.mark.skip(reason="long run: set FLEXROBOT_SLOW=1 (and -m slow)")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


# fmpy's native logger proxy (fmpy.logging.addLoggerProxy) keeps ONE Python callback for the
# whole process: the last one registered. After fmpy.simulate_fmu(logger=...) or a runner
# Execution has dropped its callback, every instance instantiated with fmpy's default callbacks
# logs through a freed ctypes thunk (SIGSEGV). flexrobot's FMUs log errors whatever
# loggingOn says (docs/fmus.md, "The export library"), so in one pytest process that fmpy fault is
# reachable: after each test the proxy is pointed back at a permanent printLogMessage thunk.
_FMPY_DEFAULT_LOGGER = []


@pytest.fixture(autouse=True)
def _fmpy_logger_proxy_points_at_a_live_callback():
    yield
    try:
        import ctypes

        from fmpy.fmi1 import printLogMessage
        from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.logging import addLoggerProxy
    except Exception:  # noqa: BLE001 -- no fmpy (or no native proxy): nothing to repair
        return
    if not _FMPY_DEFAULT_LOGGER:
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(printLogMessage)
        _FMPY_DEFAULT_LOGGER.append(cb)
    addLoggerProxy(ctypes.byref(_FMPY_DEFAULT_LOGGER[0]))


def pytest_sessionfinish(session, exitstatus):
    """Remember the session's exit status for :func:`pytest_unconfigure`."""
    session.config._flexrobot_exitstatus = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """End a session that loaded an FMU binary with ``os._exit(exitstatus)``, as the ``flexrobot``
    console does (:func:`flexrobot.cli.console`). The tests' mock FMUs are built by pythonfmu
    directly and carry pythonfmu's own export library, and an interpreter that finalizes with
    hundreds of FMU libraries loaded has corrupted the heap at exit (glibc ``corrupted
    double-linked list``; the cause found in flexrobot's build of the library, a global
    shared_ptr released twice at exit, is fixed in fmus/fmi/export). The results are reported by
    then, and the exit status stays pytest's. The teardown itself stays under test, in fresh
    interpreters that exit normally: tests/integration/test_repeat_runs.py (our runner and an
    fmpy host, 20 runs each), test_ecos_cli.py (20 runs of the ecos CLI) and test_soak.py."""
    from flexrobot.cli import _exit_without_finalization, _fmu_libraries_loaded

    code = getattr(config, "_flexrobot_exitstatus", None)
    if code is not None and _fmu_libraries_loaded():
        _exit_without_finalization(code)
