"""Per-FMU isolation (``flexrobot run --isolate-fmus``): each FMU in its own worker process.

:class:`RemoteSlave` stands in for fmpy's :class:`fmpy.fmi2.FMU2Slave` in
:class:`~flexrobot.runner.execution.Execution` (through :data:`flexrobot.runner.execution.FMU_HOST`):
the FMU's binary is loaded in a spawned worker process (killed with its parent by
``PR_SET_PDEATHSIG``; SIGINT ignored, the master owns the interrupt), and every FMI call the
master makes, raw (``fmi2DoStep``, ``fmi2Get/SetReal/Integer/Boolean`` on the ctypes buffers of
the hot loop) or through fmpy's methods (``setReal``, ``getString``, ...), is one message over a
pipe and its reply (the status, the values read, and the log messages the FMU wrote).

What it buys: a component that segfaults or is killed takes only its worker with it. The
master sees the pipe close, raises :class:`~flexrobot.errors.ComponentCrashed` naming the
component, the call and the time, and fails the run like any failed step: exit 1, the rows so far
in ``<scene>.csv.partial``, the other FMUs terminated and freed. (Without it, the ``run`` child
process dies and its rows with it.) A hung call is still the step timeout's
(:mod:`flexrobot.runner.isolation`); the worker is killed when the run ends.

What it costs: one pipe round trip per FMI call (a macro step of one component with inputs and
outputs is three); ``flexrobot bench isolation`` measures it per FMU step.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal

__all__ = ["RemoteSlave", "install"]

_CT = {"d": ctypes.c_double, "i": ctypes.c_int, "u": ctypes.c_uint}


def _host_main(conn, unzipdir: str, guid: str, model_identifier: str, instance_name: str, parent: int) -> None:
    """The worker: load the FMU and execute the master's calls until told to exit."""
    from flexrobot.runner.isolation import die_with_parent

    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from fmpy import calloc, free
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

    logs: list = []

    def logger(_env, _inst, status, category, message):
        logs.append((int(status), (category or b"").decode("utf-8", "replace"),
                     (message or b"").decode("utf-8", "replace")))

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    try:
        slave = FMU2Slave(guid=guid, unzipDirectory=unzipdir, modelIdentifier=model_identifier,
                          instanceName=instance_name)
    except Exception as exc:  # noqa: BLE001 -- reported to the master as the load failure
        conn.send(("exc", f"{exc}", []))
        return
    conn.send(("ok", sorted(slave._functions), []))
    fn = slave._functions
    ports: dict[int, tuple] = {}  # port id -> (vr array, n, value buffer)
    c = None
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        op = msg[0]
        try:
            if op == "io":  # ("io", name, port, values or None)
                _, name, pid, values = msg
                vr, n, buf = ports[pid]
                if values is not None:
                    buf[:] = values
                st = fn[name](c, vr, n, buf)
                res = (st, None if values is not None else buf[:])
            elif op == "call":  # ("call", name, args)
                res = fn[msg[1]](c, *msg[2])
            elif op == "port":  # ("port", id, ctype code, vrs)
                _, pid, code, vrs = msg
                n = len(vrs)
                ports[pid] = ((ctypes.c_uint * n)(*vrs), n, (_CT[code] * n)())
                res = None
            elif op == "method":  # ("method", name, args, kwargs)
                if msg[1] == "instantiate":
                    slave.instantiate(callbacks=cb, **msg[3])
                    c = slave.component
                    res = None
                else:
                    res = getattr(slave, msg[1])(*msg[2], **msg[3])
            elif op == "exit":
                conn.send(("ok", None, logs[:]))
                return
            else:
                raise ValueError(f"unknown request {op!r}")
            reply = ("ok", res, logs[:])
        except Exception as exc:  # noqa: BLE001 -- fmpy's FMICallException and the like go back
            reply = ("exc", f"{exc}", logs[:])
        logs.clear()
        conn.send(reply)


def _crashed(name: str, t: float, call: str, how: str):
    from flexrobot.errors import ComponentCrashed

    class FmuWorkerCrashed(ComponentCrashed):
        """The worker process of one FMU died during a call (the master lives on: rows kept)."""

    exc = FmuWorkerCrashed(name, t, call, how)
    RuntimeError.__init__(exc, f"component {name!r} crashed with {how} in {call} at t = {t:.6g} s "
                               f"(its worker process died; --isolate-fmus)")
    return exc


class _RemoteCallFailed(Exception):
    """An fmpy method raised in the worker (fmpy raises a bare ``Exception`` subclass too)."""


class RemoteSlave:
    """An FMU instance in its own worker process, with the interface the master uses of
    :class:`fmpy.fmi2.FMU2Slave`.

    Parameters
    ----------
    component : Component
        The structure entry (its name is the instance name, its FMU's GUID and model identifier
        are used to load the binary).
    unzipdir : str
        The extracted FMU.
    log : collections.deque
        Where the FMU's log messages go (the instance's log: the last one names a failure).
    """

    def __init__(self, component, unzipdir: str, log):
        import multiprocessing as mp

        self.name = component.name
        self.log = log
        self.t = 0.0
        self.call = "fmi2Instantiate"
        self.component = None
        self.dead = False
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_host_main, name=f"flexrobot-fmu-{self.name}",
                                args=(child, unzipdir, component.fmu.guid, component.fmu.model_identifier,
                                      self.name, os.getpid()), daemon=True)
        from flexrobot.runner.sweep_pool import start_ignoring_sigint

        start_ignoring_sigint(self.proc)  # the master owns the interrupt
        child.close()
        names = self._reply("fmu loading")
        self._ports: dict[int, int] = {}  # id(vr array) -> port id
        self._keep: list = []  # the vr arrays whose ids are in _ports
        self._functions = {n: self._raw(n) for n in names}

    # ---------------------------------------------------------------- plumbing
    def _reply(self, call: str):
        try:
            status, res, logs = self.conn.recv()
        except (EOFError, OSError):
            self._died(call)
        if logs:
            self.log.extend(logs)
        if status == "exc":
            raise _RemoteCallFailed(res)
        return res

    def _died(self, call: str):
        from flexrobot.runner.isolation import _signame

        if self.dead:  # reported once; later calls (the master's clean-up) fail quietly
            raise _RemoteCallFailed(f"the worker of {self.name!r} is gone")
        self.dead = True
        code = None
        if self.proc is not None:
            self.proc.join(timeout=5.0)
            code = self.proc.exitcode
        how = _signame(-code) if code is not None and code < 0 else f"exit status {code}"
        raise _crashed(self.name, self.t, call, how)

    def _send(self, msg, call: str):
        try:
            self.conn.send(msg)
        except (BrokenPipeError, OSError):
            self._died(call)

    def _port(self, vr, buf) -> int:
        pid = self._ports.get(id(vr))
        if pid is None:
            pid = self._ports[id(vr)] = len(self._ports)
            self._keep.append(vr)
            code = "d" if isinstance(buf, ctypes.Array) and buf._type_ is ctypes.c_double else "i"
            self._send(("port", pid, code, list(vr)), "port set-up")
            self._reply("port set-up")
        return pid

    def _raw(self, name: str):
        if name in ("fmi2DoStep",):
            def do_step(_c, t, h, flag):
                if self.dead:
                    return 4
                self.t, self.call = t, name
                self._send(("call", name, (t, h, flag)), name)
                return self._reply(name)
            return do_step
        if name[:7] in ("fmi2Get", "fmi2Set") and name[7:] in ("Real", "Integer", "Boolean"):
            setter = name.startswith("fmi2Set")

            def io(_c, vr, n, buf):
                if self.dead:
                    return 4
                pid = self._port(vr, buf)
                self.call = name
                self._send(("io", name, pid, buf[:n] if setter else None), name)
                st, values = self._reply(name)
                if values is not None:
                    buf[:n] = values
                return st
            return io

        def call(_c, *args):
            if self.dead:
                return 4
            if name == "fmi2SetupExperiment":
                self.t = float(args[2])
            self.call = name
            self._send(("call", name, tuple(args)), name)
            return self._reply(name)
        return call

    def _method(self, name: str, *args, **kwargs):
        self.call = name
        self._send(("method", name, args, kwargs), name)
        return self._reply(name)

    # ---------------------------------------------------------------- fmpy's interface
    def instantiate(self, callbacks=None, loggingOn: bool = False, **kwargs):
        """``fmi2Instantiate`` in the worker (``callbacks`` are the worker's own)."""
        self._method("instantiate", loggingOn=loggingOn, **kwargs)
        self.component = 1  # the handle lives in the worker; the raw calls ignore it

    def setReal(self, vr, value):
        """fmpy's ``setReal``."""
        return self._method("setReal", list(vr), list(value))

    def setInteger(self, vr, value):
        """fmpy's ``setInteger``."""
        return self._method("setInteger", list(vr), list(value))

    def setBoolean(self, vr, value):
        """fmpy's ``setBoolean``."""
        return self._method("setBoolean", list(vr), list(value))

    def setString(self, vr, value):
        """fmpy's ``setString``."""
        return self._method("setString", list(vr), list(value))

    def getReal(self, vr):
        """fmpy's ``getReal``."""
        return self._method("getReal", list(vr))

    def getString(self, vr):
        """fmpy's ``getString`` (bytes, as fmpy returns them)."""
        return self._method("getString", list(vr))

    def freeInstance(self):
        """``fmi2FreeInstance`` in the worker, then end the worker."""
        try:
            if not self.dead:
                self._method("freeInstance")
        finally:
            self.shutdown()

    def freeLibrary(self):
        """End the worker (its process unloads the binary)."""
        self.shutdown()

    def shutdown(self) -> None:
        """End the worker: ask, then kill it if it does not end within 2 s (idempotent)."""
        if self.proc is None:
            return
        proc, self.proc = self.proc, None
        if proc.is_alive():
            with contextlib.suppress(OSError, BrokenPipeError, EOFError):
                self.conn.send(("exit",))
                if self.conn.poll(2.0):
                    self.conn.recv()
            proc.join(timeout=2.0)
            if proc.is_alive():
                proc.kill()
                proc.join()
        with contextlib.suppress(OSError):
            self.conn.close()


def _host(component, unzipdir: str, log) -> RemoteSlave:
    return RemoteSlave(component, unzipdir, log)


def install(on: bool = True) -> None:
    """Host every FMU of the next Executions in its own worker process (or, ``on=False``, in this one).

    Parameters
    ----------
    on : bool
        Set (True) or clear :data:`flexrobot.runner.execution.FMU_HOST`.
    """
    from flexrobot.runner import execution

    execution.FMU_HOST = _host if on else None
