"""PlantFmu instantiated directly (no FMU): ports, signature guard, transactional steps."""

import numpy as np
import pytest
from pythonfmu.enums import Fmi2Status

from flexrobot.errors import InvalidParameter
from flexrobot.fmi import instantiate, ports_from_names
from flexrobot.plant.plant_fmu import PlantFmu
from flexrobot.robot.factories import model_for

LIM = {"preset": "lim1992", "modes": 3, "family": "quasi-comparison"}


@pytest.fixture(scope="module")
def lim_constants():
    return PlantFmu.resolve_constants(LIM)


def make(constants, name="plant"):
    s = instantiate(PlantFmu, constants, instance_name=name)
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    return s


def vr(s, name):
    return next(v.value_reference for v in s.vars.values() if v.name == name)


def test_ports_from_names_groups_vectors():
    ports = ports_from_names(["Fx", "M0", "tau1[1]", "tau1[2]", "tau2[1]"], "input", ["a", "b", "c", "d", "e"])
    assert [(p.name, p.size) for p in ports] == [("Fx", None), ("M0", None), ("tau1", 2), ("tau2", 1)]
    assert ports[2].element_names() == ["tau1[1]", "tau1[2]"]
    with pytest.raises(InvalidParameter):
        ports_from_names(["a[2]"], "input")


def test_port_names_and_defaults(lim_constants):
    s = make(lim_constants)
    m = model_for("lim1992", 3, "quasi-comparison")
    names = [v.name for v in s.vars.values()]
    assert names[:len(m.input_names)] == list(m.input_names)
    assert f"q[{m.n}]" in names and f"body_y[{m.n_body_points}]" in names
    assert np.array_equal(s.q0, m.q0) and s.model_signature == m.signature
    s.exit_initialization_mode()
    assert s.failure is None
    assert np.array_equal(s.q, m.q0)  # outputs at t0 are published at initialization


def test_signature_parameter_cannot_be_changed(lim_constants):
    s = make(lim_constants)
    s.set_string([vr(s, "model_signature")], ["something else"])
    s.exit_initialization_mode()
    assert s.failure and "model_signature" in s.failure
    assert s.do_step(0.0, 0.01) is False


def test_bad_integrator_setting_latches(lim_constants):
    s = make(lim_constants)
    s.set_real([vr(s, "rtol")], [-1.0])
    s.exit_initialization_mode()
    assert s.failure and "'rtol'" in s.failure


def real_vrs(s, causality):
    return [v.value_reference for v in s.vars.values()
            if v.causality.name == causality and type(v).__name__ == "Real"]


def step_until_discard(s):
    """RK4 at h = 0.1 s diverges: step until the plant refuses; return the state saved before
    the refused step and the outputs read then."""
    outs = real_vrs(s, "output")
    for k in range(200):
        saved, before = s._get_fmu_state(), s.get_real(outs)
        state = (s.stepper.t, s.stepper.x.copy())
        if not s.do_step(k * 0.1, 0.1):
            assert s.stepper.t == state[0] and np.array_equal(s.stepper.x, state[1])  # state at t
            return k, saved, before
    raise AssertionError("RK4 at 0.1 s should diverge")


def diverging_plant(lim_constants):
    s = make(lim_constants)
    s.set_string([vr(s, "method")], ["RK4"])
    s.q0[6:] = 1e-2
    s.exit_initialization_mode()
    return s


def test_failed_step_leaves_state_at_t_and_every_real_output_nan(lim_constants):
    s = diverging_plant(lim_constants)
    outs, params = real_vrs(s, "output"), real_vrs(s, "parameter")
    k, saved, before = step_until_discard(s)
    assert s.stepper.t == pytest.approx(k * 0.1)                       # still at t
    assert len(outs) > 30 and np.all(np.isfinite(before))            # plausible values before
    after = s.get_real(outs)
    assert np.all(np.isnan(after)), "every Real output reads NaN after a refused step"
    assert np.all(np.isnan(s.get_real(outs[3:7] + outs[:2])))         # any subset, any order
    assert np.all(np.isfinite(s.get_real(params)))                    # parameters read as set
    msg = [m.msg for m in s.log_queue if m.status == Fmi2Status.discard][-1]
    assert "plant: t = " in msg and "discarded" in msg


def test_set_fmu_state_restores_the_states_outputs(lim_constants):
    s = diverging_plant(lim_constants)
    outs = real_vrs(s, "output")
    k, saved, before = step_until_discard(s)
    assert np.all(np.isnan(s.get_real(outs)))
    s._set_fmu_state(saved)
    assert s.get_real(outs) == before                                 # that state's outputs, bit for bit
    first = s._get_fmu_state()
    s._set_fmu_state(s._fmu_state_from_bytes(s._fmu_state_to_bytes(first)))
    assert s.get_real(outs) == before                                 # also through serialization
    assert not s.do_step(k * 0.1, 0.1)                                # the same step fails again ...
    assert np.all(np.isnan(s.get_real(outs)))
    s._set_fmu_state(saved)
    assert s.get_real(outs) == before


def test_drawing_points_and_momentum_are_of_the_current_state(lim_constants):
    """body_x/body_y and px/py/hz are computed when first read: they belong to the state of
    the last step, also across FMU state save/restore."""
    s = make(lim_constants)
    s.q0[6:] = 1e-3
    s.qd0[2:6] = 0.1
    s.exit_initialization_mode()
    m = s.model
    bx_vrs = [vr(s, f"body_x[{j + 1}]") for j in range(m.n_body_points)]
    for k in range(3):
        assert s.do_step(k * 0.01, 0.01)
    x = s.stepper.x
    q, qd = x[:m.n], x[m.n:]
    assert s.get_real(bx_vrs) == m.body_points(q)[0].tolist()
    assert s.get_real([vr(s, "hz"), vr(s, "px")]) == [m.momentum(q, qd)[2], m.momentum(q, qd)[0]]
    saved = s._get_fmu_state()
    assert s.do_step(0.03, 0.01)
    moved = s.get_real(bx_vrs)
    assert moved != m.body_points(q)[0].tolist()
    s._set_fmu_state(saved)
    assert s.get_real(bx_vrs) == m.body_points(q)[0].tolist()


def test_unknown_preset_fails_at_build_time():
    with pytest.raises((InvalidParameter, KeyError, ValueError)):
        PlantFmu.resolve_constants({"preset": "nope", "modes": 5, "family": "interleaved"})


def _stepped_with(s, values: dict):
    """Set the inputs ``values`` (name -> float) by value reference, step 0.01 s; (ok, u held)."""
    s.set_real([vr(s, k) for k in values], list(values.values()))
    held = []
    real_step = s.stepper.step

    def spy(h, u=None, slope=None):
        held.append(np.array(u, float))
        return real_step(h, u, slope)

    s.stepper.step = spy
    try:
        ok = s.do_step(s.stepper.t, 0.01)
    finally:
        s.stepper.step = real_step
    return ok, (held[0] if held else None)


def test_the_step_holds_the_inputs_its_check_read(lim_constants):
    # the finiteness check gathers the inputs once and the step takes them: each step must hold
    # the values set before it, also after a refused step left nothing behind
    s = make(lim_constants)
    s.exit_initialization_mode()
    names = s._input_ports
    ok, u = _stepped_with(s, {"M1": 0.5, "M2": -0.25})
    assert ok and u[names.index("M1")] == 0.5 and u[names.index("M2")] == -0.25
    ok, u = _stepped_with(s, {"M1": float("nan")})
    assert not ok and u is None
    msg = [m.msg for m in s.log_queue if m.status == Fmi2Status.error][-1]
    assert "input 'M1' = nan is not finite" in msg, msg
    ok, u = _stepped_with(s, {"M1": 2.0})
    assert ok and u[names.index("M1")] == 2.0 and u[names.index("M2")] == -0.25


def test_finite_inputs_whose_sum_overflows_are_stepped(lim_constants):
    # 1e308 + 1e308 is inf: the quick test fails, the exact test finds every value finite, and the
    # step goes on with these values (the energy bound then refuses the state, not the inputs)
    s = make(lim_constants)
    s.exit_initialization_mode()
    names = s._input_ports
    assert _stepped_with(s, {"M3": 1.0})[0]       # an ordinary step first: nothing of it may be reused
    ok, u = _stepped_with(s, {"M3": 1e308, "M4": 1e308})
    assert u is not None and u[names.index("M3")] == 1e308 and u[names.index("M4")] == 1e308
    errors = [m.msg for m in s.log_queue if m.status == Fmi2Status.error]
    assert not any("is not finite" in m for m in errors), errors


def test_the_drawing_points_do_not_compute_the_momentum(lim_constants, monkeypatch):
    # a scene that draws the robot reads body_x/body_y at every step: the momentum (the costlier
    # of the two) is computed only when px, py or hz is read, and then of the same state
    s = make(lim_constants)
    s.q0[6:] = 1e-3
    s.qd0[2:6] = 0.1
    s.exit_initialization_mode()
    m = s.model
    calls = []
    real = m.momentum
    monkeypatch.setattr(m, "momentum", lambda q, qd: calls.append(1) or real(q, qd))
    assert s.do_step(0.0, 0.01)
    bx = s.get_real([vr(s, "body_x[1]"), vr(s, "body_y[2]")])
    assert len(bx) == 2 and not calls
    x = s.stepper.x
    assert s.get_real([vr(s, "hz")]) == [real(x[:m.n], x[m.n:])[2]] and len(calls) == 1
    s.get_real([vr(s, "px"), vr(s, "py")])
    assert len(calls) == 1                                 # computed once per step
