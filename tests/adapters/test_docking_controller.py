"""The combined docking controller (tracker + vibration in one FMU), instantiated directly.

A master without initial propagation (fmpy.ssp) sets every input to 0.0 before the first step.
The controller then samples the nominal initial inputs; in a master that propagates, those are
exactly what the plant and the target publish after initialization, so the first command is the
same bit for bit in both.
"""

import numpy as np

from flexrobot.blocks.target_fmu import TargetFmu
from flexrobot.controllers.docking.controller_fmu import DockingControllerFmu
from flexrobot.fmi import instantiate
from flexrobot.plant.plant_fmu import PlantFmu

C = {"preset": "chen1993", "modes": 5, "family": "interleaved"}
OUT = ("Fx", "Fy", "M0", "M1", "M2", "M3", "tau1", "tau2", "ur", "e", "V")


def _start(cls, constants, **params):
    s = instantiate(cls, cls.resolve_constants(dict(constants)), instance_name=cls.__name__)
    for k, v in params.items():
        setattr(s, k, v)
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    assert s.failure is None, s.failure
    return s


def _outputs(s):
    return np.concatenate([np.atleast_1d(np.asarray(getattr(s, n), dtype=float)) for n in OUT])


def test_zero_inputs_at_the_first_step_sample_what_a_propagating_master_delivers():
    plant, target = _start(PlantFmu, C), _start(TargetFmu, {})
    wired = _start(DockingControllerFmu, C, period_s=0.001)
    # the scene's wiring (ssp/docking-case1), values after initialization
    wired.qr[:], wired.qdr[:] = plant.q[:6], plant.qd[:6]
    wired.q[:], wired.qd[:] = plant.q, plant.qd
    wired.qu[:] = (plant.u12, plant.u23)
    wired.qdu[:] = (plant.u12_dot, plant.u23_dot)
    wired.qddu[:] = (plant.u12_ddot, plant.u23_ddot)
    wired.yt[:], wired.ydt[:], wired.yddt[:] = target.yt, target.ydt, target.yddt
    assert np.any(wired.qr) and np.any(wired.yt)
    assert wired.do_step(0.0, 0.001), wired.failure

    zeros = _start(DockingControllerFmu, C, period_s=0.001)  # fmpy.ssp: every input 0.0
    assert zeros.do_step(0.0, 0.001), zeros.failure
    np.testing.assert_array_equal(_outputs(zeros), _outputs(wired))
    assert np.any(_outputs(zeros) != 0.0)  # a real command, not the former zero one
    assert any(m.status == 1 and "every input reads 0" in m.msg for m in zeros.log_queue)  # fmi2Warning


def test_zero_inputs_after_the_first_step_are_taken_as_they_are():
    s = _start(DockingControllerFmu, C, period_s=0.001)
    assert s.do_step(0.0, 0.001)
    before = len([m for m in s.log_queue if "every input reads 0" in m.msg])
    s.qr[:] = 0.0
    s.yt[:] = 0.0
    s.do_step(0.001, 0.001)
    assert len([m for m in s.log_queue if "every input reads 0" in m.msg]) == before
    assert not np.any(s.qr)
