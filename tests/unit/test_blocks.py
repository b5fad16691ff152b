"""Actuator and sampler blocks: the core laws against analytic responses (adapters: tests/adapters/test_blocks_adapters.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexrobot.blocks import actuator as act
from flexrobot.blocks import sampler as smp
from flexrobot.errors import InvalidParameter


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
