"""Actuator and sampler blocks: core laws against analytic responses, adapters instantiated directly."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flexrobot.blocks import actuator as act
from flexrobot.blocks import sampler as smp
from flexrobot.blocks.actuator_fmu import ActuatorFmu
from flexrobot.blocks.sampler_fmu import SamplerFmu
from flexrobot.errors import InvalidParameter
from flexrobot.fmi import instantiate


def close(a, b, atol=1e-13, rtol=1e-12):
    a, b = np.asarray(a, float), np.asarray(b, float)
    err = np.max(np.abs(a - b) / (atol + rtol * np.abs(b)))
    assert err <= 1.0, f"normalized error {err:.3g}"


def run(spec, u, h, n, y=None, yd=None):
    y = np.zeros(spec.n) if y is None else y
    yd = np.zeros(spec.n) if yd is None else yd
    ys = [y]
    for _ in range(n):
        y, yd = act.step(spec, y, yd, u, h)
        ys.append(y)
    return np.array(ys), yd


# ------------------------------------------------------------------ actuator law
@pytest.mark.parametrize("h", [0.001, 0.013, 0.2])
def test_lag_is_exact_for_held_inputs_at_any_step(h):
    tau = 0.05
    spec = act.make_spec(3, order=1, tau=tau)
    s = np.array([1.0, -2.0, 0.5])
    ys, _ = run(spec, s, h, 20)
    t = np.arange(21) * h
    for i in range(3):
        close(ys[:, i], act.lag_step_response(t, tau, 0.0, s[i]))


def test_lag_rate_is_the_derivative():
    spec = act.make_spec(1, order=1, tau=0.1)
    y, yd = act.step(spec, [0.0], [0.0], [2.0], 0.03)
    close(yd, (2.0 - y) / 0.1)
    close(yd, 2.0 / 0.1 * math.exp(-0.3))


def test_passthrough_for_tau_zero_and_order_zero():
    u = np.array([1.5, -3.0])
    for spec in (act.make_spec(2, order=1, tau=0.0), act.make_spec(2, order=0, tau=0.3)):
        assert spec.passthrough and act.max_comm_step(spec) == math.inf
        y, _ = act.step(spec, np.zeros(2), np.zeros(2), u, 0.01)
        np.testing.assert_array_equal(y, u)


def test_saturation_clips_the_command():
    spec = act.make_spec(2, order=0, u_max=[1.0, 0.0])  # 0: no limit on channel 2
    y, _ = act.step(spec, np.zeros(2), np.zeros(2), [5.0, 5.0], 0.01)
    np.testing.assert_array_equal(y, [1.0, 5.0])
    lag = act.make_spec(1, order=1, tau=0.02, u_max=0.5)
    ys, _ = run(lag, [-4.0], 0.01, 50)
    assert ys.min() >= -0.5 - 1e-15
    close(ys[-1], [-0.5], atol=1e-9)


def test_rate_limited_lag_ramps_then_decays_exactly():
    tau, r, s = 0.1, 2.0, 1.0      # lag would start at s/tau = 10/s > r: ramp until |s - y| = r tau
    spec = act.make_spec(1, order=1, tau=tau, rate_max=r)
    t1 = (s - r * tau) / r          # 0.4 s
    h = 0.007
    ys, _ = run(spec, [s], h, 150)
    t = np.arange(151) * h
    ref = np.where(t <= t1, r * t, s - r * tau * np.exp(-(t - t1) / tau))
    close(ys[:, 0], ref, atol=1e-12)
    # the step is exact at any step size: one step of 1.05 s lands on the same value
    y1, _ = act.step(spec, [0.0], [0.0], [s], 1.05)
    close(y1, [s - r * tau * math.exp(-(1.05 - t1) / tau)])
    # and the rate never exceeds the limit
    assert np.max(np.diff(ys[:, 0]) / h) <= r * (1 + 1e-12)


def test_rate_limited_passthrough():
    spec = act.make_spec(1, order=0, rate_max=10.0)
    ys, _ = run(spec, [1.0], 0.01, 20)
    close(ys[:11, 0], 0.1 * np.arange(11))
    close(ys[10:, 0], np.ones(11))


@pytest.mark.parametrize("h", [0.0005, 0.01, 0.05])
def test_second_order_step_response_exact(h):
    wn, zeta = 40.0, 0.3
    spec = act.make_spec(2, order=2, wn=wn, zeta=zeta)
    ys, _ = run(spec, np.array([1.0, 3.0]), h, 40)
    t = np.arange(41) * h
    close(ys[:, 0], act.second_order_step_response(t, wn, zeta), atol=1e-12)
    close(ys[:, 1], 3.0 * act.second_order_step_response(t, wn, zeta), atol=1e-12)


def test_second_order_rate_limit_bounds_the_rate():
    spec = act.make_spec(1, order=2, wn=40.0, zeta=0.7, rate_max=5.0)
    y, yd = np.zeros(1), np.zeros(1)
    for _ in range(400):
        y0 = y
        y, yd = act.step(spec, y, yd, [1.0], 0.0025)
        assert abs(yd[0]) <= 5.0 + 1e-12
        assert abs(y[0] - y0[0]) <= 5.0 * 0.0025 * (1 + 1e-9)
    close(y, [1.0], atol=1e-6)


def test_max_comm_step():
    assert act.max_comm_step(act.make_spec(1, order=1, tau=0.05)) == pytest.approx(0.005)
    assert act.max_comm_step(act.make_spec(1, order=2, wn=20.0)) == pytest.approx(0.005)


@pytest.mark.parametrize("kw", [dict(order=3), dict(tau=-1.0), dict(tau=math.nan), dict(order=2, wn=0.0),
                                dict(u_max=-1.0), dict(rate_max=[1.0, -2.0])])
def test_bad_parameters(kw):
    with pytest.raises(InvalidParameter):
        act.make_spec(2, **kw)


# ------------------------------------------------------------------ sampler law
def test_sampler_push_delays_by_d_samples():
    buf = smp.initial_buffer([7.0], 2)
    outs = []
    for u in [7.0, 1.0, 2.0, 3.0, 4.0]:
        buf, y = smp.push(buf, [u])
        outs.append(y[0])
    assert outs == [7.0, 7.0, 7.0, 1.0, 2.0]
    buf0 = smp.initial_buffer([5.0, 6.0], 0)
    _, y = smp.push(buf0, [1.0, 2.0])
    np.testing.assert_array_equal(y, [1.0, 2.0])
    with pytest.raises(InvalidParameter):
        smp.initial_buffer([1.0], -1)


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
