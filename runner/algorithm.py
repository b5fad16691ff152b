r"""Algorithm: order and step the components, move values along the connections.

Ticks
-----
Time is an integer tick count ``k``: ``t_k = start + k h`` with the base step ``h``, the
double nearest to that exact decimal (:class:`~flexrobot.runner.timegrid.TimeGrid`; the
floating-point ``start + k * h`` is one ulp off at ``35 * 0.01``, libcosim's nanosecond clock
gives the same doubles as ours); it is never accumulated with ``+=``. The step passed to
``fmi2DoStep(t_k, h_k)`` is ``h_k = t_{k+d} - t_k`` of those doubles, as libcosim passes it: the
subtraction is exact, so an FMU's own ``t_k + h_k`` is the next communication point to the
bit (a constant ``h`` is not: ``0.05 + 0.01`` is ``0.060000000000000005``). Component ``i`` has a
decimation factor ``d_i`` (from ``osp:StepSizeHint`` = ``d_i * h``, or our ``flexrobot:Decimation factor="d_i"``). It steps at
the ticks with ``k % d_i == 0``, with ``do_step(t_k, d_i * h)``, and *publishes* (its outputs
are read, recorded and transferred) when that step ends, after the macro step that ends at
``t_{k+d_i}`` -- as libcosim does. Inputs are held by zero-order hold: an input keeps the
last value transferred to it.

Publish at step start (``flexrobot:Decimation factor="d" publish="start"``)
---------------------------------------------------------------------------
A *discrete-time* component's outputs after ``do_step(t_k, d h)`` are the values it holds
over ``[t_k, t_k + d h)`` (see below), so waiting for the step's end delays them by ``d - 1``
base steps for no reason: a controller at period T feeding an actuator stepped at T/10 then
acts one sample late. With ``publish="start"`` the runner reads its outputs right after its
``do_step`` at ``t_k`` and treats them, for transfers, like those of an undecimated
component: under Gauss--Seidel they are transferred at once (components later in the order
see them at ``t_k``, the others at ``t_{k+1}``); under Jacobi a connection to a component
with factor ``d_b`` transfers when ``(k + 1) % d_b == 0`` (Jacobi's own one base step of
delay remains). Its CSV rows ``k + 1 ... k + d`` hold the values computed at ``t_k``. This is
wrong for a continuous-time component (its outputs after the step belong to ``t_k + d h``);
the default, ``publish="end"``, is libcosim's behaviour, and other tools ignore the attribute.

Time semantics of a step (every FMU of this project follows it)
----------------------------------------------------------------
- A **discrete-time law** (LQR, tracker, vibration control) reads its inputs at ``t_k`` in
  ``do_step(t_k, h)``; it publishes the output it holds over ``[t_k, t_k + h)``, computed from
  those inputs and from ``t_k``. With ``delay_compensation = "predict"`` (the default of the
  maneuver LQR and the docking vibration law) it assumes that output acts over
  ``[t_{k+1}, t_{k+2})``, as in every Jacobi master, and predicts the state one sample ahead.
- A **pure time source** (maneuver generator, planar target) publishes its value *for*
  ``t_k + h`` after ``do_step(t_k, h)`` (and for ``t_0`` after initialization).
- A **continuous-time** component (plant, actuator lag) integrates over ``[t_k, t_k + h]``
  with its inputs held, and publishes its state at ``t_k + h``.
- Every output is computed in ``fmi2DoStep``: ``ModelStructure`` declares
  ``dependencies=""``, so under FMI semantics it is consumed in the *next* macro step.
- Components compute ``k = round(t / T)`` rather than comparing floats.

The CSV row of tick ``k`` holds the values published after the macro step that ends at
``t_k`` (row 0: after initialization).

Which transfers happen within a macro step
------------------------------------------
- **No order given** (the portable scenes; the default): the order is derived from the FMUs'
  ``ModelStructure`` (:func:`flexrobot.runner.structure.derived_order`); only connections
  from direct-feedthrough outputs are transferred at once, every other one after all
  components have stepped. With every output at ``dependencies=""`` this *is* Jacobi, bit
  for bit, and the result is that of libcosim, Ecos and fmpy.ssp. An output without a
  ``dependencies`` attribute counts as feedthrough (transferred at once, SSD order).
- **An explicit order** (``flexrobot:StepOrder`` or ``--order``): the zero-delay override
  described below, master-specific: every transfer happens at once, and
  :func:`flexrobot.runner.api.zero_delay` sets ``delay_compensation = "none"``.

Gauss--Seidel in an explicit order (the zero-delay override)
------------------------------------------------------------
Components step one after another in the declared order (the scene's
``flexrobot:StepOrder components="a,b,c"`` annotation or ``--order a,b,c``; components not
named follow in SSD order). Right after a component steps, its outputs are transferred to
the inputs they feed, so a component later in the order sees them in the *same* macro step::

    macro step k:  t_k ─────────────────────────────────────► t_k+1
                   source.do_step(t_k) ─► y_k
                                           └─► ctrl.do_step(t_k, u=y_k) ─► c_k
                                                                 └─► plant.do_step(t_k, u=c_k)
                                                                         ─► x(t_k+1)

With sources and controllers first, actuators next and the plant last, the controller acts
on the plant with **no computational delay**. A component placed *before* the one it reads
from sees last step's value: a feedback path against the order carries one step of delay.

Jacobi (``--algorithm jacobi``, libcosim's semantics)
-----------------------------------------------------
All components due at tick ``k`` step from the values transferred at the end of the previous
macro step; transfers happen only after all have stepped. A connection from ``a`` (factor
``d_a``) to ``b`` (``d_b``) transfers when ``(k + 1) % lcm(d_a, d_b) == 0``, exactly as
libcosim's ``fixed_step_algorithm``::

    macro step k:  source.do_step(t_k) ─┐   ctrl.do_step(t_k) ─┐   plant.do_step(t_k) ─┐
                   (inputs from k-1)    │   (inputs from k-1)  │   (inputs from k-1)   │
                   ─────────────────────┴──────────────────────┴───────────────────────┴─►
                   transfer all outputs                                       k ─► k + 1

Every connection therefore carries **one sample of delay**: a chain controller → actuator →
plant lags two samples behind Gauss--Seidel. Initialization is the same for both: while the
FMUs are in initialization mode the connections are propagated ``n_components`` times (as
libcosim does), and the outputs after ``fmi2ExitInitializationMode`` are transferred before
the first step.

Stopping between macro steps
----------------------------
:data:`STOP` is checked once per macro step, before it starts: when a stop was requested
(:meth:`StopRequest.request`, by the ``run`` command's SIGINT/SIGTERM handler), the loop raises
the requested exception (``KeyboardInterrupt`` or
:class:`~flexrobot.runner.outcome.Terminated`) with rows ``0..k`` complete, so no exception is
ever raised inside a component's own code.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from flexrobot.errors import StepFailed
from flexrobot.runner.execution import Execution, Instance, status_name
from flexrobot.runner.timegrid import TimeGrid
from flexrobot.runner.structure import Connection, SystemStructure

ALGORITHMS = ("gauss-seidel", "jacobi")
_C = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Enumeration": ctypes.c_int,
      "Boolean": ctypes.c_int}
_KIND = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean"}
#: the FMI value kinds moved by the runner, with their setter and getter
_KINDS = (("Real", "fmi2SetReal", "fmi2GetReal"),
          ("Integer", "fmi2SetInteger", "fmi2GetInteger"),
          ("Boolean", "fmi2SetBoolean", "fmi2GetBoolean"))


@dataclass
class RawSeries:
    """Recorded values: ``time[k]`` and one column per recorded variable."""

    time: np.ndarray
    names: list[str]
    columns: list[np.ndarray]
    steps: int


class _Port:
    """Per component and kind (Real/Integer/Boolean): value references and buffers."""

    def __init__(self, kind: str, vrs: Sequence[int], buf=None):
        ct = ctypes.c_double if kind == "Real" else ctypes.c_int
        self.n = len(vrs)
        self.vr = (ctypes.c_uint * self.n)(*vrs)
        self.buf = buf if buf is not None else (ct * self.n)()


@dataclass(frozen=True, slots=True)
class Transfer:
    """One connection as a buffer copy: ``target[target_index] := factor * source[source_index] + offset``.

    Attributes
    ----------
    connection : Connection
        The scene's connection.
    target : ctypes array
        The input buffer of the end component (its values are set before its next step).
    target_index : int
        Index of the end variable in ``target``.
    source : ctypes array
        The output bus of the start component's kind.
    source_index : int
        Index of the start variable in ``source``.
    factor, offset : float
        The connection's linear transformation.
    period : int
        Jacobi transfers it when ``(k + 1) % period == 0``: ``lcm(d_start, d_end)`` of the
        decimation factors, with ``d_start = 1`` for a component publishing at step start.
    kind : {"Real", "Integer", "Boolean"}
        The value kind.
    identity : bool
        ``factor == 1 and offset == 0`` (a plain copy).
    """

    connection: Connection
    target: object
    target_index: int
    source: object
    source_index: int
    factor: float
    offset: float
    period: int
    kind: str
    identity: bool


class StopRequest:
    """A request to stop :func:`simulate` before its next macro step (set by a signal handler).

    Attributes
    ----------
    exc : BaseException or None
        What the loop raises at the next macro step (None: run on).
    forced : bool
        A second signal arrived and was raised at once (wherever the main thread was): a
        component failure caused by it (an exception raised inside its Python code) is then
        reported as this interrupt, not as the component's failure.
    """

    def __init__(self):
        self.exc: BaseException | None = None
        self.forced = False

    def request(self, exc: BaseException) -> None:
        """Ask the running simulation to raise ``exc`` before its next macro step.

        Parameters
        ----------
        exc : BaseException
            ``KeyboardInterrupt()`` for SIGINT, ``Terminated(signum)`` for SIGTERM.
        """
        self.exc = exc

    def clear(self) -> None:
        """Forget any request (at the start and the end of a run)."""
        self.exc, self.forced = None, False


#: the process's stop request, checked once per macro step by :func:`simulate`
STOP = StopRequest()


def _move(transfers: Sequence[Transfer]) -> None:
    """Copy the values along ``transfers`` (a plain copy when the transformation is the identity)."""
    for tr in transfers:
        sv = tr.source[tr.source_index]
        tr.target[tr.target_index] = sv if tr.identity else sv * tr.factor + tr.offset


@dataclass(frozen=True)
class Wiring:
    """Where every value lives: output buses, per-component ports and the connections as copies.

    Attributes
    ----------
    outputs : dict
        ``{component: {kind: [variable, ...]}}``: the outputs read after a step (connected or
        recorded).
    buses : dict
        ``{kind: ctypes array}``: one contiguous bus per kind holding every component's outputs.
    views : dict
        ``{kind: numpy view}`` of each bus (the recorded row).
    out_ports, in_ports : dict
        ``{(component, kind): _Port}``: value references and buffers (an output port's buffer is
        its slice of the bus).
    index : dict
        ``{(component, variable): (kind, bus index)}``.
    transfers : list of Transfer
        The non-String connections, in SSD order.
    string_connections : list of Connection
        String connections (moved through fmpy, one by one).
    """

    outputs: dict
    buses: dict
    views: dict
    out_ports: dict
    in_ports: dict
    index: dict
    transfers: list
    string_connections: list


@dataclass(frozen=True, slots=True)
class PortCalls:
    """One value kind of one component: the bound FMI setter and getter with their arguments."""

    set_fn: Callable
    in_vr: object
    n_in: int
    in_buf: object
    get_fn: Callable
    out_vr: object
    n_out: int
    out_buf: object


@dataclass(frozen=True, slots=True)
class StepEntry:
    """One component in the stepping order, ready for the tick loop.

    Attributes
    ----------
    inst : Instance
        The FMU instance.
    handle : ctypes pointer
        Its ``fmi2Component``.
    decimation : int
        It steps at the ticks ``k % decimation == 0``.
    step_size : float
        ``decimation * base_step`` (s), the nominal communication step; ``fmi2DoStep`` gets
        ``t_{k+d} - t_k`` of the time grid, which equals it to within an ulp.
    do_step : callable
        The bound ``fmi2DoStep``.
    ports : tuple of PortCalls
        Its value kinds with inputs or outputs.
    transfers : tuple of Transfer
        The connections it is the source of (moved at once under Gauss--Seidel).
    publish_now : bool
        It publishes right after its step (undecimated, or ``publish="start"``); otherwise when
        its step ends, after the macro step ending at ``t_{k + decimation}``.
    """

    inst: Instance
    handle: object
    decimation: int
    step_size: float
    do_step: Callable
    ports: tuple
    transfers: tuple
    publish_now: bool


def _wire(structure: SystemStructure, record: Sequence[tuple[str, str]]) -> Wiring:
    """Build buses, ports and connection copies."""
    comps = {c.name: c for c in structure.components}
    # outputs to read per component and kind: connected outputs + recorded variables
    outs: dict[str, dict[str, list[str]]] = {n: {"Real": [], "Integer": [], "Boolean": []} for n in comps}
    ins: dict[str, dict[str, list[str]]] = {n: {"Real": [], "Integer": [], "Boolean": []} for n in comps}
    string_conns = []
    for con in structure.connections:
        v = comps[con.start].fmu.variables[con.start_var]
        if v.type == "String":
            string_conns.append(con)
            continue
        kind = _KIND[v.type]
        if con.start_var not in outs[con.start][kind]:
            outs[con.start][kind].append(con.start_var)
        ins[con.end][kind].append(con.end_var)
    for comp, var in record:
        v = comps[comp].fmu.variables[var]
        kind = _KIND[v.type]
        if var not in outs[comp][kind]:
            outs[comp][kind].append(var)
    # one contiguous bus per kind, sliced per component
    buses, views, offsets = {}, {}, {}
    for kind in ("Real", "Integer", "Boolean"):
        total = sum(len(outs[n][kind]) for n in comps)
        ct = ctypes.c_double if kind == "Real" else ctypes.c_int
        bus = (ct * max(total, 1))()
        buses[kind] = bus
        views[kind] = np.frombuffer(bus, dtype=np.float64 if kind == "Real" else np.intc)[:total]
        off = 0
        for n in comps:
            offsets[(n, kind)] = off
            off += len(outs[n][kind])
    out_ports, in_ports = {}, {}
    index = {}  # (comp, var) -> (kind, bus index)
    for n, comp in comps.items():
        for kind in ("Real", "Integer", "Boolean"):
            names = outs[n][kind]
            off = offsets[(n, kind)]
            ct = ctypes.c_double if kind == "Real" else ctypes.c_int
            buf = (ct * len(names)).from_buffer(buses[kind], off * ctypes.sizeof(ct)) if names else None
            out_ports[(n, kind)] = _Port(kind, [comp.fmu.variables[v].vr for v in names], buf)
            for i, v in enumerate(names):
                index[(n, v)] = (kind, off + i)
            in_ports[(n, kind)] = _Port(kind, [comp.fmu.variables[v].vr for v in ins[n][kind]])
    transfers = []
    for con in structure.connections:
        if con in string_conns:
            continue
        kind, si = index[(con.start, con.start_var)]
        tj = ins[con.end][kind].index(con.end_var)
        # a component publishing at step start transfers like an undecimated one
        ds = 1 if comps[con.start].publish == "start" else comps[con.start].decimation
        period = math.lcm(ds, comps[con.end].decimation)
        transfers.append(Transfer(con, in_ports[(con.end, kind)].buf, tj, buses[kind], si, con.factor,
                                  con.offset, period, kind, con.factor == 1.0 and con.offset == 0.0))
    return Wiring(outs, buses, views, out_ports, in_ports, index, transfers, string_conns)


def _step_plan(structure: SystemStructure, ex: Execution, wiring: Wiring,
               at_once: Callable[[Transfer], bool] = lambda tr: True) -> list[StepEntry]:
    """The components in stepping order, with their bound FMI calls and the outgoing transfers
    that Gauss--Seidel makes right after the component steps (``at_once``)."""
    grid = TimeGrid(structure.start_time, structure.base_step)
    by_source: dict[str, list[Transfer]] = {c.name: [] for c in structure.components}
    for tr in wiring.transfers:
        by_source[tr.connection.start].append(tr)
    plan = []
    for name in structure.order:
        inst = ex.instances[name]
        d = inst.component.decimation
        ports = []
        for kind, sname, gname in _KINDS:
            ip, op = wiring.in_ports[(name, kind)], wiring.out_ports[(name, kind)]
            if ip.n or op.n:
                ports.append(PortCalls(inst.fn[sname], ip.vr, ip.n, ip.buf, inst.fn[gname], op.vr, op.n, op.buf))
        plan.append(StepEntry(inst, inst.handle, d, grid.step(d), inst.fn["fmi2DoStep"], tuple(ports),
                              tuple(tr for tr in by_source[name] if at_once(tr)),
                              d == 1 or inst.component.publish == "start"))
    return plan


def simulate(structure: SystemStructure, ex: Execution, *, algorithm: str = "gauss-seidel",
             record: Sequence[tuple[str, str]] = (),
             progress: Callable[[int], None] | None = None, chunk: int = 2000) -> RawSeries:
    """Initialize and run the co-simulation from start to stop.

    Parameters
    ----------
    structure : SystemStructure
        The validated scene.
    ex : Execution
        Instantiated (not yet initialized) FMUs.
    algorithm : {"gauss-seidel", "jacobi"}
        Ordering (see the module docstring).
    record : sequence of (component, variable)
        Variables to record at every tick.
    progress : callable, optional
        Called with the tick count after every ``chunk`` macro steps.
    chunk : int
        Progress granularity.

    Returns
    -------
    RawSeries

    Raises
    ------
    StepFailed
        A component returned fmi2Discard, fmi2Error or fmi2Fatal.
    """
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {ALGORITHMS}, not {algorithm!r}")
    wiring = _wire(structure, record)
    views, out_ports, in_ports = wiring.views, wiring.out_ports, wiring.in_ports
    string_conns = wiring.string_connections
    h, t0, n = structure.base_step, structure.start_time, structure.n_steps
    grid = TimeGrid(t0, h)
    tick_time = grid.time
    insts = ex.instances

    def get_outputs(inst: Instance, t: float):
        for kind, _sname, fname in _KINDS:
            p = out_ports[(inst.name, kind)]
            if p.n:
                inst.check(inst.fn[fname](inst.handle, p.vr, p.n, p.buf), fname, t)

    def set_inputs(inst: Instance, t: float):
        for kind, fname, _gname in _KINDS:
            p = in_ports[(inst.name, kind)]
            if p.n:
                inst.check(inst.fn[fname](inst.handle, p.vr, p.n, p.buf), fname, t)

    def strings(t: float):
        for con in string_conns:
            src, dst = insts[con.start], insts[con.end]
            vs = src.component.fmu.variables[con.start_var].vr
            vd = dst.component.fmu.variables[con.end_var].vr
            try:
                dst.slave.setString([vd], [src.slave.getString([vs])[0].decode("utf-8")])
            except Exception as exc:  # fmpy raises FMICallException
                raise StepFailed(con.end, t, f"String transfer failed ({exc})", dst.last_message()) from None

    def init_pass():
        for inst in insts.values():
            get_outputs(inst, t0)
        _move(wiring.transfers)
        strings(t0)
        for inst in insts.values():
            set_inputs(inst, t0)

    ex.initialize(connections_pass=init_pass)
    for inst in insts.values():
        get_outputs(inst, t0)
    _move(wiring.transfers)
    strings(t0)

    # recording buffers: one row per tick
    rec_kinds = [k for k in ("Real", "Integer", "Boolean") if views[k].size]
    rec = {k: np.empty((n + 1, views[k].size), dtype=views[k].dtype) for k in rec_kinds}
    for k in rec_kinds:
        rec[k][0] = views[k]

    gauss_seidel = algorithm == "gauss-seidel"
    explicit = structure.order_origin is not None

    def at_once(tr: Transfer) -> bool:
        """Gauss--Seidel moves this connection right after its source steps: always under an
        explicit order (the zero-delay override), else only a direct feedthrough."""
        return gauss_seidel and (explicit or structure.feedthrough(tr.connection))

    plan = _step_plan(structure, ex, wiring, at_once)
    groups: dict[int, list[Transfer]] = {}
    for tr in wiring.transfers:  # moved after every component has stepped (Jacobi, FMI semantics)
        if not at_once(tr):
            groups.setdefault(tr.period, []).append(tr)
    jacobi_groups = sorted(groups.items())
    real_view = views["Real"] if "Real" in rec else None
    rec_real = rec.get("Real")
    other = [(rec[k], views[k]) for k in rec_kinds if k != "Real"]
    has_strings = bool(string_conns)

    def fail(inst, what, code, t):
        inst.worst = max(inst.worst, code)  # close() must know it, whatever is raised here
        if STOP.forced and STOP.exc is not None:  # the forced interrupt broke the component's call
            raise STOP.exc
        raise StepFailed(inst.name, t, f"{status_name(code)} from {what}", inst.last_message())

    deferred = [entry for entry in plan if not entry.publish_now]  # publish when their step ends

    def publish(entry: StepEntry, t: float):
        """Read a component's outputs into the bus; under Gauss--Seidel, move them at once."""
        c = entry.handle
        for p in entry.ports:
            if p.n_out:
                st = p.get_fn(c, p.out_vr, p.n_out, p.out_buf)
                if st > 1:
                    fail(entry.inst, "fmi2GetReal/Integer/Boolean", st, t)
        if gauss_seidel:
            _move(entry.transfers)

    def step(entry: StepEntry, t: float, h_k: float):
        """Set a component's inputs and step it from ``t`` over ``h_k`` (to the next point)."""
        c = entry.handle
        for p in entry.ports:
            if p.n_in:
                st = p.set_fn(c, p.in_vr, p.n_in, p.in_buf)
                if st > 1:
                    fail(entry.inst, "fmi2SetReal/Integer/Boolean", st, t)
        st = entry.do_step(c, t, h_k, 1)
        if st > 1:
            fail(entry.inst, "fmi2DoStep", st, t)

    def run(k0: int, k1: int):
        for k in range(k0, k1):
            if STOP.exc is not None:  # a stop was requested: rows 0..k are complete
                raise STOP.exc
            t = tick_time(k)
            h1 = tick_time(k + 1) - t  # exact (Sterbenz): t + h1 is t_{k+1} to the bit
            for entry in plan:
                d = entry.decimation
                if d != 1:
                    if k % d:
                        continue
                    step(entry, t, tick_time(k + d) - t)
                else:
                    step(entry, t, h1)
                if entry.publish_now:  # undecimated, or publish="start"; the others when their step ends
                    publish(entry, t)
            kk = k + 1
            for entry in deferred:
                if kk % entry.decimation == 0:
                    publish(entry, t)
            if jacobi_groups:
                for d, trs in jacobi_groups:
                    if d == 1 or kk % d == 0:
                        _move(trs)
            if has_strings:
                strings(t)
            if rec_real is not None:
                rec_real[kk] = real_view
            for arr, view in other:
                arr[kk] = view

    def series(rows: int) -> RawSeries:
        """The recorded rows ``0 .. rows - 1``."""
        time = grid.times(rows)
        names, columns = [], []
        for comp, var in record:
            kind, i = wiring.index[(comp, var)]
            names.append(f"{comp}.{var}")
            columns.append(rec[kind][:rows, i].copy() if rows <= n else rec[kind][:, i])
        return RawSeries(time, names, columns, rows - 1)

    k = 0
    try:
        while k < n:
            k1 = min(n, k + chunk)
            run(k, k1)
            k = k1
            if progress is not None:
                progress(k)
    except BaseException as exc:  # a failed step or an interrupt: attach the completed rows
        if isinstance(exc, StepFailed) and getattr(exc, "t", None) is not None:
            # rows 0 .. j are complete, j = the macro step that failed (its start is row j)
            j = int(round((exc.t - t0) / h))
        else:  # an interrupt raised before macro step j: rows 0 .. j are complete
            j = _failed_tick(exc, run.__code__, k)
        with contextlib.suppress(AttributeError):  # an exception without a __dict__
            exc.partial = series(max(1, min(j, n) + 1))
            if getattr(exc, "t", None) is None:
                exc.t = tick_time(j)
        raise
    return series(n + 1)


def _failed_tick(exc: BaseException, run_code, default: int) -> int:
    """The tick ``k`` of the macro step that raised (rows ``0..k`` are complete)."""
    tb = exc.__traceback__
    while tb is not None:
        if tb.tb_frame.f_code is run_code:
            return int(tb.tb_frame.f_locals.get("k", default))
        tb = tb.tb_next
    return default
