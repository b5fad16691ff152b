"""The process pool of ``flexrobot sweep --workers N``: a hung or crashing point fails alone.

A ``concurrent.futures.ProcessPoolExecutor`` breaks for good when one worker dies (every pending
point then fails with ``BrokenProcessPool``) and waits for ever on a point that never returns.
This pool supervises its workers the way :mod:`flexrobot.runner.isolation` supervises the
``run`` child:

- each worker (a spawned process, killed with its parent by ``PR_SET_PDEATHSIG``, SIGINT
  ignored: the parent owns the interrupt) runs one point at a time and records every FMI call
  in its own **call monitor** (:class:`~flexrobot.runner.isolation.CallMonitor`, a small file
  in the pool's folder ``$TMPDIR/flexrobot-sweep-<pid>-XXXX``, which is also the workers'
  ``TMPDIR``: their extracted FMUs go there, and the parent removes it on every exit path; after
  a SIGKILL of the parent, the next run's :func:`~flexrobot.runner.isolation.remove_stale` does);
- a worker that **dies** (SIGSEGV in an FMU, the OOM killer) fails its point with one line
  naming the component, the FMI call and the time
  (:class:`~flexrobot.errors.ComponentCrashed`: ``component 'bad' crashed with SIGSEGV
  (signal 11) in fmi2DoStep at t = 0.5 s``); a new worker takes its place and the sweep goes on;
- a call that outlasts the **step timeout** (``--step-timeout S``, else the scene's
  ``flexrobot:StepTimeout`` annotation, else :data:`~flexrobot.runner.isolation.DEFAULT_STEP_TIMEOUT`
  s per FMI call, initialization included: the semantics of ``flexrobot run``) gets SIGUSR1; the
  worker's handler breaks the call and the point fails with
  :class:`~flexrobot.errors.StepTimeout`; a worker that does not give control back within
  :data:`~flexrobot.runner.isolation.GRACE` s is killed (the same line). The worker is replaced
  either way (an FMU after a broken call may not be called again, FMI 2.0 2.1.3).

Records come back as points finish; the sweep journals each at once. No point is returned twice:
a point is handed to exactly one worker, and a replaced worker's point is the failed record.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import tempfile
import time
from collections import deque
from pathlib import Path

__all__ = ["run_pool", "start_ignoring_sigint"]

#: consecutive workers that may die before taking any point before the pool gives up
MAX_START_FAILURES = 3


def _worker_main(conn, monitor_path: str, parent: int, cli_timeout) -> None:
    """A pool worker: run the points sent on ``conn`` (None ends it), recording FMI calls."""
    from flexrobot.runner import execution, isolation
    from flexrobot.runner import sweep as sw

    isolation.die_with_parent(parent)
    # the extracted FMUs go into the pool's folder, which the parent removes whatever became of us
    run_dir = os.path.dirname(monitor_path)
    os.environ["TMPDIR"] = run_dir
    tempfile.tempdir = run_dir
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent owns the interrupt (it kills us)
    mon = isolation._ChildState.monitor = isolation.CallMonitor(monitor_path)
    execution.CALL_MONITOR = isolation.wrap_instance
    signal.signal(signal.SIGUSR1, isolation._on_timeout)

    def loaded(spec, structure):
        # the step timeout in force for this point (the parent applies it; named in the message)
        if cli_timeout is not None:
            v, origin = float(cli_timeout), "--step-timeout"
        else:
            v = isolation.scene_step_timeout(structure.ssd)
            v, origin = (isolation.DEFAULT_STEP_TIMEOUT, "default") if v is None else (v, "flexrobot:StepTimeout")
        mon.publish(timeout_origin=origin)
        mon.slots[3] = v if v > 0 else -1.0

    sw.POINT_LOADED = loaded
    while True:
        try:
            spec = conn.recv()
        except EOFError:
            return
        if spec is None:
            return
        for i in range(4):
            mon.slots[i] = 0.0
        mon.publish(scene=None, components=[], timeout_origin="default")
        isolation._ChildState.instances = {}
        conn.send(sw.run_point(spec))


def start_ignoring_sigint(proc) -> None:
    """Start a spawned process with SIGINT ignored from its first instruction.

    A Ctrl-C in a terminal reaches the whole process group; the parent owns the interrupt (it
    journals what finished and kills the workers). Python keeps SIGINT ignored when it starts
    with it ignored, so the parent ignores it only while it forks and execs the child (a few
    ms; a Ctrl-C in that window is lost, the next one counts).

    Parameters
    ----------
    proc : multiprocessing.Process
        The process to start.
    """
    old = None
    with contextlib.suppress(ValueError):  # not the main thread: start it as it is
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        proc.start()
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)


class _Worker:
    def __init__(self, ctx, run_dir: Path, serial: int, cli_timeout):
        from flexrobot.runner.isolation import CallMonitor

        path = run_dir / f"monitor-{serial}"
        self.mon = CallMonitor(path, create=True)
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child, str(path), os.getpid(), cli_timeout),
                                name=f"flexrobot-sweep-worker-{serial}", daemon=True)
        start_ignoring_sigint(self.proc)
        child.close()
        self.spec = None      # the point in progress
        self.started = 0.0    # time.monotonic() it was handed over
        self.served = 0       # points finished
        self.last = None      # (key, t) of the monitor at the last look
        self.since = 0.0      # when it changed
        self.timed_out = None  # (key, t, limit) once SIGUSR1 was sent
        self.kill_at = None
        self.stopped = False

    def give(self, spec) -> None:
        self.spec, self.started = spec, time.monotonic()
        self.last, self.since, self.timed_out, self.kill_at = None, self.started, None, None
        self.conn.send(spec)

    def stop(self, kill: bool) -> None:
        if self.stopped:
            return
        self.stopped = True
        if self.proc.is_alive():
            if kill:
                with contextlib.suppress(OSError):
                    self.proc.kill()
            else:
                with contextlib.suppress(OSError, BrokenPipeError):
                    self.conn.send(None)
        self.proc.join(timeout=None if kill else 5.0)
        if self.proc.is_alive():
            with contextlib.suppress(OSError):
                self.proc.kill()
            self.proc.join()
        with contextlib.suppress(OSError):
            self.conn.close()
        self.mon.close()


def _failed(spec, error: str, wall: float) -> dict:
    return {"point": dict(spec.point), "status": "failed", "error": " ".join(error.split()), "wall_s": wall,
            "metrics": {}}


def _death_record(w: _Worker, exitcode, cli_timeout) -> dict:
    from flexrobot.errors import ComponentCrashed, StepTimeout
    from flexrobot.runner.isolation import _signame

    wall = time.monotonic() - w.started
    if w.timed_out is not None:
        comp, call, t, _ = w.mon.describe(w.timed_out[0], w.timed_out[1])
        origin = "--step-timeout" if cli_timeout is not None else w.mon.header().get("timeout_origin", "default")
        exc = StepTimeout(comp or "?", t, call, w.timed_out[2], "it ignored the stop request: the worker "
                          "process was killed", origin=origin)
    else:
        comp, call, t, in_call = w.mon.describe()
        how = _signame(-exitcode) if exitcode is not None and exitcode < 0 else f"exit status {exitcode}"
        if in_call:
            exc = ComponentCrashed(comp, t, call, how)
        else:
            exc = ComponentCrashed(None, t if t is not None else float("nan"), f"{comp}'s {call}" if comp else "",
                                   how)
    msg = str(exc).replace(" (no rows kept)", "").replace("the simulation process", "the worker process")
    return _failed(w.spec, f"{type(exc).__name__}: {msg}", wall)


def run_pool(specs, workers: int, step_timeout: float | None = None, poll: float = 0.1):
    """Run ``specs`` on ``workers`` supervised processes; yield each point's journal record as it finishes.

    Parameters
    ----------
    specs : list of RunSpec
        The points (:class:`flexrobot.runner.sweep.RunSpec`).
    workers : int
        Worker processes (at most one per point).
    step_timeout : float, optional
        s per FMI call (``--step-timeout``; 0: none); None: each point's scene annotation or the
        default (:func:`flexrobot.runner.isolation.step_timeout`).
    poll : float
        s between looks at the workers' monitors.

    Yields
    ------
    dict
        The record of :func:`flexrobot.runner.sweep.run_point`, or a failed record for a point
        whose worker died or outlasted the step timeout.
    """
    import multiprocessing as mp
    from multiprocessing.connection import wait

    from flexrobot.errors import FlexrobotError
    from flexrobot.runner import isolation

    ctx = mp.get_context("spawn")
    pending = deque(specs)
    n = max(1, min(workers, len(pending)))
    isolation.remove_stale()
    run_dir = Path(tempfile.mkdtemp(prefix=f"flexrobot-sweep-{os.getpid()}-", dir=tempfile.gettempdir()))
    pool: list[_Worker] = []
    serial = 0
    start_failures = 0
    try:
        for _ in range(n):
            pool.append(_Worker(ctx, run_dir, serial, step_timeout))
            serial += 1
        while pending or any(w.spec is not None for w in pool):
            for w in pool:
                if w.spec is None and pending and not w.stopped and w.proc.is_alive():
                    w.give(pending.popleft())
            busy = [w for w in pool if w.spec is not None]
            wait([x for w in busy for x in (w.conn, w.proc.sentinel)], timeout=poll)
            now = time.monotonic()
            for i, w in enumerate(pool):
                rec = None
                if w.spec is not None and w.conn.poll():
                    try:
                        rec = w.conn.recv()
                    except (EOFError, OSError):
                        rec = None
                if rec is not None:
                    w.served += 1
                    w.spec = None
                    start_failures = 0
                    yield rec
                    if w.timed_out is None and not str(rec.get("error", "")).startswith("StepTimeout"):
                        continue  # a healthy worker takes the next point
                    w.stop(kill=True)  # its FMU was broken inside a call: a fresh process
                elif w.stopped:
                    continue
                elif w.proc.is_alive():
                    if w.spec is not None:
                        _watch(w, now, step_timeout)
                    continue
                else:  # died
                    w.proc.join()
                    if w.spec is not None:
                        rec = _death_record(w, w.proc.exitcode, step_timeout)
                        w.spec = None
                        start_failures = 0
                        w.stop(kill=True)
                        yield rec
                    else:
                        w.stop(kill=True)
                        start_failures += 1
                        if start_failures >= MAX_START_FAILURES:
                            raise FlexrobotError(f"sweep: {start_failures} worker processes died before taking "
                                                 f"a point (last exit status {w.proc.exitcode})")
                if pending:
                    pool[i] = _Worker(ctx, run_dir, serial, step_timeout)
                    serial += 1
                else:
                    pool[i].spec = None
    finally:
        for w in pool:
            w.stop(kill=w.spec is not None or not w.proc.is_alive())
        shutil.rmtree(run_dir, ignore_errors=True)


def _watch(w: _Worker, now: float, cli_timeout) -> None:
    """The step timeout of the worker's call in progress: SIGUSR1 once, SIGKILL after the grace."""
    from flexrobot.runner.isolation import DEFAULT_STEP_TIMEOUT, GRACE

    key, t = w.mon.state()
    if (key, t) != w.last:
        w.last, w.since = (key, t), now
    pub = w.mon.slots[3]
    limit = cli_timeout if cli_timeout is not None else (pub if pub else DEFAULT_STEP_TIMEOUT)
    if limit and limit > 0 and key > 0 and w.timed_out is None and now - w.since > limit:
        w.timed_out = (key, t, limit)
        w.mon.slots[3] = limit  # the worker's message names the limit in force
        with contextlib.suppress(OSError):
            os.kill(w.proc.pid, signal.SIGUSR1)
        w.kill_at = now + GRACE
    if w.kill_at is not None and now > w.kill_at:
        with contextlib.suppress(OSError):
            w.proc.kill()
        w.kill_at = None
