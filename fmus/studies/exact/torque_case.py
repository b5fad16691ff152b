"""The torque case of issue 15 on the project's own planar plant (numpy model, in process).

From rest and undeformed at paper 2's Eq. 72 rigid configuration with the base at the origin,
M1 = 100 s sin(πt) N·m for t ≤ 2 s, then 0; every other input zero. Integrated with scipy's
DOP853 at tight tolerances in two pieces (the torque's kink at t = 2 s is a step boundary).
The same case as :func:`flexrobot.studies.exact.exudyn_planar.simulate_torque_case`.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from ...robot.model import RobotModel
from ...robot.presets import preset
from .exudyn_planar import THETA0, TORQUE_DURATION, torque


def simulate_plant_torque_case(t_eval, stiffening: str = "none", modes: int = 5, torque_scale: float = 1.0,
                               rtol: float = 1e-10, atol: float = 1e-12, family: str | None = None) -> dict:
    """Run the torque case on :class:`RobotModel` (chen1993 preset).

    Parameters
    ----------
    t_eval : array_like
        Output times [s], increasing, from 0.
    stiffening : {"none", "foreshortening"}
        The model (the paper's, or with the arms' foreshortening).
    modes : int
        Shape functions per arm.
    torque_scale : float
        Factor s on the torque [-].
    rtol, atol : float
        DOP853 tolerances.
    family : str, optional
        Shape-function family (default: the preset's).

    Returns
    -------
    dict of ndarray
        ``t``, ``ee_x``, ``ee_y`` [m], ``u12``, ``u23`` (transverse tip deflections) [m],
        ``a12``, ``a23`` (tip shortening) [m], ``theta1``, ``theta2`` [rad], ``nfev``.
    """
    model = RobotModel(preset("chen1993", modes=modes, family=family), stiffening=stiffening)
    N = model.n
    q0 = np.zeros(N)
    q0[2:6] = THETA0
    x0 = np.concatenate([q0, np.zeros(N)])
    F = np.zeros(len(model.input_names))
    i1 = model.input_names.index("M1")

    def rhs(t, x):
        F[i1] = torque(t, torque_scale)
        return model.derivatives(t, x, F)

    t_eval = np.asarray(t_eval, float)
    T = float(t_eval[-1])
    pieces = [(0.0, min(TORQUE_DURATION, T))] + ([(TORQUE_DURATION, T)] if T > TORQUE_DURATION else [])
    ts, xs, nfev = [], [], 0
    x = x0
    for a, b in pieces:
        sel = t_eval[(t_eval >= a) & (t_eval <= b)]
        if ts:
            sel = sel[sel > a]                          # a was the previous piece's last output
        grid = np.union1d(sel, [b])                     # always end on b, to restart from it
        sol = solve_ivp(rhs, (a, b), x, method="DOP853", rtol=rtol, atol=atol, t_eval=grid)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed on the torque case: {sol.message}")
        nfev += sol.nfev
        keep = np.isin(sol.t, sel)
        ts.append(sol.t[keep])
        xs.append(sol.y.T[keep])
        x = sol.y[:, -1]
    t = np.concatenate(ts)
    X = np.concatenate(xs)
    out = {k: np.empty(len(t)) for k in ("ee_x", "ee_y", "u12", "u23", "a12", "a23", "theta1", "theta2")}
    for i, xi in enumerate(X):
        q = xi[:N]
        pose = model.end_effector(q)
        out["ee_x"][i], out["ee_y"][i] = pose[0], pose[1]
        out["u12"][i], out["u23"][i] = model.tip_deflections(q)[:2]
        out["a12"][i], out["a23"][i] = model.shortening(q)
        out["theta1"][i], out["theta2"][i] = q[3], q[4]
    out["t"] = t
    out["nfev"] = nfev
    return out
