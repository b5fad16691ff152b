"""Hard cases through the runner and the built FMUs (issue 6): a near-singular path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexrobot.errors import StepFailed
from flexrobot.runner import run_scene

pytestmark = pytest.mark.integration


def _singular_path_params(components=("generator", "controller")):
    """The near-singular path of tests/unit/test_hardcases.py (the wrist touches full reach
    minus 1 um at t_f/2 = 1.25 s), for the generator and the command component, with the plant
    starting at rest on the path."""
    from flexrobot.robot.presets import preset, rigid_ik

    p = preset("lim1992")
    xe = p.hinge_x + p.arm1_length + p.arm2_length - p.ee_length - 1e-6
    pose_i, pose_f = (xe, 0.0, math.pi - 0.5), (xe, 0.0, math.pi + 0.5)
    params = {}
    for c in components:
        for name, v in zip(("xe_i", "ye_i", "thetae_i", "xe_f", "ye_f", "thetae_f"), (*pose_i, *pose_f)):
            params[f"{c}.{name}"] = repr(float(v))
    for i, v in enumerate(rigid_ik(p, pose_i), start=1):
        params[f"plant.q0[{i}]"] = repr(float(v))
    return params


def test_near_singular_path_generator_fails_with_time_through_the_runner():
    """Open loop (the generator's F0 straight to the plant): the generator stops the run at the
    first sample past cond(J_M) = 100, t = 1.22 s, with its cause; nothing huge was commanded."""
    with pytest.raises(StepFailed) as ei:
        run_scene("maneuver-uncontrolled", stop=2.5, params=_singular_path_params())
    e = ei.value
    assert e.component == "generator" and e.t == pytest.approx(1.22)
    assert "fmi2Discard" in e.status
    assert "t = 1.22 s" in e.log and "J_M" in e.log and "max_jm_condition" in e.log
    # the run below the limit (it stops at 1.21 s): the commands stayed paper-sized
    ok = run_scene("maneuver-uncontrolled", stop=1.21, params=_singular_path_params())
    peak = max(float(np.max(np.abs(v))) for k, v in ok.series.items() if k.startswith("generator.F0"))
    assert peak < 10.0


def test_near_singular_path_lqr_refuses_at_initialization_with_the_time():
    """Closed loop: the LQR designs along the whole path at initialization, finds the singular
    sample there and refuses its first step; the message names when and why."""
    with pytest.raises(StepFailed) as ei:
        run_scene("maneuver", stop=0.5, params=_singular_path_params())
    e = ei.value
    assert e.component == "controller" and e.t == 0.0
    assert "initialization failed" in e.log and "t = 1.22 s" in e.log and "J_M" in e.log
