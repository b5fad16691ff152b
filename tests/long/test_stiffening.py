"""The foreshortening option of the planar plant (issue 15, item 1): its kinematics, M and h
against an independent point-mass model, and the paper's model left unchanged.

Conservation with the option on is in test_dynamics.py (test_free_floating_conservation_10s);
the comparison with the geometrically exact Exudyn reference in
tests/integration/test_exact_reference.py.

Long-horizon physics checks split from tests/unit/test_stiffening.py (no FMU; seconds of CPU each): test_mass_matrix_and_h_match_an_independent_point_mass_model.
"""


import numpy as np
import pytest

from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset

from _stiffening_oracle import mass_points as _mass_points, state as _state

PRESETS = ["lim1992", "chen1993"]


@pytest.mark.parametrize("name", PRESETS)
def test_mass_matrix_and_h_match_an_independent_point_mass_model(name):
    """M = Σ m JᵀJ and h = Σ m Jᵀ(J̇q̇) of the point masses, J by central differences
    (error ~1e-10 relative) and J̇q̇ by a second difference (error ~e² ≈ 1e-8): the tolerances.
    The paper's model differs from the same reference by 1e-2 … 4e-4 (M) and 20 % (h) here,
    so the test sees the shortening terms."""
    model = RobotModel(preset(name, modes=3), stiffening="foreshortening")
    q, qd = _state(model, 3)
    N = model.n
    eps, e2 = 1e-6, 1e-4
    P0, m, _ = _mass_points(model, q)
    J = np.empty((len(m), 2, N))
    for j in range(N):
        e = np.zeros(N)
        e[j] = eps
        J[:, :, j] = (_mass_points(model, q + e)[0] - _mass_points(model, q - e)[0]) / (2 * eps)
    acc = (_mass_points(model, q + e2 * qd)[0] - 2 * P0 + _mass_points(model, q - e2 * qd)[0]) / e2**2
    Mr = np.einsum("p,pin,pim->nm", m, J, J)
    hr = np.einsum("p,pin,pi->n", m, J, acc)
    M, h = model.mass_and_h(q, qd)
    assert np.max(np.abs(M - Mr)) < 1e-8 * np.max(np.abs(Mr))
    assert np.max(np.abs(h - hr)) < 1e-6 * np.max(np.abs(hr))
    # the same assembly through the batch and the single-state paths
    Mb, hb = model.mass_and_h_batch(q[None], qd[None])
    assert np.allclose(Mb[0], M, rtol=0, atol=1e-12 * np.abs(M).max())
    assert np.allclose(hb[0], h, rtol=0, atol=1e-12 * np.abs(h).max())


