"""Scene-level metrics of the paper 1 maneuver scenes (the runner's metrics hook).

Declared in ``ssp/maneuver/*.ssd`` as
``<flexrobot:Metrics module="flexrobot.studies.maneuver.metrics" function="maneuver" record="..."/>``.
The end-effector error is measured against the planned trajectory X_E(t) (paper 1 §8),
recomputed from the generator's parameters at the recorded times, so that it does not depend
on when the generator's outputs are published:

- ``ee_error_max_m``: max over 0–4 s (the whole run) of |(xe, ye) − (xe_ref, ye_ref)|;
- ``ee_error_settling_max_m``: max over the settling window t ≥ t_f (2.5–4 s);
  ``ee_error_final_m`` is its old name, kept as an alias (a ``--json`` key is a contract):
  it is not the error at the final time but the maximum after the maneuver;
- ``ee_error_end_m``: the error at the last recorded time;
- ``ee_error_maneuver_m``: max over the maneuver, 0 ≤ t ≤ t_f;
- ``ee_settle_time_s``: the first recorded time from which the error stays within
  :data:`SETTLE_TOL_M` (1 mm) to the end of the run (None if it does not);
- ``force_peak_N``, ``torque_peak_Nm``: peak |force| (Fx1, Fy1) and |torque| (M1…M8) commanded;
- ``tip_deflection_peak_m``: peak |u12|, |u23|; ``elastic_energy_final_J``;
- ``shortening_peak_m``: peak |a12|, |a23| (the arms' axial shortening), when the plant's
  ``a12``, ``a23`` are recorded (``maneuver-stiffened``);
- ``cond_M_max``, ``cond_M_min``: the 2-norm condition number of the mass matrix M(q) along
  the run (at the recorded q), and ``cond_M_rigid_max`` that of its 6 × 6 rigid-body block
  M_rr, from the model the plant's ``model_signature`` names (omitted when that model cannot
  be rebuilt here, e.g. a replaced plant or another core version).
"""

from __future__ import annotations

import numpy as np

from flexrobot.controllers.maneuver.plan import Maneuver

GENERATOR = "generator"
PLANT = "plant"
COMMAND = "controller"


def _param(result, inst, name, default):
    return result.parameters.get(f"{inst}.{name}", default) if hasattr(result, "parameters") else default


def planned(result, t):
    """Planned pose at times t from the generator's parameters in ``result``."""
    d = Maneuver()
    g = lambda n, v: float(_param(result, GENERATOR, n, v))  # noqa: E731
    man = Maneuver((g("xe_i", d.pose_initial[0]), g("ye_i", d.pose_initial[1]), g("thetae_i", d.pose_initial[2])),
                   (g("xe_f", d.pose_final[0]), g("ye_f", d.pose_final[1]), g("thetae_f", d.pose_final[2])),
                   g("tf", d.tf), (g("platform_x", 0.0), g("platform_y", 0.0), g("platform_theta", 0.0)),
                   int(_param(result, GENERATOR, "elbow", d.elbow)))
    return man, np.array([man.pose(tt)[0] for tt in t])


#: the band of ``ee_settle_time_s``, m
SETTLE_TOL_M = 1e-3


def _settle_time(t, err, tol):
    """The first recorded time from which |err| stays <= tol to the end (None if it never does)."""
    bad = np.flatnonzero(~(np.asarray(err) <= tol))
    if bad.size == 0:
        return float(t[0])
    if bad[-1] == len(t) - 1:
        return None
    return float(t[bad[-1] + 1])


def maneuver(result) -> dict:
    t = np.asarray(result.time)
    s = result.series
    man, ref = planned(result, t)
    err = np.hypot(s[f"{PLANT}.xe"] - ref[:, 0], s[f"{PLANT}.ye"] - ref[:, 1])
    during = t <= man.tf + 1e-9
    after = t >= man.tf - 1e-9
    forces = [s[k] for k in (f"{COMMAND}.Fx1", f"{COMMAND}.Fy1") if k in s]
    torques = [s[f"{COMMAND}.M{i}"] for i in range(1, 9) if f"{COMMAND}.M{i}" in s]
    out = {
        "ee_error_max_m": float(err.max()),
        "ee_error_settling_max_m": float(err[after].max()) if after.any() else float("nan"),
        "ee_error_final_m": float(err[after].max()) if after.any() else float("nan"),  # old name (alias)
        "ee_error_end_m": float(err[-1]),
        "ee_error_maneuver_m": float(err[during].max()),
        "ee_settle_time_s": _settle_time(t, err, SETTLE_TOL_M),
        "force_peak_N": float(max(np.abs(f).max() for f in forces)) if forces else float("nan"),
        "torque_peak_Nm": float(max(np.abs(f).max() for f in torques)) if torques else float("nan"),
        "tip_deflection_peak_m": float(max(np.abs(s[f"{PLANT}.u12"]).max(), np.abs(s[f"{PLANT}.u23"]).max())),
    }
    if f"{PLANT}.energy" in s:
        out["energy_final_J"] = float(s[f"{PLANT}.energy"][-1])
    if f"{PLANT}.a12" in s:                  # a plant with geometric stiffening (maneuver-stiffened)
        out["shortening_peak_m"] = float(max(np.abs(s[f"{PLANT}.a12"]).max(), np.abs(s[f"{PLANT}.a23"]).max()))
    out.update(conditioning(result))
    return out


#: ``flexrobot run --plot`` without a pattern: end-effector position, effort, tip deflections
maneuver.plot = "plant.xe,plant.ye,controller.Fx1,controller.Fy1,controller.M*,plant.u12,plant.u23"
#: the columns :func:`maneuver` reads (``flexrobot run --record`` adds them to the user's)
maneuver.reads = ("plant.xe,plant.ye,plant.u12,plant.u23,plant.energy,plant.q[[]*,"
                  "controller.Fx1,controller.Fy1,controller.M*")
#: ``flexrobot sweep``'s PNG panels: end-effector error, force and torque peaks, tip deflection
maneuver.headline = ("ee_error_max_m", "ee_error_settling_max_m", "force_peak_N", "torque_peak_Nm",
                     "tip_deflection_peak_m")


def plant_model(result):
    """The plant's core model, rebuilt from its ``model_signature`` (preset, family, modes) and
    its ``stiffening`` (the parameter when set, else the signature's fidelity part); None if
    the signature is missing or the rebuilt model's identity differs."""
    import re

    from flexrobot.robot.model import RobotModel, signature_identity
    from flexrobot.robot.presets import preset

    try:
        var = result.structure.component(PLANT).fmu.variables["model_signature"]
        sig = result.structure.component(PLANT).parameters.get("model_signature", var.start)
    except (AttributeError, KeyError):
        return None
    m = re.search(r"preset=(\S+) family=(\S+) .*modes=(\d+),(\d+)", sig or "")
    if m is None:
        return None
    st = re.search(r"\| fidelity: .*stiffening=(\S+)", sig)
    stiffening = result.structure.component(PLANT).parameters.get("stiffening") or (st.group(1) if st else "none")
    try:
        model = RobotModel(preset(m.group(1), family=m.group(2), modes1=int(m.group(3)), modes2=int(m.group(4))),
                           stiffening=stiffening)
    except ValueError:
        return None
    return model if signature_identity(model.signature) == signature_identity(sig) else None


def conditioning(result) -> dict:
    """``cond_M_max``/``cond_M_min`` of M(q) at the recorded configurations (see module docstring)."""
    model = plant_model(result)
    s = result.series
    if model is None or any(f"{PLANT}.q[{i}]" not in s for i in range(1, model.n + 1)):
        return {}
    Q = np.stack([np.asarray(s[f"{PLANT}.q[{i}]"], float) for i in range(1, model.n + 1)], axis=1)
    good = np.all(np.isfinite(Q), axis=1)
    Ms = [model.mass_matrix(q) for q in Q[good]]
    if not Ms:
        return {}
    # one stacked call each: the same LAPACK SVD per matrix as a loop of np.linalg.cond (the
    # same numbers, bit for bit) without numpy's per-call overhead (4001 samples in the
    # actuator variants)
    Ms = np.stack(Ms)
    conds = np.linalg.cond(Ms)
    rigid = np.linalg.cond(Ms[:, :6, :6])
    return {"cond_M_max": float(np.max(conds)), "cond_M_min": float(np.min(conds)),
            "cond_M_rigid_max": float(np.max(rigid))}
