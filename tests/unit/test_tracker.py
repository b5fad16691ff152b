"""Paper 2 tracker (Eqs. 29-53) and target (Eq. 71): core laws without FMI."""

import math

import numpy as np
import pytest

from flexrobot.studies.docking import loop as D
from flexrobot.blocks.target import (TargetParams, check_workspace, eq71, make_rng, measure, rng_state, set_rng_state)
from flexrobot.controllers.docking.tracker import (LiapunovTracker, TrackerParams, case2_profile, jacobians_eq36, jdot_qdot, pose_eq34, rigid_dynamics_from, rigid_forces_to_actuators)
from flexrobot.errors import TargetOutsideWorkspace, TrackerSingular
from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset

LEN = (2.5, 10.0, 10.0, 2.0)


@pytest.fixture(scope="module")
def flex():
    return RobotModel(preset("chen1993"))


@pytest.fixture(scope="module")
def rigid():
    return RobotModel(preset("chen1993", modes=0))


def _state(m, seed=1):
    rng = np.random.default_rng(seed)
    q = m.q0 + 0.05 * rng.standard_normal(m.n)
    qd = 0.3 * rng.standard_normal(m.n)
    return q, qd


def test_eq71_derivatives():
    t, h = 1.3, 1e-5
    y, yd, ydd = eq71(t)
    yp, ydp, _ = eq71(t + h)
    ym, ydm, _ = eq71(t - h)
    np.testing.assert_allclose((yp - ym) / (2 * h), yd, atol=1e-8)
    np.testing.assert_allclose((ydp - ydm) / (2 * h), ydd, atol=1e-8)
    np.testing.assert_allclose(eq71(0.0)[0], [0.0, 10.0, 0.0])


def test_target_noise_seeded_and_state_roundtrip():
    p = TargetParams(noise_std=0.01, seed=7)
    a, b = make_rng(7), make_rng(7)
    ya = [measure(0.001 * k, p, a)[0] for k in range(3)]
    st = rng_state(a)
    nxt = measure(0.004, p, a)[0]
    set_rng_state(b, st)
    np.testing.assert_array_equal(measure(0.004, p, b)[0], nxt)
    assert not np.allclose(ya[0], eq71(0.0)[0])
    # delay: the pose is the one of t - delay
    pd = TargetParams(delay_s=0.1)
    np.testing.assert_allclose(measure(0.5, pd)[0], eq71(0.4)[0])


def test_workspace_error_is_timed():
    with pytest.raises(TargetOutsideWorkspace, match=r"t = 0.16 s.*outside the workspace"):
        check_workspace(0.16, [0.6, 0.0, 0.0], TargetParams(x_max=0.5))


def test_kinematics_match_the_plant_model(flex):
    """Eq. 34-38 from (q_r, q_u) equal the exact model's end-effector pose, Jacobian and J̇q̇."""
    q, qd = _state(flex)
    qu = np.array(flex.tip_deflections(q))
    qdu = np.array(flex.tip_deflections(q, qd)[2:4])
    pose, rate = flex.end_effector(q, qd)
    np.testing.assert_allclose(pose_eq34(q[:6], qu, LEN), pose, atol=1e-12)
    Jr, Ju = jacobians_eq36(q[:6], qu, LEN)
    Jr2, Ju2 = flex.jacobians_rigid_tip(q)
    np.testing.assert_allclose(Jr, Jr2, atol=1e-12)
    np.testing.assert_allclose(Ju, Ju2, atol=1e-12)
    np.testing.assert_allclose(Jr @ qd[:6] + Ju @ qdu, rate, atol=1e-12)
    np.testing.assert_allclose(jdot_qdot(q[:6], qd[:6], qu, qdu, LEN), flex.ee_acceleration_vp(q, qd), atol=1e-10)


def test_rigid_dynamics_are_the_flexible_models_at_qe_zero(flex, rigid):
    q, qd = _state(rigid)
    M, c = rigid_dynamics_from(flex)(q, qd)
    M0, h0 = rigid.mass_and_h(q, qd)
    np.testing.assert_allclose(M, M0, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(c, h0, rtol=1e-10, atol=1e-9)


def test_case2_profile_eq75():
    a = 4 * np.array([math.pi / 6, math.pi / 4, -math.pi / 6]) / 16
    np.testing.assert_allclose(case2_profile(0.0, 4.0, (math.pi / 6, math.pi / 4, -math.pi / 6)), 0)
    np.testing.assert_allclose(case2_profile(1.0, 4.0, (math.pi / 6, math.pi / 4, -math.pi / 6)), a)
    np.testing.assert_allclose(case2_profile(2.0, 4.0, (math.pi / 6, math.pi / 4, -math.pi / 6)), a)
    np.testing.assert_allclose(case2_profile(3.0, 4.0, (math.pi / 6, math.pi / 4, -math.pi / 6)), -a)
    np.testing.assert_allclose(case2_profile(4.5, 4.0, (math.pi / 6, math.pi / 4, -math.pi / 6)), 0)


@pytest.mark.parametrize("case", [1, 2])
def test_decoupled_law_solves_eq51(rigid, case):
    """J_r u_r = s with u_r3..5 prescribed (Eq. 74/75); Q_r = M_r u_r + C_r q̇_r (Eq. 39)."""
    q, qd = _state(rigid, 3)
    tp = TrackerParams(case=case)
    trk = LiapunovTracker(tp, rigid_dynamics_from(rigid), 1e-3)
    y, yd, ydd = eq71(1.0)
    out = trk.step(1.0, q, qd, np.zeros(2), np.zeros(2), np.zeros(2), y, yd, ydd)
    Jr, _ = jacobians_eq36(q, np.zeros(2), LEN)
    z = out["z"]
    s = (ydd - jdot_qdot(q, qd, np.zeros(2), np.zeros(2), LEN) + tp.beta * out["ed"]
         + 0.5 * trk.state.sigma * z + np.sign(z) * 20.0)
    np.testing.assert_allclose(Jr @ out["ur"], s, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(out["ur"][2:5], case2_profile(1.0, 4.0, tp.dtheta) if case == 2 else 0.0)
    M, c = rigid.mass_and_h(q, qd)
    np.testing.assert_allclose(out["Qr"], M @ out["ur"] + c, rtol=1e-12)
    F = out["F"]
    np.testing.assert_allclose([F[0], F[1], F[2] - F[3], F[3] - F[4], F[4] - F[5], F[5]], out["Qr"], atol=1e-8)
    np.testing.assert_allclose(rigid_forces_to_actuators(out["Qr"]), F)


@pytest.mark.parametrize("law", ["original", "decoupled"])
def test_rigid_robot_V_decays_as_designed(law):
    """Rigid robot (zero modes), known target, δ = 0: V (original) or each V_i (decoupled)
    follows V0 e^{-σt} (Eq. 30, Eq. 47 with α_i = σ), up to the O(T) discretization error."""
    tp = TrackerParams(delta=(0.0, 0.0, 0.0))
    errs = {}
    for T in (1e-3, 2.5e-4):
        r = D.simulate(case=1, tracker=law, rigid=True, T=T, stop=0.3, tracker_params=tp)
        assert r.failure is None
        V = r.series["V"]
        sig = math.log(V[0].sum() / 1e-3) / 2.5
        bound = V[0] * np.exp(-sig * r.t)[:, None]
        if law == "original":
            ratio = V.sum(1) / (V[0].sum() * np.exp(-sig * r.t))
        else:
            ratio = V / bound
        errs[T] = float(np.max(np.abs(ratio - 1.0)))
    assert errs[1e-3] < 0.01 and errs[2.5e-4] < 0.003
    assert errs[2.5e-4] < 0.5 * errs[1e-3]          # converges with T


def test_rigid_robot_delta_term_decays_faster():
    r = D.simulate(case=1, rigid=True, T=1e-3, stop=0.3)
    V = r.series["V"]
    sig = math.log(V[0].sum() / 1e-3) / 2.5
    assert np.all(V <= V[0] * np.exp(-sig * r.t)[:, None] * 1.001 + 1e-12)


def test_original_law_singularity_is_detected_with_time(rigid):
    """zᵀJw -> 0 (Eq. 32): a constant w with J_r w ⟂ z raises TrackerSingular naming t."""
    q = rigid.q0.copy()
    qd = np.zeros(6)
    y, yd, ydd = eq71(0.0)
    probe = LiapunovTracker(TrackerParams(), rigid_dynamics_from(rigid), 1e-3)
    z = probe.errors(q, qd, np.zeros(2), np.zeros(2), y, yd)[4]
    w = (z[1], -z[0], 0.0, 0.0, 0.0, 0.0)                 # J_r w = (z2, -z1, 0) ⟂ z
    trk = LiapunovTracker(TrackerParams(law="original", w="constant", w_const=w), rigid_dynamics_from(rigid), 1e-3)
    with pytest.raises(TrackerSingular, match=r"t = 0.25 s: original law .*zᵀJw"):
        trk.step(0.25, q, qd, np.zeros(2), np.zeros(2), np.zeros(2), *eq71(0.0))


def test_default_w_is_never_singular_for_nonzero_z(rigid):
    trk = LiapunovTracker(TrackerParams(law="original"), rigid_dynamics_from(rigid), 1e-3)
    out = trk.step(0.0, rigid.q0, np.zeros(6), np.zeros(2), np.zeros(2), np.zeros(2), *eq71(0.0))
    Jr, _ = jacobians_eq36(rigid.q0, np.zeros(2), LEN)
    assert out["zJw"] == pytest.approx(float(np.sum((Jr.T @ out["z"]) ** 2)))


def test_alpha_per_component_and_state_roundtrip(rigid):
    tp = TrackerParams(alpha="per-component", qdd_u="fd")
    trk = LiapunovTracker(tp, rigid_dynamics_from(rigid), 1e-3)
    out = trk.step(0.0, rigid.q0, np.zeros(6), np.zeros(2), np.zeros(2), np.zeros(2), *eq71(0.0))
    np.testing.assert_allclose(trk.state.alpha, np.log(out["V"] / 1e-3) / 2.5)
    st = trk.get_state()
    a = trk.step(0.001, rigid.q0, np.zeros(6), np.zeros(2), np.array([0.1, 0.2]), np.zeros(2), *eq71(0.001))
    trk.set_state(st)
    b = trk.step(0.001, rigid.q0, np.zeros(6), np.zeros(2), np.array([0.1, 0.2]), np.zeros(2), *eq71(0.001))
    np.testing.assert_array_equal(a["F"], b["F"])


def test_chattering_detector():
    k = np.arange(200)
    u = np.where(k >= 100, 10.0 * (-1.0) ** k, 0.01 * k)
    ch = D.chattering(u)
    assert ch["intervals"] == 1 and ch["spans"][0][0] >= 95 and ch["spans"][0][1] == 199
    assert D.chattering(np.sin(k / 10.0))["intervals"] == 0
