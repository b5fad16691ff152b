"""The paper 2 docking scenes ``ssp/docking-case1`` and ``ssp/docking-case2``, their parameter
sets and the ``actuators`` variants of Case 2. Written by ``python -m flexrobot.studies.scenes``
(the files are checked in and carry a "generated" comment; ``tests/integration/test_scenes_sync.py``
checks them).

Portable wiring, T = 1 ms, 5 s, Eq. 72: the tracker and the vibration control are one FMU
(``controller``, :mod:`flexrobot.controllers.docking.controller_fmu`), so the vibration law
cancels the tracker's command of the same sample in every master; the target publishes for
t + T. The scenes declare no step order (portable: every master gives the same result); the
zero-delay Gauss-Seidel override of the paper is ``--order controller,plant,target``.

    target.yt/ydt/yddt            -> controller.yt/ydt/yddt
    plant.q[1..6], qd[1..6]       -> controller.qr, controller.qdr
    plant.u12, u23 (+_dot, _ddot) -> controller.qu, qdu, qddu
    plant.q, qd, qdd              -> controller.q, qd, qdd
    controller.Fx, Fy, M0..M3     -> plant
    controller.tau1, tau2         -> plant

Parameter sets (variants of the same scene, ``<folder>-<stem>``): ``original`` (tracker
law = original, the bursting study), ``naive`` (compensation = naive, the instability),
``boundary`` (sat(z/φ) with φ = 0.05), ``exact`` (exact DARE at every sample). Structural
variants of Case 2: ``actuators`` and ``actuators-nodelay`` (:mod:`flexrobot.studies.variants`),
built on the two-FMU cascade tracker -> vibration -> plant (:func:`cascade`, the sweeps' component
names) in its zero-delay order, the sources last (:data:`CASCADE_ORDER`); ``stiffened``
(:func:`stiffened`): the portable Case 2 scene with the plant whose default is geometric
stiffening (:data:`PLANT_STIFFENED`), the controller unchanged.
"""

from __future__ import annotations

from flexrobot.blocks.target_fmu import TargetFmu
from flexrobot.controllers.docking.tracker_fmu import TrackerFmu
from flexrobot.controllers.docking.vibration_fmu import VibrationFmu
from flexrobot.runner.sspwriter import Comp, Scene, ssv_xml
from flexrobot.studies.variants import BASE_STEP, DEFAULT_TAU, with_actuator, with_fmus

N = 16
M = 5
PLANT = "plant_chen1993_n5_interleaved"
#: the same plant with ``stiffening = foreshortening`` as its default (the registry's own name)
PLANT_STIFFENED = PLANT + "_stiffened"
#: both laws in one FMU (tracker then vibration control in one step): the cascade's two paths
#: carry the same delay in every master (see flexrobot.controllers.docking.controller_fmu)
CONTROLLER = "docking_controller_chen1993_n5_interleaved"
#: the controller FMU of each case: its default ``case`` is the scene's (the registry's
#: ``defaults``), so the scene means the same in a master that applies no binding (Ecos)
CONTROLLERS = {1: CONTROLLER, 2: "docking_controller_chen1993_n5_interleaved_case2"}
#: the plant: one fixed step of the 8th-order Dormand-Prince tableau per 1 ms sample (the same error
#: against the rtol 1e-11 reference as adaptive DOP853 at rtol 1e-6, 9e-12, at 12 instead of 13.6
#: right-hand sides per sample and without the adaptive solver's overhead; `flexrobot bench docking`)
PLANT_PARAMS = {"method": "DOP853-fixed", "max_step": 1e-3}
#: the sampling period of the target, the tracker and the vibration control, s (also the base step)
PERIOD_S = 0.001
#: the zero-delay Gauss-Seidel order of the two-FMU cascade that the ``actuators`` variants
#: keep (the sources last: the target publishes for t + T, so it steps after the tracker)
CASCADE_ORDER = ["tracker", "vibration", "plant", "target"]


def period_names() -> dict:
    """{component: the period parameter its adapter declares} (``T`` until the rename to
    ``period_s``; the scene binds whatever the adapter's ``PERIOD_PORT`` is)."""
    from flexrobot.controllers.docking.controller_fmu import DockingControllerFmu

    return {"target": TargetFmu.PERIOD_PORT, "tracker": TrackerFmu.PERIOD_PORT,
            "vibration": VibrationFmu.PERIOD_PORT, "controller": DockingControllerFmu.PERIOD_PORT}


CMDS = ("Fx", "Fy", "M0", "M1", "M2", "M3")


def _target_and_plant(per: dict):
    real = "Real"
    tgt = Comp("target", "resources/target_eq71.fmu",
               outputs={**{f"yt[{i}]": real for i in range(1, 4)}, **{f"ydt[{i}]": real for i in range(1, 4)},
                        **{f"yddt[{i}]": real for i in range(1, 4)}},
               params={per["target"]: PERIOD_S}, period=per["target"])
    tau = {f"tau{a}[{j}]": real for a in (1, 2) for j in range(1, M + 1)}
    pl_in = {**{k: real for k in CMDS}, **tau}
    pl_out = {**{f"{p}[{i}]": real for p in ("q", "qd", "qdd") for i in range(1, N + 1)},
              **{k: real for k in ("u12", "u23", "u12_dot", "u23_dot", "u12_ddot", "u23_ddot")}}
    plant = Comp("plant", f"resources/{PLANT}.fmu", inputs=pl_in, outputs=pl_out, params=dict(PLANT_PARAMS))
    return tgt, plant


def components(case: int):
    """The three components of Case ``case`` (1 or 2), in SSD order: target, the combined
    controller (tracker then vibration control in one FMU), plant.

    Parameters
    ----------
    case : int
        1 or 2 (paper 2, Eqs. 74-75).
    """
    real = "Real"
    per = period_names()
    tgt, plant = _target_and_plant(per)
    ctl_in = {**{f"qr[{i}]": real for i in range(1, 7)}, **{f"qdr[{i}]": real for i in range(1, 7)},
              **{f"{p}[{i}]": real for p in ("qu", "qdu", "qddu") for i in (1, 2)},
              **{f"{p}[{i}]": real for p in ("yt", "ydt", "yddt") for i in range(1, 4)},
              **{f"{p}[{i}]": real for p in ("q", "qd", "qdd") for i in range(1, N + 1)}}
    tau = {f"tau{a}[{j}]": real for a in (1, 2) for j in range(1, M + 1)}
    # declared, unconnected: what the metrics need (fmpy.ssp records declared connectors only)
    ctl_out = {**{k: real for k in CMDS}, **tau,
               **{f"{p}[{i}]": real for p in ("e", "ed", "V") for i in range(1, 4)}, "t_sample": real,
               "elastic_energy": real}
    ctl = Comp("controller", f"resources/{CONTROLLERS[int(case)]}.fmu", inputs=ctl_in, outputs=ctl_out,
               params={per["controller"]: PERIOD_S, "case": int(case)}, period=per["controller"])
    return [tgt, ctl, plant]


def connections():
    """The connections of :func:`components`, as ``(start, startConnector, end, endConnector)``."""
    c = []
    for p in ("yt", "ydt", "yddt"):
        c += [("target", f"{p}[{i}]", "controller", f"{p}[{i}]") for i in range(1, 4)]
    c += [("plant", f"q[{i}]", "controller", f"qr[{i}]") for i in range(1, 7)]
    c += [("plant", f"qd[{i}]", "controller", f"qdr[{i}]") for i in range(1, 7)]
    for k, tip in ((1, "u12"), (2, "u23")):
        c += [("plant", tip, "controller", f"qu[{k}]"), ("plant", f"{tip}_dot", "controller", f"qdu[{k}]"),
              ("plant", f"{tip}_ddot", "controller", f"qddu[{k}]")]
    for p in ("q", "qd", "qdd"):
        c += [("plant", f"{p}[{i}]", "controller", f"{p}[{i}]") for i in range(1, N + 1)]
    c += [("controller", k, "plant", k) for k in CMDS]
    c += [("controller", f"tau{a}[{j}]", "plant", f"tau{a}[{j}]") for a in (1, 2) for j in range(1, M + 1)]
    return c


def cascade_components(case: int):
    """The four components of the two-FMU cascade (target, tracker, vibration, plant) of Case
    ``case``, in SSD order: the base of the ``actuators`` variants.

    Parameters
    ----------
    case : int
        1 or 2 (paper 2, Eqs. 74-75).
    """
    real = "Real"
    per = period_names()
    tgt, plant = _target_and_plant(per)
    trk_in = {**{f"qr[{i}]": real for i in range(1, 7)}, **{f"qdr[{i}]": real for i in range(1, 7)},
              **{f"{p}[{i}]": real for p in ("qu", "qdu", "qddu") for i in (1, 2)},
              **{f"{p}[{i}]": real for p in ("yt", "ydt", "yddt") for i in range(1, 4)}}
    trk_out = {**{k: real for k in CMDS}, **{f"ur[{i}]": real for i in range(1, 7)}}
    trk = Comp("tracker", "resources/tracker_chen1993.fmu", inputs=trk_in, outputs=trk_out,
               params={per["tracker"]: PERIOD_S, "case": int(case)}, period=per["tracker"])
    vib_in = {**{f"{p}[{i}]": real for p in ("q", "qd", "qdd") for i in range(1, N + 1)},
              **{f"ur[{i}]": real for i in range(1, 7)}, "M2": real, "M3": real}
    vib_out = {f"tau{a}[{j}]": real for a in (1, 2) for j in range(1, M + 1)}
    vib = Comp("vibration", "resources/vibration_chen1993_n5_interleaved.fmu", inputs=vib_in, outputs=vib_out,
               params={per["vibration"]: PERIOD_S}, period=per["vibration"])
    return [tgt, trk, vib, plant]


def cascade_connections():
    """The connections of :func:`cascade_components`."""
    c = []
    for p in ("yt", "ydt", "yddt"):
        c += [("target", f"{p}[{i}]", "tracker", f"{p}[{i}]") for i in range(1, 4)]
    c += [("plant", f"q[{i}]", "tracker", f"qr[{i}]") for i in range(1, 7)]
    c += [("plant", f"qd[{i}]", "tracker", f"qdr[{i}]") for i in range(1, 7)]
    for k, tip in ((1, "u12"), (2, "u23")):
        c += [("plant", tip, "tracker", f"qu[{k}]"), ("plant", f"{tip}_dot", "tracker", f"qdu[{k}]"),
              ("plant", f"{tip}_ddot", "tracker", f"qddu[{k}]")]
    c += [("tracker", k, "plant", k) for k in CMDS]
    c += [("tracker", f"ur[{i}]", "vibration", f"ur[{i}]") for i in range(1, 7)]
    c += [("tracker", "M2", "vibration", "M2"), ("tracker", "M3", "vibration", "M3")]
    for p in ("q", "qd", "qdd"):
        c += [("plant", f"{p}[{i}]", "vibration", f"{p}[{i}]") for i in range(1, N + 1)]
    c += [("vibration", f"tau{a}[{j}]", "plant", f"tau{a}[{j}]") for a in (1, 2) for j in range(1, M + 1)]
    return c


VARIANTS = {
    "original": ({"controller.law": "original"}, "original coupled Liapunov law (Eqs. 29-33), w = J_r^T z"),
    "naive": ({"controller.compensation": "naive"}, "naive compensation (Eq. 55) with the Eq. 56 LQR model"),
    "boundary": ({"controller.phi": 0.05}, "boundary layer sat(z/phi), phi = 0.05, instead of sgn(z)"),
    "exact": ({"controller.riccati": "exact"}, "exact scipy DARE at every sample"),
}

_DESCRIPTION = ("paper 2 docking, Case {case} (Eq. {eq}): decoupled Liapunov tracker + modified vibration "
                "control, T = 1 ms, 5 s, Eq. 72")


def scene(case: int) -> Scene:
    """The portable ``docking-case<case>`` scene (Case 1 or 2, Eqs. 74-75): no step order.

    Parameters
    ----------
    case : int
        1 or 2 (paper 2, Eqs. 74-75).
    """
    return Scene(f"docking-case{case}", components(case), connections(), base_step=PERIOD_S, stop=5.0,
                 order=None,
                 metrics={"module": "flexrobot.studies.docking.metrics", "function": "scene_metrics",
                          "record": "controller.*,plant.u12,plant.u23,plant.q*"},
                 description=_DESCRIPTION.format(case=case, eq=73 + case))


def stiffened(case: int = 2) -> Scene:
    """``docking-case<case>-stiffened``: the portable scene with the stiffened plant
    :data:`PLANT_STIFFENED` and its shortening outputs ``a12``, ``a23`` declared (recorded); the
    combined controller is the paper-model one (designed on the
    linear-elastic model; the runner compares only the signatures' identity parts).

    Parameters
    ----------
    case : int
        1 or 2 (paper 2, Eqs. 74-75); the shipped variant is Case 2.
    """
    s = with_fmus(scene(case), fmus={"plant": PLANT_STIFFENED}, suffix="stiffened",
                  description=_DESCRIPTION.format(case=case, eq=73 + case)
                  + ", on the geometrically stiffened plant (foreshortening of the arms)")
    s.component("plant").outputs.update({"a12": "Real", "a23": "Real"})    # the shortening, recorded
    return s


def cascade(case: int) -> Scene:
    """Case ``case`` as the two-FMU cascade tracker -> vibration -> plant in the zero-delay order
    :data:`CASCADE_ORDER` (the base of the ``actuators`` variants; not written itself).

    Parameters
    ----------
    case : int
        1 or 2 (paper 2, Eqs. 74-75).
    """
    return Scene(f"docking-case{case}", cascade_components(case), cascade_connections(), base_step=PERIOD_S,
                 stop=5.0, order=list(CASCADE_ORDER),
                 metrics={"module": "flexrobot.studies.docking.metrics", "function": "scene_metrics",
                          "record": "tracker.*,vibration.*,plant.u12,plant.u23,plant.q*"},
                 description=_DESCRIPTION.format(case=case, eq=73 + case))


def actuators(publish: str = "end") -> Scene:
    """``docking-case2-actuators`` (``publish="end"``) or ``-actuators-nodelay`` (``"start"``)."""
    h = BASE_STEP["docking-case2"]
    delay = "" if publish == "end" else "; the controllers publish when their step starts (no computational delay)"
    return with_actuator(
        cascade(2), plant="plant", actuator_fmu="actuator_chen1993", channels=N, base_step=h,
        decimated=["tracker", "vibration"], at_base_step=["target"], actuator_params={"order": 1, "tau": DEFAULT_TAU},
        metrics_function="docking_metrics", publish=publish,
        suffix="actuators" if publish == "end" else "actuators-nodelay",
        description=f"paper 2 docking Case 2 with actuator dynamics (first-order lag, tau = {DEFAULT_TAU} s) "
                    f"between the controllers and the plant; base step {h} s, controller T = 1 ms{delay}")


def files() -> dict:
    """``{path relative to ssp/: text}`` of every docking file."""
    g = __name__
    out = {}
    for case in (1, 2):
        out[f"docking-case{case}/SystemStructure.ssd"] = scene(case).xml(g)
        for stem, (params, desc) in VARIANTS.items():
            out[f"docking-case{case}/{stem}.ssv"] = ssv_xml(stem, params, description=desc, generated_by=g)
    out["docking-case2/actuators.ssd"] = actuators("end").xml(g)
    out["docking-case2/actuators-nodelay.ssd"] = actuators("start").xml(g)
    out["docking-case2/stiffened.ssd"] = stiffened(2).xml(g)
    return out
