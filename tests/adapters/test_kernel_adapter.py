"""The compiled planar kernel (flexrobot.kernel) against the numpy reference model.

Tolerances are issue 14's: M and h within 1e-13 relative to their largest entry; q̈ by its
backward error ‖M q̈ + h + K q − E F‖ ≤ 1e-13 (‖M‖‖q̈‖ + ‖h‖ + ‖K q‖ + ‖E F‖) (M has cond ~1e6:
two correct summation orders give q̈ differing by ~5e-11 relative, so q̈ is not compared
entry by entry); trajectories within 1e-9 m over the torque case and the maneuver's input
history. Under FLEXROBOT_REQUIRE_KERNEL=1 a missing compiled kernel fails these tests instead
of skipping them.


The plant adapter (instantiated directly) through the compiled kernel; split from tests/unit/test_kernel.py.
"""

import os

import numpy as np
import pytest

from flexrobot import kernel
from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset

REQUIRED = os.environ.get(kernel.ENV_REQUIRE, "").strip() not in ("", "0")

#: (preset, modes1, modes2, family): both presets, several mode counts and every family


def _pair(params):
    """(numpy reference, compiled) models; skips, or fails when the kernel is required, if the
    compiled kernel is unavailable."""
    st = kernel.status()
    if not st["compiled"]:
        if REQUIRED:
            pytest.fail(f"FLEXROBOT_REQUIRE_KERNEL=1 but the compiled kernel is unavailable: {st['reason']}")
        pytest.skip(f"compiled kernel unavailable: {st['reason']}")
    ref, comp = RobotModel(params, kernel="numpy"), RobotModel(params, kernel="compiled")
    assert ref.kernel == "numpy" and comp.kernel == "compiled"
    return ref, comp


def test_plant_adapter_steps_through_the_compiled_kernel():
    """The plant FMU's adapter (instantiated directly) with RK4: each communication step is one
    compiled whole-step call, and its published state matches a plant forced onto numpy (its
    ``kernel`` parameter) to the integrator-loop round-off."""
    from flexrobot.fmi import instantiate
    from flexrobot.plant.plant_fmu import PlantFmu

    _pair(preset("lim1992", modes=3))
    constants = PlantFmu.resolve_constants({"preset": "lim1992", "modes": 3, "family": "quasi-comparison"})

    assert constants["kernel"] == "compiled"

    def run(choice):
        s = instantiate(PlantFmu, constants, instance_name="plant")
        s.setup_experiment(0.0)
        s.enter_initialization_mode()
        assert s.kernel == "compiled"                   # the parameter's start value
        s.method, s.max_step, s.kernel = "RK4", 2.5e-3, choice
        s.exit_initialization_mode()
        assert s.failure is None
        s.M1 = 1.0
        for k in range(20):
            assert s.do_step(k * 0.01, 0.01)
        return s

    comp = run("compiled")
    assert comp.model.kernel == "compiled" and comp.stepper.whole_step is not None
    calls = []
    ws = comp.stepper.whole_step
    comp.stepper.whole_step = lambda *a: calls.append(a[0]) or ws(*a)
    assert comp.do_step(0.2, 0.01) and calls == ["RK4"]
    ref = run("numpy")
    assert ref.model.kernel == "numpy" and ref.stepper.whole_step is None
    assert ref.do_step(0.2, 0.01)
    assert np.max(np.abs(comp.q - ref.q)) <= 1e-12 and abs(comp.xe - ref.xe) <= 1e-12


