"""Paper 2 docking in 3-D (paper 2 §8): the chen1993 robot as a 3-D chain, the 6-D tracker of
:mod:`.tracker3d`, the 3-D target of :mod:`.target3d` and the planar vibration control acting
on the in-plane part of the 3-D state.

Pieces (pure numpy; no pythonfmu):

- :func:`docking3d_models`: the plant chain (the ``plant3d_chen1993_n5_interleaved`` FMU's:
  spatial hinges shoulder "zy", elbow "zy", wrist "zyx", quaternion base, Euler–Bernoulli
  arms with 5 interleaved functions per bending plane, torsion off), its Eq. 72 initial state,
  and the rigid chain of the tracker.
- :func:`planar_projection` / :func:`planar_command`: the in-plane coordinates of a 3-D state
  in the planar model's coordinates [x0, y0, θ0, θ1, θ2, θ3 (absolute), ξ1, ξ2] and the planar
  u_r of the 3-D tracker's command. Exact inverses of :func:`flexrobot.robot3d.presets.planar_state`
  for planar states.
- :class:`InPlaneVibration`: the planar :class:`.vibration.VibrationController` (imported, not
  modified) fed with that projection; its piezo moments drive the 3-D plant's bending about z
  (``piezo<j>_z``). Exact in the planar special case; out of the plane it neglects the
  out-of-plane motion in its compensation Q_er and LQR design model.
- :class:`OutOfPlaneVibration`: the same scheme (Eq. 64 compensation, Eq. 69 design model,
  DARE LQR) on the out-of-plane bending u_z, through the moments about y (``piezo<j>_y``).
  Without it, an out-of-plane target bends the arms 0.185 m in the first sample.
- :class:`Vibration3D`: both together (the scene's vibration FMU).
- :func:`simulate3d`: the sampled loop of the ``docking-3d`` scene in one process (target ->
  tracker -> vibration -> plant, inputs held over each T), for tests and studies.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from flexrobot.errors import FlexrobotError, IntegrationFailed
from flexrobot.robot3d.factories import PLANT3D_CONSTANTS, docking3d_models
from flexrobot.controllers.docking3d.vibration import Vibration3D
from flexrobot.blocks.target3d import Target3DParams, check_workspace3d, make_rngs, measure3d
from flexrobot.controllers.docking3d.tracker import LiapunovTracker3D, Tracker3DParams

__all__ = ["simulate3d", "SimResult3D", "COMPONENTS6", "settling_times6"]

COMPONENTS6 = ("x", "y", "z", "yaw", "pitch", "roll")


# ------------------------------------------------------------------------------------------
# the loop in one process
# ------------------------------------------------------------------------------------------
@dataclass
class SimResult3D:
    """The recorded run of :func:`simulate3d`.

    Parameters
    ----------
    t : numpy.ndarray
        The sample times, s.
    series : dict of str to numpy.ndarray
        Per sample: ``e``, ``ed``, ``z``, ``V`` (6 pose components each), ``u`` (all plant
        inputs), ``ur``, ``tip`` (tip deflections per arm, m), ``ye``, ``yt`` (end-effector
        and target pose) and ``t``.
    failure : str, optional
        ``"TypeName: message"`` of the failure that stopped the run, or None.
    failure_time : float, optional
        Time of that failure, s.
    wall_s : float
        Wall-clock time of the run, s.
    params : dict
        ``case``, ``T`` (s), ``stop`` (s) and ``rigid`` of the run.
    """

    t: np.ndarray
    series: dict
    failure: str | None = None
    failure_time: float | None = None
    wall_s: float = 0.0
    params: dict = field(default_factory=dict)


def simulate3d(case: int = 2, T: float = 1e-3, stop: float = 5.0, *, tracker_params: Tracker3DParams | None = None,
               target_params: Target3DParams | None = None, vibration_params=None, rigid: bool = False,
               vibration: bool = True, plant_method: str = "DOP853-fixed", plant_max_step: float = 1e-3,
               plant_rtol: float = 1e-6, plant_atol: float = 1e-8, models=None, x0=None,
               out_of_plane: str = "lqr") -> SimResult3D:
    """Run the sampled 3-D docking loop (the ``docking-3d`` scene in one process). Never raises
    on a failure of the loop: the failure and its time are recorded and the run stops.

    ``rigid=True`` uses the rigid chain as the plant (no vibration control). The plant
    integrator defaults are docking-case2's (DOP853-fixed, sub-steps of at most 1 ms).
    ``out_of_plane``: "lqr" (default) or "none" (out-of-plane bending uncontrolled).

    Parameters
    ----------
    case : {1, 2}
        Paper 2's Case 1 (Eq. 74) or Case 2 (Eq. 75), set in the tracker's base parameters.
    T : float
        Sample period, s.
    stop : float
        Stop time, s.
    tracker_params : Tracker3DParams, optional
        The 3-D tracker's parameters (default: its defaults).
    target_params : Target3DParams, optional
        The target (default: the planar target, z_t = 0).
    vibration_params : VibrationParams, optional
        The in-plane vibration controller's parameters (default: paper 2's modified scheme).
    rigid : bool
        The rigid chain as the plant, no vibration control.
    vibration : bool
        Run the vibration controller.
    plant_method : str
        The plant integrator (:class:`flexrobot.numerics.integrator.Stepper`).
    plant_max_step, plant_rtol, plant_atol : float
        Its largest internal step (s) and tolerances.
    models : tuple, optional
        ``(plant ChainModel, x0, rigid ChainModel)`` (default
        :func:`~flexrobot.robot3d.factories.docking3d_models`).
    x0 : array_like, optional
        Initial state (default: the models' own).
    out_of_plane : {"lqr", "none"}
        Control of the out-of-plane bending.

    Returns
    -------
    SimResult3D
    """
    from dataclasses import replace

    from flexrobot.numerics.integrator import Stepper
    from flexrobot.robot.factories import model_for_docking
    from flexrobot.controllers.docking.vibration import VibrationParams
    from flexrobot.numerics.threads import blas_single_thread

    blas_single_thread()
    wall0 = _time.perf_counter()
    model, xf0, rmodel = models if models is not None else docking3d_models()
    if rigid:
        plant = rmodel
        from flexrobot.robot3d.factories import model3d_for
        _, xr0 = model3d_for({**PLANT3D_CONSTANTS, "modes": 0, "family": None})
        x = np.array(xr0 if x0 is None else x0, float)
    else:
        plant = model
        x = np.array(xf0 if x0 is None else x0, float)
    tp = tracker_params or Tracker3DParams()
    tp = replace(tp, base=replace(tp.base, case=case))
    gp = target_params or Target3DParams()
    rngs = make_rngs(gp.planar.seed)
    trk = LiapunovTracker3D(tp, plant, rmodel, T)
    vib = None
    if not rigid and vibration:
        vib = Vibration3D(model, model_for_docking(), vibration_params or VibrationParams(), T, rmodel.nq,
                          rmodel.nv, out_of_plane)
    st = Stepper(plant.derivatives, method=plant_method, rtol=plant_rtol, atol=plant_atol, max_step=plant_max_step,
                 name="plant3d")
    st.reset(0.0, x)
    nq, nu = plant.nq, plant.nu
    nvr = rmodel.nv
    u = np.zeros(nu)
    rec = {k: [] for k in ("t", "e", "ed", "z", "V", "u", "ur", "tip", "ye", "yt", "Ee")}
    failure = fail_t = None
    nsteps = int(round(stop / T))
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(nsteps + 1):
            t = k * T
            q, v = st.x[:nq], st.x[nq:]
            try:
                if not np.all(np.isfinite(st.x)):
                    raise IntegrationFailed("non-finite state", t)
                vd = plant.vdot(q, v, u, t)
                yt, ydt, yddt = measure3d(t, gp, rngs)
                check_workspace3d(t, yt, gp)
                out = trk.step(t, q, v, vd, yt, ydt, yddt)
                u = np.zeros(nu)
                u[:nvr] = out["u_in"]
                if vib is not None:
                    vo = vib.step(t, q, v, vd, out["ur"], out["u_in"][8], out["u_in"][10])
                    u[nvr:] = vo["piezo"]
            except (FlexrobotError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
                failure, fail_t = f"{type(exc).__name__}: {exc}", t
                break
            rec["t"].append(t)
            for key in ("e", "ed", "z", "V", "ur", "ye"):
                rec[key].append(np.array(out[key], float))
            rec["u"].append(u.copy())
            rec["yt"].append(yt)
            rec["tip"].append(plant.tip_deflections(q) if plant.flex and not rigid else np.zeros((2, 3)))
            if k == nsteps:
                break
            try:
                st.step(T, u)
            except IntegrationFailed as exc:
                failure, fail_t = f"{type(exc).__name__}: {exc}", t + T
                break
    series = {k: np.array(v) for k, v in rec.items() if k != "Ee"}
    return SimResult3D(series["t"], series, failure, fail_t, _time.perf_counter() - wall0,
                       {"case": case, "T": T, "stop": stop, "rigid": rigid})


def settling_times6(t, V, eps: float = 1e-3) -> dict:
    """Per component of :data:`COMPONENTS6`: the time after which V_i stays <= ε to the end
    (None if it is above ε at the last sample).

    Parameters
    ----------
    t : array_like (k,)
        Sample times, s.
    V : array_like (k, 6)
        V_i = ½ z_i² per pose component.
    eps : float
        ε, the bound on V_i.

    Returns
    -------
    dict
        ``{component: t (s) or None}``.
    """
    t = np.asarray(t, float)
    V = np.asarray(V, float)
    out = {}
    for i, name in enumerate(COMPONENTS6):
        bad = np.flatnonzero(~(V[:, i] <= eps))
        if bad.size == 0:
            out[name] = float(t[0])
        elif bad[-1] == len(t) - 1:
            out[name] = None
        else:
            out[name] = float(t[bad[-1] + 1])
    return out
