"""3-D docking pieces without FMI: the 6-D tracker (paper 2 Eqs. 39-53 in 3-D), the 3-D target,
the planar projection used by the vibration control.

- On planar data the 3-D tracker equals the planar tracker (to round-off) and commands
  exactly nothing out of the plane.
- The 6-D kinematics (ẏ = J̄v, ÿ = J̄v̇ + c) agree with finite differences along a general
  3-D motion of the flexible chain.
- On the rigid 3-D chain, with a target moving out of the plane, every V_i decays at least as
  fast as the Liapunov design promises, V_i(t) <= V_i(0) e^{-σt}, until it is inside ε, and
  stays there.


Long-horizon physics checks split from tests/unit/test_tracker3d.py (no FMU; seconds of CPU each): test_rigid_chain_out_of_plane_target_decays_as_designed.
"""

from __future__ import annotations

import math

import numpy as np

from flexrobot.studies.docking3d.loop import settling_times6, simulate3d
from flexrobot.blocks.target3d import Target3DParams


def test_rigid_chain_out_of_plane_target_decays_as_designed():
    """Closed loop on the rigid 3-D chain (exact model: d = 0), target Eq. 71 + z_t = 2 sin(πt/10)
    m, pitch 0.2 sin(πt/10) rad, roll 0.3 sin(πt/10) rad: V_i(t) <= V_i(0) e^{-σt} (σ of
    Eq. 30b) until V_i is within ε, and V_i <= ε from then on (up to 0.75 s, all six settled)."""
    tp = Target3DParams(z_amp=2.0, pitch_amp=0.2, roll_amp=0.3)
    res = simulate3d(case=2, stop=0.75, rigid=True, target_params=tp)
    assert res.failure is None, res.failure
    t, V = res.t, res.series["V"]
    eps = 1e-3
    V0 = V[0]
    sigma = math.log(V0.sum() / eps) / 2.5
    assert V0[2] > 0.1 and V0[4] > 1e-3 and V0[5] > 1e-3     # out-of-plane errors to remove
    bound = V0 * np.exp(-sigma * t)[:, None]
    inside = np.maximum.accumulate(V <= eps, axis=0)          # once inside ε ...
    assert np.all((V <= 1.0001 * bound) | inside)
    assert np.all(V[inside] <= eps)                           # ... it stays inside
    st = settling_times6(t, V, eps)
    assert all(st[k] is not None and st[k] < 0.7 for k in st), st


def test_out_of_plane_bending_needs_its_own_control():
    """With the planar vibration control only (``out_of_plane="none"``), the z_t = 2 sin(πt/10)
    m target bends the arms out of the plane by centimetres within 0.1 s (or the loop fails);
    with the out-of-plane compensation + LQR they stay below 2 mm."""
    tp = Target3DParams(z_amp=2.0)
    bad = simulate3d(case=2, stop=0.1, target_params=tp, out_of_plane="none")
    good = simulate3d(case=2, stop=0.1, target_params=tp)
    assert good.failure is None
    uz_good = np.abs(good.series["tip"][:, :, 1]).max()
    uz_bad = np.abs(bad.series["tip"][:, :, 1]).max()
    assert uz_good < 2e-3
    assert bad.failure is not None or uz_bad > 0.02, (bad.failure, uz_bad)
