"""One source for every parameter: ports derived from the laws' dataclasses, values converted
back, the renamed period parameter (old name ``T`` declared, deprecated), and the shared
signature check (issue 11 item 3). Adapters are instantiated directly (no FMU)."""

from __future__ import annotations

import dataclasses

import pytest
from pythonfmu.enums import Fmi2Status

from flexrobot.blocks.target import TargetParams
from flexrobot.blocks.target3d import Target3DParams
from flexrobot.blocks.target3d_fmu import Target3dFmu
from flexrobot.blocks.target_fmu import TargetFmu
from flexrobot.controllers.docking.tracker import TrackerParams
from flexrobot.controllers.docking.tracker_fmu import TrackerFmu
from flexrobot.controllers.docking.controller_fmu import DockingControllerFmu
from flexrobot.controllers.docking.vibration import VibrationParams
from flexrobot.controllers.docking.vibration_fmu import VibrationFmu
from flexrobot.controllers.docking3d.tracker import Tracker3DParams
from flexrobot.controllers.docking3d.tracker_fmu import Tracker3dFmu
from flexrobot.controllers.docking3d.vibration_fmu import Docking3dVibrationFmu
from flexrobot.controllers.maneuver.adapters import ManeuverGeneratorFmu, ManeuverLqrFmu
from flexrobot.controllers.maneuver.lqr_design import LqrParams
from flexrobot.controllers.maneuver.plan import Maneuver
from flexrobot.errors import SignatureMismatch
from flexrobot.fmi import PERIOD_NAME, instantiate, params_from_slave, ports_from_params
from flexrobot.params import param

LIM = {"preset": "lim1992", "modes": 5, "family": "quasi-comparison"}
D3 = dict(preset="chen1993", modes=5, family="interleaved", theory="euler-bernoulli", torsion=0,
          hinges="spatial", attitude="quaternion")


@dataclasses.dataclass(frozen=True)
class _Inner:
    a: float = param(1.0, "m", "inner a")
    shadowed: tuple = param((1.0, 2.0), "s", "inner, shadowed by the outer field")
    hidden: int = param(7, None, "internal", port=False)


@dataclasses.dataclass(frozen=True)
class _Outer:
    inner: _Inner = dataclasses.field(default_factory=_Inner)
    shadowed: tuple = param((3.0, 4.0, 5.0), ("m", "m", "rad"), "outer vector")
    pose: tuple = param((0.5, 0.25), "rad", "named pair", names=("p1", "p2"))
    mode: str = param("x", None, "a string")
    count: int = param(3, None, "an integer")
    flag: bool = param(False, None, "a boolean")


def test_ports_from_params_types_defaults_units_nesting():
    ports = {p.name: p for p in ports_from_params(_Outer)}
    assert list(ports) == ["a", "shadowed", "p1", "p2", "mode", "count", "flag"]  # nested first, hidden out
    assert ports["a"].type == "Real" and ports["a"].start == 1.0 and ports["a"].unit == "m"
    assert ports["shadowed"].size == 3 and ports["shadowed"].start == [3.0, 4.0, 5.0]
    assert ports["shadowed"].element_units() == ["m", "m", "rad"]
    assert (ports["p1"].start, ports["p2"].start, ports["p2"].unit) == (0.5, 0.25, "rad")
    assert [ports[k].type for k in ("mode", "count", "flag")] == ["String", "Integer", "Boolean"]
    assert ports["mode"].unit is None
    only = ports_from_params(_Outer, only=("count", "a"), start={"a": 9.0})
    assert [(p.name, p.start) for p in only] == [("a", 9.0), ("count", 3)]
    assert [p.name for p in ports_from_params(_Outer, exclude=("a", "mode"))] == \
        ["shadowed", "p1", "p2", "count", "flag"]


def test_every_adapter_parameter_default_is_the_laws_default():
    """The drift the issue found: a port whose start differs from the dataclass default, or a
    law field that one adapter exposes and its planar/3-D twin lacks."""
    cases = [
        (TrackerFmu, {}, [TrackerParams, TargetParams], {"delay_s", "noise_std", "noise_std_rate",
                                                         "noise_std_acc", "seed", "offset_x", "offset_y"}),
        (Tracker3dFmu, D3, [Tracker3DParams, Target3DParams],
         {"law", "w", "w_const", "singular_tol", "delay_s", "noise_std", "noise_std_rate", "noise_std_acc",
          "seed", "offset_x", "offset_y", "offset_z", "z_amp", "z_omega", "pitch_amp", "pitch_omega",
          "roll_amp", "roll_omega"}),
        (VibrationFmu, {"preset": "chen1993", "modes": 5, "family": "interleaved"}, [VibrationParams], set()),
        (DockingControllerFmu, {"preset": "chen1993", "modes": 5, "family": "interleaved"},
         [VibrationParams], set()),
        (Docking3dVibrationFmu, D3, [VibrationParams], set()),
        (TargetFmu, {}, [TargetParams], {"x_min", "x_max", "y_min", "y_max"}),
        (Target3dFmu, {}, [Target3DParams], {"x_min", "x_max", "y_min", "y_max", "z_min", "z_max"}),
        (ManeuverLqrFmu, LIM, [Maneuver, LqrParams], set()),
    ]
    for cls, const, laws, not_exposed in cases:
        s = instantiate(cls, const)
        # the only deliberate differences: declared by the adapter (PARAM_STARTS), law fields
        deliberate = getattr(cls, "PARAM_STARTS", {})
        assert set(deliberate) <= {p.name for law in laws for p in ports_from_params(law)}, cls.__name__
        for law in laws:
            for port in ports_from_params(law, start=deliberate):
                if port.name in not_exposed:
                    assert port.name not in s._port_by_name, (cls.__name__, port.name)
                    continue
                got = getattr(s, port.name)
                got = got.tolist() if hasattr(got, "tolist") else got
                assert got == port.initial_value() if port.size is None else got == list(port.start), \
                    (cls.__name__, port.name, got, port.start)
                assert s._port_by_name[port.name].unit == port.unit


def test_planar_and_3d_vibration_have_the_same_law_parameters():
    planar = instantiate(VibrationFmu, {"preset": "chen1993", "modes": 5, "family": "interleaved"})
    spatial = instantiate(Docking3dVibrationFmu, D3)
    law = {p.name for p in ports_from_params(VibrationParams)}
    assert "warm_start" in law   # the 3-D adapter lacked it
    for s in (planar, spatial):
        assert law <= set(s._port_by_name)
        assert {"period_s", "energy_bound_J", "model_signature"} <= set(s._port_by_name)


def test_params_round_trip_through_the_adapter():
    trk = instantiate(TrackerFmu)
    trk.beta, trk.case, trk.qdd_u = 7.5, 2, "fd"
    trk.delta[:] = [1.0, 2.0, 3.0]
    p = params_from_slave(TrackerParams, trk, lengths=(1.0, 2.0, 3.0, 4.0))
    assert p == dataclasses.replace(TrackerParams(), beta=7.5, case=2, qdd_u="fd", delta=(1.0, 2.0, 3.0),
                                    lengths=(1.0, 2.0, 3.0, 4.0))
    assert type(p.case) is int and all(type(v) is float for v in p.delta)
    t3 = instantiate(Tracker3dFmu, D3)
    t3.delta[:] = [1, 2, 3, 4, 5, 6]
    t3.hold_omega, t3.eps = 3.0, 1e-2
    p3 = params_from_slave(Tracker3DParams, t3)
    assert p3.delta == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0) and p3.hold_omega == 3.0
    assert p3.base.eps == 1e-2 and p3.base.delta == TrackerParams().delta   # shadowed: the default
    gen = instantiate(ManeuverGeneratorFmu, LIM)
    gen.xe_f, gen.platform_theta = 1.25, 0.5
    m = params_from_slave(Maneuver, gen)
    assert m.pose_final[0] == 1.25 and m.platform == (0.0, 0.0, 0.5)
    assert dataclasses.replace(m, pose_final=Maneuver().pose_final, platform=Maneuver().platform) == Maneuver()
    lqr = instantiate(ManeuverLqrFmu, LIM)
    assert params_from_slave(LqrParams, lqr) == LqrParams()


@pytest.mark.parametrize("cls,const", [(TargetFmu, {}), (Target3dFmu, {}), (TrackerFmu, {}),
                                       (Tracker3dFmu, D3), (Docking3dVibrationFmu, D3),
                                       (VibrationFmu, {"preset": "chen1993", "modes": 5, "family": "interleaved"})])
def test_old_period_name_sets_period_s_and_warns(cls, const):
    s = instantiate(cls, const)
    assert s.PERIOD_PORT == PERIOD_NAME == "period_s"
    vr = {v.name: v.value_reference for v in s.vars.values()}
    assert "T" in vr and vr["T"] != vr["period_s"]
    assert s.get_real([vr["T"]]) == [1e-3]
    s.set_real([vr["T"]], [0.002])
    assert s.period_s == 0.002 and s.get_real([vr["period_s"], vr["T"]]) == [0.002, 0.002]
    warnings = [m for m in s.log_queue if m.status == Fmi2Status.warning]
    assert len(warnings) == 1 and "'T' is deprecated" in warnings[0].msg and "period_s" in warnings[0].msg
    s.set_real([vr["T"]], [0.004])          # warns once per name
    assert len([m for m in s.log_queue if m.status == Fmi2Status.warning]) == 1
    s.set_real([vr["period_s"]], [0.003])   # the new name: no warning, the last set wins
    assert s.get_real([vr["T"]]) == [0.003]
    assert len([m for m in s.log_queue if m.status == Fmi2Status.warning]) == 1


def test_old_period_name_is_in_the_model_description_with_its_start():
    s = instantiate(TargetFmu)
    xml = s.to_xml()
    svs = {sv.get("name"): sv for sv in xml.find("ModelVariables")}
    T, P = svs["T"], svs["period_s"]
    assert T.get("causality") == P.get("causality") == "parameter"
    assert T.get("valueReference") != P.get("valueReference")
    assert T.find("Real").get("start") == P.find("Real").get("start") == "0.001"
    assert "deprecated" in T.get("description")


def test_the_period_that_takes_effect_is_the_old_names_value():
    """Stepping at h = 0.002 s: refused with the default period, accepted once T = 0.002 is set."""
    s = instantiate(TargetFmu)
    s.setup_experiment(0.0)
    s.exit_initialization_mode()
    assert s.do_step(0.0, 0.002) is False
    s2 = instantiate(TargetFmu)
    vr = {v.name: v.value_reference for v in s2.vars.values()}
    s2.set_real([vr["T"]], [0.002])
    s2.setup_experiment(0.0)
    s2.exit_initialization_mode()
    assert s2.do_step(0.0, 0.002) is True and s2.do_step(0.002, 0.002) is True
    assert s2.t_sample == 0.004   # a time source: after do_step(t_k, h) it publishes y_t(t_k + h)


def test_a_read_that_names_the_old_name_stays_on_the_fast_path():
    """A host recording ``T`` beside other variables reads it with them in one vector pass (the
    per-variable getters are never called; they once cost 160 calls per fmi2GetReal of the
    docking controller)."""
    s = instantiate(TargetFmu)
    vr = {v.name: v.value_reference for v in s.vars.values()}
    s.setup_experiment(0.0)
    s.exit_initialization_mode()
    names = ["T", "period_s", "yt[1]", "yt[2]"]
    want = s.get_real([vr[n] for n in names])
    s._getters["Real"] = {}                    # the slow path would now fail every read
    assert s.get_real([vr[n] for n in names]) == want and want[0] == want[1] == 0.001
    assert s.failure is None


@pytest.mark.parametrize("cls,const", [(TrackerFmu, {}), (Tracker3dFmu, D3), (ManeuverLqrFmu, LIM),
                                       (VibrationFmu, {"preset": "chen1993", "modes": 5, "family": "interleaved"})])
def test_signature_mismatch_is_one_error_type_for_every_adapter(cls, const):
    s = instantiate(cls, const)
    assert s.model_signature == s.constants["model"]["signature"] != ""
    s.model_signature = "someone else's robot"
    with pytest.raises(SignatureMismatch, match="someone else's robot"):
        s.check_signature()
    s.setup_experiment(0.0)
    s.exit_initialization_mode()
    assert s.failure is not None and "someone else's robot" in s.failure


def test_planar_tracker_carries_the_plants_signature():
    from flexrobot.robot.factories import model_for

    trk = instantiate(TrackerFmu, {"preset": "chen1993"})
    assert trk.model_signature == model_for("chen1993", 5, "interleaved").signature
