"""flexrobot.fmi adapter base, instantiated directly (no FMU built)."""

import json
import math

import numpy as np
import pytest
from pythonfmu.enums import Fmi2Status

from flexrobot.errors import IntegrationFailed, InvalidParameter
from flexrobot.fmi import FlexrobotSlave, Port, instantiate
from flexrobot.plant.oscillator_fmu import OscillatorFmu


class Sampled(FlexrobotSlave):
    """Toy sampled block: y[i] = gain * u[i] * k (k = tick), with a hidden counter."""

    PERIOD_PORT = "period_s"

    def ports(self):
        n = int(self.constants.get("n", 3))
        return (
            Port("u", "input", size=n, description="input vector, 1"),
            Port("y", "output", size=n, description=[f"output {i}, 1" for i in range(n)]),
            Port("label", "output", type="String", description="a string output"),
            Port("count", "output", type="Integer", description="steps taken"),
            Port("gain", "parameter", start=2.0, description="gain, 1"),
            Port("period_s", "parameter", start=0.01, description="sampling period, s"),
            Port("mode", "parameter", type="String", start="a", description="mode"),
            Port("fail", "parameter", type="Integer", start=0, description="test hook"),
        )

    def _initialize(self):
        self.hidden = 0

    def _do_step(self, t, h):
        if self.fail == 1:
            raise IntegrationFailed("solver gave up", t)
        if self.fail == 2:
            raise ZeroDivisionError("unexpected bug")
        if self.fail == 3:
            self.log_discard(f"{self._where(t)}: custom discard")
            return False
        self.hidden += 1
        self.y = self.gain * self.u * self.tick
        self.count = self.hidden
        self.label = f"k={self.tick}"
        return True

    def _get_extra_state(self):
        return {"hidden": self.hidden}

    def _set_extra_state(self, state):
        self.hidden = state["hidden"]


def init(slave, t0=0.0):
    slave.setup_experiment(t0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return slave


def messages(slave, status=None):
    return [m.msg for m in slave.log_queue if status is None or m.status == status]


def vr(slave, name):
    return next(v.value_reference for v in slave.vars.values() if v.name == name)


def test_ports_table_registers_structured_vector_names():
    s = instantiate(Sampled, {"n": 4})
    names = [v.name for v in s.vars.values()]
    assert names[:4] == ["u[1]", "u[2]", "u[3]", "u[4]"]
    assert "y[4]" in names and "period_s" in names
    assert isinstance(s.u, np.ndarray) and s.u.shape == (4,)
    desc = {v.name: v.description for v in s.vars.values()}
    assert desc["y[2]"] == "output 1, 1" and desc["u[3]"] == "input vector, 1 (element 3)"


@pytest.mark.parametrize("kwargs", [
    {"name": "a.b", "causality": "input"},
    {"name": "x", "causality": "bogus"},
    {"name": "x", "causality": "input", "type": "Float"},
    {"name": "x", "causality": "input", "size": 2, "description": ["only one"]},
])
def test_port_validation(kwargs):
    with pytest.raises(InvalidParameter):
        Port(**kwargs)


def test_get_set_by_value_reference_and_types():
    s = init(instantiate(Sampled))
    s.set_real([vr(s, "u[2]")], [3.0])
    assert s.u[1] == 3.0
    s.set_string([vr(s, "mode")], ["b"])
    assert s.get_string([vr(s, "mode")]) == ["b"]
    assert s.do_step(0.0, 0.01) is True
    assert s.do_step(0.01, 0.01) is True
    assert s.get_real([vr(s, "y[2]")]) == [2.0 * 3.0 * 1]
    assert s.get_integer([vr(s, "count")]) == [2]


def test_vector_get_set_in_any_order_equals_element_access():
    """getReal/setReal of many value references at once (the host's usual call) take whole
    slices; any order, repeats and mixed scalar/vector references give the per-element result."""
    s = init(instantiate(Sampled, {"n": 5}))
    u = [vr(s, f"u[{i}]") for i in range(1, 6)]
    order = [u[4], u[0], u[1], u[2], vr(s, "gain"), u[3], u[1]]
    s.set_real(order, [5.0, 1.0, 2.0, 3.0, 0.5, 4.0, 2.5])
    assert s.u.tolist() == [1.0, 2.5, 3.0, 4.0, 5.0] and s.gain == 0.5
    assert s.get_real(order) == [5.0, 1.0, 2.5, 3.0, 0.5, 4.0, 2.5]
    assert all(type(v) is float for v in s.get_real(order))
    assert s.get_real(u) == [1.0, 2.5, 3.0, 4.0, 5.0]            # cached plan, second call
    assert s.get_integer([vr(s, "count"), vr(s, "fail")]) == [0, 0]
    # a bad value in a vector falls back to the per-element path, which logs it
    s.set_real(u[:2], [7.0, "x"])
    assert s.u[0] == 7.0 and any("set" in m and "failed" in m for m in messages(s, Fmi2Status.error))


def test_bad_value_reference_never_raises():
    s = init(instantiate(Sampled))
    assert math.isnan(s.get_real([10_000])[0])
    s.set_real([10_000], [1.0])  # logged, not raised
    assert any("10000" in m for m in messages(s, Fmi2Status.error))


def test_nonfinite_input_refused_with_time_and_name():
    s = init(instantiate(Sampled, instance_name="blk"))
    s.set_real([vr(s, "u[3]")], [math.inf])
    assert s.do_step(0.02, 0.01) is False
    msg = messages(s, Fmi2Status.error)[-1]
    assert "blk: t = 0.02 s" in msg and "'u[3]'" in msg and "inf" in msg
    # not latched: a finite input lets it continue
    s.set_real([vr(s, "u[3]")], [1.0])
    assert s.do_step(0.02, 0.01) is True


def test_nonfinite_parameter_latches_error():
    s = instantiate(Sampled)
    s.set_real([vr(s, "gain")], [math.nan])
    init(s)
    assert s.failure is not None and "'gain'" in s.failure
    assert s.do_step(0.0, 0.01) is False
    assert "failed earlier" in messages(s, Fmi2Status.error)[-1]


def test_period_check_and_tick():
    s = init(instantiate(Sampled))
    assert s.do_step(0.0, 0.02) is False  # two periods in one step
    assert "2 periods" in messages(s, Fmi2Status.error)[-1]
    assert s.do_step(0.0, 0.011) is False
    assert s.do_step(0.005, 0.01) is False  # off the grid
    assert s.do_step(0.1 + 0.2, 0.01) is True  # 0.30000000000000004: on the grid within tolerance
    assert s.tick == 30 and isinstance(s.tick, int)


def test_step_before_initialization_refused():
    s = instantiate(Sampled)
    assert s.do_step(0.0, 0.01) is False


@pytest.mark.parametrize("fail,status,text", [
    (1, Fmi2Status.discard, "solver gave up"),
    (2, Fmi2Status.error, "ZeroDivisionError"),
    (3, Fmi2Status.discard, "custom discard"),
])
def test_hook_failures_become_false_never_exceptions(fail, status, text):
    s = instantiate(Sampled)
    s.set_integer([vr(s, "fail")], [fail])
    init(s)
    assert s.do_step(0.0, 0.01) is False
    assert any(text in m for m in messages(s, status))
    if fail == 2:  # an unexpected exception latches
        assert s.failure is not None


def test_fmu_state_roundtrip_is_json_and_exact():
    s = init(instantiate(Sampled))
    s.set_real([vr(s, "u[1]")], [0.1])
    for k in range(3):
        s.do_step(k * 0.01, 0.01)
    state = s._get_fmu_state()
    blob = Sampled._fmu_state_to_bytes(state)
    after = [s.do_step((3 + k) * 0.01, 0.01) and s.y.copy() for k in range(3)]
    s._set_fmu_state(Sampled._fmu_state_from_bytes(blob))
    assert s.hidden == 3 and s.get_integer([vr(s, "count")]) == [3]
    again = [s.do_step((3 + k) * 0.01, 0.01) and s.y.copy() for k in range(3)]
    assert all(np.array_equal(a, b) for a, b in zip(after, again))
    json.dumps(state)  # plain data


def test_state_object_is_not_aliased():
    s = init(instantiate(Sampled))
    state = s._get_fmu_state()
    s.u[0] = 42.0
    assert state["ports"]["u"][0] == 0.0
    s._set_fmu_state(state)
    s.u[0] = 7.0
    assert state["ports"]["u"][0] == 0.0


def test_set_garbage_state_is_logged_not_raised():
    s = init(instantiate(Sampled))
    s._set_fmu_state({"nonsense": 1})
    assert s.failure and "set FMU state failed" in s.failure


def test_model_description_is_complete():
    s = instantiate(Sampled)
    root = s.to_xml()
    svs = root.find("ModelVariables").findall("ScalarVariable")
    label = next(v for v in svs if v.get("name") == "label")
    assert label.get("variability") == "discrete"
    iu = [int(u.get("index")) for u in root.find("ModelStructure/InitialUnknowns")]
    outs = [i for i, v in enumerate(svs, 1) if v.get("causality") == "output"]
    assert iu == outs
    for v in svs:
        if v.get("causality") == "output":
            assert all("start" not in c.attrib for c in v)


def test_real_start_values_are_round_trip_exact():
    class P(FlexrobotSlave):
        def ports(self):
            return (Port("p", "parameter", start=0.1 + 0.2, description="p"),)

    root = instantiate(P).to_xml()
    start = root.find("ModelVariables/ScalarVariable/Real").get("start")
    assert float(start) == 0.1 + 0.2


def test_oscillator_adapter_direct():
    s = init(instantiate(OscillatorFmu, instance_name="osc"))
    for k in range(100):
        assert s.do_step(k * 0.01, 0.01)
    m, c, kk = 1.0, 0.1, 4.0
    w = math.sqrt(kk / m)
    z = c / (2 * math.sqrt(kk * m))
    wd = w * math.sqrt(1 - z * z)
    ref = math.exp(-z * w) * (math.cos(wd) + z * w / wd * math.sin(wd))
    assert s.x == pytest.approx(ref, abs=1e-7)


def test_oscillator_bad_parameter_and_method():
    s = instantiate(OscillatorFmu)
    s.set_string([vr(s, "method")], ["Euler"])
    init(s)
    assert s.failure and "'method'" in s.failure
    s = instantiate(OscillatorFmu)
    s.set_real([vr(s, "mass")], [-1.0])
    init(s)
    assert s.failure and "'mass'" in s.failure


def test_oscillator_communication_point_must_continue():
    s = init(instantiate(OscillatorFmu))
    assert s.do_step(0.0, 0.1)
    assert s.do_step(0.5, 0.1) is False  # skipped time without restoring a state
    assert "does not continue" in messages(s, Fmi2Status.error)[-1]


def test_build_constant_defaults_replace_parameter_starts():
    """``CONSTANTS["defaults"]``: a registry row gives an FMU the defaults its scene binds."""
    s = instantiate(OscillatorFmu, {"defaults": {"stiffness": 9.0, "mass": 2}})
    ports = {p.name: p for p in s._ports}
    assert ports["stiffness"].start == 9.0 and ports["mass"].start == 2.0
    assert isinstance(ports["mass"].start, float) and s.stiffness == 9.0
    assert ports["damping"].start == 0.1  # the others keep theirs
    with pytest.raises(InvalidParameter, match="no_such"):
        instantiate(OscillatorFmu, {"defaults": {"no_such": 1.0}})
    with pytest.raises(InvalidParameter, match="defaults.stiffness"):
        instantiate(OscillatorFmu, {"defaults": {"stiffness": "stiff"}})
