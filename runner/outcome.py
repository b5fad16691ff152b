"""The outcome contract of every ``flexrobot`` command: exit codes, the ``--json`` status object,
the partial-result format, atomic writes and the output-folder lock.

Other modules use these helpers and do not invent their own. The reliability work (issue 17:
interrupts, child-process isolation, hostile inputs) builds on them.

Exit codes
----------
=====  ===========================================================================================
code   meaning
=====  ===========================================================================================
0      success
1      a simulation, a sweep point or a build failed, with its time and cause (a sweep with
       failed points exits 1); also ``validate``'s answer "problems found"
2      a usage or input error found before any simulation starts (bad argument, malformed scene,
       unknown variable, invalid parameter, an output folder another process holds)
130    interrupted by SIGINT (Ctrl-C)
143    terminated by SIGTERM
=====  ===========================================================================================

:func:`classify` maps an exception to its code and status. Run failures are
:data:`RUN_FAILURES` (``StepFailed``, ``IntegrationFailed``, ``MetricsFailed``,
``BuildFailed`` and the law's own run-time errors); every other
:class:`~flexrobot.errors.FlexrobotError` is an input error. One run failure counts as input:
a component that refused a parameter in its initialization (the flexrobot FMI base latches
``initialization failed: parameter ...``, an :class:`~flexrobot.errors.InvalidParameter`
raised inside the FMU, and refuses the first step), because the input was wrong and no
simulated time has passed.

The ``--json`` status object
----------------------------
With ``--json``, a command prints exactly one JSON object on stdout, on failure too. It always
carries ``status``: ``ok``, ``failed``, ``interrupted`` or ``usage-error``. A failure adds
``error`` (the one-line message), ``component`` (or null) and ``t_fail_s`` (the simulated
time of the failure, s, or null), plus any fields the command attached with :func:`annotate`
(for example ``files``). Non-finite floats are written as ``null``, never as the string
``"nan"`` (:func:`jsonable`, :func:`dumps`).

Partial results
---------------
A run that fails or is interrupted writes the rows it has to ``<scene>.csv.partial``. Its
first line is ``# partial: failed at t = 0.24 s: <cause>`` (or ``# partial: interrupted at
...``), then the usual CSV header and rows. The name never ends in ``.csv``, so a partial
result never looks complete. :func:`read_partial_header` parses the first line back.

Atomic writes
-------------
:func:`atomic_write` writes to a temporary name in the destination folder, flushes, fsyncs,
sets the mode the umask allows (``0o666 & ~umask``, as ``open()`` would; ``mkstemp`` alone
gives 0600), renames over the destination and fsyncs the folder. On an error the temporary
file is removed and the destination is untouched.

The output-folder lock
----------------------
:class:`FolderLock` takes ``flock`` on the folder's own file descriptor (``open(dir,
O_RDONLY)``), so no lock file exists, none is left behind and nothing is unlinked after
unlocking. It is held for the whole run. ``blocking=False`` (runs, sweeps) fails at once with
:class:`OutputLocked`, naming the process that holds the folder (found in ``/proc/locks`` on
Linux); ``blocking=True`` (the FMU builder) waits. The lock is re-entrant within one process.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import re
import signal
import threading
from pathlib import Path
from typing import IO, Iterator

from flexrobot.errors import (BuildFailed, FlexrobotError, IntegrationFailed, MetricsFailed,
                              SingularConfiguration, StepFailed, TargetOutsideWorkspace,
                              TrackerSingular)

__all__ = [
    "EXIT_OK", "EXIT_FAILED", "EXIT_PROBLEMS", "EXIT_USAGE", "EXIT_SIGINT", "EXIT_SIGTERM",
    "OK", "FAILED", "INTERRUPTED", "USAGE_ERROR", "RUN_FAILURES",
    "Terminated", "OutputLocked", "OutputUnusable", "OutputWriteFailed", "classify", "failure_fields", "annotate", "status_object",
    "jsonable", "dumps", "umask", "atomic_write", "write_text", "write_json", "partial_header",
    "read_partial_header", "write_partial_csv", "partial_path", "FolderLock", "terminate_on_sigterm",
]

#: success
EXIT_OK = 0
#: a simulation, a sweep point or a build failed
EXIT_FAILED = 1
#: ``validate``: problems found (its answer, as with grep)
EXIT_PROBLEMS = 1
#: a usage or input error found before any simulation starts
EXIT_USAGE = 2
#: SIGINT (128 + 2)
EXIT_SIGINT = 130
#: SIGTERM (128 + 15)
EXIT_SIGTERM = 143

OK, FAILED, INTERRUPTED, USAGE_ERROR = "ok", "failed", "interrupted", "usage-error"

class OutputWriteFailed(FlexrobotError, OSError):
    """Writing a result file failed after the run (a full disk, an I/O error): exit 1.

    The temporary file was removed, and no result file of the run is left.

    Parameters
    ----------
    path : path-like
        The file being written.
    cause : OSError
        The system's error (its ``errno`` is kept, e.g. ``errno.ENOSPC``).
    """

    def __init__(self, path: str | os.PathLike, cause: OSError):
        self.path, self.errno_ = str(path), cause.errno
        reason = cause.strerror or str(cause)
        super().__init__(f"cannot write {self.path}: {reason}"
                         + (f" ({errno.errorcode.get(cause.errno, cause.errno)})" if cause.errno else "")
                         + "; the run's result files were removed")


#: errors that happen while a simulation, a sweep point or a build runs (exit 1)
RUN_FAILURES: tuple[type, ...] = (StepFailed, IntegrationFailed, MetricsFailed, BuildFailed,
                                  SingularConfiguration, TrackerSingular, TargetOutsideWorkspace,
                                  OutputWriteFailed)


#: a component refused a parameter in its initialization: the latch message of the flexrobot
#: FMI base (``flexrobot.fmi``) for an :class:`~flexrobot.errors.InvalidParameter`
_REFUSED_PARAMETER = re.compile(r": initialization failed: parameter ")


class Terminated(BaseException):
    """Raised in the main thread by the SIGTERM handler of :func:`terminate_on_sigterm`.

    A ``BaseException`` (like ``KeyboardInterrupt``), so ``except Exception`` blocks do not
    swallow it and ``finally`` blocks (FMU freeing, temporary folders) still run.

    Parameters
    ----------
    signum : int
        The signal number that arrived (default ``signal.SIGTERM``, 15); kept as the
        ``signum`` attribute and named in the message ``terminated by signal N``.
    """

    def __init__(self, signum: int = signal.SIGTERM):
        self.signum = signum
        super().__init__(f"terminated by signal {signum}")


class OutputLocked(FlexrobotError, RuntimeError):
    """Another process holds the output folder (found before the run: exit 2).

    Parameters
    ----------
    folder : path-like
        The locked output folder (kept as ``folder``, a str).
    pid : int, optional
        Process id of the holder, when ``/proc/locks`` names it (None: "another process").
    command : str
        The holder's command line, if known, shown after its pid ("" when unknown).
    """

    def __init__(self, folder: str | os.PathLike, pid: int | None = None, command: str = ""):
        self.folder, self.pid, self.command = str(folder), pid, command
        who = f"process {pid}" if pid else "another process"
        if command:
            who += f" ({command})"
        super().__init__(f"output folder {self.folder} is in use by {who}; wait for it to finish "
                         f"or choose another --out")


class OutputUnusable(FlexrobotError, OSError):
    """The output folder cannot be created or opened (found before the run: exit 2)."""


# --------------------------------------------------------------------------- classification
def classify(exc: BaseException) -> tuple[int, str]:
    """Map an exception to ``(exit code, status)`` of the table in the module docstring.

    Parameters
    ----------
    exc : BaseException
        What a command raised.

    Returns
    -------
    (int, str)
        ``(1, "failed")`` for :data:`RUN_FAILURES`, ``(130, "interrupted")`` for
        ``KeyboardInterrupt``, ``(143, "interrupted")`` for :class:`Terminated`,
        ``(2, "usage-error")`` for any other :class:`~flexrobot.errors.FlexrobotError` and for a
        component that refused a parameter at initialization.
        Anything else is not classified: ``(1, "failed")``.
    """
    if isinstance(exc, KeyboardInterrupt):
        return EXIT_SIGINT, INTERRUPTED
    if isinstance(exc, Terminated):
        return EXIT_SIGTERM, INTERRUPTED
    if isinstance(exc, StepFailed) and _REFUSED_PARAMETER.search(f"{exc.status} {exc.log}"):
        return EXIT_USAGE, USAGE_ERROR
    if isinstance(exc, RUN_FAILURES):
        return EXIT_FAILED, FAILED
    if isinstance(exc, FlexrobotError):
        return EXIT_USAGE, USAGE_ERROR
    return EXIT_FAILED, FAILED


def failure_fields(exc: BaseException) -> dict:
    """``error``, ``component`` and ``t_fail_s`` of an exception, plus what :func:`annotate` added.

    ``component`` and ``t_fail_s`` come from the exception's ``component`` and ``t``
    attributes (:class:`~flexrobot.errors.StepFailed`, ``IntegrationFailed``...), else null.

    Parameters
    ----------
    exc : BaseException
        The exception a command raised; ``KeyboardInterrupt`` gives the message
        ``interrupted (SIGINT)``, :class:`Terminated` ``terminated (signal N)``, anything else
        ``str(exc)`` (or the class name when that is empty).

    Returns
    -------
    dict
        ``{"error": str, "component": str or None, "t_fail_s": float or None}`` (``t_fail_s``
        in s, None unless the exception's ``t`` is a finite number), updated with the fields
        :func:`annotate` attached (which may override these three).
    """
    if isinstance(exc, KeyboardInterrupt):
        msg = "interrupted (SIGINT)"
    elif isinstance(exc, Terminated):
        msg = f"terminated (signal {exc.signum})"
    else:
        msg = str(exc) or type(exc).__name__
    t = getattr(exc, "t", None)
    out = {"error": msg, "component": getattr(exc, "component", None),
           "t_fail_s": float(t) if isinstance(t, (int, float)) and math.isfinite(t) else None}
    out.update(getattr(exc, "_outcome", {}))
    return out


def annotate(exc: BaseException, **fields) -> BaseException:
    """Attach fields (e.g. ``files=``, ``t_fail_s=``) to an exception's status object; returns it.

    Parameters
    ----------
    exc : BaseException
        The exception to annotate; the fields are merged into those attached before (later
        values win) and appear in :func:`failure_fields` and the ``--json`` status object.
    **fields
        Status-object fields, JSON-convertible by :func:`jsonable`.

    Returns
    -------
    BaseException
        ``exc`` itself, so that ``raise annotate(exc, files=...)`` works.
    """
    d = dict(getattr(exc, "_outcome", {}))
    d.update(fields)
    try:
        exc._outcome = d
    except AttributeError:  # pragma: no cover - exceptions without a __dict__
        pass
    return exc


def status_object(status: str, exc: BaseException | None = None, **fields) -> dict:
    """The ``--json`` object: ``{"status": status, **failure fields of exc, **fields}``.

    Parameters
    ----------
    status : str
        ``"ok"``, ``"failed"``, ``"interrupted"`` or ``"usage-error"`` (:data:`OK`,
        :data:`FAILED`, :data:`INTERRUPTED`, :data:`USAGE_ERROR`).
    exc : BaseException, optional
        The failure, whose :func:`failure_fields` are added (None: none added).
    **fields
        Further fields; they override the failure fields of the same name.

    Returns
    -------
    dict
        The status object (not yet made JSON-safe: see :func:`dumps`).
    """
    obj: dict = {"status": status}
    if exc is not None:
        obj.update(failure_fields(exc))
    obj.update(fields)
    return obj


def jsonable(v):
    """Convert numpy scalars/arrays and non-finite floats for JSON (NaN and +-inf -> None).

    Parameters
    ----------
    v : object
        A value: None, bool, str, int, float, numpy scalar or array, dict, list, tuple or
        path-like; containers are converted recursively (dict keys become str, arrays and
        tuples become lists, paths become str). Other objects are returned unchanged.

    Returns
    -------
    object
        The value with only JSON types inside (unless ``v`` held other objects).
    """
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return v
    if np is not None and isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, int) or (np is not None and isinstance(v, np.integer)):
        return int(v)
    if isinstance(v, float) or (np is not None and isinstance(v, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)) or (np is not None and isinstance(v, np.ndarray)):
        return [jsonable(x) for x in v]
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    return v


def dumps(obj, indent: int | None = 2) -> str:
    """``json.dumps`` of :func:`jsonable` ``(obj)``, refusing NaN (strict JSON).

    Parameters
    ----------
    obj : object
        What to write (see :func:`jsonable` for the conversions).
    indent : int or None
        Indentation of ``json.dumps`` (default 2; None: one line).

    Returns
    -------
    str
        The JSON text, non-finite floats written as ``null``.
    """
    return json.dumps(jsonable(obj), indent=indent, allow_nan=False)


# --------------------------------------------------------------------------- atomic writes
def umask() -> int:
    """The process umask (read without changing it where ``/proc`` allows)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    old = os.umask(0o022)  # pragma: no cover - non-Linux
    os.umask(old)
    return old


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some filesystems refuse fsync on folders
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", *, encoding: str | None = "utf-8",
                 newline: str | None = None, perm: int = 0o666) -> Iterator[IO]:
    """Open a temporary file next to ``path``; on success fsync, chmod and rename it to ``path``.

    Parameters
    ----------
    path : path-like
        Destination; its folder is created.
    mode : {"w", "wb"}
        Text or binary.
    encoding, newline : str, optional
        As for :func:`open` (text mode only).
    perm : int
        Permission bits before the umask is applied (``0o666``, as ``open()``).

    Yields
    ------
    file object
        Write the content to it. If the block raises, the temporary file is removed and
        ``path`` is untouched.
    """
    import tempfile

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, perm & ~umask())
        if "b" in mode:
            fh = os.fdopen(fd, mode)
        else:
            fh = os.fdopen(fd, mode, encoding=encoding, newline=newline)
        with fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` atomically (see :func:`atomic_write`); return the path.

    Parameters
    ----------
    path : path-like
        Destination; its folder is created.
    text : str
        The content, written as UTF-8.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    with atomic_write(path) as fh:
        fh.write(text)
    return Path(path)


def write_json(path: str | os.PathLike, obj) -> Path:
    """Write ``obj`` as indented strict JSON (NaN -> null) atomically; return the path.

    Parameters
    ----------
    path : path-like
        Destination; its folder is created.
    obj : object
        The content (see :func:`jsonable`), written by :func:`dumps` with a final newline.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return write_text(path, dumps(obj) + "\n")


# --------------------------------------------------------------------------- partial results
def partial_path(csv_path: str | os.PathLike) -> Path:
    """``<scene>.csv`` -> ``<scene>.csv.partial``.

    Parameters
    ----------
    csv_path : path-like
        The name the complete result would have (any suffix; ``.partial`` is appended).

    Returns
    -------
    pathlib.Path
        The same folder and name with ``.partial`` appended.
    """
    p = Path(csv_path)
    return p.with_name(p.name + ".partial")


def partial_header(t_fail_s: float | None, cause: str, status: str = FAILED) -> str:
    """The first line of a partial CSV (no newline).

    Parameters
    ----------
    t_fail_s : float or None
        Simulated time of the failure, s, written with ``%g`` (None: written as ``?``).
    cause : str
        The cause; its whitespace (newlines included) is collapsed to single spaces.
    status : {"failed", "interrupted"}
        ``"interrupted"`` writes "interrupted"; any other value writes "failed".

    Returns
    -------
    str
        ``# partial: <failed|interrupted> at t = <t> s: <cause>``.

    Examples
    --------
    >>> partial_header(0.24, "component 'plant' failed")
    "# partial: failed at t = 0.24 s: component 'plant' failed"
    >>> partial_header(None, "interrupted (SIGINT)", status="interrupted")
    '# partial: interrupted at t = ? s: interrupted (SIGINT)'
    """
    word = "interrupted" if status == INTERRUPTED else "failed"
    t = "?" if t_fail_s is None else f"{t_fail_s:g}"
    cause = " ".join(str(cause).split())  # one line
    return f"# partial: {word} at t = {t} s: {cause}"


def read_partial_header(path: str | os.PathLike) -> dict | None:
    """Parse the first line of a partial CSV: ``{"status", "t_fail_s", "cause"}``, or None.

    Parameters
    ----------
    path : path-like
        The ``.csv.partial`` file (read as UTF-8; only its first line).

    Returns
    -------
    dict or None
        ``{"status": "failed" | "interrupted", "t_fail_s": float (s) or None, "cause": str}``
        (the inverse of :func:`partial_header`), or None when the first line is not such a
        header.

    Raises
    ------
    OSError
        The file cannot be opened.
    """
    import re

    with open(path, encoding="utf-8") as fh:
        line = fh.readline().rstrip("\n")
    m = re.match(r"# partial: (failed|interrupted) at t = (\S+) s: (.*)$", line)
    if not m:
        return None
    t = None if m.group(2) == "?" else float(m.group(2))
    return {"status": m.group(1), "t_fail_s": t, "cause": m.group(3)}


def write_partial_csv(csv_path: str | os.PathLike, time, series, t_fail_s: float | None, cause: str,
                      status: str = FAILED) -> Path:
    """Write the rows so far to ``<csv_path>.partial`` (see the module docstring).

    Parameters
    ----------
    csv_path : path-like
        The name the complete result would have had (``<scene>.csv``).
    time : array_like
        Times of the rows, s.
    series : Mapping[str, array_like]
        Column name -> values, each as long as ``time``.
    t_fail_s : float or None
        Simulated time of the failure, s.
    cause : str
        One-line cause.
    status : {"failed", "interrupted"}
        Which word the header line uses (:func:`partial_header`).

    Returns
    -------
    pathlib.Path
        The ``.csv.partial`` file.
    """
    import numpy as np

    out = partial_path(csv_path)
    cols = [np.asarray(time, dtype=float)] + [np.asarray(v, dtype=float) for v in series.values()]
    with atomic_write(out, newline="") as fh:
        fh.write(partial_header(t_fail_s, cause, status) + "\n")
        fh.write(",".join(["time", *series.keys()]) + "\n")
        if len(cols[0]):
            np.savetxt(fh, np.column_stack(cols), delimiter=",", fmt="%.17g")
    return out


# --------------------------------------------------------------------------- folder lock
_HELD: dict[tuple[int, int], list] = {}  # (st_dev, st_ino) -> [fd, count]
_HELD_LOCK = threading.Lock()


def _holder(folder: Path) -> tuple[int | None, str]:
    """The pid (and command line) holding an flock on ``folder``, from ``/proc/locks``."""
    try:
        st = os.stat(folder)
        with open("/proc/locks", encoding="ascii") as fh:
            lines = fh.read().splitlines()
    except OSError:
        return None, ""
    for line in lines:
        parts = line.split()
        # "1: FLOCK  ADVISORY  WRITE 1234 08:01:5678 0 EOF" (blocked waiters carry "->")
        if "->" in parts or len(parts) < 6 or parts[1] != "FLOCK":
            continue
        try:
            pid = int(parts[4])
            dev, ino = parts[5].rsplit(":", 1)
            major, minor = (int(x, 16) for x in dev.split(":"))
        except ValueError:
            continue
        if int(ino) == st.st_ino and os.makedev(major, minor) == st.st_dev and pid != os.getpid():
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as fh:
                    cmd = fh.read().replace(b"\0", b" ").decode("utf-8", "replace").strip()
            except OSError:
                cmd = ""
            return pid, cmd[:200]
    return None, ""


class FolderLock:
    """An exclusive ``flock`` on a folder's own file descriptor, held while the block runs.

    Parameters
    ----------
    folder : path-like
        The folder (created if missing).
    blocking : bool
        Wait for the other holder (True) or raise :class:`OutputLocked` at once (False).

    Examples
    --------
    >>> import tempfile
    >>> d = tempfile.mkdtemp()
    >>> with FolderLock(d):
    ...     with FolderLock(d):  # re-entrant in one process
    ...         pass
    """

    def __init__(self, folder: str | os.PathLike, *, blocking: bool = False):
        self.folder = Path(folder)
        self.blocking = blocking
        self._key: tuple[int, int] | None = None

    def __enter__(self) -> "FolderLock":
        import fcntl

        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_CLOEXEC", 0))
        except OSError as exc:  # a file in the way, no permission, a name too long
            raise OutputUnusable(f"output folder {self.folder}: cannot be used "
                                 f"({exc.strerror or type(exc).__name__})") from None
        st = os.fstat(fd)
        key = (st.st_dev, st.st_ino)
        with _HELD_LOCK:
            held = _HELD.get(key)
            if held is not None:
                held[1] += 1
                os.close(fd)
                self._key = key
                return self
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if self.blocking else fcntl.LOCK_NB))
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise OutputLocked(self.folder, *_holder(self.folder)) from None
            raise
        except BaseException:
            os.close(fd)
            raise
        with _HELD_LOCK:
            _HELD[key] = [fd, 1]
        self._key = key
        return self

    def __exit__(self, *exc) -> None:
        if self._key is None:
            return
        with _HELD_LOCK:
            held = _HELD[self._key]
            held[1] -= 1
            if held[1] == 0:
                del _HELD[self._key]
                os.close(held[0])  # closing the last descriptor releases the flock
        self._key = None


# --------------------------------------------------------------------------- signals
@contextlib.contextmanager
def terminate_on_sigterm() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` in the main thread (exit 143).

    Outside the main thread (or where signals are unavailable) the block runs unchanged.
    The previous handler is restored on exit.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, _frame):
        raise Terminated(signum)

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except (ValueError, OSError):  # pragma: no cover
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
