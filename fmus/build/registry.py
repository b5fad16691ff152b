"""The FMU registry as data: one row per buildable FMU, read by :mod:`flexrobot.build`.

Each row of :data:`TABLE` is a dict with the keys

``name``
    FMU file stem and ``modelName`` (a contract: the scenes' ``resources/<name>.fmu``);
    omitted for a plant row, whose name is ``plant_<preset>_n<modes>_<family>``.
``adapter``
    ``"flexrobot.<module>:<Class>"`` (part of the scene format: users' packs carry it);
    omitted for a plant row (:class:`flexrobot.plant.plant_fmu.PlantFmu`).
``constants``
    build-time constants (JSON-compatible), passed to the adapter's ``resolve_constants``;
    ``defaults`` (``{parameter: value}``) replaces parameter start values
    (:meth:`flexrobot.fmi.FlexrobotSlave._apply_defaults`).
``description``, ``default``
    optional; ``default: False`` keeps the row out of a plain ``flexrobot build``.
``plant``
    True for a planar plant variant (``constants``: ``preset``, ``modes``, ``family``).

This module holds data only (no imports of the adapters).
"""

from __future__ import annotations

__all__ = ["TABLE"]

#: build constants of the docking-3d chain (the 3-D plant, its tracker and vibration control)
_D3 = dict(preset="chen1993", modes=5, family="interleaved", theory="euler-bernoulli", torsion=0, hinges="spatial",
           attitude="quaternion")
_LIM = dict(preset="lim1992", modes=5, family="quasi-comparison")
_CHEN = dict(preset="chen1993", modes=5, family="interleaved", defaults=dict(method="DOP853-fixed", max_step=1e-3))
_TINY = dict(preset="lim1992tiny", modes=5, family="quasi-comparison")
#: the lim1992 plants' defaults = the maneuver scenes' plant bindings (issue 14: DOP853-fixed,
#: 4 sub-steps of 2.5 ms per 10 ms sample; flexrobot.studies.maneuver.scenes), for the same
#: reason as chen1993's below
_LIM_FIXED = dict(method="DOP853-fixed", max_step=2.5e-3)
_LIM_PLANT = dict(_LIM, defaults=_LIM_FIXED)
_TINY_PLANT = dict(_TINY, defaults=_LIM_FIXED)
_MANEUVER = "flexrobot.controllers.maneuver.adapters"
# channel units of the blocks (their channels are build-time constants): the plant inputs they
# feed, and the plant coordinates and rates they sample (the unit of an elastic coordinate is the
# one its shape functions give it: m3/2 for lim1992's normalized basis, m for chen1993's; docs/fmus.md)
_RIGID_Q, _RIGID_QD = ["m", "m"] + ["rad"] * 4, ["m/s", "m/s"] + ["rad/s"] * 4
_SAMPLER_LIM = _RIGID_Q + ["m3/2"] * 10 + _RIGID_QD + ["m3/2/s"] * 10
_SAMPLER_CHEN = _RIGID_Q + ["m"] * 10 + _RIGID_QD + ["m/s"] * 10

TABLE: list[dict] = [
    {"plant": True, "constants": _LIM_PLANT},
    # defaults = the docking scenes' plant bindings (one fixed DOP853 step per 1-ms sample), so a
    # master that applies no binding (Ecos without a parameter set, fmpy.ssp for Strings) runs them
    {"plant": True, "constants": _CHEN},
    # the same plants with geometric stiffening as their default (issue 15): their own names, so a
    # scene that names one means the stiffened robot in every master (the maneuver-stiffened and
    # docking-case2-stiffened scenes)
    *({"name": f"plant_{c['preset']}_n{c['modes']}_{c['family']}_stiffened",
       "adapter": "flexrobot.plant.plant_fmu:PlantFmu", "constants": {**c, "stiffening": "foreshortening"},
       "description": f"flexible space robot plant: preset {c['preset']}, {c['modes']} modes per arm, "
                      f"{c['family']} shape functions, stiffening = foreshortening by default (the arms' "
                      f"second-order axial shortening; numpy kernel)"}
      for c in (_LIM_PLANT, _CHEN)),
    {"name": "demo_oscillator", "adapter": "flexrobot.plant.oscillator_fmu:OscillatorFmu", "default": False,
     "description": "damped mass-spring oscillator (demo and test of the FMU machinery)"},
    {"name": "actuator_lim1992", "adapter": "flexrobot.blocks.actuator_fmu:ActuatorFmu",
     "constants": dict(channels=10, units=["N"] * 2 + ["N.m"] * 8),
     "description": "actuator dynamics, 10 channels (lim1992 inputs Fx1, Fy1, M1..M8)"},
    {"name": "actuator_chen1993", "adapter": "flexrobot.blocks.actuator_fmu:ActuatorFmu",
     "constants": dict(channels=16, units=["N"] * 2 + ["N.m"] * 14),
     "description": "actuator dynamics, 16 channels (chen1993 n5 inputs Fx, Fy, M0..M3, tau1[1..5], tau2[1..5])"},
    {"name": "sampler_lim1992", "adapter": "flexrobot.blocks.sampler_fmu:SamplerFmu",
     "constants": dict(channels=32, units=_SAMPLER_LIM),
     "description": "ZOH sampler + delay, 32 channels (lim1992 n5 q[1..16], qd[1..16])"},
    {"name": "sampler_chen1993", "adapter": "flexrobot.blocks.sampler_fmu:SamplerFmu",
     "constants": dict(channels=32, units=_SAMPLER_CHEN),
     "description": "ZOH sampler + delay, 32 channels (chen1993 n5 q[1..16], qd[1..16])"},
    # paper 1 maneuver components, for the lim1992 n5 plant
    *({"name": f"maneuver_{kind}_lim1992_n5_quasi-comparison", "adapter": f"{_MANEUVER}:{cls}",
       "constants": _LIM, "description": f"paper 1 maneuver {kind} for plant_lim1992_n5_quasi-comparison"}
      for kind, cls in (("generator", "ManeuverGeneratorFmu"), ("lqr", "ManeuverLqrFmu"),
                        ("passthrough", "ManeuverPassthroughFmu"))),
    # the near-singular mass matrix hard case: lim1992 with a tiny payload (derived preset lim1992tiny)
    {"plant": True, "constants": _TINY_PLANT, "default": False},
    *({"name": f"maneuver_{kind}_lim1992tiny_n5_quasi-comparison", "adapter": f"{_MANEUVER}:{cls}",
       "constants": _TINY, "default": False,
       "description": f"paper 1 maneuver {kind} for plant_lim1992tiny_n5_quasi-comparison"}
      for kind, cls in (("generator", "ManeuverGeneratorFmu"), ("lqr", "ManeuverLqrFmu"))),
    {"name": "target_eq71", "adapter": "flexrobot.blocks.target_fmu:TargetFmu",
     "description": "paper 2 docking target (Eq. 71) with seeded measurement noise and delay"},
    {"name": "tracker_chen1993", "adapter": "flexrobot.controllers.docking.tracker_fmu:TrackerFmu",
     "constants": dict(preset="chen1993"),
     "description": "paper 2 Liapunov tracker, original (Eqs. 29-33) and decoupled (Eqs. 39-53)"},
    {"name": "vibration_chen1993_n5_interleaved", "adapter": "flexrobot.controllers.docking.vibration_fmu:VibrationFmu",
     "constants": dict(preset="chen1993", modes=5, family="interleaved"),
     "description": "paper 2 vibration control: compensation (Eq. 55/64) + per-sample DARE LQR"},
    {"name": "docking_controller_chen1993_n5_interleaved",
     "adapter": "flexrobot.controllers.docking.controller_fmu:DockingControllerFmu",
     "constants": dict(preset="chen1993", modes=5, family="interleaved"),
     "description": "paper 2 docking laws in one FMU: Liapunov tracker then vibration control, same sample"},
    # docking-case2's controller: the same FMU with case = 2 as its default (see the plant row)
    {"name": "docking_controller_chen1993_n5_interleaved_case2",
     "adapter": "flexrobot.controllers.docking.controller_fmu:DockingControllerFmu",
     "constants": dict(preset="chen1993", modes=5, family="interleaved", defaults=dict(case=2)),
     "description": "paper 2 docking laws in one FMU, Case 2 (Eq. 75) by default: docking-case2"},
    {"name": "plant3d_chen1993_n3", "adapter": "flexrobot.plant.plant3d_fmu:Plant3dFmu",
     "constants": dict(preset="chen1993", modes=3, theory="euler-bernoulli", torsion=0, hinges="spatial",
                       attitude="quaternion"),
     "description": "3-D chen1993 chain in quasi-coordinates (paper 3): 3 functions per bending field, "
                    "Euler-Bernoulli, torsion off, spatial hinges zy/zy/zyx, quaternion base"},
    # docking-3d (paper 2 §8): the chen1993 docking robot as a 3-D chain, its 6-D tracker and target
    {"name": "plant3d_chen1993_n5_interleaved", "adapter": "flexrobot.plant.plant3d_fmu:Plant3dFmu",
     "constants": _D3,
     "description": "3-D chen1993 chain (paper 3) for docking-3d: 5 interleaved functions per bending plane, "
                    "Euler-Bernoulli, torsion off, spatial hinges zy/zy/zyx, quaternion base"},
    {"name": "tracker3d_chen1993_n5_interleaved", "adapter": "flexrobot.controllers.docking3d.tracker_fmu:Tracker3dFmu",
     "constants": _D3,
     "description": "paper 2 decoupled Liapunov tracker for a 6-D pose on plant3d_chen1993_n5_interleaved"},
    {"name": "vibration3d_chen1993_n5_interleaved",
     "adapter": "flexrobot.controllers.docking3d.vibration_fmu:Docking3dVibrationFmu", "constants": _D3,
     "description": "paper 2 vibration control on plant3d_chen1993_n5_interleaved: planar law in the plane, "
                    "compensation + LQR out of it"},
    {"name": "target3d_eq71", "adapter": "flexrobot.blocks.target3d_fmu:Target3dFmu",
     "description": "paper 2 docking target (Eq. 71) extended to a 6-D pose (z_t, pitch, roll), measured online"},
]
