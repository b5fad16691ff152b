"""Monolithic simulation of paper 1's maneuver: the same equations and control law as the
``maneuver`` scene, without FMI (reference for the benchmark and fast tests).

Sample-and-hold exactly as in the scene under Gauss–Seidel ordering: at t_k = kT the command
F_k = F0 + F1o + G_k(x(t_k) − x0_k) is computed from the plant state and held while the full
nonlinear equations are integrated to t_{k+1} (restarting the integrator at every sample, as
the plant FMU does).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from flexrobot.errors import IntegrationFailed
from flexrobot.controllers.maneuver.lqr_design import ticks


def simulate(model, design, t_end: float = 4.0, x0=None, method: str = "DOP853", rtol: float = 1e-8,
             atol: float = 1e-10, open_loop: bool = False, energy_bound: float = 1e6):
    """Closed-loop (or, with ``open_loop``, F = F0 only) run; returns (t, X, F) at the samples.

    Raises :class:`IntegrationFailed` with the time if the integration fails or the energy
    exceeds ``energy_bound`` [J] (divergence test)."""
    T = design.T
    K = ticks(t_end, T, "t_end")
    N = model.n
    x = design.x0[0].copy() if x0 is None else np.asarray(x0, float).copy()
    ts = np.arange(K + 1) * T
    X = np.empty((K + 1, 2 * N))
    F = np.empty((K + 1, len(model.input_names)))
    X[0] = x
    for k in range(K + 1):
        t = k * T
        kn = min(k, design.k_f)
        Fk = design.F0[kn].copy() if open_loop else design.command(t, x)
        F[k] = Fk
        if k == K:
            break
        extra = {"jac": (lambda tt, xx: model.jacobian(tt, xx, Fk))} if method in ("Radau", "BDF", "LSODA") else {}
        sol = solve_ivp(lambda tt, xx: model.derivatives(tt, xx, Fk), (t, t + T), x, method=method,
                        rtol=rtol, atol=atol, **extra)
        if not sol.success or not np.all(np.isfinite(sol.y[:, -1])):
            raise IntegrationFailed(f"monolithic maneuver: {sol.message}", t)
        x = sol.y[:, -1]
        e = model.energy(x[:N], x[N:])
        if not e < energy_bound:
            raise IntegrationFailed(f"monolithic maneuver diverged: energy {e:.3g} J > {energy_bound:.3g} J", t + T)
        X[k + 1] = x
    return ts, X, F


def ee_errors(model, man, ts, X):
    """|(xe, ye) − planned| at the samples."""
    N = model.n
    out = np.empty(len(ts))
    for i, (t, x) in enumerate(zip(ts, X)):
        pose = model.end_effector(x[:N])
        ref = man.pose(t)[0]
        out[i] = np.hypot(pose[0] - ref[0], pose[1] - ref[1])
    return out
