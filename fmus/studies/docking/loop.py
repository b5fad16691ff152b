"""Paper 2 docking example: closed loop, metrics, chattering detector, settling times.

:func:`simulate` runs the same sampled loop as the ``docking-case1``/``docking-case2`` scenes
(Gauss-Seidel order target -> tracker -> vibration -> plant, inputs held over each sample
T), monolithically in one process, with the same core laws the FMUs wrap
(:mod:`.target`, :mod:`.tracker`, :mod:`.vibration`) and the plant integrated by
:class:`flexrobot.numerics.integrator.Stepper`. ``T`` much smaller than 1 ms gives the
"close to continuous time" runs of Fig. 3.

Definitions used by the report, the bench and the tests
-------------------------------------------------------
- **Divergence** (:func:`divergence_time`): the first sample at which the state is not finite
  or the elastic energy ½q_eᵀKq_e + ½q̇_eᵀM_eeq̇_e exceeds ``E_DIV_J`` = 1e4 J. (The initial
  elastic energy of Eq. 72 is 16.9 J; the modified runs peak at 29 J; the naive one reaches
  3.9e7 J at the first sample.) Passing 10x the
  initial elastic norm is *not* a divergence: every run does it in the first sample.
- **Chattering** (:func:`chattering`): for a sampled control channel u_k, the increments
  d_k = u_k - u_{k-1}; a *reversal* at k is d_k d_{k-1} < 0 with both |d| > ``thr``. A
  chattering interval is a maximal run of samples in which every window of ``window``
  consecutive samples contains at least ``min_reversals`` reversals (defaults: thr = 1 % of
  the channel's peak |u| over the run, window = 10 samples, min_reversals = 5), i.e. the
  control reverses direction at least every other sample. Reported: number of intervals,
  their total and longest length, and the peak force.
- **Settling time** (:func:`settling_times`): per component i of (x, y, θ), the time after
  which V_i = ½ z_i² stays <= ε to the end of the run, with |e_i| and |ė_i| at that moment.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field, replace

import numpy as np

from flexrobot.errors import FlexrobotError, IntegrationFailed
from flexrobot.robot.factories import model_for_docking
from flexrobot.blocks.target import TargetParams, check_workspace, make_rng, measure
from flexrobot.controllers.docking.tracker import LiapunovTracker, TrackerParams, rigid_dynamics_from
from flexrobot.controllers.docking.vibration import VibrationController, VibrationParams, elastic_energy

__all__ = ["simulate", "SimResult", "chattering", "settling_times", "divergence_time", "E_DIV_J", "COMPONENTS"]

#: elastic-energy bound of the divergence test [J]
E_DIV_J = 1.0e4
COMPONENTS = ("x", "y", "theta")


@dataclass
class SimResult:
    """The recorded run of :func:`simulate`.

    Parameters
    ----------
    t : numpy.ndarray
        The recorded sample times, s (every ``record_every``-th sample).
    series : dict of str to numpy.ndarray
        Per recorded sample: ``e``, ``ed``, ``z``, ``V`` (tracking error, its rate, z and
        V_i, per x, y, θ), ``F`` (all plant inputs), ``ur``, ``tau_er``, ``tau_ee``, ``qu``
        (tip deflections, m), ``Ee`` (elastic energy, J), ``ye``, ``yt`` (end-effector and
        target pose), ``q`` (rigid coordinates); ``body_x``, ``body_y`` every 0.25 s; and ``t``.
    failure : str, optional
        ``"TypeName: message"`` of the failure that stopped the run, or None.
    failure_time : float, optional
        Time of that failure, s.
    wall_s : float
        Wall-clock time of the run, s.
    riccati_stats : dict
        The vibration controller's solver statistics (empty without it).
    params : dict
        ``case``, ``tracker``, ``compensation``, ``T`` (s) and ``stop`` (s) of the run.
    """

    t: np.ndarray
    series: dict
    failure: str | None = None
    failure_time: float | None = None
    wall_s: float = 0.0
    riccati_stats: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)


def simulate(case: int = 2, tracker: str = "decoupled", compensation: str = "modified", T: float = 1e-3,
             stop: float = 5.0, *, tracker_params: TrackerParams | None = None,
             vibration_params: VibrationParams | None = None, target_params: TargetParams | None = None,
             model=None, plant_method: str = "DOP853-fixed", plant_max_step: float = 1e-3, plant_rtol: float = 1e-6,
             plant_atol: float = 1e-8, rigid: bool = False, vibration: bool = True,
             stop_on_divergence: bool = True, record_every: int = 1) -> SimResult:
    """Run the sampled docking loop; returns :class:`SimResult` (never raises on a failure of
    the loop: the failure and its time are recorded and the run stops).

    ``rigid=True`` uses a robot without elastic coordinates (modes = 0) and no vibration
    control. ``vibration=False`` disables the vibration controller (τ = 0).

    Parameters
    ----------
    case : {1, 2}
        Paper 2's Case 1 (Eq. 74) or Case 2 (Eq. 75).
    tracker : {"decoupled", "original"}
        The tracking law (:class:`~flexrobot.controllers.docking.tracker.TrackerParams`).
    compensation : {"modified", "naive", "none"}
        The vibration controller's disturbance compensation.
    T : float
        Sample period, s.
    stop : float
        Stop time, s.
    tracker_params, vibration_params, target_params : optional
        Further parameters (defaults: paper 2's); ``law``, ``case``, the lengths and
        ``compensation`` are set from the arguments above and the model.
    model : flexrobot.robot.model.RobotModel, optional
        The plant (default :func:`~flexrobot.robot.factories.model_for_docking`; with
        ``rigid``, its modes = 0 variant).
    plant_method : str
        The plant integrator (:class:`flexrobot.numerics.integrator.Stepper`).
    plant_max_step, plant_rtol, plant_atol : float
        Its largest internal step (s) and tolerances.
    rigid : bool
        Rigid robot, no vibration control.
    vibration : bool
        Run the vibration controller.
    stop_on_divergence : bool
        Stop when the elastic energy exceeds ``E_DIV_J``.
    record_every : int
        Record every n-th sample.

    Returns
    -------
    SimResult
    """
    from flexrobot.numerics.integrator import Stepper
    from flexrobot.numerics.threads import blas_single_thread

    blas_single_thread()
    t_wall = _time.perf_counter()
    if model is None:
        model = model_for_docking(modes=0) if rigid else model_for_docking()
    n = model.n
    rigid = n == 6
    tp = tracker_params or TrackerParams()
    L = model.params
    tp = replace(tp, law=tracker, case=case,
                 lengths=(L.hinge_y, L.arm1_length, L.arm2_length, L.ee_length))
    vp = vibration_params or VibrationParams()
    vp = replace(vp, compensation=compensation if compensation != "none" else "none")
    gp = target_params or TargetParams()
    rng = make_rng(gp.seed)
    trk = LiapunovTracker(tp, rigid_dynamics_from(model), T)
    vib = VibrationController(model, vp, T) if (not rigid and vibration) else None
    st = Stepper(model.derivatives, method=plant_method, rtol=plant_rtol, atol=plant_atol,
                 max_step=plant_max_step, name="plant")
    x = np.concatenate([model.q0, model.qd0])
    st.reset(0.0, x)
    nsteps = int(round(stop / T))
    F = np.zeros(len(model.input_names))
    rec = {k: [] for k in ("t", "e", "ed", "z", "V", "F", "ur", "tau_er", "tau_ee", "qu", "Ee", "body_x", "body_y",
                           "ye", "yt", "q")}
    failure = None
    fail_t = None
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(nsteps + 1):
            t = k * T
            q, qd = st.x[:n], st.x[n:]
            try:
                if not np.all(np.isfinite(st.x)):
                    raise IntegrationFailed("non-finite state", t)
                Ee = elastic_energy(model, q, qd) if not rigid else 0.0
                if stop_on_divergence and not Ee <= E_DIV_J:
                    raise IntegrationFailed(f"elastic energy {Ee:.3e} J above the divergence bound "
                                            f"{E_DIV_J:.0e} J", t)
                qdd = model.qdd(q, qd, F, t)
                if rigid:
                    qu = qdu = qddu = np.zeros(2)
                else:
                    u = model.tip_deflections(q, qd, qdd)
                    qu, qdu, qddu = np.array(u[0:2]), np.array(u[2:4]), np.array(u[4:6])
                yt, ydt, yddt = measure(t, gp, rng)
                check_workspace(t, yt, gp)
                out = trk.step(t, q[:6], qd[:6], qu, qdu, qddu, yt, ydt, yddt)
                F = np.zeros(len(model.input_names))
                F[:6] = out["F"]
                if vib is not None:
                    vo = vib.step(t, q, qd, qdd, out["ur"], out["F"][4], out["F"][5])
                    F[6:] = vo["tau"]
                else:
                    vo = None
            except (FlexrobotError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
                failure, fail_t = f"{type(exc).__name__}: {exc}", t
                break
            if k % record_every == 0:
                rec["t"].append(t)
                rec["e"].append(out["e"])
                rec["ed"].append(out["ed"])
                rec["z"].append(out["z"])
                rec["V"].append(out["V"])
                rec["F"].append(out["F"].copy())
                rec["ur"].append(out["ur"].copy())
                rec["qu"].append(qu.copy())
                rec["Ee"].append(Ee)
                rec["ye"].append(out["ye"])
                rec["yt"].append(yt)
                rec["q"].append(q[:6].copy())
                ne = n - 6
                rec["tau_er"].append(vo["tau_er"] if vo is not None else np.zeros(ne))
                rec["tau_ee"].append(vo["tau_ee"] if vo is not None else np.zeros(ne))
                if k % max(1, int(round(0.25 / T))) == 0:
                    bx, by = model.body_points(q)
                    rec["body_x"].append(bx)
                    rec["body_y"].append(by)
            if k == nsteps:
                break
            try:
                st.step(T, F)
            except IntegrationFailed as exc:
                failure, fail_t = f"{type(exc).__name__}: {exc}", t + T
                break
    series = {k: np.array(v) for k, v in rec.items()}
    return SimResult(series["t"], series, failure, fail_t, _time.perf_counter() - t_wall,
                     dict(vib.stats) if vib is not None else {},
                     {"case": case, "tracker": tracker, "compensation": compensation, "T": T, "stop": stop})


# ------------------------------------------------------------------------------------------
# metrics
# ------------------------------------------------------------------------------------------
def chattering(u, thr: float | None = None, window: int = 10, min_reversals: int = 5, rel_thr: float = 0.01):
    """Chattering intervals of one sampled channel (see the module docstring).

    Returns dict(intervals, samples, longest, peak, threshold, spans=[(k0, k1), ...]).

    Parameters
    ----------
    u : array_like
        The channel's samples u_k.
    thr : float, optional
        Increment threshold of a reversal, units of u (None: ``rel_thr`` times the peak |u|).
    window : int
        Window length, samples.
    min_reversals : int
        Reversals a window must contain.
    rel_thr : float
        The default threshold as a fraction of the peak |u|.

    Returns
    -------
    dict
        ``intervals``, ``samples`` (total), ``longest`` (samples), ``peak`` (max |u|),
        ``threshold`` and ``spans`` (inclusive sample index pairs).
    """
    u = np.asarray(u, float)
    peak = float(np.max(np.abs(u))) if u.size else 0.0
    if thr is None:
        thr = rel_thr * peak
    d = np.diff(u)
    rev = np.zeros(u.size, bool)
    if d.size >= 2:
        big = np.abs(d) > thr
        r = (d[1:] * d[:-1] < 0) & big[1:] & big[:-1]
        rev[2:] = r
    c = np.convolve(rev.astype(int), np.ones(window, int), mode="full")[:u.size]  # reversals in (k-w, k]
    active = np.zeros(u.size, bool)
    for k in np.flatnonzero(c >= min_reversals):
        active[max(0, k - window + 1):k + 1] = True
    spans = []
    k = 0
    while k < u.size:
        if active[k]:
            k0 = k
            while k < u.size and active[k]:
                k += 1
            spans.append((k0, k - 1))
        else:
            k += 1
    lengths = [b - a + 1 for a, b in spans]
    return {"intervals": len(spans), "samples": int(sum(lengths)), "longest": int(max(lengths, default=0)),
            "peak": peak, "threshold": float(thr), "spans": spans}


def force_chattering(res: SimResult, channels=(0, 1), **kw):
    """Chattering of the base thrusts Fx, Fy (the channels of Fig. 3), combined: intervals of
    the union, peak |F| over both."""
    F = res.series["F"]
    per = [chattering(F[:, c], **kw) for c in channels]
    mask = np.zeros(F.shape[0], bool)
    for p in per:
        for a, b in p["spans"]:
            mask[a:b + 1] = True
    spans = []
    k = 0
    while k < mask.size:
        if mask[k]:
            k0 = k
            while k < mask.size and mask[k]:
                k += 1
            spans.append((k0, k - 1))
        else:
            k += 1
    T = res.params["T"]
    return {"intervals": len(spans), "chattering_time_s": float(sum(b - a + 1 for a, b in spans) * T),
            "longest_s": float(max((b - a + 1 for a, b in spans), default=0) * T),
            "first_s": float(res.t[spans[0][0]]) if spans else None,
            "peak_force": float(np.max(np.abs(F[:, list(channels)]))),
            "per_channel": {f"ch{c}": {k: v for k, v in p.items() if k != "spans"} for c, p in zip(channels, per)}}


def settling_times(res: SimResult, eps: float = 1e-3) -> dict:
    """Per component: the time after which V_i = ½ z_i² stays <= ε, with |e_i|, |ė_i| then.

    Parameters
    ----------
    res : SimResult
        A run of :func:`simulate`.
    eps : float
        ε, the bound on V_i.

    Returns
    -------
    dict
        ``{"x" | "y" | "theta": {"t": s, "e": |e_i|, "ed": |ė_i|}}``, all None for a
        component whose V_i exceeds ε at the last recorded sample.
    """
    V = res.series["V"]
    t = res.t
    out = {}
    for i, name in enumerate(COMPONENTS):
        bad = np.flatnonzero(V[:, i] > eps)
        if bad.size == 0:
            k = 0
        elif bad[-1] == len(t) - 1:
            out[name] = {"t": None, "e": None, "ed": None}
            continue
        else:
            k = bad[-1] + 1
        out[name] = {"t": float(t[k]), "e": float(abs(res.series["e"][k, i])),
                     "ed": float(abs(res.series["ed"][k, i]))}
    return out


def divergence_time(res: SimResult):
    """Time of divergence by the test above (None if the run stayed bounded to its end).

    Parameters
    ----------
    res : SimResult
        A run of :func:`simulate`.

    Returns
    -------
    float or None
        The failure time, s, when the run stopped on a non-finite state, the divergence
        bound, an integration failure or a singular configuration; else None.
    """
    if res.failure is not None and ("non-finite" in res.failure or "divergence" in res.failure
                                    or "IntegrationFailed" in res.failure or "Singular" in res.failure):
        return res.failure_time
    return None


def mean_abs_diff(a: SimResult, b: SimResult, channel: int = 0):
    """Mean of F_a over the run against the mean of F_b resampled onto a's grid."""
    Fa = a.series["F"][:, channel]
    Fb = np.interp(a.t, b.t, b.series["F"][:, channel])
    return float(np.mean(Fa)), float(np.mean(Fb)), float(np.mean(np.abs(Fa - Fb)))
