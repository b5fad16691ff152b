"""Structure: parse and validate an SSD into frozen plain data.

:func:`load_structure` reads a scene with :func:`fmpy.ssp.ssd.read_ssd` (with its XML schema),
then checks everything the schema cannot and raises one
:class:`~flexrobot.errors.InvalidSystemStructure` listing **every** problem:

- each component's FMU exists and is FMI 2.0 co-simulation;
- each connector maps to a variable of the right type and causality;
- each connection's ends exist (only component-to-component connections), are an output
  and an input of the same type, and no input has two sources; every declared input is
  connected (our SSP dialect, see ``docs/ssp-dialect.md``);
- parameter values name settable variables, have the right type and are finite;
- the base step, stop time and step-size hints are consistent (integer decimation), and
  ``flexrobot:Decimation publish=`` is ``end`` or ``start``;
- the step order and ``--replace`` / ``--set`` name existing components and variables.

Connected components that both carry a ``model_signature`` parameter must agree, else
:class:`~flexrobot.errors.SignatureMismatch`. A signature may end with a declared *fidelity*
part, ``<identity> | fidelity: <text>`` (:data:`FIDELITY_MARK`): only the identities are
compared, so a higher-fidelity model of the same system can replace the nominal one behind
components built for it (:func:`signature_identity`).

Phases
------
:func:`load_structure` runs, each producing frozen plain data:

1. :func:`parse_scene` -- the SSD as written (:class:`ParsedScene`; no FMU read);
2. :func:`validate_scene` -- FMUs found and read, connectors, connections, timing, rates,
   order, metrics hook checked (:class:`ValidatedScene`, with its problems);
3. :func:`resolve_parameters` -- values in rising precedence, typed and checked
   (:class:`ResolvedParameters`, with its problems);

then raises one :class:`~flexrobot.errors.InvalidSystemStructure` with the problems of 2 and 3,
runs :func:`check_signatures` and assembles the :class:`SystemStructure`.

Parameter precedence (rising)
-----------------------------
1. FMU start values (left untouched: nothing is set);
2. the SSD's ParameterBindings, inline or external ``.ssv`` -- on a component, names are the
   component's variable names (after the binding's ``prefix``); on the system, names are
   ``<instance>.<variable>``;
3. the named parameter set (``--parameter-set NAME``: ``<root>/NAME.ssv`` or the ``.ssv`` of
   the scene folder whose ``ssv:ParameterSet name`` is NAME; names ``<instance>.<variable>``);
4. ``--set comp.var=value`` overrides.
"""

from __future__ import annotations

import fnmatch
import io
import logging
import math
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Callable, Mapping, Sequence

from lxml import etree

from flexrobot.errors import AlgebraicLoop, InvalidSystemStructure, SignatureMismatch
from flexrobot.runner.scenes import SceneRef

NS = {
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
#: annotation type of the Open Simulation Platform (libcosim) annotations
OSP_ANNOTATION = "com.opensimulationplatform"
#: annotation type of our own annotations (``flexrobot:StepOrder``, ``flexrobot:Metrics``, ...)
FLEXROBOT_ANNOTATION = "org.flexrobot"
#: namespace URI bound to the ``flexrobot:`` prefix in our SSDs
FLEXROBOT_NS = "urn:flexrobot:ssp:1"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"

_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")

#: ``resolver(source, root) -> Path | None`` finds the FMU file of a component's ``source``
Resolver = Callable[[str, Path], "Path | None"]


# --------------------------------------------------------------------------- data
@dataclass(frozen=True)
class VariableInfo:
    """One FMU variable (from ``modelDescription.xml``)."""

    name: str
    vr: int
    type: str
    causality: str
    variability: str
    start: str | None = None
    #: outputs: the inputs it depends on at the same communication point (ModelStructure
    #: ``dependencies``); None when the FMU does not say, which FMI 2.0 reads as "all inputs"
    dependencies: tuple[str, ...] | None = None


@dataclass(frozen=True)
class FmuInfo:
    """What the runner needs of one FMU file."""

    path: Path
    guid: str
    model_identifier: str
    variables: Mapping[str, VariableInfo]
    description: str = ""


@dataclass(frozen=True)
class Component:
    """A component (FMU instance) of the system.

    Attributes
    ----------
    name : str
        Instance name (from the SSD).
    source : str
        ``source`` attribute in the SSD (``resources/<name>.fmu``).
    fmu : FmuInfo
        The resolved FMU.
    decimation : int
        Communication step = ``decimation * base_step``.
    publish : {"end", "start"}
        When a decimated component's outputs are published (``flexrobot:Decimation
        publish=``): ``"end"`` (default, libcosim) when its step ends, ``"start"`` right after
        its step starts (only right for a discrete-time component, whose outputs hold over the
        step); see :mod:`flexrobot.runner.algorithm`.
    connectors : tuple of (name, kind)
        Declared connectors.
    parameters : Mapping[str, object]
        Values to set before initialization (variable -> typed value).
    origins : Mapping[str, str]
        Where each value came from (``ssd``, ``parameter set X``, ``--set``).
    """

    name: str
    source: str
    fmu: FmuInfo
    decimation: int
    connectors: tuple[tuple[str, str], ...]
    parameters: Mapping[str, object] = field(default_factory=lambda: MappingProxyType({}))
    origins: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))
    publish: str = "end"


#: values of ``flexrobot:Decimation publish=``
PUBLISH = ("end", "start")


@dataclass(frozen=True)
class Connection:
    """``end.end_var := factor * start.start_var + offset``."""

    start: str
    start_var: str
    end: str
    end_var: str
    type: str = "Real"
    factor: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class MetricsHook:
    """A scene's post-processing entry point (``flexrobot:Metrics``).

    ``module.function(result)`` receives the :class:`~flexrobot.runner.results.Result` and
    returns a JSON-able dict. ``record`` patterns are added to the default CSV selection.
    """

    module: str
    function: str
    record: tuple[str, ...] = ()


@dataclass(frozen=True)
class SystemStructure:
    """A validated scene: frozen plain data, no FMU loaded.

    Attributes
    ----------
    name : str
        The scene's name (as ``flexrobot scenes`` lists it).
    description : str
        The SSD system's description.
    ssd : pathlib.Path
        The system structure file.
    root : pathlib.Path
        The scene folder (FMU sources and ``.ssv`` files are relative to it).
    components : tuple of Component
        The components in SSD order, with resolved FMUs and parameters.
    connections : tuple of Connection
        The validated connections.
    start_time, stop_time : float
        Start and stop time of the run, s.
    base_step : float
        The base (communication) step, s; a component steps every ``decimation`` base steps.
    order : tuple of str
        The Gauss--Seidel stepping order of the component names.
    metrics : MetricsHook, optional
        The scene's post-processing hook (``flexrobot:Metrics``), or None.
    parameter_set : str, optional
        The named parameter set applied, or None.
    order_origin : {"--order", "flexrobot:StepOrder", None}
        Where ``order`` came from: an explicit order (the zero-delay override: every transfer at
        once, master-specific) or None (derived from the FMUs' declared dependencies: only
        direct feedthrough is transferred within a macro step).
    """

    name: str
    description: str
    ssd: Path
    root: Path
    components: tuple[Component, ...]
    connections: tuple[Connection, ...]
    start_time: float
    stop_time: float
    base_step: float
    order: tuple[str, ...]
    metrics: MetricsHook | None = None
    parameter_set: str | None = None
    #: where ``order`` came from: "--order", "flexrobot:StepOrder" (the zero-delay override:
    #: every transfer at once, master-specific) or None (derived from the FMUs' dependencies:
    #: only direct feedthrough is transferred within a macro step)
    order_origin: str | None = None

    def feedthrough(self, con: "Connection") -> bool:
        """True if ``con``'s source output depends on the source's inputs at the same
        communication point (no ``dependencies`` attribute counts as feedthrough)."""
        v = self.component(con.start).fmu.variables[con.start_var]
        return v.dependencies is None or len(v.dependencies) > 0

    @property
    def n_steps(self) -> int:
        """Number of base steps from start to stop."""
        return int(round((self.stop_time - self.start_time) / self.base_step))

    def component(self, name: str) -> Component:
        """Return the component called ``name``."""
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(name)


# --------------------------------------------------------------------------- resolvers
def derived_order(names: Sequence[str], connections, fmus, src: str = "") -> tuple[str, ...]:
    """The Gauss--Seidel order implied by the FMUs' ``ModelStructure`` dependencies.

    An edge a -> b for every connection from an output of ``a`` that *declares* dependencies on
    inputs at the same communication point. A topological order of those edges, ties in SSD
    order. An output without a ``dependencies`` attribute (FMI 2.0: "depends on every input")
    adds no edge: its component keeps its SSD place and the connection is still transferred at
    once (:meth:`SystemStructure.feedthrough`), as before dependencies were read. Connections
    from outputs with ``dependencies=""`` are consumed in the next macro step.

    Raises
    ------
    AlgebraicLoop
        The feedthrough edges form a cycle; the message names its components.
    """
    succ: dict[str, list[str]] = {n: [] for n in names}
    indeg = {n: 0 for n in names}
    for con in connections:
        v = fmus[con.start].variables.get(con.start_var)
        if v is None or not v.dependencies:   # None (undeclared) or () (computed in fmi2DoStep)
            continue
        if con.end not in succ[con.start]:
            succ[con.start].append(con.end)
            indeg[con.end] += 1
    order, ready = [], [n for n in names if indeg[n] == 0]
    while ready:
        n = ready.pop(0)
        order.append(n)
        for m in succ[n]:
            indeg[m] -= 1
            if indeg[m] == 0:
                ready.append(m)
                ready.sort(key=list(names).index)
    if len(order) < len(names):
        left = [n for n in names if n not in order]
        # one cycle among the rest: walk successors inside ``left`` until a repeat
        cur, path = left[0], []
        while cur not in path:
            path.append(cur)
            cur = next(m for m in succ[cur] if m in left)
        loop = path[path.index(cur):] + [cur]
        raise AlgebraicLoop(src, f"algebraic loop through direct feedthrough: {' -> '.join(loop)} "
                                 f"(declare the outputs' dependencies, or give a step order)", loop[:-1])
    return tuple(order)


def local_resolver(source: str, root: Path) -> Path | None:
    """Find ``source`` relative to the scene folder (archives carry their FMUs)."""
    p = (Path(root) / source)
    return p if p.is_file() else None


def repository_resolver(source: str, root: Path) -> Path | None:
    """The application's FMU resolver (:attr:`flexrobot.runner.extensions.Extensions.fmu_resolver`),
    e.g. ``resources/<name>.fmu`` built on demand; None when none is installed or it does not
    know ``source``."""
    from flexrobot.runner.extensions import current

    resolve = current().fmu_resolver
    return None if resolve is None else resolve(source, root)


def default_resolver(source: str, root: Path) -> Path | None:
    """The scene folder first, then the repository's built FMUs."""
    return local_resolver(source, root) or repository_resolver(source, root)


# --------------------------------------------------------------------------- helpers
def _annotation_children(el, type_: str):
    if el is None:
        return []
    out = []
    for ann in el.findall("ssd:Annotations/ssc:Annotation", NS):
        if ann.get("type") == type_:
            out.extend(c for c in ann if isinstance(c.tag, str))
    return out


def _local(el) -> str:
    return etree.QName(el).localname


def _connector_type(el) -> str | None:
    for child in el:
        if isinstance(child.tag, str) and etree.QName(child).namespace == NS["ssc"] \
                and _local(child) in _TYPES:
            return _local(child)
    return None


def _same_type(a: str, b: str) -> bool:
    norm = {"Enumeration": "Integer"}
    return norm.get(a, a) == norm.get(b, b)


def _parse_value(raw, vtype: str):
    """Convert a textual value to the Python type of an FMI variable (ValueError if bad)."""
    if vtype == "Real":
        v = float(raw)
        if not math.isfinite(v):
            raise ValueError("not finite")
        return v
    if vtype in ("Integer", "Enumeration"):
        if isinstance(raw, str) and raw.strip().lower() in ("true", "false"):
            raise ValueError("not an integer")
        f = float(raw)
        if not math.isfinite(f) or f != int(f):
            raise ValueError("not an integer")
        return int(f)
    if vtype == "Boolean":
        s = str(raw).strip().lower()
        if s in ("true", "1"):
            return True
        if s in ("false", "0"):
            return False
        raise ValueError("not a Boolean (true/false/1/0)")
    if vtype == "String":
        return "" if raw is None else str(raw)
    raise ValueError(f"variables of type {vtype} cannot be set")


_FMU_CACHE: dict[tuple[str, float], FmuInfo | str] = {}


def _duplicates(names: Sequence[str]) -> list[str]:
    """The names that occur more than once, sorted."""
    seen: set[str] = set()
    return sorted({n for n in names if n in seen or seen.add(n)})


def read_fmu(path: Path) -> FmuInfo | str:
    """Read an FMU's model description; return FmuInfo or a problem string (cached)."""
    from fmpy import read_model_description

    path = Path(path).resolve()
    try:
        key = (str(path), path.stat().st_mtime)
    except OSError as exc:
        return f"cannot read FMU {path}: {exc}"
    if key in _FMU_CACHE:
        return _FMU_CACHE[key]
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # fmpy raises bare Exception / zip / XML errors: convert
        info: FmuInfo | str = f"cannot read FMU {path.name}: {exc}"
    else:
        if md.fmiVersion != "2.0":
            info = f"FMU {path.name} is FMI {md.fmiVersion}, not FMI 2.0"
        elif md.coSimulation is None:
            info = f"FMU {path.name} does not support co-simulation"
        elif dup := _duplicates([v.name for v in md.modelVariables]):
            info = (f"FMU {path.name}: modelDescription.xml declares the variable name(s) {dup} more "
                    f"than once (the runner would read the wrong variables)")
        else:
            deps = {u.variable.name: (None if u.dependencies is None else tuple(d.name for d in u.dependencies))
                    for u in md.outputs}
            variables = {v.name: VariableInfo(v.name, int(v.valueReference), v.type, v.causality,
                                              v.variability, None if v.start is None else str(v.start),
                                              deps.get(v.name))
                         for v in md.modelVariables}
            info = FmuInfo(path, md.guid, md.coSimulation.modelIdentifier,
                           MappingProxyType(variables), md.description or "")
    _FMU_CACHE[key] = info
    return info


def _zip_scene(ref: SceneRef) -> io.BytesIO:
    """In-memory SSP of the scene: the chosen SSD as SystemStructure.ssd plus its .ssv/.ssm."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.write(ref.ssd, "SystemStructure.ssd")
        root = Path(ref.root)
        for ext in ("*.ssv", "*.ssm", "*.ssb"):
            for f in root.rglob(ext):
                if not f.is_file():  # a FIFO would block the read forever; a device, a socket...
                    raise InvalidSystemStructure(str(f), "not a regular file (a FIFO, device, socket or "
                                                         "folder); refusing to read it")
                zf.write(f, f.relative_to(root).as_posix())
    buf.seek(0)
    return buf


def parse_ssd(ref: SceneRef):
    """Parse and schema-validate a scene's SSD with fmpy.

    Returns
    -------
    (fmpy.ssp.ssd.SystemStructureDescription, lxml root element)

    Raises
    ------
    InvalidSystemStructure
        Malformed XML, schema violation or a missing referenced ``.ssv``.
    """
    from fmpy.ssp.ssd import read_ssd

    src = str(ref.ssd)
    try:
        root = etree.parse(src).getroot()
    except etree.XMLSyntaxError as exc:
        raise InvalidSystemStructure(src, f"malformed XML: {exc}") from None
    except OSError as exc:
        raise InvalidSystemStructure(src, f"cannot read: {exc}") from None
    scene_zip = _zip_scene(ref)  # raises for a non-regular .ssv/.ssm/.ssb (a FIFO would hang)
    try:
        ssd = read_ssd(scene_zip, validate=True)
    except etree.XMLSyntaxError as exc:
        raise InvalidSystemStructure(src, f"malformed XML in a referenced file: {exc}") from None
    except KeyError as exc:
        raise InvalidSystemStructure(src, f"referenced file not found: {exc}") from None
    except Exception as exc:  # fmpy's schema check raises a bare Exception
        lines = [ln.strip() for ln in str(exc).splitlines()[1:] if ln.strip()] or [str(exc)]
        raise InvalidSystemStructure(src, [f"schema violation: {ln}" for ln in lines]) from None
    return ssd, root


def _find_parameter_set(ref: SceneRef, name: str) -> Path | None:
    root = Path(ref.root)
    direct = root / (name if name.endswith(".ssv") else name + ".ssv")
    if direct.is_file():
        return direct
    for f in sorted(root.glob("*.ssv")):
        if not f.is_file():  # never open a FIFO
            continue
        try:
            if etree.parse(str(f)).getroot().get("name") == name:
                return f
        except etree.XMLSyntaxError:
            continue
    return None


def parameter_sets(ref: SceneRef) -> list[str]:
    """Names (file stems) of the ``.ssv`` files in a scene's folder."""
    return sorted(f.stem for f in Path(ref.root).glob("*.ssv"))


# --------------------------------------------------------------------------- loading, phase 1: parse
@dataclass(frozen=True)
class ParsedConnector:
    """A connector as declared in the SSD: ``name``, ``kind`` and the ``ssc:`` type element's
    name (None if the connector declares none)."""

    name: str
    kind: str
    type: str | None


@dataclass(frozen=True)
class ParameterValue:
    """One textual parameter value, addressed to ``component.variable``, with its origin
    (``SSD ParameterBinding ...``, ``parameter set 'X'``, ``--set``) and declared type (None
    if untyped)."""

    component: str
    variable: str
    value: object
    type: str | None
    origin: str


@dataclass(frozen=True)
class ParsedComponent:
    """A component as written in the SSD, before its FMU is read.

    Attributes
    ----------
    name, source : str
        Instance name and ``source`` attribute.
    connectors : tuple of ParsedConnector
        In SSD order.
    bindings : tuple of ParameterValue
        Its ParameterBindings (names after the binding's ``prefix``).
    step_size_hint : float or None
        ``osp:StepSizeHint value`` (s).
    decimation : str or None
        ``flexrobot:Decimation factor`` as written.
    publish : tuple of str
        Every ``flexrobot:Decimation publish`` value as written.
    """

    name: str
    source: str
    connectors: tuple[ParsedConnector, ...]
    bindings: tuple[ParameterValue, ...]
    step_size_hint: float | None
    decimation: str | None
    publish: tuple[str, ...]


@dataclass(frozen=True)
class ParsedConnection:
    """A connection as written: ends (None for the system boundary) and the optional
    ``ssc:LinearTransformation`` as ``(factor, offset)``."""

    start: str | None
    start_connector: str | None
    end: str | None
    end_connector: str | None
    transformation: tuple[float, float] | None


@dataclass(frozen=True)
class ParsedScene:
    """Phase 1's output: everything the SSD says, as plain frozen data; nothing checked against
    an FMU yet.

    Attributes
    ----------
    ref : SceneRef
        The scene.
    unsupported : tuple of str
        Names of the system's elements that are not ``ssd:Component``.
    components : tuple of ParsedComponent
        In SSD order.
    connections : tuple of ParsedConnection
        In SSD order.
    bindings : tuple of ParameterValue
        The system's ParameterBindings (names ``<instance>.<variable>``).
    start_time : float
        ``ssd:DefaultExperiment startTime`` (s), 0 if absent.
    stop_time, base_step : float or None
        ``stopTime`` and the OSP ``FixedStepAlgorithm baseStepSize`` (s), None if absent.
    step_order : tuple of str
        ``flexrobot:StepOrder components``, empty if absent.
    metrics : tuple of (module, function, record)
        Every ``flexrobot:Metrics`` annotation (system first, then the root), attributes as
        written (None if missing); ``record`` already split at commas.
    description : str
        The system's, the root's or the scene reference's description, whitespace collapsed.
    """

    ref: SceneRef
    unsupported: tuple[str, ...]
    components: tuple[ParsedComponent, ...]
    connections: tuple[ParsedConnection, ...]
    bindings: tuple[ParameterValue, ...]
    start_time: float
    stop_time: float | None
    base_step: float | None
    step_order: tuple[str, ...]
    metrics: tuple[tuple[str | None, str | None, tuple[str, ...]], ...]
    description: str


def _binding_values(element, scope: str | None) -> tuple[ParameterValue, ...]:
    """The ParameterBindings of an fmpy element; ``scope`` is the component (None: the system,
    whose names are ``<instance>.<variable>``)."""
    out = []
    for b in element.parameterBindings:
        prefix = b.prefix or ""
        for pset in b.parameterValues:
            where = f"SSD ParameterBinding {b.source or 'inline'} ({pset.name})"
            for p in pset.parameters:
                name = prefix + p.name
                if scope is None:
                    comp, _, var = name.partition(".")
                else:
                    comp, var = scope, name
                out.append(ParameterValue(comp, var, p.value, p.type, where))
    return tuple(out)


def _step_attribute(raw: str | None, field: str, problems: list[str]) -> float | None:
    """A step-size attribute (``baseStepSize``, ``StepSizeHint value``) as a positive finite
    float (s); a problem naming ``field`` and the value otherwise (and None)."""
    if raw is None:
        problems.append(f"{field} is missing (a step size in s)")
        return None
    try:
        v = float(raw)
    except ValueError:
        problems.append(f"{field}={raw!r} is not a number (a step size in s)")
        return None
    if not (math.isfinite(v) and v > 0):
        problems.append(f"{field}={raw!r} must be a positive finite step size (s)")
        return None
    return v


def parse_scene(ref: SceneRef) -> ParsedScene:
    """Phase 1: read a scene's SSD (schema-validated by fmpy) into :class:`ParsedScene`.

    Parameters
    ----------
    ref : SceneRef
        The scene (see :func:`flexrobot.runner.scenes.resolve_scene`).

    Returns
    -------
    ParsedScene

    Raises
    ------
    InvalidSystemStructure
        Malformed XML, schema violation or a missing referenced ``.ssv`` (from :func:`parse_ssd`);
        a ``baseStepSize`` or ``StepSizeHint value`` that is not a positive finite number.
    """
    from fmpy.ssp.ssd import Component as SsdComponent

    ssd, root = parse_ssd(ref)
    system = ssd.system
    sys_el = root.find("ssd:System", NS)
    comp_els = {c.get("name"): c for c in sys_el.findall("ssd:Elements/ssd:Component", NS)}

    unsupported, components = [], []
    bad_steps: list[str] = []  # step attributes that are not positive finite numbers
    for el in system.elements:
        if not isinstance(el, SsdComponent):
            unsupported.append(el.name)
            continue
        cel = comp_els.get(el.name)
        conn_els = {e.get("name"): e for e in cel.findall("ssd:Connectors/ssd:Connector", NS)} \
            if cel is not None else {}
        connectors = tuple(ParsedConnector(con.name, con.kind,
                                           _connector_type(conn_els[con.name]) if con.name in conn_els else None)
                           for con in el.connectors)
        hint = None
        for a in _annotation_children(cel, OSP_ANNOTATION):
            if _local(a) == "StepSizeHint":
                hint = _step_attribute(a.get("value"), f"component {el.name!r}: osp:StepSizeHint value",
                                       bad_steps)
        factor, publish = None, []
        for a in _annotation_children(cel, FLEXROBOT_ANNOTATION):
            if _local(a) == "Decimation":
                factor = a.get("factor")
                if a.get("publish") is not None:
                    publish.append(a.get("publish"))
        components.append(ParsedComponent(el.name, el.source, connectors, _binding_values(el, el.name),
                                          hint, factor, tuple(publish)))

    connections = []
    for cel in sys_el.findall("ssd:Connections/ssd:Connection", NS):
        lt = cel.find("ssc:LinearTransformation", NS)
        transformation = None if lt is None else (float(lt.get("factor", 1.0)), float(lt.get("offset", 0.0)))
        connections.append(ParsedConnection(cel.get("startElement"), cel.get("startConnector"),
                                            cel.get("endElement"), cel.get("endConnector"), transformation))

    de = root.find("ssd:DefaultExperiment", NS)
    start_time = float(de.get("startTime", 0.0)) if de is not None else 0.0
    stop_time = float(de.get("stopTime")) if de is not None and de.get("stopTime") else None
    base = None
    for a in _annotation_children(de, OSP_ANNOTATION):
        if _local(a) == "Algorithm":
            for alg in a:
                if isinstance(alg.tag, str) and _local(alg) == "FixedStepAlgorithm":
                    base = _step_attribute(alg.get("baseStepSize"),
                                           "osp:FixedStepAlgorithm baseStepSize", bad_steps)
    if bad_steps:
        raise InvalidSystemStructure(str(ref.ssd), bad_steps)

    step_order: tuple[str, ...] = ()
    for a in _annotation_children(sys_el, FLEXROBOT_ANNOTATION):
        if _local(a) == "StepOrder":
            step_order = tuple(s.strip() for s in (a.get("components") or "").split(",") if s.strip())

    metrics = []
    for el in (sys_el, root):
        for a in _annotation_children(el, FLEXROBOT_ANNOTATION):
            if _local(a) == "Metrics":
                rec = tuple(s.strip() for s in (a.get("record") or "").split(",") if s.strip())
                metrics.append((a.get("module"), a.get("function"), rec))

    desc = (sys_el.get("description") or root.get("description") or ref.description or "").strip()
    return ParsedScene(ref, tuple(unsupported), tuple(components), tuple(connections),
                       _binding_values(system, None), start_time, stop_time, base, step_order,
                       tuple(metrics), " ".join(desc.split()))


# --------------------------------------------------------------------------- phase 2: validate
@dataclass(frozen=True)
class ValidatedScene:
    """Phase 2's output: the parsed scene checked against its FMUs, with the timing decided.

    Attributes
    ----------
    fmus : Mapping[str, FmuInfo]
        Component name -> its FMU (components whose FMU could not be read are absent).
    declared : Mapping[str, Mapping[str, str]]
        Component -> {connector: kind}.
    connections : tuple of Connection
        Component-to-component connections whose ends exist.
    start_time : float
    stop_time, base_step : float or None
        (s); None when missing or invalid (a problem is then reported).
    decimation : Mapping[str, int]
        Component -> decimation factor.
    publish : Mapping[str, str]
        Component -> ``"end"`` or ``"start"``.
    order : tuple of str
        The Gauss--Seidel stepping order (named components first, the others in SSD order).
    metrics : MetricsHook or None
    problems : tuple of str
        Every problem found (empty: valid).
    """

    fmus: Mapping[str, FmuInfo]
    declared: Mapping[str, Mapping[str, str]]
    connections: tuple[Connection, ...]
    start_time: float
    stop_time: float | None
    base_step: float | None
    decimation: Mapping[str, int]
    publish: Mapping[str, str]
    order: tuple[str, ...]
    metrics: MetricsHook | None
    problems: tuple[str, ...]


def _check_elements(scene: ParsedScene, replace: Mapping, problems: list[str]) -> None:
    """Only components, unique names, ``--replace`` naming existing components."""
    for name in scene.unsupported:
        problems.append(f"element {name!r}: only ssd:Component elements are supported "
                        f"(no nested systems or signal dictionaries)")
    names = [c.name for c in scene.components]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        problems.append(f"duplicate component names: {dup}")
    for unknown in sorted(set(replace) - set(names)):
        problems.append(f"--replace {unknown}=...: no component {unknown!r}{_near(unknown, names)} (have {names})")


def _near(name: str, names) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``names`` to a mistyped ``name``, or ``""``."""
    import difflib

    near = difflib.get_close_matches(name, list(names), n=1)
    return f"; did you mean {near[0]!r}?" if near else ""


def _check_experiment(scene: ParsedScene, stop: float | None, step: float | None,
                      problems: list[str]) -> tuple[float | None, float | None]:
    """The stop time and base step (overrides first), checked: ``(stop_time, base_step)``."""
    start_time = scene.start_time
    stop_time = stop if stop is not None else scene.stop_time
    base_step = step if step is not None else scene.base_step
    if base_step is None:
        problems.append("no base step: add the OSP FixedStepAlgorithm baseStepSize annotation under "
                        "ssd:DefaultExperiment or pass --step")
    elif not (math.isfinite(base_step) and base_step > 0):
        problems.append(f"base step {base_step!r} must be positive and finite")
        base_step = None
    if stop_time is None:
        problems.append("no stop time: set ssd:DefaultExperiment stopTime or pass --stop")
    elif not (math.isfinite(stop_time) and stop_time > start_time):
        problems.append(f"stop time {stop_time!r} must be finite and after the start time {start_time}")
        stop_time = None
    if base_step and stop_time is not None:
        n = (stop_time - start_time) / base_step
        if not math.isfinite(n):
            problems.append(f"stop time {stop_time} - start {start_time} over the base step {base_step} "
                            f"is not a finite number of steps")
        elif abs(n - round(n)) > 1e-9 * max(1.0, abs(n)):
            problems.append(f"stop time {stop_time} - start {start_time} is not a whole number of "
                            f"base steps {base_step}")
    return stop_time, base_step


def _escapes(source: str) -> bool:
    """``source`` is absolute, a URI, or climbs out of its folder (``../x.fmu``)."""
    from pathlib import PurePosixPath, PureWindowsPath

    s = source.replace("\\", "/")
    if "://" in s or s.startswith("/") or PureWindowsPath(source).drive:
        return True
    depth = 0
    for part in PurePosixPath(s).parts:
        depth += -1 if part == ".." else (0 if part == "." else 1)
        if depth < 0:
            return True
    return False


def _resolve_fmus(scene: ParsedScene, replace: Mapping, resolver: Resolver,
                  problems: list[str]) -> dict[str, FmuInfo]:
    """Find and read every component's FMU (``--replace`` first, then ``resolver``)."""
    root = Path(scene.ref.root)
    fmus: dict[str, FmuInfo] = {}
    for c in scene.components:
        if scene.ref.archive is not None and c.name not in replace and _escapes(c.source):
            problems.append(f"component {c.name!r}: source {c.source!r} points outside the archive "
                            f"{scene.ref.archive.name} (an .ssp must carry its FMUs, e.g. "
                            f"resources/<name>.fmu)")
            continue
        if c.name in replace:
            path = Path(replace[c.name])
            if not path.is_file():
                problems.append(f"component {c.name!r}: replacement FMU {str(path)!r} not found")
                continue
        else:
            try:
                path = resolver(c.source, root)
            except Exception as exc:  # a failing build must become one problem, not a traceback
                problems.append(f"component {c.name!r}: cannot build FMU {c.source!r}: {exc}")
                continue
            if path is None:
                problems.append(f"component {c.name!r}: FMU {c.source!r} not found (looked in "
                                f"{root} and the repository's FMU builder)")
                continue
        info = read_fmu(path)
        if isinstance(info, str):
            problems.append(f"component {c.name!r}: {info}")
        else:
            fmus[c.name] = info
    return fmus


def _check_connectors(scene: ParsedScene, fmus: Mapping[str, FmuInfo],
                      problems: list[str], replaced: Sequence[str] = ()) -> dict[str, dict[str, str]]:
    """Each connector names a variable of its FMU with the declared causality and type;
    return ``{component: {connector: kind}}``. On a ``replaced`` component, unwired output
    connectors (recorded only) that the replacement lacks are dropped with one warning line."""
    declared: dict[str, dict[str, str]] = {}
    summaries: list[str] = []
    ends = {(pc.end, pc.end_connector) for pc in scene.connections}
    starts = {(pc.start, pc.start_connector) for pc in scene.connections}
    for c in scene.components:
        declared[c.name] = {}
        info = fmus.get(c.name)
        have = info.variables if info is not None else None
        for kind, used in (("input", ends), ("output", starts)):
            wired = [con.name for con in c.connectors if con.kind == kind and (c.name, con.name) in used]
            lacking = [n for n in wired if have is not None and n not in have]
            if lacking:
                summaries.append(f"{info.path.name} lacks {len(lacking)} of the {len(wired)} {kind}s the "
                                 f"scene wires, e.g. {lacking[0]} (component {c.name!r})")
        unwired = [con.name for con in c.connectors if have is not None and c.name in replaced
                   and con.kind == "output" and (c.name, con.name) not in starts and con.name not in have]
        if unwired:
            logging.getLogger("flexrobot.runner").warning(
                "component %r: %d unwired output connector(s) that the replacement %s lacks are not "
                "recorded: %s", c.name, len(unwired), info.path.name,
                ", ".join(unwired[:4]) + (", ..." if len(unwired) > 4 else ""))
        for con in c.connectors:
            if con.name in unwired:
                continue
            declared[c.name][con.name] = con.kind
            info = fmus.get(c.name)
            if info is None:
                continue
            var = info.variables.get(con.name)
            if var is None:
                problems.append(f"component {c.name!r}: connector {con.name!r} is not a variable of "
                                f"{info.path.name} (unknown variable)")
                continue
            if con.kind in ("input", "output", "parameter", "calculatedParameter") and var.causality != con.kind:
                problems.append(f"component {c.name!r}: connector {con.name!r} has kind {con.kind!r} "
                                f"but the variable's causality is {var.causality!r}")
            if con.type is not None and not _same_type(con.type, var.type):
                problems.append(f"component {c.name!r}: connector {con.name!r} is declared {con.type} "
                                f"but the variable is {var.type} (type mismatch)")
    problems[:0] = summaries                 # one line per wrong FMU first, then the details
    return declared


def _check_connections(scene: ParsedScene, fmus: Mapping[str, FmuInfo],
                       declared: Mapping[str, Mapping[str, str]], problems: list[str]) -> list[Connection]:
    """Ends exist, output to input of one type, one source per input, every declared input
    connected; return the connections whose ends exist."""
    connections: list[Connection] = []
    sources_of: dict[tuple[str, str], str] = {}
    for pc in scene.connections:
        se, sc, ee, ec = pc.start, pc.start_connector, pc.end, pc.end_connector
        label = f"connection {se}.{sc} -> {ee}.{ec}"
        if se is None or ee is None:
            problems.append(f"{label}: connections to the system boundary are not supported "
                            f"(connect components only)")
            continue
        ok = True
        for end, cname, conn in (("start", se, sc), ("end", ee, ec)):
            if cname not in declared:
                problems.append(f"{label}: {end} element {cname!r} does not exist")
                ok = False
            elif conn not in declared[cname]:
                problems.append(f"{label}: {end} connector {conn!r} is not declared on {cname!r}")
                ok = False
        if not ok:
            continue
        factor, offset = pc.transformation or (1.0, 0.0)
        if pc.transformation is not None and not (math.isfinite(factor) and math.isfinite(offset)):
            problems.append(f"{label}: LinearTransformation factor/offset must be finite")
        key = (ee, ec)
        if key in sources_of:
            problems.append(f"input {ee}.{ec} has two sources: {sources_of[key]} and {se}.{sc}")
            continue
        sources_of[key] = f"{se}.{sc}"
        sv = fmus[se].variables.get(sc) if se in fmus else None
        ev = fmus[ee].variables.get(ec) if ee in fmus else None
        vtype = "Real"
        if sv is not None and ev is not None:
            vtype = sv.type
            if sv.causality != "output":
                problems.append(f"{label}: start {se}.{sc} is not an output (causality {sv.causality})")
            if ev.causality != "input":
                problems.append(f"{label}: end {ee}.{ec} is not an input (causality {ev.causality})")
            if not _same_type(sv.type, ev.type):
                problems.append(f"{label}: type mismatch, {sv.type} output to {ev.type} input")
            if pc.transformation is not None and sv.type != "Real":
                problems.append(f"{label}: LinearTransformation needs Real variables, not {sv.type}")
        connections.append(Connection(se, sc, ee, ec, vtype, factor, offset))
    for c in scene.components:
        for con, kind in declared[c.name].items():
            if kind == "input" and (c.name, con) not in sources_of:
                problems.append(f"input connector {c.name}.{con} is not connected (our SSP dialect "
                                f"requires every declared input to be connected)")
    return connections


def _check_rates(scene: ParsedScene, base_step: float | None,
                 problems: list[str]) -> tuple[dict[str, int], dict[str, str]]:
    """Each component's decimation factor (``flexrobot:Decimation`` first, else the
    ``osp:StepSizeHint`` as a whole multiple of the base step) and publish time."""
    decim: dict[str, int] = {}
    publish: dict[str, str] = {}
    for c in scene.components:
        pub = "end"
        for raw in c.publish:
            if raw in PUBLISH:
                pub = raw
            else:
                problems.append(f"component {c.name!r}: flexrobot:Decimation publish={raw!r} must be "
                                f"one of {list(PUBLISH)} ('end': outputs published when the step ends, "
                                f"the default; 'start': right after the step starts)")
        publish[c.name] = pub
        d = 1
        if c.decimation is not None:
            try:
                d = int(c.decimation)
                if d < 1:
                    raise ValueError
            except ValueError:
                problems.append(f"component {c.name!r}: flexrobot:Decimation factor {c.decimation!r} must "
                                f"be a positive integer")
                d = 1
        elif c.step_size_hint is not None and base_step:
            hint = c.step_size_hint
            q = hint / base_step
            if q < 1 - 1e-9 or abs(q - round(q)) > 1e-9 * q:
                problems.append(f"component {c.name!r}: osp:StepSizeHint {hint} is not an integer "
                                f"multiple of the base step {base_step}")
            else:
                d = int(round(q))
        decim[c.name] = d
    return decim, publish


def _check_order(scene: ParsedScene, order: Sequence[str] | None, problems: list[str]) -> tuple[str, ...]:
    """The stepping order: ``order`` (``--order``) or the scene's ``flexrobot:StepOrder``, then
    the components not named, in SSD order."""
    declared_order = [c.name for c in scene.components]
    if order is not None:
        wanted, origin = [o for o in order if o], "--order"
    else:
        wanted, origin = list(scene.step_order), "flexrobot:StepOrder"
    for w in wanted:
        if w not in declared_order:
            problems.append(f"{origin}: no component {w!r}{_near(w, declared_order)} (have {declared_order})")
    if len(set(wanted)) != len(wanted):
        problems.append(f"{origin}: a component is named twice: {wanted}")
    named = [w for w in dict.fromkeys(wanted) if w in declared_order]
    return tuple(named + [n for n in declared_order if n not in named])


def _check_metrics(scene: ParsedScene, problems: list[str]) -> MetricsHook | None:
    """The scene's metrics hook (the last complete ``flexrobot:Metrics``)."""
    metrics = None
    for mod, fun, rec in scene.metrics:
        if not mod or not fun:
            problems.append("flexrobot:Metrics needs module= and function= attributes")
        else:
            metrics = MetricsHook(mod, fun, rec)
    return metrics


def validate_scene(scene: ParsedScene, *, replace: Mapping[str, str | os.PathLike] | None = None,
                   resolver: Resolver | None = None, stop: float | None = None,
                   step: float | None = None, order: Sequence[str] | None = None) -> ValidatedScene:
    """Phase 2: check a parsed scene against its FMUs and decide its timing; collect every problem.

    Checks, in this order: elements, experiment (stop time, base step), FMUs, connectors,
    connections, rates (decimation, publish), step order, metrics hook.

    Parameters
    ----------
    scene : ParsedScene
        Phase 1's output.
    replace : Mapping[str, path], optional
        ``{"comp": "path/to.fmu"}`` from ``--replace``.
    resolver : callable, optional
        ``resolver(source, root) -> Path | None``; default :func:`default_resolver`.
    stop, step : float, optional
        Override the stop time and the base step (s).
    order : sequence of str, optional
        Gauss--Seidel order (overrides the scene's ``flexrobot:StepOrder``).

    Returns
    -------
    ValidatedScene
        With ``problems`` listing every problem found (nothing is raised).
    """
    resolver = default_resolver if resolver is None else resolver
    replace = dict(replace or {})
    problems: list[str] = []
    _check_elements(scene, replace, problems)
    stop_time, base_step = _check_experiment(scene, stop, step, problems)
    fmus = _resolve_fmus(scene, replace, resolver, problems)
    declared = _check_connectors(scene, fmus, problems, replaced=tuple(replace))
    connections = _check_connections(scene, fmus, declared, problems)
    decimation, publish = _check_rates(scene, base_step, problems)
    final_order = _check_order(scene, order, problems)
    metrics = _check_metrics(scene, problems)
    return ValidatedScene(MappingProxyType(fmus), MappingProxyType(declared), tuple(connections),
                          scene.start_time, stop_time, base_step, MappingProxyType(decimation),
                          MappingProxyType(publish), final_order, metrics, tuple(problems))


# --------------------------------------------------------------------------- phase 3: parameters
@dataclass(frozen=True)
class ResolvedParameters:
    """Phase 3's output: each component's typed values and their origins, and the problems.

    Attributes
    ----------
    values : Mapping[str, Mapping[str, object]]
        Component -> {variable: typed value}, the highest-precedence value of each.
    origins : Mapping[str, Mapping[str, str]]
        Component -> {variable: where its value came from}.
    problems : tuple of str
    """

    values: Mapping[str, Mapping[str, object]]
    origins: Mapping[str, Mapping[str, str]]
    problems: tuple[str, ...]


def _parameter_set_values(ref: SceneRef, name: str, problems: list[str]) -> list[ParameterValue]:
    """The values of the named parameter set (``--parameter-set``), names ``<instance>.<variable>``."""
    path = _find_parameter_set(ref, name)
    if path is None:
        avail = parameter_sets(ref)
        problems.append(f"--parameter-set {name!r}: no such parameter set in {ref.root} "
                        f"(have {avail})")
        return []
    from fmpy.ssp.ssd import read_ssv
    try:
        pset = read_ssv(str(path), validate=True)
    except etree.XMLSyntaxError as exc:
        problems.append(f"parameter set {path.name}: malformed XML: {exc}")
        return []
    except Exception as exc:  # schema violation (bare Exception from fmpy)
        problems.append(f"parameter set {path.name}: {exc}")
        return []
    out = []
    for p in pset.parameters:
        comp, _, var = p.name.partition(".")
        out.append(ParameterValue(comp, var, p.value, p.type, f"parameter set {name!r}"))
    return out


def _override_values(overrides: Mapping[str, str], problems: list[str]) -> list[ParameterValue]:
    """``--set comp.var=value`` as untyped values."""
    out = []
    for key, raw in overrides.items():
        comp, dot, var = key.partition(".")
        if not dot or not var:
            problems.append(f"--set {key}={raw}: expected comp.var=value")
            continue
        out.append(ParameterValue(comp, var, raw, None, "--set"))
    return out


def resolve_parameters(scene: ParsedScene, fmus: Mapping[str, FmuInfo], *,
                       parameter_set: str | None = None,
                       overrides: Mapping[str, str] | None = None,
                       replaced: Sequence[str] = ()) -> ResolvedParameters:
    """Phase 3: apply the parameter values in rising precedence, typed and checked.

    Precedence (rising): the SSD's system bindings, each component's bindings (in SSD order),
    the named parameter set, ``--set`` (see the module docstring). Each value must name a
    settable variable (causality parameter or input, not constant) of a component whose FMU
    was read, match its type and parse (finite Real, integral Integer, true/false/1/0 Boolean).

    Parameters
    ----------
    scene : ParsedScene
        Phase 1's output.
    fmus : Mapping[str, FmuInfo]
        Phase 2's FMUs (values for a component without one are skipped silently: its FMU
        problem is already reported).
    parameter_set : str, optional
        Named parameter set.
    overrides : Mapping[str, str], optional
        ``{"comp.var": "value"}`` from ``--set``.
    replaced : sequence of str, optional
        Components whose FMU ``--replace`` swapped: a value that the scene (its SSD or the
        parameter set, not ``--set``) gives such a component for a variable the replacement
        lacks is dropped with one warning line (logger ``flexrobot.runner``), not a problem.

    Returns
    -------
    ResolvedParameters
        With ``problems`` listing every bad value (nothing is raised).
    """
    problems: list[str] = []
    names = [c.name for c in scene.components]
    values: dict[str, dict[str, object]] = {n: {} for n in names}
    origins: dict[str, dict[str, str]] = {n: {} for n in names}
    given = list(scene.bindings)
    for c in scene.components:
        given.extend(c.bindings)
    if parameter_set:
        given.extend(_parameter_set_values(scene.ref, parameter_set, problems))
    given.extend(_override_values(dict(overrides or {}), problems))
    first: dict[tuple[str, str, str], object] = {}  # one value per name in one parameter set
    for pv in given:
        key = (pv.origin, pv.component, pv.variable)
        if key in first:
            problems.append(f"{pv.origin}: {pv.component}.{pv.variable} is given twice "
                            f"({first[key]!r} and {pv.value!r}); give each parameter once")
            continue
        first[key] = pv.value
    for pv in given:
        comp, var, raw, origin = pv.component, pv.variable, pv.value, pv.origin
        if comp not in values:
            problems.append(f"{origin}: no component {comp!r}{_near(comp, values)} (for {comp}.{var} = {raw!r})")
            continue
        info = fmus.get(comp)
        if info is None:
            continue
        v = info.variables.get(var)
        if v is None and comp in replaced and origin != "--set":
            logging.getLogger("flexrobot.runner").warning(
                "%s: %s.%s = %r dropped: the replacement %s has no variable %r",
                origin, comp, var, raw, info.path.name, var)
            continue
        if v is None:
            import difflib

            close = difflib.get_close_matches(var, list(info.variables), n=1)
            near = fnmatch.filter(info.variables, f"*{var[:3]}*")[:5]
            problems.append(f"{origin}: unknown variable {comp}.{var} (= {raw!r})"
                            + (f"; did you mean {comp}.{close[0]}?" if close else "")
                            + (f"; similar: {near}" if near else ""))
            continue
        if v.causality not in ("parameter", "input") or v.variability == "constant":
            problems.append(f"{origin}: {comp}.{var} cannot be set (causality {v.causality}, "
                            f"variability {v.variability})")
            continue
        if pv.type is not None and not _same_type(pv.type, v.type):
            problems.append(f"{origin}: {comp}.{var} is {v.type} but the value is given as {pv.type} "
                            f"(type mismatch)")
            continue
        try:
            values[comp][var] = _parse_value(raw, v.type)
        except (TypeError, ValueError) as exc:
            problems.append(f"{origin}: {comp}.{var} = {raw!r}: {exc}")
            continue
        origins[comp][var] = origin
    return ResolvedParameters(MappingProxyType(values), MappingProxyType(origins), tuple(problems))


# --------------------------------------------------------------------------- phase 4: signatures
#: the separator of a ``model_signature``'s declared fidelity part: ``<identity> | fidelity: <text>``
FIDELITY_MARK = " | fidelity: "


def signature_identity(signature: str) -> str:
    """The part of a ``model_signature`` that connected components must share: the text
    before :data:`FIDELITY_MARK` (the whole signature when it declares no fidelity part).

    Parameters
    ----------
    signature : str

    Returns
    -------
    str

    Examples
    --------
    >>> signature_identity("robot/1 modes=5 | fidelity: stiffening=on")
    'robot/1 modes=5'
    >>> signature_identity("robot/1 modes=5")
    'robot/1 modes=5'
    """
    return signature.split(FIDELITY_MARK, 1)[0]


def check_signatures(src: str, fmus: Mapping[str, FmuInfo], values: Mapping[str, Mapping[str, object]],
                     connections: Sequence[Connection]) -> None:
    """Connected components that both have a ``model_signature`` parameter must agree on its
    identity part (:func:`signature_identity`); a declared fidelity part may differ.

    Parameters
    ----------
    src : str
        The SSD (for the message).
    fmus : Mapping[str, FmuInfo]
        Every component's FMU.
    values : Mapping[str, Mapping[str, object]]
        The resolved parameter values (a set ``model_signature`` wins over the FMU's start).
    connections : sequence of Connection

    Raises
    ------
    SignatureMismatch
        Listing every pair whose identities differ.
    """
    def signature(comp: str):
        info = fmus[comp]
        if "model_signature" not in info.variables:
            return None
        if "model_signature" in values[comp]:
            return values[comp]["model_signature"]
        return info.variables["model_signature"].start or ""

    mism = []
    for con in connections:
        a, b = signature(con.start), signature(con.end)
        if a is not None and b is not None and signature_identity(a) != signature_identity(b):
            mism.append(f"{con.start} ({a!r}) -> {con.end} ({b!r}) via {con.start}.{con.start_var}")
    if mism:
        raise SignatureMismatch(f"{src}: model_signature of connected components differ: "
                                + "; ".join(sorted(set(mism))))


# --------------------------------------------------------------------------- all phases
def load_structure(ref: SceneRef, *, parameter_set: str | None = None,
                   overrides: Mapping[str, str] | None = None,
                   replace: Mapping[str, str | os.PathLike] | None = None,
                   resolver: Resolver | None = None,
                   stop: float | None = None, step: float | None = None,
                   order: list[str] | tuple[str, ...] | None = None) -> SystemStructure:
    """Parse, validate and resolve a scene: :func:`parse_scene`, :func:`validate_scene`,
    :func:`resolve_parameters`, then :func:`check_signatures`.

    Parameters
    ----------
    ref : SceneRef
        The scene (see :func:`flexrobot.runner.scenes.resolve_scene`).
    parameter_set : str, optional
        Named parameter set (overrides the one implied by the scene name).
    overrides : Mapping[str, str], optional
        ``{"comp.var": "value"}`` from ``--set``.
    replace : Mapping[str, path], optional
        ``{"comp": "path/to.fmu"}`` from ``--replace``.
    resolver : callable, optional
        ``resolver(source, root) -> Path | None``; default :func:`default_resolver`.
    stop, step : float, optional
        Override the DefaultExperiment stop time and the base step.
    order : sequence of str, optional
        Gauss--Seidel order (overrides the scene's ``flexrobot:StepOrder``).

    Returns
    -------
    SystemStructure

    Raises
    ------
    InvalidSystemStructure
        Listing every problem found by phases 2 and 3.
    SignatureMismatch
        Connected components carry different ``model_signature`` values.
    """
    parameter_set = parameter_set if parameter_set is not None else ref.parameter_set
    scene = parse_scene(ref)
    checked = validate_scene(scene, replace=replace, resolver=resolver, stop=stop, step=step, order=order)
    params = resolve_parameters(scene, checked.fmus, parameter_set=parameter_set, overrides=overrides,
                                replaced=tuple(replace or ()))
    src = str(ref.ssd)
    problems = list(checked.problems) + list(params.problems)
    if problems:
        raise InvalidSystemStructure(src, problems)
    check_signatures(src, checked.fmus, params.values, checked.connections)
    components = tuple(
        Component(c.name, c.source, checked.fmus[c.name], checked.decimation[c.name],
                  tuple(checked.declared[c.name].items()),
                  MappingProxyType(dict(params.values[c.name])), MappingProxyType(dict(params.origins[c.name])),
                  checked.publish[c.name])
        for c in scene.components)
    # an explicit order (--order, or the scene's flexrobot:StepOrder) is the zero-delay override;
    # without one the order is derived from the FMUs' ModelStructure dependencies
    explicit = [o for o in order if o] if order is not None else list(scene.step_order)
    order_origin = ("--order" if order is not None else "flexrobot:StepOrder") if explicit else None
    final_order = checked.order if explicit else derived_order([c.name for c in scene.components],
                                                               checked.connections, checked.fmus, src)
    return SystemStructure(ref.name, scene.description, Path(ref.ssd), Path(ref.root), components,
                           checked.connections, checked.start_time, float(checked.stop_time),
                           float(checked.base_step), final_order, checked.metrics, parameter_set,
                           order_origin)
