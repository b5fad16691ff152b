"""Isolation: ``flexrobot run`` simulates in a child process, so that a hung or crashing component
cannot take the master with it.

A blocked FMU call cannot be abandoned in-process, and a SIGSEGV cannot be reported by the
process that took it. So the ``run`` command (unless ``--in-process``) starts a child process
(``sys.executable -c ...``, its own process group, killed with its parent by
``PR_SET_PDEATHSIG`` on Linux) that runs the command in-process, with:

- a **run folder** ``$TMPDIR/flexrobot-run-<pid>-XXXX`` (``<pid>`` the parent's) as the child's
  ``TMPDIR``: the extracted FMUs and scene archives go there, and the parent removes it on every
  exit path, whatever became of the child;
- a **call monitor** (:class:`CallMonitor`), a small file in that folder mapped by both
  processes. Before each FMI call the child writes ``(component, call, t)`` to it, and zero
  after the call returns (:func:`wrap_instance` wraps the instance's FMI functions; the hot
  loop is unchanged). The parent only waits (it wakes when the child exits, through a pidfd,
  and every 0.1 s to look at the monitor), relays SIGINT and SIGTERM,
  and reads the monitor when the child dies by a signal or a call outlasts the step timeout.

Outcomes (the parent's exit status and one line on stderr):

- the child exits by itself: its own exit status and messages (the outcome contract of
  :mod:`flexrobot.runner.outcome`: 0, 1, 2, 130, 143);
- the child dies by a signal it did not ask for (a SIGSEGV in an FMU, the OOM killer's
  SIGKILL): exit 1, ``component 'c' failed at t = ... s with SIGSEGV (signal 11) in fmi2DoStep
  ...`` (:class:`~flexrobot.errors.ComponentCrashed`); the rows were in the dead process, so
  only the failed ``<scene>.json`` is written and a stale ``<scene>.csv`` removed;
- one FMI call runs longer than the step timeout (``--step-timeout``, default
  :data:`DEFAULT_STEP_TIMEOUT` s, initialization included; a scene can set it with the SSD
  annotation ``flexrobot:StepTimeout seconds="S"``): the parent sends SIGUSR1; the child's
  handler raises inside the blocked call, which ends the run like a failed step: exit 1,
  ``<scene>.csv.partial`` with the rows so far and the failed summary
  (:class:`~flexrobot.errors.StepTimeout`). If the call does not give control back to Python
  within :data:`GRACE` s (a component blocked in C), the parent kills the child: exit 1, the
  same line, and no rows.
- a second SIGINT/SIGTERM is forwarded (the child aborts at once); if the child still has not
  ended after :data:`GRACE` s, it is killed and the parent exits 130/143.

:func:`remove_stale` (run at the start of every ``run``) removes the ``flexrobot-<kind>-<pid>-*``
temporary folders whose owner process is dead (a SIGKILLed run cannot clean up after itself).
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import mmap
import os
import pickle
import re
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from flexrobot.errors import ComponentCrashed, StepFailed, StepTimeout, UsageError

#: default of ``flexrobot run --step-timeout`` (s per FMI call, initialization included)
DEFAULT_STEP_TIMEOUT = 30.0
#: s the parent waits for the child after a timeout or a second interrupt before killing it
GRACE = 5.0
#: s between the parent's looks at the child
POLL = 0.1

#: FMI calls named in the monitor (code = index + 1)
CALLS = ("fmi2Instantiate", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
         "fmi2ExitInitializationMode", "fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean",
         "fmi2SetString", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString",
         "fmi2DoStep", "fmi2Terminate", "fmi2FreeInstance", "fmi2Reset", "fmi2CancelStep",
         "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus",
         "fmi2GetStringStatus", "fmi2SetDebugLogging", "fmi2GetFMUstate", "fmi2SetFMUstate",
         "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate",
         "fmi2DeSerializeFMUstate", "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives",
         "fmi2GetRealOutputDerivatives", "fmi2GetTypesPlatform", "fmi2GetVersion")
_CODE = {name: i + 1 for i, name in enumerate(CALLS)}
_STRIDE = 64  # key = (component index + 1) * _STRIDE + call code

_STALE = re.compile(r"^flexrobot-[a-z]+-(\d+)-")
_HEADER = 64  # bytes of the numeric slots; the JSON header follows
_SIZE = 1 << 16


# --------------------------------------------------------------------------- stale folders
def _alive(pid: int) -> bool:
    """``os.kill(pid, 0)`` succeeds and the process is no zombie (a dead process nobody reaped:
    in a container without an init that reaps, an orphan's zombie stays)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def remove_stale(tmpdir: str | os.PathLike | None = None) -> list[Path]:
    """Remove the ``flexrobot-<kind>-<pid>-*`` folders of ``tmpdir`` whose owner process is dead.

    A run names its temporary folders with its process id (``flexrobot-run-``, ``-ssp-``,
    ``-fmu-``); a run killed by SIGKILL leaves them behind. Only folders owned by this user
    are touched; a live (or unknown) owner keeps its folder.

    Parameters
    ----------
    tmpdir : path-like, optional
        The folder to clean (default :func:`tempfile.gettempdir`).

    Returns
    -------
    list of pathlib.Path
        The folders removed.
    """
    root = Path(tmpdir if tmpdir is not None else tempfile.gettempdir())
    removed = []
    try:
        entries = list(os.scandir(root))
    except OSError:
        return removed
    uid = os.getuid()
    for e in entries:
        m = _STALE.match(e.name)
        if not m:
            continue
        pid = int(m.group(1))
        try:
            st = e.stat(follow_symlinks=False)
        except OSError:
            continue
        if pid == os.getpid() or not e.is_dir(follow_symlinks=False) or st.st_uid != uid or _alive(pid):
            continue
        shutil.rmtree(e.path, ignore_errors=True)
        if not os.path.exists(e.path):
            removed.append(Path(e.path))
    return removed


# --------------------------------------------------------------------------- the call monitor
class CallMonitor:
    """The shared record of the FMI call in progress: a small file mapped by parent and child.

    Slots (float64): ``key`` (``(component + 1) * 64 + call code`` during a call, its negative
    after the call returned, 0 before the first), ``t`` (s: the call's communication point;
    the component's current time for set/get calls), a spare slot, ``timeout`` (s, published
    by the child once the scene is loaded: 0 unknown, -1 none); then the JSON header
    ``{"scene": ..., "components": [...], "timeout_origin": ...}``. Two writes before a call
    and one after it: a call that outlasts the timeout is one whose ``(key, t)`` the parent
    sees unchanged (a master never repeats one call of one component at one time).

    Parameters
    ----------
    path : path-like
        The file (created with its full size when ``create``).
    create : bool
        Create (the parent) or open (the child).
    """

    def __init__(self, path: str | os.PathLike, create: bool = False):
        self.path = Path(path)
        if create:
            with open(self.path, "wb") as fh:
                fh.truncate(_SIZE)
        with open(self.path, "r+b") as fh:
            self._mm = mmap.mmap(fh.fileno(), _SIZE)
        self.slots = (ctypes.c_double * 4).from_buffer(self._mm)
        self._n_len = ctypes.c_int64.from_buffer(self._mm, 32)
        #: set by the child once its signal handlers are in place (the parent holds signals till then)
        self.ready = ctypes.c_int64.from_buffer(self._mm, 40)
        #: ``1000 + exit status`` once the child's command returned (its interpreter may still
        #: crash while it exits: the run's outcome is this one)
        self.done = ctypes.c_int64.from_buffer(self._mm, 48)

    def close(self) -> None:
        """Unmap the file (the slots must no longer be used)."""
        self.slots = self._n_len = self.ready = self.done = None
        with contextlib.suppress(BufferError):
            self._mm.close()

    def publish(self, **header) -> None:
        """Write the JSON header (merged into the one written before)."""
        data = {**self.header(), **header}
        raw = json.dumps(data).encode()[: _SIZE - _HEADER]
        self._mm[_HEADER:_HEADER + len(raw)] = raw
        self._n_len.value = len(raw)

    def header(self) -> dict:
        """The JSON header (empty before the child wrote it)."""
        n = int(self._n_len.value)
        if n <= 0:
            return {}
        try:
            return json.loads(bytes(self._mm[_HEADER:_HEADER + n]))
        except ValueError:
            return {}

    def state(self) -> tuple[int, float]:
        """``(key, t)``: the call in progress (key > 0; -key after it returned, 0 before the
        first) and its time (s)."""
        s = self.slots
        return int(s[0]), float(s[1])

    def describe(self, key: int | None = None, t: float | None = None) -> tuple[str | None, str, float | None, bool]:
        """``(component, call, t, in_call)`` of ``key`` (default: the current one).

        A negative key names the last call, which has returned (``in_call`` False); the
        component is None before the first call.
        """
        if key is None:
            key, t = self.state()
        if not key:
            return None, "", t, False
        comps = self.header().get("components", [])
        ci, code = divmod(abs(key), _STRIDE)
        name = comps[ci - 1] if 0 < ci <= len(comps) else f"#{ci - 1}"
        call = CALLS[code - 1] if 0 < code <= len(CALLS) else f"call {code}"
        return name, call, t, key > 0


class _Abort(BaseException):
    """Raised by the timeout handler inside a blocked component call (its own ``except Exception``
    cannot swallow it); the call's wrapper turns the failed call into a StepTimeout."""


class _ChildState:
    monitor: CallMonitor | None = None
    instances: dict = {}  # component index -> Instance


#: ``[StepTimeout or None]``: set by the child's timeout handler, checked after every FMI call
_PENDING: list = [None]


def _wrap_step(fn, a, key, now, inst):
    pend = _PENDING
    done = -key  # after the call: not in a call, the last one was key

    def do_step(c, t, h, flag):
        try:
            a[1] = t
            a[0] = key
            st = fn(c, t, h, flag)
            a[0] = done
        except _Abort:
            a[0] = done
            st = 4
        now[0] = t + h
        if st > 1 and pend[0] is not None:
            _raise_pending(inst, st)
        return st
    return do_step


def _wrap_io(fn, a, key, now, inst):
    pend = _PENDING
    done = -key  # after the call: not in a call, the last one was key

    def io(c, vr, n, buf):
        try:
            a[1] = now[0]
            a[0] = key
            st = fn(c, vr, n, buf)
            a[0] = done
        except _Abort:
            a[0] = done
            st = 4
        if st > 1 and pend[0] is not None:
            _raise_pending(inst, st)
        return st
    return io


def _wrap_any(fn, a, key, now, inst):
    pend = _PENDING
    done = -key  # after the call: not in a call, the last one was key

    def call(*args, **kw):
        try:
            a[1] = now[0]
            a[0] = key
            st = fn(*args, **kw)
            a[0] = done
        except BaseException:  # _Abort, or fmpy's exception for the call the handler broke
            a[0] = done
            if pend[0] is not None:
                _raise_pending(inst, 4)
            raise
        if pend[0] is not None:
            _raise_pending(inst, st if isinstance(st, int) else 4)
        return st
    return call


def _raise_pending(inst, status: int):
    """The blocked call failed because the timeout handler raised inside it: this instance
    may not be called again (FMI 2.0 2.1.3 after fmi2Fatal), and the run fails with the timeout."""
    inst.worst = max(inst.worst, 4, status if isinstance(status, int) else 4)
    raise _PENDING[0]


def wrap_instance(execution, inst, index: int) -> None:
    """:data:`flexrobot.runner.execution.CALL_MONITOR` in the child: record every FMI call of ``inst``.

    Each function of ``inst.fn`` (the raw calls of the hot loop) and fmpy's ``instantiate``,
    ``set*``/``getString`` and ``freeInstance`` are replaced by wrappers that write
    ``(component, call, t)`` to the monitor before the call and zero after it.

    Parameters
    ----------
    execution : Execution
        The owner (its structure names the components in the monitor's header).
    inst : Instance
        The instance just loaded (not yet instantiated).
    index : int
        Its position in ``execution.structure.components``.
    """
    mon = _ChildState.monitor
    if mon is None:
        return
    if index == 0:
        s = execution.structure
        mon.publish(scene=s.name, components=[c.name for c in s.components])
    a = mon.slots
    now = [execution.structure.start_time]
    _ChildState.instances[index] = inst
    base = (index + 1) * _STRIDE
    fn = {}
    for name, f in inst.fn.items():
        key = float(base + _CODE.get(name, 0))
        if name == "fmi2DoStep":
            fn[name] = _wrap_step(f, a, key, now, inst)
        elif name.startswith(("fmi2Set", "fmi2Get")) and name[7:] in ("Real", "Integer", "Boolean"):
            fn[name] = _wrap_io(f, a, key, now, inst)
        else:
            fn[name] = _wrap_any(f, a, key, now, inst)
    inst.fn = fn
    slave = inst.slave
    for meth, call in (("instantiate", "fmi2Instantiate"), ("setReal", "fmi2SetReal"),
                       ("setInteger", "fmi2SetInteger"), ("setBoolean", "fmi2SetBoolean"),
                       ("setString", "fmi2SetString"), ("getString", "fmi2GetString"),
                       ("freeInstance", "fmi2FreeInstance")):
        f = getattr(slave, meth, None)
        if f is not None:
            setattr(slave, meth, _wrap_any(f, a, float(base + _CODE[call]), now, inst))


def _on_timeout(signum, frame):
    """SIGUSR1 from the parent: the call in progress outlasted the step timeout."""
    mon = _ChildState.monitor
    comp, call, t, in_call = mon.describe() if mon is not None else (None, "", None, False)
    limit = mon.slots[3] if mon is not None else 0.0
    if _PENDING[0] is None:
        origin = mon.header().get("timeout_origin", "default") if mon is not None else "default"
        _PENDING[0] = StepTimeout(comp or "?", t if t is not None else float("nan"), call or "a call", limit,
                                  origin=origin)
    if in_call:  # inside a component's call: escape its own code
        raise _Abort()
    raise _PENDING[0]


# --------------------------------------------------------------------------- the SSD annotation
def scene_step_timeout(ssd: str | os.PathLike) -> float | None:
    """The scene's ``flexrobot:StepTimeout seconds="S"`` annotation (system or root), or None.

    Parameters
    ----------
    ssd : path-like
        The ``SystemStructure.ssd``.

    Returns
    -------
    float or None
        The step timeout, s (0: none); None when the scene does not set one.

    Raises
    ------
    UsageError
        ``seconds`` is not a number >= 0 (the message names the file and the value).
    """
    from lxml import etree

    from flexrobot.runner.structure import FLEXROBOT_ANNOTATION, NS, _annotation_children, _local

    try:
        root = etree.parse(str(ssd)).getroot()
    except (OSError, etree.XMLSyntaxError):  # the loader has reported it already
        return None
    sys_el = root.find("ssd:System", NS)
    value = None
    for el in (root, sys_el):
        if el is None:
            continue
        for a in _annotation_children(el, FLEXROBOT_ANNOTATION):
            if _local(a) == "StepTimeout":
                raw = a.get("seconds")
                try:
                    v = float(raw)
                except (TypeError, ValueError):
                    v = float("nan")
                if not v >= 0 or v == float("inf"):
                    raise UsageError(f"{ssd}: flexrobot:StepTimeout seconds={raw!r} must be a number >= 0 "
                                     f"(s; 0: no timeout)")
                value = v
    return value


def step_timeout(ns, structure) -> tuple[float, str]:
    """The step timeout of a run and where it was set.

    Parameters
    ----------
    ns : argparse.Namespace
        The ``run`` arguments (``step_timeout``: ``--step-timeout`` S or None).
    structure : SystemStructure
        The loaded scene (its SSD may carry ``flexrobot:StepTimeout``).

    Returns
    -------
    (float, str)
        The timeout, s (0: none), and ``"--step-timeout"``, ``"flexrobot:StepTimeout"`` or
        ``"default"`` (:data:`DEFAULT_STEP_TIMEOUT`).
    """
    if getattr(ns, "step_timeout", None) is not None:
        return float(ns.step_timeout), "--step-timeout"
    v = scene_step_timeout(structure.ssd)
    return (DEFAULT_STEP_TIMEOUT, "default") if v is None else (v, "flexrobot:StepTimeout")


def publish_timeout(ns, structure) -> None:
    """In the child, once the scene is loaded: tell the parent the step timeout in force.

    Parameters
    ----------
    ns : argparse.Namespace
        The ``run`` arguments.
    structure : SystemStructure
        The loaded scene.
    """
    mon = _ChildState.monitor
    if mon is not None:
        v, origin = step_timeout(ns, structure)
        mon.publish(timeout_origin=origin)
        mon.slots[3] = v if v > 0 else -1.0


# --------------------------------------------------------------------------- child
def die_with_parent(parent: int) -> None:
    """Linux: ask the kernel to SIGKILL this process when its parent dies (``PR_SET_PDEATHSIG``).

    Used by the isolated ``run`` child and, as the pool's initializer, by the workers of
    ``flexrobot sweep --workers N``: a parent killed by SIGKILL cannot take them down itself.
    Elsewhere it only checks the parent.

    Parameters
    ----------
    parent : int
        The parent's process id; if it is already gone (the parent died before the call), the
        process exits at once.
    """
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:
        os._exit(1)


def child_main(run_dir: str) -> int:
    """The child's entry point: run the pickled command in-process, recording every FMI call.

    Parameters
    ----------
    run_dir : str
        The run folder holding ``payload.pkl`` and the monitor file.

    Returns
    -------
    int
        The command's exit status (the outcome contract).
    """
    from flexrobot.runner import outcome

    payload = pickle.loads(Path(run_dir, "payload.pkl").read_bytes())
    die_with_parent(payload["parent"])
    prog = payload["prog"]
    try:
        with outcome.terminate_on_sigterm():
            # the parent blocked them around the fork (its relay holds them until we are ready)
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
            from flexrobot.runner import execution, extensions
            from flexrobot.runner.cli import execute

            extensions.install(payload["extensions"])
            mon = _ChildState.monitor = CallMonitor(Path(run_dir, "monitor"))
            execution.CALL_MONITOR = wrap_instance
            signal.signal(signal.SIGUSR1, _on_timeout)
            ns = payload["ns"]
            ns.in_process = True
            ns.isolated_child = True
            mon.ready.value = 1  # the parent relays the signals it held from now on
            rc = execute(ns, prog, as_json=payload["as_json"], debug=payload["debug"],
                         around=payload["around"])
            mon.done.value = 1000 + rc
            return rc
    except _Abort:  # the timeout handler fired between a call's bookkeeping and the call
        print(f"{prog}: error: {_PENDING[0]}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, outcome.Terminated) as exc:  # before the command's own handling
        code, _ = outcome.classify(exc)
        print(f"{prog}: {outcome.failure_fields(exc)['error']}", file=sys.stderr)
        return code


_BOOT = "import sys; from flexrobot.runner.isolation import child_main; sys.exit(child_main(sys.argv[1]))"


def _signame(sig: int) -> str:
    try:
        return f"{signal.Signals(sig).name} (signal {sig})"
    except ValueError:
        return f"signal {sig}"


# --------------------------------------------------------------------------- parent
def supervise(ns) -> int:
    """Run the ``run`` command ``ns`` in a child process and report how it ended.

    Parameters
    ----------
    ns : argparse.Namespace
        The parsed ``run`` arguments; ``ns._context`` holds the dispatcher's ``(prog, as_json,
        debug, around)``.

    Returns
    -------
    int
        The child's exit status when it exited by itself.

    Raises
    ------
    ComponentCrashed
        The child died by a signal it did not ask for (exit 1).
    StepTimeout
        An FMI call outlasted the step timeout and the child had to be killed (exit 1).
    KeyboardInterrupt, Terminated
        A second interrupt and the child did not end within :data:`GRACE` s (exit 130/143).
    """
    from flexrobot.runner import extensions, outcome

    prog, as_json, debug, around = ns._context
    remove_stale()
    parent_tmp = tempfile.gettempdir()
    run_dir = tempfile.mkdtemp(prefix=f"flexrobot-run-{os.getpid()}-", dir=parent_tmp)
    proc = None
    mon = None
    try:
        mon = CallMonitor(Path(run_dir, "monitor"), create=True)
        ns_child = _copy_ns(ns)
        Path(run_dir, "payload.pkl").write_bytes(pickle.dumps(
            {"ns": ns_child, "prog": prog, "as_json": as_json, "debug": debug, "around": around,
             "extensions": extensions.current(), "parent": os.getpid()}))
        env = dict(os.environ)
        env["TMPDIR"] = run_dir
        extra = [p for p in sys.path if p and not p.startswith((sys.prefix, sys.base_prefix))]
        if extra:
            env["PYTHONPATH"] = os.pathsep.join(extra + [env["PYTHONPATH"]] if env.get("PYTHONPATH") else extra)
        started = time.time()
        relay = _Relay(mon)
        # no signal between the fork and the relay's handlers: a Terminated raised inside Popen
        # would lose the child; the child unblocks them once it can handle them (child_main)
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            relay.install()
            proc = relay.proc = subprocess.Popen([sys.executable, "-c", _BOOT, run_dir], env=env,
                                                 process_group=0)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        try:
            return _wait(proc, mon, ns, started, relay)
        finally:
            relay.restore()
    finally:
        if proc is not None and proc.poll() is None:
            with contextlib.suppress(OSError):
                proc.kill()
            proc.wait()
        if mon is not None:
            mon.close()
        shutil.rmtree(run_dir, ignore_errors=True)


def _copy_ns(ns):
    import argparse

    d = {k: v for k, v in vars(ns).items() if k not in ("_context", "parent")}
    return argparse.Namespace(**d)


class _Relay:
    """The parent's SIGINT/SIGTERM handlers: each signal is passed on to the child, held until
    the child has its own handlers in place (``monitor.ready``)."""

    def __init__(self, mon: CallMonitor):
        self.mon, self.proc = mon, None
        self.got: list[int] = []   # every signal received
        self.held: list[int] = []  # received before the child could handle them
        self._old: dict = {}

    def send(self, signum: int) -> None:
        with contextlib.suppress(OSError):
            os.kill(self.proc.pid, signum)

    def __call__(self, signum, _frame):
        self.got.append(signum)
        if self.proc is not None and self.mon.ready.value:
            self.send(signum)
        else:
            self.held.append(signum)

    def flush(self) -> None:
        while self.held and self.proc is not None and self.mon.ready.value:
            self.send(self.held.pop(0))

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(ValueError, OSError):  # not the main thread: nothing to relay
                if signal.getsignal(sig) is not signal.SIG_IGN:
                    self._old[sig] = signal.signal(sig, self)

    def restore(self) -> None:
        for sig, h in self._old.items():
            signal.signal(sig, h)
        self._old.clear()


def _wait(proc, mon: CallMonitor, ns, started: float, relay: _Relay) -> int:
    from flexrobot.runner import outcome

    got = relay.got
    cli_timeout = getattr(ns, "step_timeout", None)
    last, since = None, time.monotonic()
    timed_out = None   # (key, t, limit) of the call that outlasted the timeout
    kill_at = None
    killed = False
    try:  # Linux >= 5.3: wake when the child exits, else every POLL s (few wake-ups)
        pidfd = os.pidfd_open(proc.pid)
    except (AttributeError, OSError):
        pidfd = None
    try:
        while True:
            if pidfd is not None:
                select.select([pidfd], [], [], POLL)
            else:
                time.sleep(POLL)
            rc = proc.poll()
            if rc is not None:
                break
            now = time.monotonic()
            relay.flush()
            key, t = mon.state()
            if (key, t) != last:
                last, since = (key, t), now
            pub = mon.slots[3]
            limit = cli_timeout if cli_timeout is not None else (pub if pub else DEFAULT_STEP_TIMEOUT)
            if limit and limit > 0 and key > 0 and timed_out is None and now - since > limit:
                timed_out = (key, t, limit)
                mon.slots[3] = limit  # the child's message names the limit in force
                relay.send(signal.SIGUSR1)
                kill_at = now + GRACE
            if len(got) >= 2 and kill_at is None:
                kill_at = now + GRACE
            if kill_at is not None and now > kill_at and not killed:
                with contextlib.suppress(OSError):
                    proc.kill()
                killed = True
    finally:
        if pidfd is not None:
            os.close(pidfd)
    if rc >= 0:
        if relay.held:  # the child ended before it could take the signal: it is ours
            raise KeyboardInterrupt() if relay.held[-1] == signal.SIGINT else outcome.Terminated(relay.held[-1])
        return rc
    if mon.done.value >= 1000:  # the command had finished: a crash in the interpreter's exit
        print(f"{ns._context[0]}: warning: the simulation process died with {_signame(-rc)} while "
              f"exiting, after the run had ended", file=sys.stderr)
        return int(mon.done.value) - 1000
    # the child died by a signal: report it here, on one line
    comp, call, t, in_call = mon.describe()
    if killed and timed_out is not None:
        comp, call, t, _ = mon.describe(timed_out[0], timed_out[1])
        exc: BaseException = StepTimeout(comp or "?", t, call, timed_out[2],
                                         "it ignored the stop request: the simulation process was "
                                         "killed (no rows kept)",
                                         origin=("--step-timeout" if cli_timeout is not None else
                                                 mon.header().get("timeout_origin", "default")))
    elif killed and got:
        exc = KeyboardInterrupt() if got[-1] == signal.SIGINT else outcome.Terminated(got[-1])
        where = f" in component {comp!r}'s {call} at t = {t:g} s" if in_call else ""
        print(f"{ns._context[0]}: the simulation did not stop{where} within {GRACE:g} s of the second "
              f"signal: killed it", file=sys.stderr)
    elif got and -rc in got:  # a relayed signal ended the child before it could handle it
        exc = KeyboardInterrupt() if -rc == signal.SIGINT else outcome.Terminated(-rc)
    elif in_call:
        exc = ComponentCrashed(comp, t, call, _signame(-rc))
    else:  # between calls (the master itself, or the last call's side effects)
        exc = ComponentCrashed(None, t if t is not None else float("nan"),
                               f"{comp}'s {call}" if comp else "", _signame(-rc))
    _leave_failure(exc, mon, ns, started)
    raise exc


def _leave_failure(exc: BaseException, mon: CallMonitor, ns, started: float) -> None:
    """After the child died: no complete-looking ``<scene>.csv``; a failed ``<scene>.json``."""
    from flexrobot.runner import outcome

    scene = mon.header().get("scene")
    if not scene:
        return
    out = Path(ns.out) if getattr(ns, "out", None) else Path("results") / scene
    if not out.is_dir():
        return
    try:
        with outcome.FolderLock(out):
            csv = out / f"{scene}.csv"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(csv)
            code, status = outcome.classify(exc)
            fields = outcome.failure_fields(exc)
            files = {"json": str(out / f"{scene}.json")}
            partial = outcome.partial_path(csv)
            if partial.exists() and partial.stat().st_mtime >= started:
                files["partial"] = str(partial)
            if not getattr(ns, "no_summary", False):
                outcome.write_json(out / f"{scene}.json",
                                   {"scene": scene, "status": status, **fields,
                                    "algorithm": getattr(ns, "algorithm", None),
                                    "wall_s": round(time.time() - started, 6), "files": files})
            outcome.annotate(exc, files=files)
    except (OSError, StepFailed, outcome.OutputLocked):  # best effort: the line is what counts
        pass
