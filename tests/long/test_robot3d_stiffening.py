"""Geometric stiffening (stiffening="foreshortening") and prescribed motion in the 3-D chain
(flexrobot.robot3d): the default stays the paper's model bit for bit; Southwell's spin
stiffening of a spinning cantilever, with a tolerance derived from Temple's inequality; the
spin-up of Kane, Ryan & Banerjee (1987) stays bounded with the option and diverges without it;
free flight with the option on conserves energy and momentum; the prescribed-motion reaction.

Long-horizon physics checks split from tests/unit/test_robot3d_stiffening.py (no FMU; seconds of CPU each): test_free_floating_stiffened_chain_conserves_energy_and_momentum, test_prescribed_motion_reaction_and_power, test_spin_up_linear_model_diverges_and_stiffened_model_stays_bounded.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys

import numpy as np
from scipy.integrate import simpson, solve_ivp

from flexrobot.robot3d.model import ChainModel
from flexrobot.robot3d.prescribed import SpinUp
from flexrobot.robot3d.spec import Chain3D, FlexibleBody3D, Hinge3D, RigidBody3D

BASE_LOCK = ["Vx", "Vy", "Vz", "wx", "wy", "wz"]
#: the spin-up case (Kane, Ryan & Banerjee 1987)
L, MU, EI = 10.0, 1.2, 14000.0


def _spinner(stiffening, profile, n=5, nz=None, L=L, mu=MU, EI=EI):
    """A cantilever on a hub of zero radius: base locked, a "z" hinge at the base origin
    driven along ``profile``, Euler–Bernoulli beam (no rotatory inertia), clamped-free functions."""
    beam = FlexibleBody3D("beam", L, mu, EI, EI, modes_y=n, modes_z=n if nz is None else nz, family="clamped-free",
                          stiffening=stiffening)
    ch = Chain3D("spinner", (RigidBody3D("hub", 1.0, second_moments=(1.0, 1.0, 1.0)), beam), (Hinge3D("z"),))
    return ChainModel(ch, locked=BASE_LOCK, prescribed={"theta2_z_dot": profile})


# ------------------------------------------------------------------------------------------
# the default is the paper's model, bit for bit
# ------------------------------------------------------------------------------------------


# ------------------------------------------------------------------------------------------
# Southwell: ω² = ω₀² + κΩ² out of the plane of rotation, ω₀² + (κ − 1)Ω² in it
# ------------------------------------------------------------------------------------------


# ------------------------------------------------------------------------------------------
# spin-up (Kane, Ryan & Banerjee 1987): bounded with the option, unbounded without
# ------------------------------------------------------------------------------------------
def test_spin_up_linear_model_diverges_and_stiffened_model_stays_bounded():
    """Ω_s = 6 rad/s > ω₀ = 3.516√(EI/ρAL⁴) = 3.80 rad/s: the linear model's in-plane
    ω² = ω₀² − Ω² turns negative and its tip deflection passes L/2 before 20 s; the stiffened one
    peaks near 0.55 m and has settled to within 2 cm after the spin-up."""
    w0 = 1.875104068711961**2 * math.sqrt(EI / (MU * L**4))
    assert abs(w0 - 3.80) < 0.005
    prof = SpinUp(6.0, 15.0)
    u = None
    lin = _spinner("none", prof, n=2, nz=0)
    u = np.zeros(lin.nu)
    iy = lin.eq[1]
    tipmap = lin._tip[1][0]

    def escape(t, x):
        return abs(tipmap @ x[iy]) - 0.5 * L
    escape.terminal = True
    s = solve_ivp(lambda t, x: lin.derivatives(t, x, u), (0, 20), lin.impose(0, lin.x0()), method="DOP853",
                  rtol=1e-7, atol=1e-9, events=escape)
    assert s.status == 1 and s.t_events[0].size == 1 and s.t_events[0][0] < 20.0
    st = _spinner("foreshortening", prof, n=2, nz=0)
    ts = np.linspace(0, 18, 181)
    s = solve_ivp(lambda t, x: st.derivatives(t, x, u), (0, 18), st.impose(0, st.x0()), method="DOP853",
                  rtol=1e-7, atol=1e-9, t_eval=ts)
    assert s.success
    tip = np.array([st.tip_deflections(s.y[:st.nq, k])[0, 0] for k in range(len(ts))])
    assert 0.5 < np.max(np.abs(tip)) < 0.6
    assert np.max(np.abs(tip[ts >= 16.0])) < 0.02


def test_prescribed_motion_reaction_and_power():
    """Prescribed spin-up of a stiffened beam: the drive's reaction torque τ does the work,
    E(t) − E(0) = ∫ τ θ̇ dt, and it is the rate of the angular momentum about the hub axis,
    H_z(t) − H_z(0) = ∫ τ dt (base locked at the origin: no other moment about z). Integrals by
    Simpson's rule on a 5 ms grid."""
    prof = SpinUp(6.0, 15.0)
    m = _spinner("foreshortening", prof, n=3, nz=1)
    u = np.zeros(m.nu)
    ts = np.linspace(0.0, 2.5, 501)
    s = solve_ivp(lambda t, x: m.derivatives(t, x, u), (0, 2.5), m.impose(0, m.x0()), method="DOP853",
                  rtol=1e-10, atol=1e-12, t_eval=ts)
    assert s.success
    tau, power, E, Hz = [], [], [], []
    for k, t in enumerate(ts):
        x = m.impose(t, s.y[:, k])
        q, v = x[:m.nq], x[m.nq:]
        tau.append(m.reaction(t, x, u)[0])
        power.append(tau[-1] * prof(t)[1])
        E.append(m.energy(q, v))
        Hz.append(m.momentum(q, v)[1][2])
    E, Hz = np.array(E), np.array(Hz)
    assert abs(E[-1] - E[0] - simpson(power, x=ts)) < 1e-6 * E[-1]
    assert abs(Hz[-1] - Hz[0] - simpson(tau, x=ts)) < 1e-6 * abs(Hz[-1])
    # the prescribed state entries follow the profile exactly
    assert abs(m.impose(2.0, s.y[:, 400])[m.hq[0]][0] - prof(2.0)[0]) == 0.0
    # rigid check: a rigid arm (inertia about the hinge J) needs τ = J θ̈
    arm = RigidBody3D("arm", 3.0, (0.7, 0.0, 0.0), (0.2, 0.1, 0.05))
    ch = Chain3D("rigid", (RigidBody3D("hub", 1.0, second_moments=(1, 1, 1)), arm), (Hinge3D("z"),))
    mr = ChainModel(ch, locked=BASE_LOCK, prescribed={"theta2_z_dot": prof})
    J = 3.0 * 0.7**2 + 0.2 + 0.1
    for t in (1.0, 7.5, 16.0):
        assert abs(mr.reaction(t, mr.x0(), np.zeros(mr.nu))[0] - J * prof(t)[2]) < 1e-12 * max(1.0, J)


# ------------------------------------------------------------------------------------------
# free flight with the option on
# ------------------------------------------------------------------------------------------
def test_free_floating_stiffened_chain_conserves_energy_and_momentum():
    """The tumbler of test_robot3d (quaternion base, 3-rotation quasi-velocity shoulder, 2-rotation
    elbow, torsion) with both arms foreshortened, deflections ~0.1 m: energy and linear
    and angular momentum to 1e-9 relative over 4 s (the same case over 10 s, run once by hand,
    stayed below 3e-12); the shortening is visibly non-zero."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    try:
        from test_robot3d import _tumbler, _tumbler_state
    finally:
        sys.path.pop(0)
    ch = _tumbler()
    bodies = tuple(dataclasses.replace(b, stiffening="foreshortening") if isinstance(b, FlexibleBody3D) else b
                   for b in ch.bodies)
    m = ChainModel(dataclasses.replace(ch, bodies=bodies))
    q, v = _tumbler_state(m)
    for s in m.eq.values():
        q[s] *= 20.0
    v[3:6] *= 5.0
    u = np.zeros(m.nu)
    sol = solve_ivp(lambda t, x: m.derivatives(t, x, u), (0, 4), np.concatenate([q, v]), method="DOP853",
                    rtol=1e-11, atol=1e-12, t_eval=np.linspace(0, 4, 5))
    assert sol.success
    E0 = m.energy(q, v)
    p0, H0 = m.momentum(q, v)
    assert np.max(np.abs(m.shortening(q))) > 1e-3
    for k in range(sol.y.shape[1]):
        qk, vk = sol.y[:m.nq, k], sol.y[m.nq:, k]
        assert abs(m.energy(qk, vk) - E0) / E0 < 1e-9
        p, H = m.momentum(qk, vk)
        assert np.linalg.norm(p - p0) / np.linalg.norm(p0) < 1e-9
        assert np.linalg.norm(H - H0) / np.linalg.norm(H0) < 1e-9
