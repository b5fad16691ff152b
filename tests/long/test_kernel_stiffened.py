"""The compiled kernel with geometric stiffening over the torque case (issue 14: trajectories
within 1e-9 m), split from tests/unit/test_kernel_stiffened.py (seconds of CPU: the numpy
reference of the stiffened model costs about 0.35 ms per right-hand side).

The torque case: chen1993 n5 interleaved from rest at Eq. 72's rigid configuration,
M1 = 100 sin(πt) N·m for t ≤ 2 s, then 0, 5 s; the input held at each communication point.
"""

import os

import numpy as np
import pytest

from flexrobot import kernel
from flexrobot.kernel.bench import torque_case
from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset

REQUIRED = os.environ.get(kernel.ENV_REQUIRE, "").strip() not in ("", "0")


@pytest.mark.parametrize("method, T", [("RK4", 2.5e-3), ("DOP853-fixed", 5e-3)])
def test_stiffened_torque_case_trajectory(method, T):
    st = kernel.status()
    if not st["compiled"]:
        if REQUIRED:
            pytest.fail(f"FLEXROBOT_REQUIRE_KERNEL=1 but the compiled kernel is unavailable: {st['reason']}")
        pytest.skip(f"compiled kernel unavailable: {st['reason']}")
    p = preset("chen1993")
    ref = RobotModel(p, kernel="numpy", stiffening="foreshortening")
    comp = RobotModel(p, kernel="compiled", stiffening="foreshortening")
    assert ref.kernel == "numpy" and comp.kernel == "compiled"
    t, Xr, eer = torque_case(ref, method, T)
    _, Xc, eec = torque_case(comp, method, T)
    assert t[-1] == pytest.approx(5.0)
    assert np.max(np.hypot(*(eer - eec).T)) <= 1e-9
    # the case moves and bends the robot, and the stiffening shows: the linear model's path
    # parts from the stiffened one by far more than the tolerance
    assert np.ptp(eer, axis=0).max() > 0.5
    assert np.max(np.abs(Xr[:, 6:ref.n])) > 1e-4
    _, _, eel = torque_case(RobotModel(p, kernel="compiled"), method, T)
    assert np.max(np.hypot(*(eel - eer).T)) > 1e-6
