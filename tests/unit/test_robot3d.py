"""3-D chain in quasi-coordinates (flexrobot.robot3d): planar special case, Timoshenko and
torsion frequencies, free-floating conservation, intermediate-axis instability, quasi-
coordinates against standard Lagrange, Euler-angle singularity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import eigh, expm
from scipy.optimize import brentq

from flexrobot.errors import SingularConfiguration
from flexrobot.robot.shapes import beam_root
from flexrobot.robot3d.model import ChainModel
from flexrobot.robot3d.rotations import euler_matrix, matrix_to_quat, rot
from flexrobot.robot3d.spec import Chain3D, FlexibleBody3D, Hinge3D, RigidBody3D


# ------------------------------------------------------------------------------------------
# planar special case
# ------------------------------------------------------------------------------------------


# ------------------------------------------------------------------------------------------
# clamped bars through the chain model
# ------------------------------------------------------------------------------------------
E_AL, G_AL, RHO_AL, K_CIRC = 70e9, 26e9, 2700.0, 0.9


def _bar(r, n, theory="timoshenko", nt=0, L=1.0, family="legendre"):
    A, I = math.pi * r * r, math.pi * r**4 / 4
    return FlexibleBody3D("bar", L, RHO_AL * A, E_AL * I, E_AL * I, GJ=G_AL * 2 * I, kGA_y=K_CIRC * G_AL * A,
                          kGA_z=K_CIRC * G_AL * A, rho_Iy=RHO_AL * I, rho_Iz=RHO_AL * I, theory=theory,
                          modes_y=n, modes_z=0, modes_torsion=nt, family=family)


def _clamped_frequencies(bar):
    """Frequencies of the bar clamped at its root: the elastic block of the chain model's M
    and K at rest (base and hinge held)."""
    m = ChainModel(Chain3D("clamped", (RigidBody3D("root", 1.0, second_moments=(1, 1, 1)), bar), (Hinge3D("z"),)))
    M = m.mass_matrix(m.q0)
    s = m.ev[1]
    return np.sqrt(np.clip(eigh(m.K[s, s], M[s, s], eigvals_only=True), 0.0, None))


def _timoshenko_theory(bar, n):
    """Clamped-free Timoshenko beam: roots of the frequency determinant of
    μü = [kGA(u' − ψ)]', Jψ̈ = EIψ'' + kGA(u' − ψ), u = ψ = 0 at 0, ψ' = u' − ψ = 0 at ℓ
    (transfer matrix of the constant-coefficient ODE, written here independently)."""
    mu, J, EI, kGA, L = bar.mass_per_length, bar.rho_Iz, bar.EI_z, bar.kGA_y, bar.length

    def det(w):
        A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [-mu * w * w / kGA, 0, 0, 1],
                      [0, (kGA - J * w * w) / EI, -kGA / EI, 0]])
        Y = expm(A * L)[:, 2:]
        return np.linalg.det(np.array([[0, 0, 0, 1], [0, -1, 1, 0]]) @ Y)

    ws = np.linspace(1.0, 30 * 1.8751**2 * math.sqrt(EI / mu) / L**2, 6000)
    d = [det(w) for w in ws]
    roots = [brentq(det, ws[i], ws[i + 1], xtol=1e-10) for i in range(len(ws) - 1) if d[i] * d[i + 1] < 0]
    return np.array(roots[:n])


def _euler_bernoulli(bar, n):
    return np.array([beam_root("CF", k)[0] ** 2 for k in range(1, n + 1)]) * math.sqrt(
        bar.EI_z / bar.mass_per_length) / bar.length**2


def test_stocky_timoshenko_bar_matches_timoshenko_theory():
    bar = _bar(0.1, 12)                              # L/r = 10
    f = _clamped_frequencies(bar)[:3]
    ref = _timoshenko_theory(bar, 3)
    assert np.max(np.abs(f / ref - 1)) < 1e-6
    eb = _euler_bernoulli(bar, 3)
    assert np.min(np.abs(eb / ref - 1)) > 0.02        # visibly different from Euler–Bernoulli


def test_slender_timoshenko_bar_approaches_euler_bernoulli():
    devs = []
    for r in (0.02, 0.002):                          # L/r = 50, 500
        bar = _bar(r, 10)
        devs.append(np.max(np.abs(_clamped_frequencies(bar)[:3] / _euler_bernoulli(bar, 3) - 1)))
    assert devs[1] < 3e-4 and devs[1] < 0.05 * devs[0]
    # the Euler–Bernoulli option of the chain model: the CF functions' own frequencies
    bar = _bar(0.002, 3, theory="euler-bernoulli", family="clamped-free")
    assert np.max(np.abs(_clamped_frequencies(bar)[:2] / _euler_bernoulli(bar, 2) - 1)) < 1e-3


def test_torsional_frequencies():
    bar = _bar(0.05, 2, theory="euler-bernoulli", nt=4, family="clamped-free")
    m = ChainModel(Chain3D("clamped", (RigidBody3D("root", 1.0, second_moments=(1, 1, 1)), bar), (Hinge3D("z"),)))
    M = m.mass_matrix(m.q0)
    s = m.ev[1]
    st = slice(s.start + 2, s.stop)                  # the ψ_x block (after u_y)
    f = np.sqrt(eigh(m.K[st, st], M[st, st], eigvals_only=True))
    c = math.sqrt(bar.GJ / (bar.rho_Iy + bar.rho_Iz))
    ref = np.array([(2 * k - 1) * math.pi * c / (2 * bar.length) for k in range(1, 5)])
    assert np.max(np.abs(f / ref - 1)) < 1e-12
    # torsion is decoupled from in-plane bending at rest
    assert np.max(np.abs(M[s.start:s.start + 2, st])) < 1e-14


# ------------------------------------------------------------------------------------------
# free-floating 3-D motion
# ------------------------------------------------------------------------------------------


# ------------------------------------------------------------------------------------------
# quasi-coordinates against the standard Lagrange form
# ------------------------------------------------------------------------------------------
def _Rc(ax, a):
    """Elementary rotation, complex-safe (written here, independently of the model)."""
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(c), np.zeros_like(c)
    return {0: np.array([[o, z, z], [z, c, -s], [z, s, c]]), 1: np.array([[c, z, s], [z, o, z], [-s, z, c]]),
            2: np.array([[c, -s, z], [s, c, z], [z, z, o]])}[ax]


def test_quasi_coordinates_match_standard_lagrange_for_two_rigid_bodies():
    """Two rigid bodies: a base with Euler angles zyx and a 2-rotation hinge. The standard
    Lagrange form in q, M_L(q) q̈ + Ṁ_L q̇ − ∂T/∂q = Q with T = ½ Σ (m|ċ|² + ωᵀIω) written here
    from positions and rotation matrices (Jacobians by complex step, ∂M_L/∂q by central
    differences), gives the same q̈ as the quasi-coordinate equations mapped by q̇ = B(q) v."""
    b1 = RigidBody3D("b1", 5.0, (0.2, -0.1, 0.05), (1.0, 0.6, 0.3))
    b2 = RigidBody3D("b2", 2.0, (0.8, 0.1, 0.0), (0.5, 0.1, 0.2))
    offset = np.array((0.5, 0.3, -0.2))
    ch = Chain3D("two", (b1, b2), (Hinge3D("zy", offset=tuple(offset)),), attitude="euler", euler_axes="zyx")
    m = ChainModel(ch)
    n = 8

    def poses(q):
        R1 = _Rc(2, q[3]) @ _Rc(1, q[4]) @ _Rc(0, q[5])
        R2 = R1 @ _Rc(2, q[6]) @ _Rc(1, q[7])
        O1 = q[0:3]
        O2 = O1 + R1 @ offset
        return ((O1 + R1 @ np.array(b1.com), R1, b1), (O2 + R2 @ np.array(b2.com), R2, b2))

    def ML(q):
        h = 1e-30
        cols = [poses(q + 1j * h * np.eye(n)[j]) for j in range(n)]
        base = poses(q.astype(complex))
        M = np.zeros((n, n))
        for k, (c0, R0, b) in enumerate(base):
            Jc = np.array([cols[j][k][0].imag / h for j in range(n)]).T
            Jw = np.empty((3, n))
            for j in range(n):
                W = R0.real.T @ (cols[j][k][1].imag / h)            # body-axes ω̃ per unit q̇_j
                Jw[:, j] = (W[2, 1], W[0, 2], W[1, 0])
            M += b.mass * Jc.T @ Jc + Jw.T @ b.inertia @ Jw
        return M

    rng = np.random.default_rng(7)
    for _ in range(3):
        q = rng.uniform(-1, 1, n)
        v = rng.uniform(-1, 1, m.nv)
        tau = rng.uniform(-1, 1, 2)
        u = np.zeros(m.nu)
        u[6:8] = tau
        qd = m.qdot(q, v)
        e = 1e-5
        dM = [(ML(q + e * np.eye(n)[k]) - ML(q - e * np.eye(n)[k])) / (2 * e) for k in range(n)]
        Mdot = sum(dM[k] * qd[k] for k in range(n))
        dTdq = np.array([0.5 * qd @ dM[k] @ qd for k in range(n)])
        Q = np.zeros(n)
        Q[6:8] = tau                                                  # hinge torques on θ
        qdd_lag = np.linalg.solve(ML(q), Q - Mdot @ qd + dTdq)
        vd = m.vdot(q, v, u)
        # q̈ = d/dt (B(q) v) = B(q) v̇ + ∂(B v)/∂q · q̇; B is linear in v
        qdd_quasi = m.qdot(q, vd) + (m.qdot(q + e * qd, v) - m.qdot(q - e * qd, v)) / (2 * e)
        assert np.max(np.abs(qdd_quasi - qdd_lag)) / max(1.0, np.max(np.abs(qdd_lag))) < 1e-8
        # and the quasi-coordinate mass matrix is the Lagrange one transformed: M = Bᵀ M_L B
        B = np.array([m.qdot(q, np.eye(m.nv)[j]) for j in range(m.nv)]).T
        assert np.max(np.abs(B.T @ ML(q) @ B - m.mass_matrix(q))) < 1e-10


# ------------------------------------------------------------------------------------------
# Euler-angle singularity
# ------------------------------------------------------------------------------------------
def _spinner(attitude):
    b = RigidBody3D("sat", 10.0, second_moments=(3.0, 2.0, 1.0))
    a2 = RigidBody3D("tip", 1.0, (0.2, 0.0, 0.0), (0.01, 0.01, 0.01))
    return ChainModel(Chain3D("spinner", (b, a2), (Hinge3D("z", offset=(0.0, 0.0, 0.0)),), attitude=attitude),
                      locked=["theta2_z_dot"])


def test_euler_singularity_gives_timed_error_and_quaternion_passes():
    """A spin about the base y axis (a principal axis of the locked composite) drives the zyx
    pitch through π/2 at t = 1.5 s: the Euler option stops there with a clear, timed
    SingularConfiguration; the quaternion option follows the exact rotation R0 R_y(ω t)."""
    wy = 0.5
    th0 = math.pi / 2 - 0.75
    me = _spinner("euler")
    x = me.x0()
    x[4] = th0
    x[me.nq + 4] = wy
    u = np.zeros(me.nu)
    with pytest.raises(SingularConfiguration) as ei:
        solve_ivp(lambda t, y: me.derivatives(t, y, u), (0, 4), x, method="DOP853", rtol=1e-10, atol=1e-12)
    msg = str(ei.value)
    assert msg.startswith("t = 1.") and "quaternion" in msg and "base" in msg and "singularity" in msg
    assert abs(ei.value.t - 1.5) < 0.1              # the first evaluation past the chart (one step)
    # the chart margin (signed det D) tells where the singularity lies: cos θ2 for zyx
    assert abs(me.base_euler_margin(0.0, x) - math.cos(th0)) < 1e-12
    mq = _spinner("quaternion")
    x = mq.x0()
    R0 = euler_matrix((2, 1, 0), (0.0, th0, 0.0))
    x[3:7] = matrix_to_quat(R0)
    x[mq.nq + 4] = wy
    sol = solve_ivp(lambda t, y: mq.derivatives(t, y, u), (0, 4), x, method="DOP853", rtol=1e-12, atol=1e-13)
    assert sol.success
    R = mq.base_rotation(sol.y[:mq.nq, -1])
    assert np.max(np.abs(R - R0 @ rot(1, wy * 4.0))) < 1e-8


