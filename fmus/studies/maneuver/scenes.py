"""The paper 1 maneuver scenes (``ssp/maneuver``), as a base scene plus deltas.

Written by ``python -m flexrobot.studies.scenes`` (the files are checked in and carry a
"generated" comment; ``tests/integration/test_scenes_sync.py`` checks them).

Wiring (T = 0.01 s, 4 s; paper 1 §8); the portable ``maneuver`` scene declares no step order
(the generator publishes for t + T, every master gives the same answer); the other scenes keep
the zero-delay Gauss-Seidel order :data:`ZERO_DELAY` (the source last):

    generator.F0, q_nom, qd_nom  -> controller
    plant.q[1..16], qd[1..16]    -> controller
    controller.Fx1, Fy1, M1..M8  -> plant

Scenes: ``maneuver`` (the discrete LQR, alpha = 0.1), ``maneuver-uncontrolled`` (the
pass-through: F = F0), ``maneuver-tiny-payload`` (the FMUs of the derived preset
``lim1992tiny``), ``maneuver-actuators`` and ``maneuver-actuators-nodelay`` (an actuator lag
between the LQR and the plant, see :mod:`flexrobot.studies.variants`), ``maneuver-stiffened``
(the portable scene with the plant whose default is geometric stiffening,
``plant_<ROBOT>_stiffened``; the generator and the LQR unchanged, designed on the paper's
model); parameter set ``alpha1`` (paper 1 Fig. 7 / Table 4).
"""

from __future__ import annotations

from flexrobot.controllers.maneuver.adapters import ManeuverGeneratorFmu
from flexrobot.runner.sspwriter import Comp, Scene, ssv_xml
from flexrobot.studies.variants import BASE_STEP, DEFAULT_TAU, with_actuator, with_fmus

#: the robot of the scene's FMUs (``flexrobot.build`` registry names end in it)
ROBOT = "lim1992_n5_quasi-comparison"
TINY = "lim1992tiny_n5_quasi-comparison"
#: the sampling period of the generator and the controller, s (it is also the base step)
PERIOD_S = 0.01
#: the period parameter the maneuver adapters declare (``period_s``)
PERIOD = ManeuverGeneratorFmu.PERIOD_PORT
#: the plant's inputs, in its input order
FORCES = ("Fx1", "Fy1", "M1", "M2", "M3", "M4", "M5", "M6", "M7", "M8")
NQ = 16
NBODY = 29
#: the zero-delay Gauss-Seidel order (the generator, a time source publishing for t + T, last)
ZERO_DELAY = ["controller", "plant", "generator"]

#: the plant's integrator in the closed-loop maneuver scenes: DOP853-fixed (the 12-stage,
#: 8th-order tableau without error control, run as compiled whole steps), 4 sub-steps of
#: 2.5 ms per 10 ms sample (omega_max h = 397 rad/s * 2.5 ms = 1.0, inside DOP853's stability
#: region). Against the adaptive DOP853 at rtol 1e-8 (the plant's default, used before issue 14)
#: the scene metrics move by <= 6e-11 m (maneuver), 1.9e-10 m (maneuver-stiffened), 1.3e-9 m
#: (maneuver-tiny-payload); with 2 sub-steps (5 ms) by up to 2.6e-7 m (tiny payload), with 1 by
#: 3.3e-6 m. tests/integration/test_maneuver_integrator.py holds each scene to 1e-6 m.
#: These two are also the lim1992 plants' defaults (``flexrobot.build.registry``), so a master
#: that applies no binding (Ecos without a parameter set, fmpy.ssp for Strings) runs the same.
FIXED_METHOD = "DOP853-fixed"
FIXED_MAX_STEP = 0.0025
#: the open loop (``maneuver-uncontrolled``) excites the highest arm modes far more: 2.5 ms
#: sub-steps move its metrics by 1.7e-4 m, 1 ms sub-steps by 7e-9 m
UNCONTROLLED_MAX_STEP = 0.001
#: the actuator variants step the plant every 1 ms: one DOP853-fixed step of 1 ms moves the
#: divergence of ``maneuver-actuators`` from 1.75 s to 1.749 s; two sub-steps (0.5 ms) keep it
#: and hold ``maneuver-actuators-nodelay`` within 4e-8 m
ACTUATOR_MAX_STEP = 0.0005
#: the parameter set ``alpha1`` diverges (paper 1 Fig. 7 on the nonlinear plant): a fixed step
#: cannot see its own error once the state grows (with 2.5 ms sub-steps the divergence is
#: reported at 0.20 s instead of 0.22 s), so the set restores the adaptive DOP853 (rtol 1e-8)
#: that follows the divergence until the energy guard reports it
ADAPTIVE = {"plant.method": "DOP853", "plant.max_step": 0.0}


def _vec(name: str, n: int) -> list[str]:
    return [f"{name}[{i}]" for i in range(1, n + 1)]


def _real(names) -> dict:
    return {k: "Real" for k in names}


def base(controller: str = "lqr", order: list | None = None, max_step: float = FIXED_MAX_STEP) -> Scene:
    """The ``maneuver`` scene with the controller FMU ``maneuver_<controller>_<ROBOT>``.

    Parameters
    ----------
    controller : {"lqr", "passthrough"}
    order : list of str, optional
        A step order (default none: the portable scene, the order derived from feedthrough).
    max_step : float
        The plant's DOP853-fixed sub-step, s (:data:`FIXED_MAX_STEP`).

    Returns
    -------
    Scene
    """
    nominal = [*_vec("F0", len(FORCES)), *_vec("q_nom", 6), *_vec("qd_nom", 6)]
    state = [*_vec("q", NQ), *_vec("qd", NQ)]
    gen = Comp("generator", f"resources/maneuver_generator_{ROBOT}.fmu",
               outputs=_real([*nominal, "xe_ref", "ye_ref", "thetae_ref"]),
               params={PERIOD: PERIOD_S}, period=PERIOD)
    ctl = Comp("controller", f"resources/maneuver_{controller}_{ROBOT}.fmu",
               inputs=_real([*state, *nominal]),
               outputs=_real([*FORCES, *_vec("F1o", len(FORCES)), *_vec("F1c", len(FORCES))]),
               params={PERIOD: PERIOD_S}, period=PERIOD)
    plant = Comp("plant", f"resources/plant_{ROBOT}.fmu", inputs=_real(FORCES),
                 outputs=_real([*state, "xe", "ye", "thetae", "u12", "u23", "energy",
                                *_vec("body_x", NBODY), *_vec("body_y", NBODY)]),
                 params={"method": FIXED_METHOD, "max_step": float(max_step)})
    conns = [("generator", k, "controller", k) for k in nominal]
    conns += [("plant", k, "controller", k) for k in state]
    conns += [("controller", k, "plant", k) for k in FORCES]
    return Scene("maneuver", [gen, ctl, plant], conns, base_step=PERIOD_S, stop=4.0,
                 order=None if order is None else list(order),
                 metrics={"module": "flexrobot.studies.maneuver.metrics", "function": "maneuver"},
                 description="paper 1 maneuver: generator -> discrete LQR (alpha = 0.1) -> lim1992 plant, "
                             "T = 0.01 s, 4 s")


def uncontrolled() -> Scene:
    """``maneuver-uncontrolled``: the pass-through controller (F = F0, open loop)."""
    s = base("passthrough", order=ZERO_DELAY, max_step=UNCONTROLLED_MAX_STEP)
    s.name = "maneuver-uncontrolled"
    s.description = "paper 1 maneuver, uncontrolled: generator -> pass-through (F0 only) -> lim1992 plant"
    return s


def tiny_payload() -> Scene:
    """``maneuver-tiny-payload``: the near-singular mass matrix hard case (preset ``lim1992tiny``)."""
    return with_fmus(base(order=ZERO_DELAY), fmus={"generator": f"maneuver_generator_{TINY}", "controller": f"maneuver_lqr_{TINY}",
                                   "plant": f"plant_{TINY}"}, suffix="tiny-payload",
                     description="paper 1 maneuver with a tiny payload (m4 = 1e-4 kg, J2 = 3e-3 kg m2, preset "
                                 "lim1992tiny): generator -> discrete LQR (alpha = 0.1) -> plant, T = 0.01 s, 4 s")


def stiffened() -> Scene:
    """``maneuver-stiffened``: the portable ``maneuver`` scene with the stiffened plant
    (``plant_<ROBOT>_stiffened``, default ``stiffening = foreshortening``) and its shortening
    outputs ``a12``, ``a23`` declared (recorded); the controllers are the paper-model ones (the
    runner compares only the signatures' identity parts)."""
    s = with_fmus(base(), fmus={"plant": f"plant_{ROBOT}_stiffened"}, suffix="stiffened",
                  description="paper 1 maneuver on the geometrically stiffened plant (foreshortening of the "
                              "arms): generator -> discrete LQR (alpha = 0.1, designed on the paper's model) "
                              "-> lim1992 plant, T = 0.01 s, 4 s")
    s.component("plant").outputs.update(_real(("a12", "a23")))    # the shortening, recorded
    return s


def actuators(publish: str = "end") -> Scene:
    """``maneuver-actuators`` (``publish="end"``) or ``maneuver-actuators-nodelay`` (``"start"``)."""
    h = BASE_STEP["maneuver"]
    delay = "" if publish == "end" else "; the controllers publish when their step starts (no computational delay)"
    return with_actuator(
        base(order=ZERO_DELAY, max_step=ACTUATOR_MAX_STEP), plant="plant", actuator_fmu="actuator_lim1992", channels=len(FORCES), base_step=h,
        decimated=["controller"], at_base_step=["generator"], actuator_params={"order": 1, "tau": DEFAULT_TAU},
        metrics_function="maneuver_metrics", publish=publish,
        suffix="actuators" if publish == "end" else "actuators-nodelay",
        description=f"paper 1 maneuver with actuator dynamics (first-order lag, tau = {DEFAULT_TAU} s) between the "
                    f"LQR and the plant; base step {h} s, controller T = {PERIOD_S} s{delay}")


def files() -> dict:
    """``{path relative to ssp/: text}`` of every maneuver file."""
    g = __name__
    return {
        "maneuver/SystemStructure.ssd": base().xml(g),
        "maneuver/uncontrolled.ssd": uncontrolled().xml(g),
        "maneuver/tiny-payload.ssd": tiny_payload().xml(g),
        "maneuver/actuators.ssd": actuators("end").xml(g),
        "maneuver/actuators-nodelay.ssd": actuators("start").xml(g),
        "maneuver/stiffened.ssd": stiffened().xml(g),
        "maneuver/alpha1.ssv": ssv_xml("alpha1", {"controller.alpha": 1.0, **ADAPTIVE},
                                       description="paper 1 Fig. 7 / Table 4: alpha = 1", generated_by=g),
    }
