"""Laws whose inputs must come from a plant refuse to run unwired (issue 13 item 1, "laws fail
loudly"): after the first step (a master without initial propagation sets every input to 0.0
there), a step at which every Real input still reads exactly 0.0 is refused with an error-level
message naming the cause."""

from __future__ import annotations

import pytest
from pythonfmu.enums import Fmi2Status

from flexrobot.controllers.docking.tracker_fmu import TrackerFmu
from flexrobot.controllers.docking.vibration_fmu import VibrationFmu
from flexrobot.fmi import instantiate

LAWS = {"tracker": (TrackerFmu, {"preset": "chen1993"}),
        "vibration": (VibrationFmu, {"preset": "chen1993", "modes": 5, "family": "interleaved"})}


def _ready(name):
    adapter, constants = LAWS[name]
    s = instantiate(adapter, constants, instance_name=name)
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    assert s.failure is None
    return s


@pytest.mark.parametrize("name", sorted(LAWS))
def test_an_unwired_law_refuses_the_second_step_with_the_cause(name):
    s = _ready(name)
    T = float(s.period_s)
    s.do_step(0.0, T)                   # the first step: inputs may all read 0 (fmpy.ssp)
    s.log_queue.clear()
    assert s.do_step(T, T) is False
    errors = [m.msg for m in s.log_queue if m.status == Fmi2Status.error]
    assert errors and "not connected" in errors[0] and "reads 0.0" in errors[0], [m.msg for m in s.log_queue]


@pytest.mark.parametrize("name", sorted(LAWS))
def test_one_nonzero_input_is_not_unwired(name):
    s = _ready(name)
    T = float(s.period_s)
    s.do_step(0.0, T)
    s.log_queue.clear()
    (s.qdr if name == "tracker" else s.qd)[0] = 1e-12
    s.do_step(T, T)
    assert not any("not connected" in m.msg for m in s.log_queue), [m.msg for m in s.log_queue]
