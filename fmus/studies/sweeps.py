"""The shipped sweep studies (``flexrobot sweep --study NAME``): grid, fixed settings, metrics.

A study may derive settings from a grid point with an *expand* function
(``"module:function"``, ``f(settings) -> dict``), e.g. the base step and the controller's
communication step from the sample period T and the actuator time constant tau. Study
write-ups: ``docs/studies.md``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping

from flexrobot.errors import FlexrobotError

__all__ = ["Study", "STUDIES", "get", "names", "base_step_for"]


@dataclasses.dataclass(frozen=True)
class Study:
    """A shipped sweep study: a scene, its grid, fixed settings and metrics.

    Parameters
    ----------
    name : str
        The name given to ``flexrobot sweep --study``.
    scene : str
        The scene the study sweeps.
    grid : tuple of str
        ``--grid`` items, ``KEY=v1,v2,...`` (see :mod:`flexrobot.runner.sweep`); a user's
        ``--grid`` of the same key replaces one.
    fixed : Mapping[str, str]
        Settings shared by every point (as ``--set``).
    metrics : tuple of str
        Metrics of the scene's hook kept in the table (empty: all).
    headline : tuple of str
        The metrics the sweep's PNG panels show (empty: the metrics hook's ``headline``).
    expand : callable, optional
        ``expand(settings) -> settings``, deriving scene settings from the point (for
        ``study.*`` keys); a module-level function, since it is pickled.
    description : str
        One line for the study list.
    """

    name: str
    scene: str
    grid: tuple[str, ...]
    fixed: Mapping[str, str] = dataclasses.field(default_factory=dict)
    metrics: tuple[str, ...] = ()
    expand: Callable[[dict], dict] | None = None
    headline: tuple[str, ...] = ()
    description: str = ""


def base_step_for(T: float, tau: float, ratio: int = 10) -> float:
    """Largest base step that divides T and is <= tau / ratio (T itself for tau = 0).

    Parameters
    ----------
    T : float
        The controller's sample period, s.
    tau : float
        The actuator time constant, s (<= 0: no actuator lag).
    ratio : int
        Base steps per tau at least (default 10, as :func:`flexrobot.blocks.actuator.max_comm_step`).

    Returns
    -------
    float
        ``T / n`` with the smallest whole ``n >= 1`` giving ``T / n <= tau / ratio``, s.
    """
    if tau <= 0:
        return T
    n = math.ceil(T / (tau / ratio) - 1e-9)
    return T / max(1, n)


STUDIES: dict[str, Study] = {}


def add(study: Study) -> Study:
    STUDIES[study.name] = study
    return study


def get(name: str) -> Study:
    """The shipped study called ``name``.

    Parameters
    ----------
    name : str
        A study name (:func:`names`).

    Returns
    -------
    Study

    Raises
    ------
    FlexrobotError
        No such study (the message lists the shipped ones).
    """
    if name not in STUDIES:
        raise FlexrobotError(f"unknown study {name!r}; shipped: {names()}")
    return STUDIES[name]


def names() -> list[str]:
    """The names of the shipped studies, sorted.

    Returns
    -------
    list of str
    """
    return sorted(STUDIES)


# --------------------------------------------------------------------------- metrics wrappers
def _series(result, pattern_names):
    import numpy as np
    return [np.asarray(result.series[k], float) for k in pattern_names if k in result.series]


def _effort(result, channels_force, channels_torque, prefix="actuator.y"):
    """Peak and RMS of the forces/torques *applied* (actuator outputs)."""
    import numpy as np
    out = {}
    for label, chans, unit in (("force", channels_force, "N"), ("torque", channels_torque, "Nm")):
        ys = _series(result, [f"{prefix}[{i}]" for i in chans])
        if ys:
            Y = np.stack(ys)
            out[f"applied_{label}_peak_{unit}"] = float(np.max(np.abs(Y)))
            out[f"applied_{label}_rms_{unit}"] = float(np.sqrt(np.mean(Y * Y)))
    return out


def elastic_energy(result, preset: str, modes: int, family: str):
    """V_e(t) = 1/2 q^T K q of the plant (strain energy of the arms), J, at every tick."""
    import numpy as np
    from flexrobot.robot.factories import model_for

    K = model_for(preset, modes, family).K
    n = K.shape[0]
    Q = np.stack([np.asarray(result.series[f"plant.q[{i}]"], float) for i in range(1, n + 1)], axis=1)
    return 0.5 * np.einsum("ti,ij,tj->t", Q, K, Q)


def stable_flag(t, Ve, tail: float = 0.25, growth: float = 1.0, settle_from: float | None = None) -> bool | None:
    """Divergence test on the elastic energy: finite everywhere, and its peak over the last
    ``tail`` of the run does not exceed ``growth`` x its peak before (a controlled arm rings
    down after the maneuver; a diverging loop keeps pumping energy in).

    Parameters
    ----------
    t : array_like
        Times, s.
    Ve : array_like
        Elastic energy, J.
    tail : float
        Fraction of the run that forms the late window.
    growth : float
        Allowed ratio of the late peak to the early peak.
    settle_from : float, optional
        Time from which the energy is expected to ring down (the maneuver's end t_f), s.

    Returns
    -------
    bool or None
        False for a non-finite energy or a late peak above the early one; True otherwise;
        None (unknown, JSON null) when the run is too short to tell: no sample before the late
        window, or the late window starts before ``settle_from`` (the arm is still driven).
    """
    import numpy as np
    t, Ve = np.asarray(t, float), np.asarray(Ve, float)
    if not np.all(np.isfinite(Ve)):
        return False
    cut = t[0] + (1.0 - tail) * (t[-1] - t[0])
    late, early = Ve[t >= cut], Ve[t < cut]
    if not early.size or not late.size or (settle_from is not None and cut < settle_from - 1e-9):
        return None
    return bool(late.max() <= growth * early.max())


def maneuver_metrics(result) -> dict:
    """Paper 1 maneuver metrics (flexrobot.studies.maneuver.metrics) + applied effort, V_e, stable."""
    import numpy as np
    from flexrobot.studies.maneuver.metrics import maneuver

    out = dict(maneuver(result))
    out.update(_effort(result, (1, 2), range(3, 11)))
    Ve = elastic_energy(result, "lim1992", 5, "quasi-comparison")
    out["elastic_energy_peak_J"] = float(np.max(Ve))
    out["elastic_energy_final_J"] = float(Ve[-1])
    from flexrobot.studies.maneuver.metrics import planned

    out["stable"] = stable_flag(result.time, Ve, settle_from=planned(result, [0.0])[0].tf)
    return out


def docking_metrics(result) -> dict:
    """Paper 2 docking metrics (flexrobot.studies.docking.metrics) + applied effort, V_e, stable."""
    import numpy as np
    from flexrobot.studies.docking.metrics import scene_metrics

    out = dict(scene_metrics(result))
    out.pop("settle_detail", None)
    out.update(_effort(result, (1, 2), range(3, 7)))
    Ve = elastic_energy(result, "chen1993", 5, "interleaved")
    out["elastic_energy_peak_J"] = float(np.max(Ve))
    out["elastic_energy_final_J"] = float(Ve[-1])
    out["stable"] = stable_flag(result.time, Ve)
    return out


maneuver_metrics.plot = "plant.xe,plant.ye,controller.Fx1,controller.Fy1,controller.M*,plant.u12,plant.u23"
docking_metrics.plot = "tracker.e[[]*,tracker.Fx,tracker.Fy,tracker.M*,plant.u12,plant.u23"
#: the PNG panels of a sweep (``flexrobot.runner.sweep.panel_metrics``): end-effector error (for
#: docking: how fast it settles), force and torque peaks, tip deflection
maneuver_metrics.headline = ("ee_error_max_m", "ee_error_settling_max_m", "force_peak_N", "torque_peak_Nm",
                             "tip_deflection_peak_m")
docking_metrics.headline = ("settle_time_s.x", "settle_time_s.y", "settle_time_s.theta", "applied_force_peak_N",
                            "applied_torque_peak_Nm", "peak_tip_deflection_m")


# --------------------------------------------------------------------------- expand functions
#: reference sample period of paper 1 (alpha is per sample at this T)
T_REF_MANEUVER = 0.01
#: nonzero actuator time constants swept by the studies are >= 10 ms, so a base step <= 1 ms
MAX_BASE_STEP = 0.001


def base_step_T(T: float, hmax: float = MAX_BASE_STEP) -> float:
    """Largest divisor T/n of T that is <= hmax (the same for every tau at this T)."""
    n = math.ceil(T / hmax - 1e-9)
    return T / max(1, n)


def expand_maneuver(s: dict) -> dict:
    """``study.T`` (s), ``study.alpha_ref`` (alpha at T = 0.01 s), ``study.hold`` (rate | sample)."""
    T = float(s.pop("study.T"))
    a_ref = float(s.pop("study.alpha_ref"))
    hold = s.pop("study.hold", "rate")
    # fine: base step <= 1 ms; T: base step = T (no actuator); tau: the largest divisor of T
    # that is <= tau/10 (T at tau = 0), i.e. the actuator's own step
    base = s.pop("study.base", "fine")
    if hold not in ("rate", "sample"):
        raise FlexrobotError(f"study.hold = {hold!r}: expected 'rate' (alpha/T fixed) or 'sample' (alpha fixed)")
    if base not in ("fine", "T", "tau"):
        raise FlexrobotError(f"study.base = {base!r}: expected 'fine', 'T' or 'tau'")
    if base == "tau":
        h = base_step_for(T, float(s.get("actuator.tau", "0")))
    else:
        h = T if base == "T" else base_step_T(T)
    alpha = a_ref * T / T_REF_MANEUVER if hold == "rate" else a_ref
    s.update({"@step": repr(h), "controller.period_s": repr(T), "controller.@period": repr(T),
              "generator.period_s": repr(h), "controller.alpha": repr(alpha)})
    return s


#: docking: actuator tau >= 5 ms is swept (the vibration control of Case 2 breaks down near
#: tau = 10 ms), so its base step is 0.5 ms
DOCKING_BASE_STEP = 0.0005

#: study.law -> tracker.law: paper 2's modified (decoupled, Eqs. 39-53) and original (Eqs. 29-33) law
LAWS = {"modified": "decoupled", "original": "original"}


def expand_docking(s: dict) -> dict:
    """``study.T`` (s): tracker and vibration control at T, base step <= 1 ms; ``study.law``."""
    T = float(s.pop("study.T"))
    law = s.pop("study.law", "modified")
    if law not in LAWS:
        raise FlexrobotError(f"study.law = {law!r}: expected one of {sorted(LAWS)}")
    s["tracker.law"] = LAWS[law]
    base = s.pop("study.base", "fine")  # fine: base step <= 0.5 ms; T: base step = T
    h = T if base == "T" else base_step_T(T, DOCKING_BASE_STEP)
    s.update({"@step": repr(h), "tracker.T": repr(T), "tracker.@period": repr(T), "vibration.T": repr(T),
              "vibration.@period": repr(T), "target.T": repr(h)})
    return s


_M_METRICS = ("ee_error_max_m", "ee_error_final_m", "force_peak_N", "torque_peak_Nm",
              "applied_force_rms_N", "applied_torque_rms_Nm", "tip_deflection_peak_m",
              "elastic_energy_peak_J", "stable")
#: the maneuver studies' panels: their tables keep ee_error_final_m, the old name of the
#: settling error (a table's columns are its journal's context, so they stay)
_M_HEADLINE = ("ee_error_max_m", "ee_error_final_m", "force_peak_N", "torque_peak_Nm", "tip_deflection_peak_m")
_D_METRICS = ("settle_time_s.x", "settle_time_s.y", "settle_time_s.theta", "peak_tip_deflection_m",
              "applied_force_peak_N", "applied_force_rms_N", "applied_torque_peak_Nm", "applied_torque_rms_Nm",
              "elastic_energy_peak_J", "stable")
#: maneuver studies: fixed-step RK4 at <= 0.5 ms sub-steps (h * omega_max ~ 0.13 for the fifth
#: elastic mode, ~250 rad/s). On the no-delay baseline it matches the scene's DOP853 (rtol 1e-8)
#: to 3e-10 m in the end-effector error, at a cost bounded even when the loop diverges (an
#: adaptive solver grinds for minutes before it fails).
_FAST_PLANT = {"plant.method": "RK4", "plant.max_step": "0.0005"}
#: docking: the scene's own plant settings (RK4, 0.25 ms); 2 s of the 5 s run (settling < 1 s)
_DOCKING_FIXED = {"@stop": "2.0"}

for _hold in ("rate", "sample"):
    add(Study(
        f"maneuver-{_hold}", "maneuver-actuators",
        grid=("study.T=0.0025,0.005,0.01,0.02,0.05", "actuator.tau=0,0.01,0.02,0.05,0.1",
              "study.alpha_ref=0.1,1"),
        fixed={"study.hold": _hold, **_FAST_PLANT}, metrics=_M_METRICS, headline=_M_HEADLINE,
        expand=expand_maneuver,
        description=f"paper 1 maneuver, T x tau x alpha, {'alpha/T' if _hold == 'rate' else 'alpha'} held fixed"))
add(Study(
    "maneuver-nodelay", "maneuver-actuators",
    grid=("study.T=0.0025,0.005,0.01,0.02,0.05", "study.alpha_ref=0.1,1"),
    fixed={"study.hold": "rate", "study.base": "T", "actuator.tau": "0", **_FAST_PLANT}, metrics=_M_METRICS,
    headline=_M_HEADLINE, expand=expand_maneuver,
    description="paper 1 maneuver, T x alpha without actuator and without the decimation delay "
                "(base step = T: the variant reduces to the plain scene)"))
for _hold in ("rate", "sample"):
    add(Study(
        f"maneuver-coarse-{_hold}", "maneuver-actuators",
        grid=("study.T=0.0025,0.005,0.01,0.02,0.05", "actuator.tau=0,0.01,0.02,0.05,0.1",
              "study.alpha_ref=0.1,1"),
        fixed={"study.hold": _hold, "study.base": "T", "actuator.check_step": "false", **_FAST_PLANT},
        metrics=_M_METRICS, headline=_M_HEADLINE, expand=expand_maneuver,
        description="paper 1 maneuver, T x tau x alpha with NO computational delay: base step = T, the lag "
                    "stepped at the controller's rate (exact for the held command; the plant sees its value "
                    "at the end of each step), i.e. below the tau/10 rule"))
add(Study(
    "maneuver-nodelay-sample", "maneuver-actuators",
    grid=("study.T=0.0025,0.005,0.01,0.02,0.05", "study.alpha_ref=0.1,1"),
    fixed={"study.hold": "sample", "study.base": "T", "actuator.tau": "0", **_FAST_PLANT}, metrics=_M_METRICS,
    headline=_M_HEADLINE, expand=expand_maneuver,
    description="paper 1 maneuver, T x alpha (alpha per sample held), no actuator, no decimation delay"))
add(Study(
    "maneuver-lag", "maneuver-actuators-nodelay",
    grid=("actuator.tau=0,0.001,0.002,0.003,0.005,0.01,0.02,0.05",),
    fixed={"study.T": "0.01", "study.alpha_ref": "0.1", "study.hold": "rate", "study.base": "tau"},
    metrics=_M_METRICS, headline=_M_HEADLINE, expand=expand_maneuver,
    description="paper 1 maneuver at T = 0.01 s, actuator lag tau alone: the controller publishes when its step "
                "starts (no computational delay), the lag stepped at tau/10, the scene's own plant (DOP853)"))
add(Study(
    "docking", "docking-case2-actuators",
    grid=("study.T=0.001,0.002,0.005", "actuator.tau=0,0.005,0.01,0.02", "study.law=modified,original"),
    fixed=dict(_DOCKING_FIXED), metrics=_D_METRICS,
    expand=expand_docking,
    description="paper 2 docking Case 2, T x tau, modified and original tracker"))
add(Study(
    "docking-coarse", "docking-case2-actuators",
    grid=("study.T=0.001,0.002,0.005", "actuator.tau=0,0.002,0.005,0.01,0.02",
          "study.law=modified,original"),
    fixed={"study.base": "T", "actuator.check_step": "false", **_DOCKING_FIXED}, metrics=_D_METRICS,
    expand=expand_docking,
    description="paper 2 docking Case 2, T x tau, both trackers, NO computational delay (base step = T; "
                "the tau/10 rule holds only where tau >= 10 T)"))
