"""Typed exceptions of flexrobot, one module for the whole project.

Every exception subclasses a built-in so callers may catch either. Messages name
the component (or file), the field (or variable) and the offending value.
"""

from __future__ import annotations


class FlexrobotError(Exception):
    """Mixin base of every flexrobot error (the CLI prints these without a traceback)."""


class UsageError(FlexrobotError, ValueError):
    """A malformed command-line argument or option combination (exit status 2)."""


# --- physics / core library -------------------------------------------------------
class InvalidParameter(FlexrobotError, ValueError):
    """A model or controller parameter is out of its domain (names field and value)."""

    def __init__(self, field: str, value, reason: str, where: str = ""):
        self.field, self.value, self.reason, self.where = field, value, reason, where
        prefix = f"{where}: " if where else ""
        super().__init__(f"{prefix}parameter {field!r} = {value!r}: {reason}")


class SingularConfiguration(FlexrobotError, ArithmeticError):
    """A Jacobian or mass matrix is (numerically) singular at time ``t``."""

    def __init__(self, message: str, t: float | None = None):
        self.t = t
        super().__init__(message if t is None else f"t = {t:.6g} s: {message}")


class IntegrationFailed(FlexrobotError, RuntimeError):
    """An integration step failed or diverged (non-finite state, solver failure)."""

    def __init__(self, message: str, t: float | None = None):
        self.t = t
        super().__init__(message if t is None else f"t = {t:.6g} s: {message}")


class NonFiniteInput(FlexrobotError, ValueError):
    """An input or parameter is NaN or Inf."""


# --- scenes / runner --------------------------------------------------------------
class InvalidSystemStructure(FlexrobotError, ValueError):
    """An SSD/SSP scene is malformed or inconsistent; ``problems`` lists every one found."""

    def __init__(self, source: str, problems: list[str] | str):
        self.source = source
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        body = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{source}: {len(self.problems)} problem(s):\n{body}")


class AlgebraicLoop(InvalidSystemStructure):
    """Direct-feedthrough connections form a cycle; ``components`` names the loop's members."""

    def __init__(self, source: str, problem: str, components):
        self.components = list(components)
        super().__init__(source, problem)


class SignatureMismatch(FlexrobotError, ValueError):
    """Two connected components carry different ``model_signature`` values."""


class StepFailed(FlexrobotError, RuntimeError):
    """A component returned fmi2Discard/fmi2Error during a co-simulation step."""

    def __init__(self, component: str, t: float, status: str, log: str = ""):
        self.component, self.t, self.status, self.log = component, t, status, log
        msg = f"component {component!r} failed at t = {t:.6g} s with {status}"
        if log:
            msg += f": {log}"
        super().__init__(msg)


class StepTimeout(StepFailed):
    """A component's FMI call did not return within the step timeout (``--step-timeout``).

    Parameters
    ----------
    component : str
        The component (instance name).
    t : float
        The call's time, s (a ``fmi2DoStep``'s communication point).
    call : str
        The FMI function, e.g. ``fmi2DoStep``.
    timeout_s : float
        The step timeout in force, s.
    detail : str
        What became of the run (appended after ``; ``).
    origin : str
        Where the timeout was set: ``--step-timeout``, ``flexrobot:StepTimeout`` or ``default``.
    """

    def __init__(self, component: str, t: float, call: str, timeout_s: float, detail: str = "",
                 origin: str = "--step-timeout"):
        self.call, self.timeout_s = call, timeout_s
        super().__init__(component, t, f"no return from {call} within {timeout_s:g} s")
        RuntimeError.__init__(self, f"component {component!r} did not return from {call} at t = {t:.6g} s "
                                    f"within the step timeout of {timeout_s:g} s ({origin})"
                                    + (f"; {detail}" if detail else ""))


class ComponentCrashed(StepFailed):
    """The simulation process died by a signal (SIGSEGV, SIGKILL, ...) during a component's FMI call.

    Parameters
    ----------
    component : str or None
        The component whose call was in progress (None: no call was).
    t : float
        The call's time, s (or the last call's, or NaN).
    call : str
        The FMI function in progress (or the last one).
    signal_name : str
        E.g. ``SIGSEGV (signal 11)``.
    """

    def __init__(self, component: str | None, t: float, call: str, signal_name: str):
        self.call, self.signal_name = call, signal_name
        super().__init__(component or "?", t, f"{signal_name} in {call}")
        if component is not None:
            msg = f"component {component!r} crashed with {signal_name} in {call} at t = {t:.6g} s"
        else:
            msg = f"the simulation process died with {signal_name} outside any component call" + \
                  (f" (the last: {call} at t = {t:.6g} s)" if call else "")
        RuntimeError.__init__(self, msg + " (no rows kept)")


class UnsafeArchive(FlexrobotError, ValueError):
    """An .ssp archive has entries escaping the target directory, absolute paths or links."""


class BuildFailed(FlexrobotError, RuntimeError):
    """Building an FMU failed."""


class MetricsFailed(FlexrobotError, RuntimeError):
    """A scene's metrics hook (``flexrobot:Metrics``) could not be imported or failed."""


# --- paper 2 docking controllers (tracker, target, vibration control) -----------------
class TargetOutsideWorkspace(FlexrobotError, ValueError):
    """The target position left the declared workspace at time ``t``."""

    def __init__(self, message: str, t: float | None = None):
        self.t = t
        super().__init__(message if t is None else f"t = {t:.6g} s: {message}")


class TrackerSingular(FlexrobotError, ArithmeticError):
    """The original Liapunov law's denominator zᵀJw vanished (paper 2, Eq. 32) at time ``t``."""

    def __init__(self, message: str, t: float | None = None):
        self.t = t
        super().__init__(message if t is None else f"t = {t:.6g} s: {message}")
