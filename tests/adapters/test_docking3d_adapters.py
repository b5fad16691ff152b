"""The 3-D docking adapters instantiated directly (no FMU build): timed errors for a target
outside the workspace, a pitch singularity, a signature mismatch, a non-finite input, a singular
target pitch amplitude. (The ``docking-3d`` scene: tests/integration/test_docking3d.py.)"""

from __future__ import annotations

import numpy as np

from flexrobot.fmi import instantiate


def _tracker(params=None):
    from flexrobot.robot3d.factories import PLANT3D_CONSTANTS
    from flexrobot.controllers.docking3d.tracker_fmu import Tracker3dFmu

    s = instantiate(Tracker3dFmu, dict(PLANT3D_CONSTANTS), instance_name="tracker")
    for k, v in (params or {}).items():
        setattr(s, k, v)
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    from flexrobot.robot3d.factories import docking3d_models

    _, x0, _ = docking3d_models()
    nq = s.constants["model"]["nq"]
    s.q[:], s.v[:] = x0[:nq], x0[nq:]
    return s, x0


def test_tracker_adapter_steps_and_fails_with_timed_messages():
    from flexrobot.blocks.target3d import Target3DParams, measure3d

    s, x0 = _tracker()
    y, yd, ydd = measure3d(0.0, Target3DParams(z_amp=2.0))
    s.yt[:], s.ydt[:], s.yddt[:] = y, yd, ydd
    assert s.do_step(0.0, 0.001) is True
    assert abs(s.Fz) > 100.0 and np.all(np.isfinite(s.ur))
    # target outside the z box
    s2, _ = _tracker({"z_max": 1.0})
    s2.yt[:] = [0.0, 10.0, 1.5, 0.0, 0.0, 0.0]
    assert s2.do_step(0.002, 0.001) is False
    msg = s2.log_queue[-1].msg
    assert "t = 0.002 s" in msg and "outside the workspace" in msg
    # a non-finite input
    s3, _ = _tracker()
    s3.yt[:] = [np.nan, 0, 0, 0, 0, 0]
    assert s3.do_step(0.0, 0.001) is False
    assert "not finite" in s3.log_queue[-1].msg
    # pitch singularity of the Z-Y-X pose
    s4, x0 = _tracker()
    m = s4._trk.model
    s4.q[m.hq[2].start + 1] = -np.pi / 2
    assert s4.do_step(0.005, 0.001) is False
    msg = s4.log_queue[-1].msg
    assert "t = 0.005 s" in msg and "pitch" in msg


def test_signature_mismatch_is_refused():
    from flexrobot.robot3d.factories import PLANT3D_CONSTANTS
    from flexrobot.controllers.docking3d.vibration_fmu import Docking3dVibrationFmu

    for cls_path in ("tracker3d", "vibration"):
        if cls_path == "tracker3d":
            s, _ = _tracker({"model_signature": "other"})
        else:
            s = instantiate(Docking3dVibrationFmu, dict(PLANT3D_CONSTANTS), instance_name="vibration")
            s.model_signature = "other"
            s.setup_experiment(0.0)
            s.enter_initialization_mode()
            s.exit_initialization_mode()
        assert s.do_step(0.0, 0.001) is False
        assert "model_signature" in s.log_queue[-1].msg


def test_target_adapter_refuses_a_singular_pitch_amplitude():
    from flexrobot.blocks.target3d_fmu import Target3dFmu

    s = instantiate(Target3dFmu, {}, instance_name="target")
    s.pitch_amp = 1.6
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    assert s.do_step(0.0, 0.001) is False
    assert "pitch_amp" in s.log_queue[-1].msg and "pi/2" in s.log_queue[-1].msg
