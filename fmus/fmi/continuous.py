"""Base adapter for continuous-time FMUs integrated internally by a :class:`~.integrator.Stepper`.

A subclass supplies the dynamics through hooks and gets the integrator parameters, the
restart-per-communication-point stepping, the failure mapping and the hidden state for
get/set FMU state.

Ports added by this base
------------------------
Parameters:
    ``method`` (String)    integrator, one of :data:`~.integrator.METHODS`
    ``rtol`` (Real, 1)     relative tolerance of the adaptive methods
    ``atol`` (Real, 1)     absolute tolerance of the adaptive methods (units of the state)
    ``max_step`` (Real, s) largest internal step; 0 = unlimited (RK4: sub-step length)
``input_hold`` (String) only where a subclass declares it (:meth:`ContinuousSlave.input_hold_ports`):
                       ``zero`` (default) holds the inputs over the step; ``first`` extrapolates
                       them linearly from the previous communication point's inputs

Input hold
----------
A master sets the inputs at t_k and calls ``do_step(t_k, h)``; with ``input_hold = zero`` the
FMU integrates with u(t) = u_k over [t_k, t_k + h], an error of first order in h for an input
that varies smoothly. pythonfmu 0.7 does not expose ``fmi2SetRealInputDerivatives``, so
``input_hold = first`` estimates the slope from the previous communication point:
u(t) = u_k + (u_k - u_{k-1}) (t - t_k) / (t_k - t_{k-1}), exact for a linear input and of
second order for a smooth one. The first step after initialization (no previous point) holds
u_k. Inputs that are piecewise constant by design (every controller output) must keep
``zero``: extrapolating across a held command's jump is wrong. With ``first`` the fixed-step
methods still run compiled whole steps (the slope is handed to ``whole_step``, which ramps the
input at every stage time as :meth:`ContinuousSlave._ramped` does), and the previous point's
(t, u) is part of the FMU state.

Hooks
-----
``_x0() -> ndarray``                initial state, from the parameters
``_input_vector() -> ndarray``      inputs, read at the communication point and held
``_rhs(t, x, u) -> ndarray``        x' = f(t, x, u)
``_jacobian(t, x, u)``              d f / d x, or None to let implicit solvers difference
``_publish(t, x, u)``               set the outputs from the state at t
"""

from __future__ import annotations

import math
from contextlib import nullcontext
from typing import ClassVar, Sequence

import numpy as np

from flexrobot.errors import FlexrobotError, IntegrationFailed, InvalidParameter
from flexrobot.fmi import STEP_REL_TOL, FlexrobotSlave, Port
from flexrobot.numerics.integrator import METHODS, Stepper

_NO_GUARD = nullcontext()       # reentrant and reusable: no numpy error state to set

__all__ = ["ContinuousSlave", "ModelPlantSlave", "INPUT_HOLDS"]

#: values of the ``input_hold`` parameter
INPUT_HOLDS = ("zero", "first")


class ContinuousSlave(FlexrobotSlave):
    """Continuous-time FMU: integrates over each ``do_step``, publishes the state at t + h."""

    DEFAULT_METHOD: ClassVar[str] = "RK45"
    #: a communication step that needs more internal steps is reported as a divergence
    #: (fmi2Discard with the time) instead of grinding on: the host must never hang
    MAX_INTERNAL_STEPS: ClassVar[int] = 200_000
    DEFAULT_RTOL: ClassVar[float] = 1e-8
    DEFAULT_ATOL: ClassVar[float] = 1e-10
    DEFAULT_MAX_STEP: ClassVar[float] = 0.0
    HAS_JACOBIAN: ClassVar[bool] = False

    def input_hold_ports(self) -> Sequence[Port]:
        """The ``input_hold`` parameter (String, ``zero`` | ``first``), for subclasses that offer it."""
        return (
            Port("input_hold", "parameter", type="String", start="zero",
                 description="input hold over a communication step: zero (held at the communication "
                             "point's value) or first (extrapolated linearly from the previous "
                             "communication point's input; not for piecewise-constant commands)"),
        )

    def integrator_ports(self) -> Sequence[Port]:
        return (
            Port("method", "parameter", type="String", start=self.DEFAULT_METHOD,
                 description=f"integrator: one of {', '.join(METHODS)} (restarted at every "
                             f"communication point)"),
            Port("rtol", "parameter", start=self.DEFAULT_RTOL, unit="1",
                 description="relative tolerance of the adaptive integrators, dimensionless"),
            Port("atol", "parameter", start=self.DEFAULT_ATOL, unit="1",
                 description="absolute tolerance of the adaptive integrators: one number, applied to "
                             "every state component in that component's own unit"),
            Port("max_step", "parameter", start=self.DEFAULT_MAX_STEP, unit="s",
                 description="largest internal step, s; 0 = unlimited (RK4: one sub-step per "
                             "communication step)"),
        )

    # ------------------------------------------------------------------ hooks to override
    def _x0(self) -> np.ndarray:
        raise NotImplementedError

    def _input_vector(self) -> np.ndarray:
        """The inputs held over the step, as a fresh float array (the step keeps it)."""
        raise NotImplementedError

    def _rhs(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _jacobian(self, t: float, x: np.ndarray, u: np.ndarray):
        return None

    def _publish(self, t: float, x: np.ndarray, u: np.ndarray) -> None:
        """Set the outputs from the state x at t (the stepper's own state array, which it
        replaces and never mutates: it may be kept) and the input u held over the step."""
        raise NotImplementedError

    def _publish_is_quiet(self) -> bool:
        """True if :meth:`_publish` runs no numpy arithmetic that could overflow (a compiled
        model's outputs): the step then skips ``numpy.errstate`` (about 1.8 µs). The
        integration loops guard themselves (:class:`~flexrobot.numerics.integrator.Stepper`)."""
        return False

    def _setup_model(self) -> None:
        """Heavy model construction (before the stepper is made)."""

    # ------------------------------------------------------------------ machinery
    def _check_parameters(self) -> None:
        super()._check_parameters()
        if self.method not in METHODS:
            raise InvalidParameter("method", self.method, f"expected one of {list(METHODS)}", self.instance_name)
        for field in ("rtol", "atol"):
            value = getattr(self, field)
            if not value > 0.0:
                raise InvalidParameter(field, value, "must be > 0", self.instance_name)
        if not self.max_step >= 0.0:
            raise InvalidParameter("max_step", self.max_step, "must be >= 0 (0: unlimited)", self.instance_name)
        hold = getattr(self, "input_hold", "zero")
        if hold not in INPUT_HOLDS:
            raise InvalidParameter("input_hold", hold, f"expected one of {list(INPUT_HOLDS)}", self.instance_name)

    def _initialize(self) -> None:
        self._setup_model()
        jac = self._jacobian_callable()
        self._first_hold = getattr(self, "input_hold", "zero") == "first"
        self._u_prev = None          # (t, u) of the previous communication point (input_hold = first)
        self._ramp = (0.0, None)     # (t_k, slope) of the current step's extrapolated input
        whole_step = getattr(getattr(self, "model", None), "whole_step", None)
        if self._first_hold:
            # the Python loops and scipy ramp through fun; a compiled whole step gets the slope
            fun = self._rhs_ramp
            jac = None if jac is None else self._jacobian_ramp
        else:
            fun = self._rhs
        self.stepper = Stepper(fun, method=self.method, rtol=self.rtol, atol=self.atol,
                               max_step=self.max_step, jac=jac, name=self.instance_name,
                               max_internal_steps=self.MAX_INTERNAL_STEPS, whole_step=whole_step)
        self.stepper.reset(self.start_time, self._x0())
        self._quiet_publish = bool(self._publish_is_quiet())
        u = self._input_vector()
        self._publish(self.start_time, self.stepper.x, u)

    def _jacobian_callable(self):
        return self._jacobian if self.HAS_JACOBIAN else None

    def _ramped(self, t, u):
        t0, slope = self._ramp
        return u if slope is None else u + slope * (t - t0)

    def _rhs_ramp(self, t, x, u):
        return self._rhs(t, x, self._ramped(t, u))

    def _jacobian_ramp(self, t, x, u):
        return self._jacobian(t, x, self._ramped(t, u))

    def _set_ramp(self, t: float, u: np.ndarray) -> None:
        """input_hold = first: the slope from the previous communication point to this one."""
        prev = self._u_prev
        slope = None
        if prev is not None and t > prev[0]:
            slope = (u - prev[1]) / (t - prev[0])
        self._ramp = (t, slope)

    def _do_step(self, t: float, h: float) -> bool:
        st = self.stepper
        if abs(st.t - t) > STEP_REL_TOL * max(1.0, abs(t)):
            self.log_error(f"{self._where(t)}: communication point t = {t!r} s does not continue the "
                           f"state at t = {st.t!r} s (restore an FMU state to go back)")
            return False
        st.t = t  # the master's time is authoritative (no accumulated round-off)
        u = np.asarray(self._input_vector(), dtype=float)     # a fresh array (the hook's contract)
        saved = (st.t, st.x, st.h_abs)  # step() replaces, never mutates, these
        first = self._first_hold
        if first:
            self._set_ramp(t, u)
        try:
            # overflow on the way to a non-finite state is detected and reported as a discard;
            # numpy's RuntimeWarnings would only be noise on the host's stderr (the stepper's
            # loops guard themselves; a compiled step and publish run no numpy arithmetic)
            with (_NO_GUARD if self._quiet_publish and not first
                  else np.errstate(over="ignore", invalid="ignore", divide="ignore")):
                x = st.step(h, u, slope=self._ramp[1] if first else None)
                self._publish(t + h, x, self._ramped(t + h, u) if first else u)
            if first:
                self._u_prev = (t, u)
        except IntegrationFailed:
            st.t, st.x, st.h_abs = saved
            raise
        except (FlexrobotError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            st.t, st.x, st.h_abs = saved  # transactional: outputs and state stay at t
            raise IntegrationFailed(f"outputs at t + h = {t + h:.9g} s failed: {type(exc).__name__}: {exc}",
                                    t) from exc
        return True

    def _get_extra_state(self):
        state = {"stepper": self.stepper.get_state()}
        if self._first_hold:
            prev = self._u_prev
            state["u_prev"] = None if prev is None else [prev[0], prev[1].tolist()]
        return state

    def _set_extra_state(self, state) -> None:
        self.stepper.set_state(state["stepper"])
        if self._first_hold:
            prev = state.get("u_prev")
            self._u_prev = None if prev is None else (float(prev[0]), np.array(prev[1], dtype=float))



class ModelPlantSlave(ContinuousSlave):
    """A continuous-time FMU over a core model object with ``derivatives(t, x, u)`` and
    ``jacobian(t, x, u)`` (the planar and 3-D plants): the inputs are the Real input ports named
    in ``self._input_ports``, concatenated in order and held over the step."""

    def _gather(self) -> list:
        # as Python floats: numpy.hstack of a dozen scalars and short vectors costs about 8 µs
        vals = []
        for name in self._input_ports:
            v = getattr(self, name)
            if isinstance(v, np.ndarray):
                vals.extend(v.ravel().tolist())
            else:
                vals.append(v)
        return vals

    def _initialize(self):
        # when the input ports are exactly the Real inputs (every plant here), one gather of them
        # serves the finiteness check and the step (see _nonfinite_input)
        self._gather_checks = sorted(p.name for p in self._real_inputs) == sorted(self._input_ports)
        self._checked_inputs = None
        super()._initialize()

    def _nonfinite_input(self):
        # a finite sum means every input is finite, and the step takes the values gathered here;
        # a sum that overflows, or a non-finite value, goes to the exact test
        self._checked_inputs = None
        if self._gather_checks:
            vals = self._gather()
            if math.isfinite(sum(vals)):
                self._checked_inputs = vals
                return None
        return super()._nonfinite_input()

    def _input_vector(self):
        vals, self._checked_inputs = self._checked_inputs, None     # this step's, just checked
        return np.array(self._gather() if vals is None else vals, dtype=float)

    def _rhs(self, t, x, u):
        return self.model.derivatives(t, x, u)

    def _jacobian(self, t, x, u):
        return self.model.jacobian(t, x, u)
