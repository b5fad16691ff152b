"""Stepper for continuous-time FMUs: integrate over one communication step, inputs held.

The co-simulation rule is: at a communication point t_k the master sets the inputs, then
``do_step(t_k, h)`` integrates ``x' = f(t, x, u_k)`` over [t_k, t_k + h] with u_k held, and the
FMU publishes its state at t_k + h. Inputs may jump at communication points, so the
integrator **restarts at every communication point**: no solver history crosses a point.
The only thing carried over is the step size the variable-step solver last used, as the
first-step suggestion of the next restart (it saves the initial step-size search).

The stepper's full state is therefore ``(t, x, h_abs)``; :meth:`Stepper.get_state` /
:meth:`Stepper.set_state` save and restore it, and a restored stepper reproduces the original
bit for bit (the solver is rebuilt from the same numbers each step).

Methods
-------
``RK45``, ``DOP853``, ``RK23`` (explicit, adaptive), ``Radau``, ``BDF`` (implicit; give a
Jacobian: scipy's finite-difference Jacobian fails for the plant, whose equations never
contain the platform position X, Y), ``LSODA`` (automatic stiffness switching), all from
:mod:`scipy.integrate` (the ``OdeSolver`` classes ``solve_ivp`` drives, stepped here
directly to avoid its per-call overhead), and two fixed-step methods with
``ceil(h / max_step)`` equal sub-steps per communication step (one if ``max_step`` is 0):
``RK4``, classical Runge-Kutta, and ``DOP853-fixed``, the 12-stage, 8th-order Dormand-Prince
tableau of scipy's DOP853 (its class attributes ``A``, ``B``, ``C``) without error control:
12 right-hand sides per sub-step and none of the adaptive solver's per-step overhead, for
scenes whose communication step already resolves the dynamics (the docking scenes, where
one step per 1 ms sample matches the adaptive DOP853 to 1e-12, ``flexrobot bench docking``).
A fixed-step method cannot see its own error: the plant's energy guard and the finite-state
checks still apply.

Failures (a non-finite state, a solver failure, a right-hand side that raises, more than
``max_internal_steps`` internal steps in one communication step) raise
:class:`flexrobot.errors.IntegrationFailed` stating the time and the cause; the state is
left at the start of the failed step, so a master may roll back or retry.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from flexrobot.errors import IntegrationFailed, InvalidParameter
from flexrobot.numerics.tableau import dop853

__all__ = ["Stepper", "METHODS", "IMPLICIT_METHODS"]

#: scipy's adaptive solvers (``scipy.integrate`` classes), imported when one is used: the
#: fixed-step methods need no ``scipy.integrate`` (0.22 s of CPU at start-up)
_SCIPY = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
#: every accepted method name
METHODS = _SCIPY + ("RK4", "DOP853-fixed")
#: explicit fixed-step tableaux (A, B, C) beside RK4
_FIXED_TABLEAUX = {"DOP853-fixed": dop853()[1:]}


def _quiet():
    """The numpy error state of the Python integration loops: overflow on the way to a
    non-finite state is detected and reported (:class:`IntegrationFailed`); numpy's
    RuntimeWarnings would only be noise on the host's stderr. (A compiled whole step runs no
    numpy arithmetic and skips it: entering ``numpy.errstate`` costs about 1.8 µs.)"""
    return np.errstate(over="ignore", invalid="ignore", divide="ignore")


def _scipy_solver(name: str):
    """The ``scipy.integrate`` solver class of an adaptive method."""
    from scipy import integrate

    return getattr(integrate, name)


#: methods that use a Jacobian
IMPLICIT_METHODS = ("Radau", "BDF", "LSODA")


class Stepper:
    """Integrate ``x' = fun(t, x, u)`` one communication step at a time.

    Parameters
    ----------
    fun : callable ``fun(t, x, u) -> ndarray``
        Right-hand side; ``u`` is the input vector held over the step.
    method : str
        One of :data:`METHODS`.
    rtol, atol : float
        Tolerances of the adaptive methods (ignored by ``RK4``).
    max_step : float
        Largest internal step in s; 0 means unlimited (``RK4``: one sub-step per
        communication step).
    jac : callable ``jac(t, x, u) -> ndarray (n, n)``, optional
        d fun / d x, used by Radau, BDF and LSODA.
    max_internal_steps : int
        Guard against a runaway step loop (the host must never hang).
    name : str
        Used in messages.
    whole_step : callable, optional
        ``whole_step(method, t0, x, h, n, u, name) -> x`` integrating ``n`` fixed sub-steps of
        ``RK4`` or ``DOP853-fixed`` in one call (the compiled kernel,
        ``RobotModel.whole_step``), raising as the Python loops do (a non-finite state raises, so
        the state it returns is finite and is not tested again); it returns None for a
        method it does not cover, which then runs the Python loop. A step given a ``slope``
        (:meth:`step`) calls it with the keyword ``slope=`` as well: the input ramps as
        u(t) = u + (t − t0) slope over the step, which ``fun`` must then compute too.

    State
    -----
    t : float
        Time of the state, s.
    x : ndarray
        The state at ``t``.
    h_abs : float or None
        Last internal step size, the next restart's first-step suggestion.
    """

    def __init__(self, fun: Callable, *, method: str = "RK45", rtol: float = 1e-6, atol: float = 1e-9,
                 max_step: float = 0.0, jac: Callable | None = None, max_internal_steps: int = 200_000,
                 name: str = "integrator", whole_step: Callable | None = None):
        if method not in METHODS:
            raise InvalidParameter("method", method, f"expected one of {list(METHODS)}", name)
        for field, value in (("rtol", rtol), ("atol", atol)):
            if not (math.isfinite(value) and value > 0.0):
                raise InvalidParameter(field, value, "must be finite and > 0", name)
        if not (math.isfinite(max_step) and max_step >= 0.0):
            raise InvalidParameter("max_step", max_step, "must be finite and >= 0 (0: unlimited)", name)
        self.fun, self.jac = fun, jac
        self.method, self.rtol, self.atol, self.max_step = method, float(rtol), float(atol), float(max_step)
        self.max_internal_steps = int(max_internal_steps)
        self.name = name
        self.whole_step = whole_step
        self.t = 0.0
        self.x = np.zeros(0)
        self.h_abs: float | None = None
        self.n_internal_steps = 0  # statistics of the last communication step
        self._slope = None         # input slope of the current step (step(slope=...))

    # ------------------------------------------------------------------ state
    def reset(self, t0: float, x0) -> None:
        """Start at time ``t0`` with state ``x0`` (copied); forgets the step-size suggestion."""
        x0 = np.array(x0, dtype=float)
        if not np.all(np.isfinite(x0)):
            raise IntegrationFailed(f"{self.name}: non-finite initial state {x0.tolist()}", t0)
        self.t, self.x, self.h_abs = float(t0), x0, None

    def get_state(self) -> dict:
        """The full state as plain JSON-compatible data (floats are exact)."""
        return {"t": self.t, "x": self.x.tolist(), "h_abs": self.h_abs}

    def set_state(self, state: dict) -> None:
        self.t = float(state["t"])
        self.x = np.array(state["x"], dtype=float)
        self.h_abs = None if state["h_abs"] is None else float(state["h_abs"])

    # ------------------------------------------------------------------ stepping
    def step(self, h: float, u=None, slope=None) -> np.ndarray:
        """Integrate from ``self.t`` to ``self.t + h`` with input ``u`` held; return the new state.

        Parameters
        ----------
        h : float
            Communication step, s.
        u : ndarray, optional
            Input at ``self.t``, passed to ``fun``.
        slope : ndarray, optional
            du/dt over the step, handed to ``whole_step`` only (``input_hold = first``): ``fun``
            is expected to apply the same ramp u + (t − t0) slope itself, so the Python loops
            and the compiled whole step integrate the same input.

        Raises
        ------
        IntegrationFailed
            Non-finite state, solver failure, failing right-hand side, or too many steps.
            The stepper's state is unchanged.
        """
        t0 = self.t
        if not (math.isfinite(h) and h > 0.0):
            raise IntegrationFailed(f"{self.name}: invalid step size h = {h!r}", t0)
        u = None if u is None else np.asarray(u, dtype=float)
        self._slope = None if slope is None else np.asarray(slope, dtype=float)
        self._whole_done = False
        try:
            if self.method == "RK4":
                x, h_abs = self._rk4(t0, h, u)
            elif self.method in _FIXED_TABLEAUX:
                x, h_abs = self._fixed_tableau(t0, h, u, *_FIXED_TABLEAUX[self.method])
            else:
                x, h_abs = self._scipy(t0, h, u)
        except IntegrationFailed:
            raise
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            raise IntegrationFailed(f"{self.name} ({self.method}): right-hand side failed: "
                                    f"{type(exc).__name__}: {exc}", t0) from exc
        if not self._whole_done and not np.all(np.isfinite(x)):
            raise IntegrationFailed(f"{self.name} ({self.method}): state became non-finite "
                                    f"over [{t0:.9g}, {t0 + h:.9g}] s", t0)
        self.t = t0 + h
        self.x = x
        self.h_abs = h_abs
        return x

    def _whole(self, t0: float, h: float, n: int, u):
        if self._slope is None:
            x = self.whole_step(self.method, t0, self.x, h, n, u, self.name)
        else:
            x = self.whole_step(self.method, t0, self.x, h, n, u, self.name, slope=self._slope)
        self._whole_done = x is not None          # a whole step's state is finite (it raises otherwise)
        return x

    def _rk4(self, t0: float, h: float, u):
        n = 1 if self.max_step == 0.0 else max(1, math.ceil(h / self.max_step * (1 - 1e-12)))
        if n > self.max_internal_steps:
            raise IntegrationFailed(f"{self.name} (RK4): {n} sub-steps exceed max_internal_steps", t0)
        dt = h / n
        x = self.whole_step and self._whole(t0, h, n, u)
        if x is not None:
            self.n_internal_steps = n
            return x, dt
        with _quiet():
            return self._rk4_loop(t0, n, dt, u)

    def _rk4_loop(self, t0: float, n: int, dt: float, u):
        f = self.fun
        x = self.x.copy()
        for i in range(n):
            t = t0 + i * dt
            k1 = f(t, x, u)
            if not np.all(np.isfinite(k1)):
                raise IntegrationFailed(f"{self.name} (RK4): non-finite derivative at t = {t:.9g} s", t0)
            k2 = f(t + 0.5 * dt, x + 0.5 * dt * k1, u)
            k3 = f(t + 0.5 * dt, x + 0.5 * dt * k2, u)
            k4 = f(t + dt, x + dt * k3, u)
            x = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            if not np.all(np.isfinite(x)):
                raise IntegrationFailed(f"{self.name} (RK4): state became non-finite at sub-step "
                                        f"{i + 1}/{n} (dt = {dt:.3g} s)", t)
        self.n_internal_steps = n
        return x, dt

    def _fixed_tableau(self, t0: float, h: float, u, A, B, C):
        n = 1 if self.max_step == 0.0 else max(1, math.ceil(h / self.max_step * (1 - 1e-12)))
        if n > self.max_internal_steps:
            raise IntegrationFailed(f"{self.name} ({self.method}): {n} sub-steps exceed max_internal_steps", t0)
        dt = h / n
        x = self.whole_step and self._whole(t0, h, n, u)
        if x is not None:
            self.n_internal_steps = n
            return x, dt
        with _quiet():
            return self._tableau_loop(t0, n, dt, u, A, B, C)

    def _tableau_loop(self, t0: float, n: int, dt: float, u, A, B, C):
        f = self.fun
        x = self.x.copy()
        stages = len(B)
        K = np.empty((stages, x.size))
        rows = [np.asarray(A[j, :j]) * dt for j in range(stages)]      # dt·a_j, once per step
        cdt = (np.asarray(C) * dt).tolist()
        bdt = np.asarray(B) * dt
        for i in range(n):
            t = t0 + i * dt
            K[0] = f(t, x, u)
            if not np.all(np.isfinite(K[0])):
                raise IntegrationFailed(f"{self.name} ({self.method}): non-finite derivative at t = {t:.9g} s", t0)
            for j in range(1, stages):
                K[j] = f(t + cdt[j], x + rows[j] @ K[:j], u)
            x = x + bdt @ K
            if not np.all(np.isfinite(x)):
                raise IntegrationFailed(f"{self.name} ({self.method}): state became non-finite at sub-step "
                                        f"{i + 1}/{n} (dt = {dt:.3g} s)", t)
        self.n_internal_steps = n
        return x, dt

    def _scipy(self, t0: float, h: float, u):
        t_end = t0 + h
        user_fun, name, method = self.fun, self.name, self.method

        def fun(t, x):
            # Strict: a non-finite derivative fails the step at once. Besides being the honest
            # answer, this is what keeps the host from hanging: scipy's initial step selection
            # turns a NaN derivative into h = NaN, and its step loop then never terminates.
            dx = user_fun(t, x, u)
            if not np.all(np.isfinite(dx)):
                raise IntegrationFailed(f"{name} ({method}): non-finite derivative at t = {t:.9g} s", t0)
            return dx

        kwargs = {"rtol": self.rtol, "atol": self.atol}
        if self.max_step > 0.0:
            kwargs["max_step"] = self.max_step
        if self.h_abs is not None and self.h_abs > 0.0:
            kwargs["first_step"] = min(self.h_abs, t_end - t0)
        if self.jac is not None and self.method in IMPLICIT_METHODS:
            kwargs["jac"] = (lambda t, x: self.jac(t, x, u))
        with _quiet():
            return self._scipy_loop(_scipy_solver(self.method)(fun, t0, self.x.copy(), t_end, **kwargs), t0)

    def _scipy_loop(self, solver, t0: float):
        n = 0
        last_h = None
        while solver.status == "running":
            message = solver.step()
            n += 1
            if solver.status == "failed":
                raise IntegrationFailed(f"{self.name} ({self.method}): solver failed at "
                                        f"t = {solver.t:.9g} s: {message}", t0)
            if not np.all(np.isfinite(solver.y)):
                raise IntegrationFailed(f"{self.name} ({self.method}): state became non-finite at "
                                        f"t = {solver.t:.9g} s", t0)
            if n > self.max_internal_steps:
                raise IntegrationFailed(f"{self.name} ({self.method}): more than {self.max_internal_steps} "
                                        f"internal steps in one communication step (stuck at "
                                        f"t = {solver.t:.9g} s)", t0)
            last_h = solver.step_size
        self.n_internal_steps = n
        h_abs = getattr(solver, "h_abs", None)
        if h_abs is None or not math.isfinite(h_abs) or h_abs <= 0.0:
            h_abs = last_h
        return np.array(solver.y, dtype=float), (None if h_abs is None else float(h_abs))
