"""Execution: own the FMU instances from instantiation to freeing.

:class:`Execution` is a context manager. Entering it extracts each distinct FMU once,
instantiates one :class:`fmpy.fmi2.FMU2Slave` per SSD component (instance names from the SSD;
several instances of one FMU coexist), captures each instance's log messages through the
FMI logger callback, sets the parameter values and runs the initialization. Leaving it
terminates and frees every instance and removes the extraction folders -- always, also
after a failure (``finally``).

The hot loop (:mod:`flexrobot.runner.algorithm`) calls the FMI functions through the raw
ctypes pointers in :attr:`Instance.fn` with pre-built value-reference arrays, which skips
fmpy's per-call Python wrapping; a status above ``fmi2Warning`` becomes
:class:`~flexrobot.errors.StepFailed` with the instance's last log message.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import tempfile
from collections import deque
from dataclasses import dataclass, field

from flexrobot.errors import StepFailed
from flexrobot.runner.structure import Component, SystemStructure

#: called as ``CALL_MONITOR(execution, instance, index)`` right after each FMU is loaded and
#: before ``fmi2Instantiate``, when set (the isolated ``run`` child sets it: it wraps the
#: instance's FMI functions to record the call in progress, :mod:`flexrobot.runner.isolation`)
CALL_MONITOR = None
#: when set, ``FMU_HOST(component, unzipdir, log)`` returns the object that stands in for fmpy's
#: ``FMU2Slave`` (``flexrobot run --isolate-fmus``: each FMU in its own worker process,
#: :mod:`flexrobot.runner.remote`)
FMU_HOST = None

STATUS = ["fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending"]


def status_name(code: int) -> str:
    """Return the FMI 2.0 name of a status code."""
    return STATUS[code] if 0 <= code < len(STATUS) else f"status {code}"


@dataclass
class Instance:
    """One instantiated FMU.

    Attributes
    ----------
    component : Component
        Its structure entry.
    slave : fmpy.fmi2.FMU2Slave
        The fmpy object.
    fn : dict
        Raw ctypes functions (``fmi2DoStep``, ``fmi2GetReal``, ...).
    handle : int
        The ``fmi2Component`` pointer.
    log : collections.deque
        The last log messages ``(status, category, message)``.
    """

    component: Component
    slave: object
    fn: dict
    handle: object
    log: deque = field(default_factory=lambda: deque(maxlen=20))
    initialized: bool = False
    worst: int = 0  # the worst status any call returned (decides what close() may still call)

    @property
    def name(self) -> str:
        return self.component.name

    def last_message(self) -> str:
        """The most relevant last log message (the last non-OK one, else the last one)."""
        for status, _cat, msg in reversed(self.log):
            if status >= 1:
                return msg
        return self.log[-1][2] if self.log else ""

    def check(self, status: int, what: str, t: float) -> None:
        """Raise StepFailed if ``status`` is worse than fmi2Warning."""
        if status > 1:
            self.worst = max(self.worst, status)
            raise StepFailed(self.name, t, f"{status_name(status)} from {what}", self.last_message())

    # slow, general accessors (initialization, strings)
    def set_value(self, var: str, value, t: float) -> None:
        v = self.component.fmu.variables[var]
        s = self.slave
        try:
            if v.type == "Real":
                s.setReal([v.vr], [float(value)])
            elif v.type in ("Integer", "Enumeration"):
                s.setInteger([v.vr], [int(value)])
            elif v.type == "Boolean":
                s.setBoolean([v.vr], [bool(value)])
            elif v.type == "String":
                s.setString([v.vr], [str(value)])
        except Exception as exc:  # fmpy raises FMICallException (a bare Exception subclass)
            raise StepFailed(self.name, t, f"setting {var}={value!r} failed ({exc})",
                             self.last_message()) from None


_FMPY_PRINT_LOGGER: list = []  # one permanent ctypes thunk of fmpy's printLogMessage


def _restore_fmpy_logger() -> None:
    """Point fmpy's native logger proxy back at a permanent Python logger.

    ``fmpy.logging.addLoggerProxy`` keeps ONE Python logger for the whole process, the last one
    registered, and every instance created with fmpy's default callbacks (``fmpy.simulate_fmu``,
    ``fmpy.ssp``) logs through it. An Execution registers its own; once it has freed its
    callbacks, a later fmpy-hosted FMU that logs (flexrobot's FMUs log warnings and errors
    whatever ``loggingOn`` says) would call a freed ctypes thunk: a segfault, seen when
    ``fmpy.ssp`` ran docking-case1 after a flexrobot run in one process.
    """
    try:
        from fmpy.fmi1 import printLogMessage
        from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.logging import addLoggerProxy
    except ImportError:  # pragma: no cover - no native proxy: nothing to restore
        return
    if not _FMPY_PRINT_LOGGER:
        _FMPY_PRINT_LOGGER.append(fmi2CallbackLoggerTYPE(printLogMessage))
    cb = fmi2CallbackFunctions()  # a fresh struct: the proxy keeps only the logger pointer
    cb.logger = _FMPY_PRINT_LOGGER[0]
    addLoggerProxy(ctypes.byref(cb))


class Execution:
    """Instantiate, initialize and (always) free the FMUs of a structure.

    Parameters
    ----------
    structure : SystemStructure
        The validated scene.

    Examples
    --------
    >>> with Execution(structure) as ex:          # doctest: +SKIP
    ...     ex.instances["gain"].slave.getReal([1])
    """

    def __init__(self, structure: SystemStructure):
        self.structure = structure
        self.instances: dict[str, Instance] = {}
        self._unzipdirs: dict[str, str] = {}
        self._callbacks = []  # keep ctypes callbacks alive
        self._logs: dict = {}  # instance name -> its recent log messages

    def __enter__(self) -> "Execution":
        try:
            self._instantiate()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _instantiate(self) -> None:
        from fmpy import extract
        from fmpy import calloc, free
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

        try:
            from fmpy.logging import addLoggerProxy
        except ImportError:  # pragma: no cover - older fmpy
            addLoggerProxy = None
        t0 = self.structure.start_time
        for comp in self.structure.components:
            key = str(comp.fmu.path)
            if key not in self._unzipdirs:
                # named with our pid: a later run removes it if this process dies (SIGKILL)
                self._unzipdirs[key] = extract(key, unzipdir=tempfile.mkdtemp(prefix=f"flexrobot-fmu-{os.getpid()}-"))
            log: deque = deque(maxlen=20)
            self._logs[comp.name] = log

            # fmpy's native logger proxy keeps ONE Python callback for the whole process (the
            # last one registered), so every instance's messages arrive at the same function:
            # route them by the instance name the FMU passes, not by closure.
            def logger(_env, inst, status, category, message, _logs=self._logs, _own=log):
                name = (inst or b"").decode("utf-8", "replace")
                _logs.get(name, _own).append((int(status), (category or b"").decode("utf-8", "replace"),
                                              (message or b"").decode("utf-8", "replace")))

            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(logger)
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            if addLoggerProxy is not None:
                addLoggerProxy(ctypes.byref(cb))
            self._callbacks.append(cb)
            try:
                if FMU_HOST is not None:
                    slave = FMU_HOST(comp, self._unzipdirs[key], log)
                else:
                    slave = FMU2Slave(guid=comp.fmu.guid, unzipDirectory=self._unzipdirs[key],
                                      modelIdentifier=comp.fmu.model_identifier, instanceName=comp.name)
            except StepFailed:
                raise
            except Exception as exc:  # fmpy: bare Exception when the binary cannot be loaded
                raise StepFailed(comp.name, t0, f"loading the FMU binary failed ({exc})") from None
            inst = Instance(comp, slave, dict(slave._functions), None, log)
            if CALL_MONITOR is not None:
                CALL_MONITOR(self, inst, len(self.instances))
            try:
                slave.instantiate(callbacks=cb, loggingOn=True)
            except Exception as exc:
                slave.freeLibrary()
                raise StepFailed(comp.name, t0, f"fmi2Instantiate failed ({exc})",
                                 inst.last_message()) from None
            inst.handle = slave.component
            self.instances[comp.name] = inst

    def initialize(self, connections_pass=None) -> None:
        """Set up the experiment, set parameters and run the initialization mode.

        Parameters
        ----------
        connections_pass : callable, optional
            Called ``len(components)`` times while every FMU is in initialization mode, to
            propagate initial values along the connections (libcosim does the same).
        """
        s = self.structure
        for inst in self.instances.values():
            fn = inst.fn
            inst.check(fn["fmi2SetupExperiment"](inst.handle, 0, 0.0, s.start_time, 1, s.stop_time),
                       "fmi2SetupExperiment", s.start_time)
            for var, value in inst.component.parameters.items():
                inst.set_value(var, value, s.start_time)
        for inst in self.instances.values():
            inst.check(inst.fn["fmi2EnterInitializationMode"](inst.handle),
                       "fmi2EnterInitializationMode", s.start_time)
            inst.initialized = True
        if connections_pass is not None:
            for _ in range(len(self.instances)):
                connections_pass()
        for inst in self.instances.values():
            inst.check(inst.fn["fmi2ExitInitializationMode"](inst.handle),
                       "fmi2ExitInitializationMode", s.start_time)

    def close(self) -> None:
        """Terminate and free every instance, remove extracted FMUs (idempotent).

        Follows the FMI 2.0 state machine (section 2.1.3): after ``fmi2Error`` an instance may
        only be freed or reset, so it is freed without ``fmi2Terminate``; after ``fmi2Fatal``
        "it is not possible to call any other function for any of the FMU instances", so no
        instance of that FMU is terminated or freed, and its library stays loaded until the
        process ends. (pythonfmu 0.7 already released its Python objects when it returned
        ``fmi2Fatal``; freeing the instance would release them again and corrupt the heap.)
        """
        fatal = {str(i.component.fmu.path) for i in self.instances.values() if i.worst >= 4}
        hosted = [i.slave for i in self.instances.values() if hasattr(i.slave, "shutdown")]
        try:
            for inst in list(self.instances.values())[::-1]:
                if str(inst.component.fmu.path) in fatal:
                    continue
                try:
                    if inst.initialized and inst.worst < 3:
                        inst.fn["fmi2Terminate"](inst.handle)
                finally:
                    try:
                        inst.slave.freeInstance()
                    except Exception:  # noqa: BLE001 - freeing must continue for the others
                        pass
        finally:
            for slave in hosted:  # --isolate-fmus: every worker process ends with the run
                slave.shutdown()
        self.instances.clear()
        for d in self._unzipdirs.values():
            shutil.rmtree(d, ignore_errors=True)
        self._unzipdirs.clear()
        if self._callbacks:
            _restore_fmpy_logger()
        self._callbacks.clear()
