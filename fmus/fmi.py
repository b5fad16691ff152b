"""Adapter base for flexrobot's FMI 2.0 co-simulation FMUs (over ``pythonfmu.Fmi2Slave``).

An adapter is a thin class: it declares its ports in one table (:meth:`FlexrobotSlave.ports`)
and overrides a few private hooks. The base class does everything that is the same for
every FMU:

- registers the ports (scalars, and vectors as ``q[1]``, ``q[2]``, ... stored in numpy arrays);
- writes a model description that passes ``fmpy validate`` (explicit variability,
  ``ModelStructure/InitialUnknowns``, the FMU's variant name as ``modelName``);
- checks before every step (finite Real inputs, time and step size finite, the step size
  against a declared sampling period, the tick ``k = round(t / T)``), then calls the hook
  :meth:`FlexrobotSlave._do_step`;
- defers heavy set-up to :meth:`FlexrobotSlave._initialize`, called from
  ``exit_initialization_mode`` (pythonfmu instantiates the class at build time to write
  ``modelDescription.xml``, so ``__init__`` must stay cheap);
- snapshots the FMU state *including hidden state* (:meth:`_get_extra_state` /
  :meth:`_set_extra_state`), JSON-serializable and bit-exact;
- guards every entry point that pythonfmu's C++ wrapper calls, so that no Python exception
  ever reaches it.

How pythonfmu 0.7.0 maps Python to FMI (measured with fmpy 0.3.32)
--------------------------------------------------------------------
- ``do_step`` returning True gives fmi2OK; returning False gives **fmi2Discard**, whatever
  status was logged. There is no way to return fmi2Warning or fmi2Error from Python.
- An exception escaping any method gives **fmi2Fatal**, and the wrapper's
  ``handle_py_exception`` then releases (``Py_XDECREF``) the instance, its class and its log
  queue while the host still holds the component: later calls and ``fmi2FreeInstance`` act on
  released objects. This base therefore never lets an exception escape.
- ``self.log(msg, status)`` queues a message; the wrapper forwards the queue to the host's
  logger callback (category ``logStatusError`` etc.) after each call. ``fmi2SetDebugLogging``
  is ignored, so this base logs only failures, never per step.
- ``fmi2GetFMUstate`` keeps the object returned by ``_get_fmu_state`` (no copy), and
  serialization is ``json.dumps`` of it: the state must be a fresh, JSON-compatible object.

Failure policy (what a host sees)
---------------------------------
- *Error class* (NaN/Inf input or parameter, step size off the declared period, heavy
  initialization failed, an unexpected exception): the message is logged with status
  fmi2Error and ``do_step`` returns False, i.e. the host sees **fmi2Discard with an
  fmi2Error log message** (pythonfmu 0.7 cannot return fmi2Error). Parameter and
  initialization failures latch: every later ``do_step`` is refused with the same message.
- *Discard class* (the hook returns False or raises
  :class:`flexrobot.errors.IntegrationFailed`, e.g. a non-finite state or a solver failure):
  logged with status fmi2Discard; the master may roll back with get/set FMU state.
- Every message states the instance, the time and the cause, e.g.
  ``"plant: t = 1.23 s: input 'Fx1' = nan is not finite"``.

Ports table
-----------
``ports()`` returns a sequence of :class:`Port`::

    Port("F", "input", description="external force on the mass, inertial x axis, N")
    Port("x", "output", size=3, description=("position", ...))   # -> x[1], x[2], x[3]
    Port("method", "parameter", type="String", start="RK45", description="...")

The attribute holding a port's value is the port's name (``self.F``, ``self.x`` — a numpy
array for a vector). Names must be Python identifiers (no ``.``: pythonfmu would treat it as
attribute nesting).
"""

from __future__ import annotations

import json
import math
import re
import traceback
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping, Sequence
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from .errors import FlexrobotError, IntegrationFailed, InvalidParameter, NonFiniteInput

__all__ = ["Port", "FlexrobotSlave", "instantiate", "ports_from_names", "STEP_REL_TOL"]

#: relative tolerance used when comparing a step size or a time with a sampling period
STEP_REL_TOL = 1e-9

_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_CAUSALITIES = {"input", "output", "parameter", "local"}
_VARIABILITIES = {"constant", "fixed", "tunable", "discrete", "continuous"}
_PY = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
_DTYPE = {"Real": np.float64, "Integer": np.int64, "Boolean": np.bool_}
_DEFAULT_START = {"Real": 0.0, "Integer": 0, "Boolean": False, "String": ""}


@dataclass(frozen=True)
class Port:
    """One row of an adapter's port table.

    Parameters
    ----------
    name : str
        Base name; a Python identifier. A vector port of size n is exposed as
        ``name[1]`` ... ``name[n]`` (structured naming convention).
    causality : {"input", "output", "parameter", "local"}
    type : {"Real", "Integer", "Boolean", "String"}
    start : scalar or sequence, optional
        Start value (per element for a vector). Default 0 / False / "".
    size : int or None
        None for a scalar, otherwise the vector length (>= 0).
    description : str or sequence of str
        Meaning, frame and unit. For a vector either one string (the element index is
        appended) or one string per element.
    variability : str, optional
        Default: parameter -> "fixed"; Real input/output/local -> "continuous";
        other types -> "discrete".
    """

    name: str
    causality: str
    type: str = "Real"
    start: Any = None
    size: int | None = None
    description: str | Sequence[str] = ""
    variability: str | None = None

    def __post_init__(self):
        if not _NAME_RE.match(self.name):
            raise InvalidParameter("name", self.name, "port names must be Python identifiers", "Port")
        if self.causality not in _CAUSALITIES:
            raise InvalidParameter("causality", self.causality, f"expected one of {sorted(_CAUSALITIES)}",
                                   f"Port {self.name!r}")
        if self.type not in _TYPES:
            raise InvalidParameter("type", self.type, f"expected one of {sorted(_TYPES)}", f"Port {self.name!r}")
        if self.variability is not None and self.variability not in _VARIABILITIES:
            raise InvalidParameter("variability", self.variability, f"expected one of {sorted(_VARIABILITIES)}",
                                   f"Port {self.name!r}")
        if self.size is not None and (int(self.size) != self.size or self.size < 0):
            raise InvalidParameter("size", self.size, "must be a non-negative integer or None", f"Port {self.name!r}")
        if self.size is not None and self.type == "String":
            raise InvalidParameter("size", self.size, "String vectors are not supported", f"Port {self.name!r}")
        if (self.size is not None and not isinstance(self.description, str)
                and len(self.description) != self.size):
            raise InvalidParameter("description", len(self.description),
                                   f"needs one entry per element ({self.size})", f"Port {self.name!r}")

    @property
    def resolved_variability(self) -> str:
        if self.variability is not None:
            return self.variability
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.type == "Real" else "discrete"

    def element_names(self) -> list[str]:
        """FMI variable names of this port, in value-reference order."""
        if self.size is None:
            return [self.name]
        return [f"{self.name}[{i}]" for i in range(1, self.size + 1)]

    def element_descriptions(self) -> list[str]:
        if self.size is None:
            return [str(self.description)]
        if isinstance(self.description, str):
            return [f"{self.description} (element {i})" if self.description else f"element {i}"
                    for i in range(1, self.size + 1)]
        return [str(d) for d in self.description]

    def initial_value(self):
        """The storage value: a python scalar, or a fresh numpy array for a vector."""
        default = _DEFAULT_START[self.type]
        if self.size is None:
            return _PY[self.type](default if self.start is None else self.start)
        if self.start is None:
            return np.full(self.size, default, dtype=_DTYPE[self.type])
        arr = np.array(self.start, dtype=_DTYPE[self.type]).reshape(-1)
        if arr.size == 1 and self.size != 1:
            arr = np.full(self.size, arr[0], dtype=_DTYPE[self.type])
        if arr.size != self.size:
            raise InvalidParameter("start", list(arr), f"needs {self.size} elements", f"Port {self.name!r}")
        return arr


def _xml_value(kind: str, value) -> str:
    if kind == "Real":
        value = float(value)
        if math.isfinite(value):
            return repr(value)  # shortest round-trip form
        return "NaN" if math.isnan(value) else ("INF" if value > 0 else "-INF")  # xs:double spelling
    if kind == "Boolean":
        return "true" if value else "false"
    if kind == "Integer":
        return str(int(value))
    return str(value)


def _jsonable(value):
    """A JSON-compatible deep copy of a port value or extra state (floats stay bit-exact)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


class FlexrobotSlave(Fmi2Slave):
    """Base class of every flexrobot FMU adapter (FMI 2.0 co-simulation, via pythonfmu).

    Subclasses override :meth:`ports` (the table) and :meth:`_do_step`; optionally
    :meth:`resolve_constants` (build time), :meth:`_initialize` (heavy set-up),
    :meth:`_get_extra_state` / :meth:`_set_extra_state` (hidden state) and
    :meth:`_check_parameters`.

    Class attributes
    ----------------
    CONSTANTS : dict
        Build-time constants (fixed structure: preset, number of modes, ...). The build
        system writes them, resolved, into the generated FMU script.
    FMU_NAME : str or None
        The FMU's variant name, written as ``modelName`` (e.g.
        ``plant_lim1992_n5_quasi-comparison``). The ``modelIdentifier`` stays the class name.
    PERIOD_PORT : str or None
        Name of a Real parameter holding the sampling period T in seconds. If set, every
        communication step must satisfy h == T (or an integer multiple if
        ``ALLOW_PERIOD_MULTIPLES``) and t must lie on the grid k*T; ``self.tick`` is
        ``round(t / T)`` and ``self.step_ticks`` is ``round(h / T)``.
    """

    CONSTANTS: ClassVar[dict] = {}
    FMU_NAME: ClassVar[str | None] = None
    FMU_DESCRIPTION: ClassVar[str | None] = None
    PERIOD_PORT: ClassVar[str | None] = None
    ALLOW_PERIOD_MULTIPLES: ClassVar[bool] = False
    author = "flexrobot"

    # ------------------------------------------------------------------ construction
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.constants: dict = dict(self.CONSTANTS)
        self.description = self.FMU_DESCRIPTION or (type(self).__doc__ or "").strip().split("\n")[0] or None
        self.start_time = 0.0
        self.time: float | None = None
        self.tick: int | None = None
        self.step_ticks: int | None = None
        self._initialized = False
        self._failure: str | None = None
        self._ports: list[Port] = list(self.ports())
        self._port_by_name: dict[str, Port] = {}
        self._getters: dict[str, dict[int, Any]] = {t: {} for t in _TYPES}
        self._setters: dict[str, dict[int, Any]] = {t: {} for t in _TYPES}
        for port in self._ports:
            if port.name in self._port_by_name:
                raise InvalidParameter("name", port.name, "duplicate port", type(self).__name__)
            self._port_by_name[port.name] = port
            setattr(self, port.name, port.initial_value())
            self._register_port(port)

    @classmethod
    def resolve_constants(cls, constants: Mapping[str, Any]) -> dict:
        """Build time: validate and complete the constants (may precompute port data).

        The result must be JSON-serializable; it becomes ``CONSTANTS`` of the built class.
        """
        return dict(constants)

    def ports(self) -> Sequence[Port]:
        """The port table (may depend on ``self.constants``). Override."""
        return ()

    def _register_port(self, port: Port) -> None:
        cls = _TYPES[port.type]
        variability = getattr(Fmi2Variability, port.resolved_variability)
        causality = getattr(Fmi2Causality, port.causality)
        initial = None
        if port.causality == "local":
            initial = Fmi2Initial.calculated
        conv = _PY[port.type]
        for i, (vname, desc) in enumerate(zip(port.element_names(), port.element_descriptions())):
            if port.size is None:
                getter = (lambda a=port.name: getattr(self, a))
                setter = (lambda v, a=port.name, c=conv: setattr(self, a, c(v)))
            else:
                getter = (lambda a=port.name, i=i: getattr(self, a)[i])
                setter = (lambda v, a=port.name, i=i: getattr(self, a).__setitem__(i, v))
            var = cls(vname, causality=causality, variability=variability, initial=initial,
                      description=desc or None, getter=getter, setter=setter)
            self.register_variable(var, nested=False)
            self._getters[port.type][var.value_reference] = getter
            self._setters[port.type][var.value_reference] = setter

    # ------------------------------------------------------------------ model description
    def to_xml(self, model_options: Mapping[str, str] | None = None) -> Element:
        """pythonfmu's model description, completed so that ``fmpy validate`` finds nothing.

        Adds explicit variability (String outputs need ``discrete``), removes start values
        of calculated variables, writes ``ModelStructure/InitialUnknowns`` (every output and
        calculated local is an initial unknown, depending on all knowns) and sets
        ``modelName`` to :attr:`FMU_NAME`.
        """
        root = super().to_xml(dict(model_options or {}))
        if self.FMU_NAME:
            root.set("modelName", self.FMU_NAME)
        variables = root.find("ModelVariables")
        starts = {}
        for port in self._ports:
            start = port.initial_value()
            values = [start] if port.size is None else list(start)
            for vname, value in zip(port.element_names(), values):
                starts[vname] = _xml_value(port.type, value)
        output_indices = []
        for index, sv in enumerate(variables.findall("ScalarVariable"), start=1):
            if sv.get("causality") == "output":
                output_indices.append(index)
            for child in sv:
                if "start" in child.attrib:
                    if sv.get("causality") == "output":  # initial="calculated": no start value
                        del child.attrib["start"]
                    else:  # the table's start, written round-trip exact (pythonfmu uses %.16g)
                        child.set("start", starts[sv.get("name")])
        structure = root.find("ModelStructure")
        for old in structure.findall("InitialUnknowns"):
            structure.remove(old)
        if output_indices:
            iu = SubElement(structure, "InitialUnknowns")
            for index in output_indices:
                SubElement(iu, "Unknown", attrib={"index": str(index)})
        return root

    # ------------------------------------------------------------------ logging helpers
    def _where(self, t: float | None = None) -> str:
        t = self.time if t is None else t
        return f"{self.instance_name}: t = {t:.9g} s" if t is not None else f"{self.instance_name}"

    def log_error(self, message: str) -> None:
        self.log(message, Fmi2Status.error)

    def log_discard(self, message: str) -> None:
        self.log(message, Fmi2Status.discard)

    def log_warning(self, message: str) -> None:
        self.log(message, Fmi2Status.warning)

    def _latch(self, message: str) -> None:
        """Record an error-class failure: every later step is refused with this message."""
        if self._failure is None:
            self._failure = message
        self.log_error(message)

    @property
    def failure(self) -> str | None:
        """The latched error message, or None."""
        return self._failure

    # ------------------------------------------------------------------ hooks
    def _check_parameters(self) -> None:
        """Raise :class:`~flexrobot.errors.FlexrobotError` on an invalid parameter.

        The default checks that every Real parameter is finite.
        """
        for port in self._ports:
            if port.causality == "parameter" and port.type == "Real":
                values = np.atleast_1d(getattr(self, port.name))
                bad = np.flatnonzero(~np.isfinite(values))
                if bad.size:
                    name = port.element_names()[int(bad[0])]
                    raise NonFiniteInput(f"parameter {name!r} = {float(values[bad[0]])!r} is not finite")

    def _initialize(self) -> None:
        """Heavy set-up (model construction, initial outputs). Called once parameters are final."""

    def _do_step(self, t: float, h: float) -> bool:
        """Advance from t to t + h. Return False (after :meth:`log_discard`) to discard."""
        raise NotImplementedError

    def _get_extra_state(self):
        """Hidden state (not in any port) needed to resume bit for bit; JSON-compatible."""
        return None

    def _set_extra_state(self, state) -> None:
        """Restore what :meth:`_get_extra_state` returned."""

    # ------------------------------------------------------------------ FMI entry points
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None):
        try:
            self.start_time = float(start_time)
        except (TypeError, ValueError) as exc:
            self._latch(f"{self.instance_name}: bad start time {start_time!r}: {exc}")

    def enter_initialization_mode(self):
        pass

    def exit_initialization_mode(self):
        if self._initialized:
            return
        self.time = self.start_time
        try:
            self._check_parameters()
            self._initialize()
            self._initialized = True
        except FlexrobotError as exc:
            self._latch(f"{self._where()}: initialization failed: {exc}")
        except Exception as exc:  # noqa: BLE001 -- FMI boundary: an escaping exception is fmi2Fatal
            self._latch(f"{self._where()}: initialization failed: {type(exc).__name__}: {exc}\n"
                        f"{traceback.format_exc(limit=6)}")

    def _nonfinite_input(self) -> str | None:
        for port in self._ports:
            if port.causality == "input" and port.type == "Real":
                values = np.atleast_1d(getattr(self, port.name))
                if not np.all(np.isfinite(values)):
                    i = int(np.flatnonzero(~np.isfinite(values))[0])
                    return f"input {port.element_names()[i]!r} = {float(values[i])!r} is not finite"
        return None

    def _check_period(self, t: float, h: float) -> str | None:
        if self.PERIOD_PORT is None:
            return None
        T = float(getattr(self, self.PERIOD_PORT))
        if not (math.isfinite(T) and T > 0.0):
            return f"parameter {self.PERIOD_PORT!r} = {T!r} must be finite and > 0"
        n = round(h / T)
        if n < 1 or abs(h - n * T) > STEP_REL_TOL * n * T:
            return f"communication step size h = {h!r} s does not match {self.PERIOD_PORT} = {T!r} s"
        if n != 1 and not self.ALLOW_PERIOD_MULTIPLES:
            return (f"communication step size h = {h!r} s is {n} periods; this FMU needs one step per "
                    f"period {self.PERIOD_PORT} = {T!r} s")
        k = round(t / T)
        if abs(t - k * T) > STEP_REL_TOL * max(1, abs(k)) * T:
            return f"time t = {t!r} s is not on the sampling grid k*{T!r} s"
        self.tick, self.step_ticks = int(k), int(n)
        return None

    def do_step(self, current_time: float, step_size: float) -> bool:
        """Check, then call :meth:`_do_step`. Never raises (see the module docstring)."""
        t, h = float(current_time), float(step_size)
        try:
            if self._failure is not None:
                self.log_error(f"{self._where(t)}: step refused, the instance failed earlier: {self._failure}")
                return False
            if not self._initialized:
                self.log_error(f"{self._where(t)}: do_step called before exit_initialization_mode")
                return False
            if not (math.isfinite(t) and math.isfinite(h) and h > 0.0):
                self.log_error(f"{self._where(t)}: invalid communication step t = {t!r}, h = {h!r}")
                return False
            problem = self._check_period(t, h) or self._nonfinite_input()
            if problem:
                self.log_error(f"{self._where(t)}: {problem}")
                return False
            ok = bool(self._do_step(t, h))
            if ok:
                self.time = t + h
            return ok
        except IntegrationFailed as exc:
            self.log_discard(f"{self._where(t)}: step to {t + h:.9g} s discarded: {exc}")
            return False
        except FlexrobotError as exc:
            self.log_error(f"{self._where(t)}: step to {t + h:.9g} s failed: {exc}")
            return False
        except Exception as exc:  # noqa: BLE001 -- FMI boundary: an escaping exception is fmi2Fatal
            self._latch(f"{self._where(t)}: unexpected {type(exc).__name__} in do_step: {exc}\n"
                        f"{traceback.format_exc(limit=6)}")
            return False

    def terminate(self):
        pass

    # --- getters / setters: type-checked by value reference, never raising
    def _get(self, kind: str, vrs, default):
        getters = self._getters[kind]
        conv = _PY[kind]
        try:
            return [conv(getters[vr]()) for vr in vrs]
        except Exception as exc:  # noqa: BLE001 -- FMI boundary
            out = []
            for vr in vrs:
                try:
                    out.append(conv(getters[vr]()))
                except Exception:  # noqa: BLE001
                    out.append(default)
            self.log_error(f"{self.instance_name}: get{kind} failed for value references {list(vrs)}: "
                           f"{type(exc).__name__}: {exc}")
            return out

    def _set(self, kind: str, vrs, values) -> None:
        setters = self._setters[kind]
        conv = _PY[kind]
        for vr, value in zip(vrs, values):
            try:
                setters[vr](conv(value))
            except Exception as exc:  # noqa: BLE001 -- FMI boundary
                self.log_error(f"{self.instance_name}: set{kind} of value reference {vr} to {value!r} "
                               f"failed: {type(exc).__name__}: {exc}")

    def get_real(self, vrs):
        return self._get("Real", vrs, math.nan)

    def get_integer(self, vrs):
        return self._get("Integer", vrs, 0)

    def get_boolean(self, vrs):
        return self._get("Boolean", vrs, False)

    def get_string(self, vrs):
        return self._get("String", vrs, "")

    def set_real(self, vrs, values):
        self._set("Real", vrs, values)

    def set_integer(self, vrs, values):
        self._set("Integer", vrs, values)

    def set_boolean(self, vrs, values):
        self._set("Boolean", vrs, values)

    def set_string(self, vrs, values):
        self._set("String", vrs, values)

    # --- FMU state
    def _get_fmu_state(self):
        """A fresh JSON-compatible snapshot: all port values, base state and hidden state."""
        try:
            return {
                "ports": {p.name: _jsonable(getattr(self, p.name)) for p in self._ports},
                "base": {"initialized": self._initialized, "failure": self._failure,
                         "time": self.time, "start_time": self.start_time,
                         "tick": self.tick, "step_ticks": self.step_ticks},
                "extra": _jsonable(self._get_extra_state()) if self._initialized else None,
            }
        except Exception as exc:  # noqa: BLE001 -- FMI boundary
            self._latch(f"{self._where()}: get FMU state failed: {type(exc).__name__}: {exc}")
            return {"invalid": True}

    def _set_fmu_state(self, state):
        try:
            if not isinstance(state, dict) or state.get("invalid") or "ports" not in state:
                raise ValueError("not a state of this FMU")
            for port in self._ports:
                value = state["ports"][port.name]
                if port.size is None:
                    setattr(self, port.name, _PY[port.type](value))
                else:
                    setattr(self, port.name, np.array(value, dtype=_DTYPE[port.type]))
            base = state["base"]
            if base["initialized"] and not self._initialized:
                self._check_parameters()
                self._initialize()
            self._initialized = bool(base["initialized"])
            self._failure = base["failure"]
            self.time, self.start_time = base["time"], base["start_time"]
            self.tick, self.step_ticks = base["tick"], base["step_ticks"]
            if self._initialized:
                self._set_extra_state(state["extra"])
        except Exception as exc:  # noqa: BLE001 -- FMI boundary
            self._latch(f"{self._where()}: set FMU state failed: {type(exc).__name__}: {exc}")

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return json.dumps(state, allow_nan=True).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        return json.loads(state.decode("utf-8"))


_ELEMENT_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\[([0-9]+)\]$")


def ports_from_names(names: Sequence[str], causality: str, descriptions: Sequence[str] | None = None,
                     type: str = "Real", start=None) -> list[Port]:
    """Ports for a list of FMI names, grouping runs ``a[1]``, ``a[2]``, ... into vector ports.

    ``names`` keep their order: ``["Fx", "M0", "tau1[1]", "tau1[2]"]`` gives scalar ports
    ``Fx``, ``M0`` and a vector port ``tau1`` of size 2. ``descriptions`` has one entry per name.
    """
    descriptions = list(descriptions) if descriptions is not None else [""] * len(names)
    if len(descriptions) != len(names):
        raise InvalidParameter("descriptions", len(descriptions), f"need one per name ({len(names)})",
                               "ports_from_names")
    ports: list[Port] = []
    i = 0
    while i < len(names):
        m = _ELEMENT_RE.match(names[i])
        if m is None:
            ports.append(Port(names[i], causality, type=type, start=start, description=descriptions[i]))
            i += 1
            continue
        base, j = m.group(1), i
        while j < len(names) and (mm := _ELEMENT_RE.match(names[j])) and mm.group(1) == base \
                and int(mm.group(2)) == j - i + 1:
            j += 1
        if int(m.group(2)) != 1:
            raise InvalidParameter("names", names[i], "vector elements must start at [1] and be consecutive",
                                   "ports_from_names")
        ports.append(Port(base, causality, type=type, start=start, size=j - i, description=descriptions[i:j]))
        i = j
    return ports


def instantiate(adapter: type[FlexrobotSlave], constants: Mapping[str, Any] | None = None,
                instance_name: str = "test", **kwargs) -> FlexrobotSlave:
    """Instantiate an adapter directly (no FMU), with constants resolved as the build does.

    Used by tests: ``s = instantiate(PlantFmu, {"preset": "lim1992", "modes": 5, ...})``.
    """
    resolved = adapter.resolve_constants(dict(constants or {}))
    sub = type(adapter.__name__ + "Direct", (adapter,), {"CONSTANTS": resolved})
    return sub(instance_name=instance_name, **kwargs)
