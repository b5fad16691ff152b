"""Paper 1's zero-order maneuver: trajectory, inverse kinematics (Eq. 45), inverse dynamics (Eq. 31)."""

import numpy as np
import pytest

from flexrobot.controllers.maneuver.plan import Maneuver, nominal_state, sinusoidal_profile, zero_order_forces
from flexrobot.errors import InvalidParameter, SingularConfiguration
from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset


@pytest.fixture(scope="module")
def model():
    return RobotModel(preset("lim1992"))


def test_profile_is_one_cycle_sinusoid():
    tf = 2.5
    assert sinusoidal_profile(0.0, tf) == (0.0, 0.0, 0.0) and sinusoidal_profile(tf, tf)[0] == 1.0
    t = np.linspace(0.01, tf - 0.01, 50)
    s = np.array([sinusoidal_profile(x, tf) for x in t])
    e = 1e-6
    fd = [(sinusoidal_profile(x + e, tf)[1] - sinusoidal_profile(x - e, tf)[1]) / (2 * e) for x in t]
    assert np.allclose(fd, s[:, 2], atol=1e-6)
    assert np.all(s[: len(t) // 2, 2] > 0) and np.all(s[len(t) // 2 + 1:, 2] < 0)


def test_inverse_kinematics_follows_the_planned_path(model):
    man = Maneuver()
    for t in np.linspace(0.0, 2.5, 11):
        q, qd, qdd = nominal_state(model, man, t)
        X, Xd, Xdd = man.pose(t)
        pose, rate = model.end_effector(q, qd)
        assert np.allclose(pose, X, atol=1e-12) and np.allclose(rate, Xd, atol=1e-12)
        assert np.all(q[:3] == 0) and np.all(q[6:] == 0)
        # q̈ consistent with q̇ (finite differences in time)
        if 0.05 < t < 2.45:
            e = 1e-5
            qa = nominal_state(model, man, t + e)[1]
            qb = nominal_state(model, man, t - e)[1]
            assert np.allclose((qa - qb) / (2 * e), qdd, atol=1e-7)


def test_inverse_dynamics_realizes_the_nominal_on_the_rigid_robot():
    rigid = RobotModel(preset("lim1992", modes=0))
    man = Maneuver()
    for t in (0.3, 1.1, 2.0):
        q, qd, qdd = nominal_state(rigid, man, t)
        F0, r = zero_order_forces(rigid, q, qd, qdd)
        assert np.allclose(rigid.qdd(q, qd, F0), qdd, atol=1e-9)
        assert np.allclose(r, 0, atol=1e-9) and np.all(F0[6:] == 0)


def test_residual_is_elastic_only(model):
    q, qd, qdd = nominal_state(model, Maneuver(), 1.0)
    F0, r = zero_order_forces(model, q, qd, qdd)
    assert np.allclose(r[:6], 0, atol=1e-10) and np.abs(r[6:]).max() > 1e-3


def test_unreachable_pose_and_singular_path(model):
    with pytest.raises(InvalidParameter, match="unreachable at t = 2.5 s"):
        nominal_state(model, Maneuver(pose_final=(30.0, 0.0, 0.0)), 2.5)
    # a final wrist exactly at full reach: the arms are aligned, J_M is singular
    p = model.params
    reach = p.hinge_x + p.arm1_length + p.arm2_length + p.ee_length
    with pytest.raises(SingularConfiguration, match=r"t = 2.5 s: J_M is \(nearly\) singular"):
        nominal_state(model, Maneuver(pose_final=(reach, 0.0, 0.0)), 2.5)
    # 0.1 mm short of full reach at rest: cond(J_M) = 230 > 100, the arms 0.5 deg apart
    with pytest.raises(SingularConfiguration, match="condition number 230 "):
        nominal_state(model, Maneuver(pose_final=(reach - 1e-4, 0.0, 0.0)), 2.5)
    # 1 cm short: cond 7.4, accepted
    nominal_state(model, Maneuver(pose_final=(reach - 0.1, 0.0, 0.0)), 2.5)
    with pytest.raises(InvalidParameter, match="max_jm_condition"):
        Maneuver(max_jm_condition=float("nan"))
    with pytest.raises(InvalidParameter, match="tf"):
        Maneuver(tf=0.0)
