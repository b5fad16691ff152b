"""Hard cases through the runner and the built FMUs (issue 6): a near-singular path, and a
near-singular mass matrix (a tiny payload, scene ``maneuver-tiny-payload``).

The 4 s tiny-payload comparison is ``slow``:
``FLEXROBOT_SLOW=1 python3 -m pytest -m slow tests/integration/test_hardcase_scenes.py``.
"""

from __future__ import annotations

import math
import os

import pytest

from flexrobot.errors import StepFailed
from flexrobot.runner import run_scene

pytestmark = pytest.mark.integration
SLOW = pytest.mark.skipif(not os.environ.get("FLEXROBOT_SLOW"), reason="long run: set FLEXROBOT_SLOW=1 (and -m slow)")


def _singular_path_params(components=("generator", "controller")):
    """The near-singular path of tests/unit/test_singular_path.py (the wrist touches full reach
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
    first sample past cond(J_M) = 100, t = 1.22 s, with its cause. The generator publishes its
    value for t + h (issue 12), so the refused step is the one from 1.21 s to that sample."""
    with pytest.raises(StepFailed) as ei:
        run_scene("maneuver-uncontrolled", stop=2.5, params=_singular_path_params())
    e = ei.value
    assert e.component == "generator" and e.t == pytest.approx(1.21)
    assert "fmi2Discard" in e.status
    assert "t = 1.22 s" in e.log and "J_M" in e.log and "max_jm_condition" in e.log
    # (what it commanded before, below 10 N m, is checked on the adapter in tests/adapters/test_hardcases.py)


def test_near_singular_path_lqr_refuses_at_initialization_with_the_time():
    """Closed loop: the LQR designs along the whole path at initialization, finds the singular
    sample there and refuses its first step; the message names when and why."""
    with pytest.raises(StepFailed) as ei:
        run_scene("maneuver", stop=0.5, params=_singular_path_params())
    e = ei.value
    assert e.component == "controller" and e.t == 0.0
    assert "initialization failed" in e.log and "t = 1.22 s" in e.log and "J_M" in e.log


# ------------------------------------------------------------------ tiny payload
def _tiny_against_nominal(stop):
    nominal = run_scene("maneuver", stop=stop)
    tiny = run_scene("maneuver-tiny-payload", stop=stop)
    # the variant really runs the tiny payload, consistently in all three FMUs
    for c in ("generator", "controller", "plant"):
        sig = tiny.structure.component(c).fmu.variables["model_signature"].start
        assert "preset=lim1992tiny" in sig, (c, sig)
    for r in (nominal, tiny):
        assert r.time[-1] == pytest.approx(stop)
        # cond(M) along the run is reported by the scene's metrics hook
        assert 1e5 < r.metrics["cond_M_min"] <= r.metrics["cond_M_max"] < 1e7
    # the tiny payload makes the rigid-body block near-singular (12 -> 1.1e4); the full M is
    # already at 3e5 from the nearly dependent shape functions
    assert nominal.metrics["cond_M_rigid_max"] < 100 < 1e3 < tiny.metrics["cond_M_rigid_max"]
    return nominal.metrics, tiny.metrics


def test_tiny_payload_maneuver_runs_first_half_second():
    nominal, tiny = _tiny_against_nominal(0.5)
    assert tiny["ee_error_max_m"] <= 2 * nominal["ee_error_max_m"]


@pytest.mark.slow
@SLOW
def test_tiny_payload_maneuver_4s_error_within_twice_nominal():
    nominal, tiny = _tiny_against_nominal(4.0)
    assert tiny["ee_error_max_m"] <= 2 * nominal["ee_error_max_m"]
    assert tiny["ee_error_final_m"] <= 2 * nominal["ee_error_final_m"]
