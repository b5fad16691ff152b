"""The near-singular maneuver path (issue 6) in the core: the generator law and the LQR design
raise a timed :class:`~flexrobot.errors.SingularConfiguration` instead of commanding huge torques.
(The generator adapter's fmi2Discard on the same path: tests/adapters/test_hardcases.py.)"""

from __future__ import annotations

import numpy as np
import pytest

T = 0.01


def _near_singular_path(delta=1e-6):
    """The end-effector held at a point, rotating 1 rad about theta = pi (pointing back at the
    platform): the wrist sweeps a circle of radius L4 that touches full reach minus ``delta`` at
    t_f/2 = 1.25 s, where the arms are almost aligned, with the wrist still moving."""
    import math

    from flexrobot.controllers.maneuver.plan import Maneuver
    from flexrobot.robot.presets import preset

    p = preset("lim1992")
    xe = p.hinge_x + p.arm1_length + p.arm2_length - p.ee_length - delta
    return Maneuver(pose_initial=(xe, 0.0, math.pi - 0.5), pose_final=(xe, 0.0, math.pi + 0.5))


def _model():
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset
    return RobotModel(preset("lim1992"))


#: first sample of the path at which cond(J_M) >= 100 (86.4 at 1.21 s, 115 at 1.22 s)
T_SINGULAR = 1.22


def test_near_singular_path_raises_a_timed_error_not_huge_torques():
    from flexrobot.controllers.maneuver.plan import nominal_state, zero_order_forces
    from flexrobot.errors import SingularConfiguration

    model, man = _model(), _near_singular_path()
    peak = 0.0
    with pytest.raises(SingularConfiguration) as ei:
        for k in range(251):
            q, qd, qdd = nominal_state(model, man, k * T)
            peak = max(peak, np.max(np.abs(zero_order_forces(model, q, qd, qdd)[0])))
    assert ei.value.t == pytest.approx(T_SINGULAR, abs=1e-12)
    msg = str(ei.value)
    assert msg.startswith("t = 1.22 s:") and "J_M" in msg and "condition number" in msg and "aligned" in msg
    assert peak < 10.0  # what was commanded before the error: paper-1-sized (its path peaks at 31 N m)
    # what the guard prevents: with the limit lifted the samples through t_f/2 need 5.4e3 N m
    from dataclasses import replace
    loose = replace(man, max_jm_condition=1e6)
    q, qd, qdd = nominal_state(model, loose, 1.25)
    assert np.max(np.abs(zero_order_forces(model, q, qd, qdd)[0])) > 1e3


def test_near_singular_path_lqr_design_fails_with_the_time():
    from flexrobot.controllers.maneuver.lqr_design import design
    from flexrobot.errors import SingularConfiguration

    with pytest.raises(SingularConfiguration, match=r"^t = 1\.22 s: J_M"):
        design(_model(), _near_singular_path(), T)
