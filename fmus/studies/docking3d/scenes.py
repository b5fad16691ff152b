"""The ``docking-3d`` scene (``ssp/docking-3d``) and its parameter sets. Written by
``python -m flexrobot.studies.scenes`` (the files are checked in and carry a "generated"
comment; ``tests/integration/test_scenes_sync.py`` checks them).

Wiring (Gauss-Seidel order target -> tracker -> vibration -> plant, T = 1 ms, 5 s, Eq. 72
mapped to 3-D, Case 2 of Eq. 75):

    target.yt/ydt/yddt[1..6]          -> tracker.yt/ydt/yddt
    plant.q, v, vdot                  -> tracker, vibration
    tracker.Fx Fy Fz Mx My Mz T*      -> plant (the rigid inputs)
    tracker.ur, T3_z, T4_z            -> vibration.ur, M2, M3
    vibration.piezo<j>_y, piezo<j>_z  -> plant

The default experiment has the planar target (z_t = 0): it reproduces ``docking-case2``.
Parameter sets: ``outofplane`` (z_t = 2 sin(πt/10) m, the issue's example), ``outofplane-tilt``
(also pitch 0.2 sin(πt/10) rad and roll 0.3 sin(πt/10) rad), ``boundary`` (sat(z/φ),
φ = 0.05, with the out-of-plane target).
"""

from __future__ import annotations

import functools

from flexrobot.blocks.target3d_fmu import Target3dFmu
from flexrobot.controllers.docking3d.tracker_fmu import Tracker3dFmu
from flexrobot.controllers.docking3d.vibration_fmu import Docking3dVibrationFmu
from flexrobot.runner.sspwriter import Comp, Scene, ssv_xml

PLANT = "plant3d_chen1993_n5_interleaved"
TRACKER = "tracker3d_chen1993_n5_interleaved"
VIBRATION = "vibration3d_chen1993_n5_interleaved"
TARGET = "target3d_eq71"
#: the plant integrator of docking-case2, taken from its generator so the two scenes stay alike
#: (at the time of writing DOP853-fixed, sub-steps of at most 1 ms)
from flexrobot.studies.docking.scenes import PERIOD_S, PLANT_PARAMS  # noqa: E402


def period_names() -> dict:
    """{component: the period parameter its adapter declares} (``T`` until the rename to
    ``period_s``; the scene binds whatever the adapter's ``PERIOD_PORT`` is)."""
    return {"target": Target3dFmu.PERIOD_PORT, "tracker": Tracker3dFmu.PERIOD_PORT,
            "vibration": Docking3dVibrationFmu.PERIOD_PORT}


@functools.lru_cache(maxsize=None)
def _layout():
    """(nq, nv, rigid input names, piezo input names) of the scene's plant (built once: ~5 s)."""
    from flexrobot.robot3d.factories import docking3d_models

    m, _, r = docking3d_models()
    i0 = m.input_names.index("piezo1_y")
    return m.nq, m.nv, tuple(m.input_names[:r.nv]), tuple(m.input_names[i0:])


def components(case: int = 2):
    """The four components (Case ``case`` of Eq. 75), in SSD order."""
    real = "Real"
    per = period_names()
    nq, nv, rig, pz = _layout()
    nr = len(rig)
    six = range(1, 7)
    tgt = Comp("target", f"resources/{TARGET}.fmu",
               outputs={f"{p}[{i}]": real for p in ("yt", "ydt", "yddt") for i in six}, params={per["target"]: PERIOD_S},
               period=per["target"])
    state = {**{f"q[{i}]": real for i in range(1, nq + 1)}, **{f"{p}[{i}]": real for p in ("v", "vdot")
                                                                for i in range(1, nv + 1)}}
    trk = Comp("tracker", f"resources/{TRACKER}.fmu",
               inputs={**state, **{f"{p}[{i}]": real for p in ("yt", "ydt", "yddt") for i in six}},
               outputs={**{k: real for k in rig}, **{f"ur[{i}]": real for i in range(1, nr + 1)}},
               params={per["tracker"]: PERIOD_S, "case": int(case)}, period=per["tracker"])
    vib = Comp("vibration", f"resources/{VIBRATION}.fmu",
               inputs={**state, **{f"ur[{i}]": real for i in range(1, nr + 1)}, "M2": real, "M3": real},
               outputs={k: real for k in pz}, params={per["vibration"]: PERIOD_S}, period=per["vibration"])
    plant = Comp("plant", f"resources/{PLANT}.fmu", inputs={**{k: real for k in rig}, **{k: real for k in pz}},
                 outputs=dict(state), params=dict(PLANT_PARAMS))
    return [tgt, trk, vib, plant]


def connections():
    """The connections, as ``(start, startConnector, end, endConnector)``."""
    nq, nv, rig, pz = _layout()
    c = []
    for p in ("yt", "ydt", "yddt"):
        c += [("target", f"{p}[{i}]", "tracker", f"{p}[{i}]") for i in range(1, 7)]
    for comp in ("tracker", "vibration"):
        c += [("plant", f"q[{i}]", comp, f"q[{i}]") for i in range(1, nq + 1)]
        c += [("plant", f"{p}[{i}]", comp, f"{p}[{i}]") for p in ("v", "vdot") for i in range(1, nv + 1)]
    c += [("tracker", k, "plant", k) for k in rig]
    c += [("tracker", f"ur[{i}]", "vibration", f"ur[{i}]") for i in range(1, len(rig) + 1)]
    c += [("tracker", "T3_z", "vibration", "M2"), ("tracker", "T4_z", "vibration", "M3")]
    c += [("vibration", k, "plant", k) for k in pz]
    return c


OUT_OF_PLANE = {"target.z_amp": 2.0}
VARIANTS = {
    "outofplane": (dict(OUT_OF_PLANE), "target out of the plane: Eq. 71 plus z_t = 2 sin(pi t/10) m"),
    "outofplane-tilt": ({**OUT_OF_PLANE, "target.pitch_amp": 0.2, "target.roll_amp": 0.3},
                        "Eq. 71 plus z_t = 2 sin(pi t/10) m, pitch 0.2 sin(pi t/10) rad, roll 0.3 sin(pi t/10) rad"),
    "boundary": ({**OUT_OF_PLANE, "tracker.phi": 0.05},
                 "out-of-plane target with the boundary layer sat(z/phi), phi = 0.05, instead of sgn(z)"),
}


def scene() -> Scene:
    """The ``docking-3d`` scene (Case 2, planar target)."""
    return Scene("docking-3d", components(2), connections(), base_step=PERIOD_S, stop=5.0,
                 order=["target", "tracker", "vibration", "plant"],
                 metrics={"module": "flexrobot.studies.docking3d.metrics", "function": "scene_metrics",
                          "record": "tracker.*,vibration.tau*,plant.tip*,target.yt*"},
                 description="paper 2 docking in 3-D (paper 2 section 8): 6-D decoupled Liapunov tracker, in-plane "
                             "vibration control, 3-D chen1993 chain; planar target (reproduces docking-case2), "
                             "T = 1 ms, 5 s, Eq. 72, Case 2")


def files() -> dict:
    """``{path relative to ssp/: text}`` of every docking-3d file."""
    g = __name__
    out = {"docking-3d/SystemStructure.ssd": scene().xml(g)}
    for stem, (params, desc) in VARIANTS.items():
        out[f"docking-3d/{stem}.ssv"] = ssv_xml(stem, params, description=desc, generated_by=g)
    return out
