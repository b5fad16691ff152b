"""Actuator and sampler adapters instantiated directly (no FMU build), against the core laws."""

from __future__ import annotations

import json

import numpy as np

from flexrobot.blocks import actuator as act
from flexrobot.blocks import sampler as smp
from flexrobot.blocks.actuator_fmu import ActuatorFmu
from flexrobot.blocks.sampler_fmu import SamplerFmu
from flexrobot.fmi import instantiate


def close(a, b, atol=1e-13, rtol=1e-12):
    a, b = np.asarray(a, float), np.asarray(b, float)
    err = np.max(np.abs(a - b) / (atol + rtol * np.abs(b)))
    assert err <= 1.0, f"normalized error {err:.3g}"




# ------------------------------------------------------------------ adapters (direct)
def init(slave, t0=0.0, **params):
    for k, v in params.items():
        setattr(slave, k, v)
    slave.setup_experiment(t0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    assert slave.failure is None, slave.failure
    return slave


def test_actuator_adapter_lag_and_state_roundtrip():
    a = init(instantiate(ActuatorFmu, {"channels": 3}), tau=0.02)
    a.u = np.array([1.0, 2.0, -1.0])
    h = 0.002
    for k in range(5):
        assert a.do_step(k * h, h)
    close(a.y, [act.lag_step_response(5 * h, 0.02, 0.0, s) for s in (1.0, 2.0, -1.0)])
    state = json.loads(a._fmu_state_to_bytes(a._get_fmu_state()))
    y5 = a.y.copy()
    assert a.do_step(5 * h, h)
    y6 = a.y.copy()
    a._set_fmu_state(state)
    np.testing.assert_array_equal(a.y, y5)
    assert a.do_step(5 * h, h)
    np.testing.assert_array_equal(a.y, y6)


def test_actuator_refuses_a_step_above_tau_over_10():
    a = init(instantiate(ActuatorFmu, {"channels": 2}), tau=0.05)
    msgs = []
    a.log = lambda msg, status=None, **kw: msgs.append(msg)
    assert not a.do_step(0.0, 0.01)
    assert "tau/10" in msgs[-1] and "0.005" in msgs[-1]
    b = init(instantiate(ActuatorFmu, {"channels": 2}), tau=0.05, check_step=False)
    assert b.do_step(0.0, 0.01)


def test_actuator_bad_parameter_latches():
    a = instantiate(ActuatorFmu, {"channels": 2})
    a.order = 7
    a.setup_experiment(0.0)
    a.enter_initialization_mode()
    a.exit_initialization_mode()
    assert a.failure is not None and "order" in a.failure
    assert not a.do_step(0.0, 0.001)


def test_actuator_channel_counts_in_registry():
    from flexrobot.build import REGISTRY
    assert REGISTRY["actuator_lim1992"].constants["channels"] == 10
    assert REGISTRY["actuator_chen1993"].constants["channels"] == 16
    a = instantiate(ActuatorFmu, {"channels": 10})
    names = [v.name for v in a.vars.values()]
    assert "u[10]" in names and "y[10]" in names and "u[11]" not in names


def test_sampler_adapter_zoh_and_delay_against_reference():
    T, h, d = 0.05, 0.01, 2
    s = init(instantiate(SamplerFmu, {"channels": 1}), period_s=T, delay=d)
    tk = np.arange(0, 60) * h
    sig = np.sin(7.0 * tk) + 2.0
    out = []
    for k, t in enumerate(tk):
        s.u = np.array([sig[k]])
        assert s.do_step(t, h), s.failure
        out.append(s.y[0])
    ref = smp.delayed_zoh(tk, tk, sig, T, d)
    np.testing.assert_array_equal(out, ref)
    # first samples hold u(t0); then the sample of two periods earlier
    assert out[0] == sig[0] and out[10] == sig[0] and out[15] == sig[5]


def test_sampler_state_roundtrip_and_bad_step():
    s = init(instantiate(SamplerFmu, {"channels": 2}), period_s=0.02, delay=1)
    for k in range(4):
        s.u = np.array([k, -k], dtype=float)
        assert s.do_step(k * 0.01, 0.01)
    st = s._get_fmu_state()
    s.u = np.array([9.0, 9.0])
    assert s.do_step(0.04, 0.01)
    after = s.y.copy()
    s._set_fmu_state(json.loads(json.dumps(st)))
    s.u = np.array([9.0, 9.0])
    assert s.do_step(0.04, 0.01)
    np.testing.assert_array_equal(s.y, after)
    np.testing.assert_array_equal(after, [2.0, -2.0])
    s2 = init(instantiate(SamplerFmu, {"channels": 1}), period_s=0.025)
    assert not s2.do_step(0.0, 0.01)  # 0.01 does not divide 0.025
