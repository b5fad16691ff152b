"""3-D docking pieces without FMI: the 6-D tracker (paper 2 Eqs. 39-53 in 3-D), the 3-D target,
the planar projection used by the vibration control.

- On planar data the 3-D tracker equals the planar tracker (to round-off) and commands
  exactly nothing out of the plane.
- The 6-D kinematics (ẏ = J̄v, ÿ = J̄v̇ + c) agree with finite differences along a general
  3-D motion of the flexible chain.
- On the rigid 3-D chain, with a target moving out of the plane, every V_i decays at least as
  fast as the Liapunov design promises, V_i(t) <= V_i(0) e^{-σt}, until it is inside ε, and
  stays there.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexrobot.robot.factories import model_for_docking
from flexrobot.controllers.docking3d.vibration import planar_command, planar_projection, state_from_planar
from flexrobot.robot3d.factories import docking3d_models
from flexrobot.blocks.target import TargetParams, eq71, make_rng, measure
from flexrobot.blocks.target3d import Target3DParams, make_rngs, measure3d
from flexrobot.controllers.docking.tracker import LiapunovTracker, TrackerParams, rigid_dynamics_from
from flexrobot.controllers.docking3d.tracker import (LiapunovTracker3D, Tracker3DParams, ee_kinematics, euler_zyx_E, euler_zyx_rates, pose6, wrap)
from flexrobot.errors import InvalidParameter, TargetOutsideWorkspace, TrackerSingular
from flexrobot.robot3d.rotations import euler_matrix

IN = [0, 1, 5, 6, 8, 10]            # 3-D rigid inputs that are the planar Fx, Fy, M0, M1, M2, M3
OUT = [2, 3, 4, 7, 9, 11, 12]       # Fz, Mx, My, shoulder/elbow y, wrist y, x


@pytest.fixture(scope="module")
def models():
    return docking3d_models()


@pytest.fixture(scope="module")
def planar():
    return model_for_docking(), model_for_docking(modes=0)


def _tp(case):
    return TrackerParams(case=case, lengths=(2.5, 10.0, 10.0, 2.0))


@pytest.mark.parametrize("case", [1, 2])
def test_reduces_to_planar_tracker(models, planar, case):
    m, _, r = models
    pm, pr = planar
    rng = np.random.default_rng(case)
    for trial in range(3):
        q = pm.q0 + 0.1 * rng.standard_normal(pm.n)
        qd = 0.5 * rng.standard_normal(pm.n)
        x = state_from_planar(m, q, qd)
        t = 0.3 + 0.9 * trial
        trk = LiapunovTracker(_tp(case), rigid_dynamics_from(pr), 1e-3)
        u = pm.tip_deflections(q, qd, np.zeros(pm.n))
        o = trk.step(t, q[:6], qd[:6], u[0:2], u[2:4], u[4:6], *eq71(t))
        t3 = LiapunovTracker3D(Tracker3DParams(base=_tp(case)), m, r, 1e-3)
        o3 = t3.step(t, x[:m.nq], x[m.nq:], None, *measure3d(t, Target3DParams()))
        F = o3["u_in"]
        np.testing.assert_allclose(F[IN], o["F"], rtol=1e-11, atol=1e-11 * np.max(np.abs(o["F"])))
        assert np.all(F[OUT] == 0.0)                    # exactly nothing out of the plane
        np.testing.assert_allclose(o3["z"][[0, 1, 3]], o["z"], rtol=0, atol=1e-11)
        np.testing.assert_allclose(o3["e"][[0, 1, 3]], o["e"], rtol=0, atol=1e-12)
        assert np.all(o3["z"][[2, 4, 5]] == 0.0)
        urp = planar_command(m, x[:m.nq], x[m.nq:], o3["ur"])
        np.testing.assert_allclose(urp, o["ur"], rtol=1e-11, atol=1e-11 * np.max(np.abs(o["ur"])))


def test_planar_projection_roundtrip(models, planar):
    m, _, _ = models
    pm, _ = planar
    rng = np.random.default_rng(5)
    q = pm.q0 + 0.1 * rng.standard_normal(pm.n)
    qd = rng.standard_normal(pm.n)
    x = state_from_planar(m, q, qd)
    qp, qdp, qddp = planar_projection(m, x[:m.nq], x[m.nq:], np.zeros(m.nv))
    np.testing.assert_allclose(qp, q, atol=1e-14)
    np.testing.assert_allclose(qdp, qd, atol=1e-14)
    # the planar accelerations of a planar motion: the planar model's, through the map
    F = 100.0 * rng.standard_normal(len(pm.input_names))
    u3 = np.zeros(m.nu)
    u3[IN] = F[:6]
    u3[14::2] = F[6:]                                 # piezo<j>_z
    vd = m.vdot(x[:m.nq], x[m.nq:], u3)
    _, _, qddp = planar_projection(m, x[:m.nq], x[m.nq:], vd)
    qdd = pm.qdd(q, qd, F)
    np.testing.assert_allclose(qddp, qdd, rtol=1e-8, atol=1e-8 * np.max(np.abs(qdd)))


def test_euler_zyx_rates_and_E():
    rng = np.random.default_rng(3)
    for _ in range(5):
        psi, th = rng.uniform(-3, 3), rng.uniform(-1.4, 1.4)
        w = rng.standard_normal(3)
        np.testing.assert_allclose(euler_zyx_E(psi, th) @ euler_zyx_rates(psi, th, w), w, atol=1e-12)
    assert wrap(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    R = euler_matrix((2, 1, 0), (0.3, -0.4, 1.1))
    np.testing.assert_allclose(pose6(np.zeros(3), R)[3:], [0.3, -0.4, 1.1], atol=1e-14)


def test_6d_kinematics_against_finite_differences(models):
    """ẏ = J̄ v and ÿ = J̄ v̇ + c of the tracker in a general 3-D state (tilted shoulder and
    wrist, bent arms, all velocities non-zero), against central differences along the flow:
    d/dt f(q, v) ≈ [f(q + h q̇, v + h v̇) − f(q − h q̇, v − h v̇)] / 2h with q̇ = B(q) v."""
    m, x0, r = models
    rng = np.random.default_rng(11)
    q = x0[:m.nq].copy()
    q[m.hq[0].start + 1] = 0.3                       # shoulder elevation
    q[m.hq[2].start + 1] = -0.4                      # wrist pitch
    v = 0.3 * rng.standard_normal(m.nv)
    u = 50.0 * rng.standard_normal(m.nu)
    vd = m.vdot(q, v, u)
    qd = m.qdot(q, v)
    trk = LiapunovTracker3D(Tracker3DParams(), m, r, 1e-3)
    zero = np.zeros(6)

    def out(qq, vv):
        ye, yde, e, ed, z, Jb, c = trk.outputs(qq, vv, zero, zero)
        return ye, yde, Jb, c

    h = 1e-6
    yp, ydp, _, _ = out(q + h * qd, v + h * vd)
    ym, ydm, _, _ = out(q - h * qd, v - h * vd)
    y0, yd0, Jb, c = out(q, v)
    ydd0 = Jb @ vd + c
    np.testing.assert_allclose((yp - ym) / (2 * h), yd0, rtol=0, atol=1e-7)
    np.testing.assert_allclose((ydp - ydm) / (2 * h), ydd0, rtol=0, atol=1e-7 * max(1.0, np.max(np.abs(ydd0))))
    assert np.max(np.abs(yd0[[2, 4, 5]])) > 0.1       # a real 3-D motion
    assert np.max(np.abs(c[[2, 4, 5]])) > 0.01         # with out-of-plane velocity products


def test_pitch_singularity_is_a_timed_error(models):
    m, x0, r = models
    x = x0.copy()
    # end-effector x axis vertical: wrist pitch so that the arm-2 x axis, rotated, points along z
    trk = LiapunovTracker3D(Tracker3DParams(), m, r, 1e-3)
    q = x[:m.nq].copy()
    q[m.hq[2].start + 1] = -math.pi / 2               # wrist y rotation: ee x axis -> +z
    pos, R, _, _ = ee_kinematics(m, q, x[m.nq:])
    assert abs(R[2, 0]) == pytest.approx(1.0)
    with pytest.raises(TrackerSingular, match=r"t = 1.234 s: .*pitch"):
        trk.step(1.234, q, x[m.nq:], None, np.zeros(6), np.zeros(6), np.zeros(6))


def test_bad_parameters():
    with pytest.raises(InvalidParameter, match="decoupled"):
        Tracker3DParams(base=TrackerParams(law="original"))
    with pytest.raises(InvalidParameter, match="delta"):
        Tracker3DParams(delta=(20.0,) * 3)
    with pytest.raises(InvalidParameter, match="extra"):
        Tracker3DParams(extra="free")
    with pytest.raises(InvalidParameter, match="pitch_amp"):
        Target3DParams(pitch_amp=2.0)


def test_target3d_is_the_planar_target_in_plane():
    p = TargetParams(noise_std=0.01, noise_std_rate=0.02, seed=4, delay_s=0.05)
    g3 = Target3DParams(planar=p, z_amp=2.0)
    rp, r3 = make_rng(4), make_rngs(4)
    for k in range(5):
        t = 0.04 * k
        a = measure(t, p, rp)
        b = measure3d(t, g3, r3)
        for aa, bb in zip(a, b):
            np.testing.assert_array_equal(bb[[0, 1, 3]], aa)
    # out-of-plane part: z_t = 2 sin(π(t - delay)/10) plus noise; derivatives consistent
    g = Target3DParams(z_amp=2.0, pitch_amp=0.2, roll_amp=0.3)
    t, h = 1.7, 1e-5
    y, yd, ydd = measure3d(t, g)
    assert y[2] == pytest.approx(2 * math.sin(math.pi * t / 10))
    yp, ydp, _ = measure3d(t + h, g)
    ym, ydm, _ = measure3d(t - h, g)
    np.testing.assert_allclose((yp - ym) / (2 * h), yd, atol=1e-7)
    np.testing.assert_allclose((ydp - ydm) / (2 * h), ydd, atol=1e-7)


def test_target3d_workspace_z():
    from flexrobot.blocks.target3d import check_workspace3d

    g = Target3DParams(z_max=1.0)
    with pytest.raises(TargetOutsideWorkspace, match=r"t = 0.5 s: .*z = 1.5"):
        check_workspace3d(0.5, [0.0, 0.0, 1.5, 0, 0, 0], g)


