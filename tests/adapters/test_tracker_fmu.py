"""Paper 2 adapters instantiated directly (no FMU build): FMU state round trip, bit for bit,
including the hidden state (tracker σ/α/estimator, Riccati warm start, noise generator)."""

import numpy as np

from flexrobot.blocks.target_fmu import TargetFmu
from flexrobot.controllers.docking.tracker_fmu import TrackerFmu
from flexrobot.controllers.docking.vibration_fmu import VibrationFmu
from flexrobot.fmi import instantiate
from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset


def _start(cls, constants=None, **params):
    s = instantiate(cls, cls.resolve_constants(constants or {}), instance_name=cls.__name__)
    for k, v in params.items():
        setattr(s, k, v)
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    assert s.failure is None, s.failure
    return s


def test_state_round_trip_is_bit_exact():
    m = RobotModel(preset("chen1993"))
    tgt = _start(TargetFmu, noise_std=0.01, seed=3)
    trk = _start(TrackerFmu, qdd_u="fd", case=2)
    vib = _start(VibrationFmu, {"preset": "chen1993", "modes": 5, "family": "interleaved"})
    q, qd = m.q0.copy(), m.qd0.copy()

    def step(k):
        t = 0.001 * k
        assert tgt.do_step(t, 0.001)
        trk.qr[:], trk.qdr[:] = q[:6], qd[:6]
        trk.qu[:] = m.tip_deflections(q)
        trk.yt[:], trk.ydt[:], trk.yddt[:] = tgt.yt, tgt.ydt, tgt.yddt
        assert trk.do_step(t, 0.001)
        vib.q[:], vib.qd[:], vib.ur[:] = q, qd, trk.ur
        vib.M2, vib.M3 = trk.M2, trk.M3
        assert vib.do_step(t, 0.001), vib.failure
        return np.concatenate([tgt.yt, [trk.Fx, trk.Fy, trk.M0], trk.ur, vib.tau1, vib.tau2])

    step(0)
    states = [s._fmu_state_from_bytes(s._fmu_state_to_bytes(s._get_fmu_state())) for s in (tgt, trk, vib)]
    a = [step(1), step(2)]
    for s, st in zip((tgt, trk, vib), states):
        s._set_fmu_state(st)
    b = [step(1), step(2)]
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_step_size_must_be_the_sampling_period():
    trk = _start(TrackerFmu)
    assert trk.do_step(0.0, 0.002) is False
    assert "does not match T" in trk.log_queue[-1].msg or "periods" in trk.log_queue[-1].msg
