"""3-D chain in quasi-coordinates (flexrobot.robot3d): planar special case, Timoshenko and
torsion frequencies, free-floating conservation, intermediate-axis instability, quasi-
coordinates against standard Lagrange, Euler-angle singularity.

Long-horizon physics checks split from tests/unit/test_robot3d.py (no FMU; seconds of CPU each): test_free_floating_timoshenko_chain_conserves_energy_and_momentum, test_free_floating_tumbling_conserves_energy_and_momentum, test_intermediate_axis_instability_with_hinges_locked, test_planar_special_case_reproduces_planar_plant.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset
from flexrobot.robot3d.model import ChainModel
from flexrobot.robot3d.presets import chain_from_planar, planar_inputs, planar_state
from flexrobot.robot3d.spec import Chain3D, FlexibleBody3D, Hinge3D, RigidBody3D


def _rel(a, b, scale):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) / scale


# ------------------------------------------------------------------------------------------
# planar special case
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["lim1992", "chen1993"])
def test_planar_special_case_reproduces_planar_plant(name):
    """Planar inputs and initial conditions, torsion off, Euler–Bernoulli (with out-of-plane
    bending functions present): end-effector pose, tip deflections and energy equal the
    planar plant's to 1e-8 relative over 1 s; the out-of-plane motion stays zero."""
    p = preset(name, modes=2)
    pm = RobotModel(p)
    m = ChainModel(chain_from_planar(p, modes_z=1))
    q0 = pm.q0.copy()
    q0[6:] = 1e-2 * np.arange(1, pm.n - 5)
    qd0 = np.zeros(pm.n)
    qd0[:6] = [0.05, -0.03, 0.05, -0.1, 0.2, 0.3]
    F = 0.3 * np.sin(np.arange(len(pm.input_names)) + 1.0)
    x3 = planar_state(m, p, q0, qd0)
    u3 = planar_inputs(m, p, F)
    ts = np.linspace(0.0, 1.0, 6)
    opts = dict(method="DOP853", rtol=1e-11, atol=1e-12, t_eval=ts)
    s2 = solve_ivp(lambda t, x: pm.derivatives(t, x, F), (0, 1), np.concatenate([q0, qd0]), **opts)
    s3 = solve_ivp(lambda t, x: m.derivatives(t, x, u3), (0, 1), x3, **opts)
    assert s2.success and s3.success
    for k in range(len(ts)):
        q, qd = s2.y[:pm.n, k], s2.y[pm.n:, k]
        x = s3.y[:, k]
        q3, v3 = x[:m.nq], x[m.nq:]
        pose = pm.end_effector(q)
        pos, R = m.end_effector(q3)
        L = p.arm1_length + p.arm2_length
        assert _rel(pos[:2], pose[:2], L) < 1e-8
        assert abs(pos[2]) < 1e-12
        dth = math.atan2(math.sin(pose[2] - math.atan2(R[1, 0], R[0, 0])), math.cos(pose[2] - math.atan2(R[1, 0], R[0, 0])))
        assert abs(dth) < 1e-8
        tips = m.tip_deflections(q3)
        u12, u23 = pm.tip_deflections(q)
        scale = max(abs(u12), abs(u23), 1e-3)
        assert _rel(tips[:, 0], [u12, u23], scale) < 1e-8
        assert np.max(np.abs(tips[:, 1:])) < 1e-12
        e2 = pm.energy(q, qd)
        assert abs(m.energy(q3, v3) - e2) / e2 < 1e-8


# ------------------------------------------------------------------------------------------
# clamped bars through the chain model
# ------------------------------------------------------------------------------------------
E_AL, G_AL, RHO_AL, K_CIRC = 70e9, 26e9, 2700.0, 0.9


# ------------------------------------------------------------------------------------------
# free-floating 3-D motion
# ------------------------------------------------------------------------------------------
def _tumbler(attitude="quaternion", torsion=1):
    """Base, a flexible arm on a 3-rotation quasi-velocity shoulder, a second flexible arm on a
    2-rotation elbow, a rigid end-effector on a 1-rotation wrist."""
    base = RigidBody3D("base", 40.0, (0.3, -0.2, 0.1), (20.0, 8.0, 3.0))
    arm = dict(mass_per_length=1.0, EI_y=600.0, EI_z=400.0, GJ=20.0, rho_Iy=0.02, rho_Iz=0.02,
               modes_y=1, modes_z=1, modes_torsion=torsion, family="clamped-free")
    a1 = FlexibleBody3D("arm1", 6.0, **arm)
    a2 = FlexibleBody3D("arm2", 5.0, **arm)
    ee = RigidBody3D("ee", 2.0, (0.5, 0.0, 0.0), (0.2, 0.05, 0.05))
    hs = (Hinge3D("zyx", velocities="quasi", offset=(1.0, 0.5, 0.0)), Hinge3D("zy"), Hinge3D("x"))
    return Chain3D("tumbler", (base, a1, a2, ee), hs, attitude=attitude, ee_point=(1.0, 0.0, 0.0))


def _tumbler_state(m, shoulder=(0.4, -0.3, 0.2), elbow=(0.8, 0.3)):
    rng = np.random.default_rng(3)
    q = m.q0.copy()
    q[m.hq[0]] = shoulder
    q[m.hq[1]] = elbow
    q[m.hq[2]] = [0.5]
    for i, s in m.eq.items():
        q[s] = 2e-3 * rng.standard_normal(s.stop - s.start)
    v = np.zeros(m.nv)
    v[0:3] = [0.05, -0.02, 0.01]
    v[3:6] = [0.02, 0.05, -0.015]                    # |ω| ≈ 0.056 rad/s
    v[6:] = 0.01 * rng.standard_normal(m.nv - 6)
    return q, v


def test_free_floating_tumbling_conserves_energy_and_momentum():
    """20 s of free flight, spin ≈ 0.056 rad/s, hinge rates ~0.01 rad/s. Bound: the spin must stay
    well below the lowest elastic frequency (here 0.25 rad/s with hinges
    held; 1.1 rad/s in free flight): the model has no axial
    shortening, hence no geometric stiffening, and at high spin the arms' bending would go
    unstable where the real (stiffened) arms would not."""
    m = ChainModel(_tumbler())
    q, v = _tumbler_state(m)
    x0 = np.concatenate([q, v])
    u = np.zeros(m.nu)
    sol = solve_ivp(lambda t, x: m.derivatives(t, x, u), (0, 20), x0, method="DOP853", rtol=1e-10,
                    atol=1e-12, t_eval=np.linspace(0, 20, 5))
    assert sol.success
    E0 = m.energy(q, v)
    p0, H0 = m.momentum(q, v)
    for k in range(sol.y.shape[1]):
        qk, vk = sol.y[:m.nq, k], sol.y[m.nq:, k]
        assert abs(m.energy(qk, vk) - E0) / E0 < 1e-8
        p, H = m.momentum(qk, vk)
        assert np.linalg.norm(p - p0) / np.linalg.norm(p0) < 1e-8
        assert np.linalg.norm(H - H0) / np.linalg.norm(H0) < 1e-8
    # it did move in 3-D: the base turned through a large angle
    R0 = m.base_rotation(sol.y[:m.nq, 0])
    R1 = m.base_rotation(sol.y[:m.nq, -1])
    assert np.arccos(np.clip((np.trace(R0.T @ R1) - 1) / 2, -1, 1)) > 1.0


def _locked_spin(axis_index, spin, t_end):
    """Hinges and elastic coordinates locked (a rigid composite); spin about a principal axis of
    the composite, with a 1e-4 perturbation; returns the largest angle (rad) between the
    angular velocity and its initial principal axis, in base axes."""
    ch = _tumbler(torsion=0)
    m0 = ChainModel(ch)
    q, _ = _tumbler_state(m0, shoulder=(1.0, 0.5, 0.2), elbow=(2.0, 1.0))
    locked = list(range(6, m0.nv))
    m = ChainModel(ch, locked=locked)
    M = m.mass_matrix(q)[:6, :6]
    mass = M[0, 0]
    c = np.array([M[2, 4], M[0, 5], M[1, 3]]) / mass          # M[0:3, 3:6] = −m c̃  =>  centroid c
    Ic = M[3:6, 3:6] - mass * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
    w, V = np.linalg.eigh(Ic)
    axis = V[:, axis_index]
    other = V[:, (axis_index + 1) % 3]
    omega = spin * (axis + 1e-4 * other)
    v = np.zeros(m.nv)
    v[3:6] = omega
    v[0:3] = -np.cross(omega, c)                                # centroid at rest
    u = np.zeros(m.nu)
    sol = solve_ivp(lambda t, x: m.derivatives(t, x, u), (0, t_end), np.concatenate([q, v]), method="DOP853",
                    rtol=1e-10, atol=1e-12, t_eval=np.linspace(0, t_end, 200))
    assert sol.success
    om = sol.y[m.nq + 3:m.nq + 6]
    cosang = np.abs(axis @ om) / np.linalg.norm(om, axis=0)
    return float(np.max(np.arccos(np.clip(cosang, -1, 1)))), w


def test_intermediate_axis_instability_with_hinges_locked():
    ang_mid, w = _locked_spin(1, 0.5, 60.0)
    ang_major, _ = _locked_spin(2, 0.5, 60.0)
    assert w[0] < w[1] < w[2] and (w[1] - w[0]) > 0.05 * w[2] and (w[2] - w[1]) > 0.05 * w[2]
    assert ang_mid > 1.0                 # the intermediate-axis spin tumbles
    assert ang_major < 1e-3              # the major-axis spin stays put


# ------------------------------------------------------------------------------------------
# quasi-coordinates against the standard Lagrange form
# ------------------------------------------------------------------------------------------


# ------------------------------------------------------------------------------------------
# Euler-angle singularity
# ------------------------------------------------------------------------------------------


def test_free_floating_timoshenko_chain_conserves_energy_and_momentum():
    """The same tumbler with Timoshenko arms (ψ_y, ψ_z fields, rotatory inertia, torsion; soft
    shear so the shear modes stay near 100 rad/s) over 0.5 s: the section-point terms of M and h
    conserve energy and momentum too."""
    import dataclasses

    ch = _tumbler()
    arms = tuple(dataclasses.replace(b, theory="timoshenko", family="legendre", modes_y=2, modes_z=1,
                                     kGA_y=200.0, kGA_z=300.0) if isinstance(b, FlexibleBody3D) else b
                 for b in ch.bodies)
    m = ChainModel(dataclasses.replace(ch, bodies=arms))
    q, v = _tumbler_state(m)
    u = np.zeros(m.nu)
    sol = solve_ivp(lambda t, x: m.derivatives(t, x, u), (0, 0.5), np.concatenate([q, v]), method="DOP853",
                    rtol=1e-11, atol=1e-12, t_eval=[0.0, 0.25, 0.5])
    assert sol.success
    E0 = m.energy(q, v)
    p0, H0 = m.momentum(q, v)
    for k in range(sol.y.shape[1]):
        qk, vk = sol.y[:m.nq, k], sol.y[m.nq:, k]
        assert abs(m.energy(qk, vk) - E0) / E0 < 1e-8
        p, H = m.momentum(qk, vk)
        assert np.linalg.norm(p - p0) / np.linalg.norm(p0) < 1e-8
        assert np.linalg.norm(H - H0) / np.linalg.norm(H0) < 1e-8
