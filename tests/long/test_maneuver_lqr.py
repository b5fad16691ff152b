"""Paper 1's first-order control along the nominal: model, gains, poles, feedforward.

Long-horizon physics checks split from tests/unit/test_maneuver_lqr.py (no FMU; seconds of CPU each): test_closed_loop_beats_open_loop, test_feedforward_lowers_elastic_energy_at_tf.
"""

import numpy as np
import pytest

from flexrobot.controllers.maneuver.plan import Maneuver
from flexrobot.controllers.maneuver.lqr_design import design
from flexrobot.studies.maneuver.loop import ee_errors, simulate
from flexrobot.errors import IntegrationFailed
from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset

# paper 1, Table 3 (alpha = 0.1), closed-loop poles in the time-invariant period


@pytest.fixture(scope="module")
def model():
    return RobotModel(preset("lim1992"))


@pytest.fixture(scope="module")
def d01(model):
    return design(model, Maneuver(), alpha=0.1)


def test_feedforward_lowers_elastic_energy_at_tf(model, d01):
    """Elastic (strain + elastic kinetic) energy at t_f = 2.5 s, with and without the
    feedforward. Without it the loop diverges on the full nonlinear plant (README): its energy
    at t_f is then taken as infinite, after checking that the divergence is detected."""
    dn = design(model, Maneuver(), alpha=0.1, feedforward_mode="none")
    N = model.n

    def elastic_energy(d):
        try:
            ts, X, _ = simulate(model, d, t_end=2.5, rtol=1e-7, atol=1e-9, energy_bound=1e3)
        except IntegrationFailed as exc:
            assert exc.t is not None and 0 < exc.t <= 2.5
            return np.inf
        q, qd = X[-1, :N], X[-1, N:]
        qe, qde = np.zeros(N), np.zeros(N)
        qe[6:], qde[6:] = q[6:], qd[6:]
        return 0.5 * qe @ model.K @ qe + 0.5 * qde @ model.mass_matrix(q) @ qde

    with_ff, without = elastic_energy(d01), elastic_energy(dn)
    assert np.isfinite(with_ff) and with_ff < without


def test_closed_loop_beats_open_loop(model, d01):
    man = Maneuver()
    ts, X, _ = simulate(model, d01, t_end=4.0, rtol=1e-7, atol=1e-9)
    e_cl = ee_errors(model, man, ts, X)
    ts, X, _ = simulate(model, d01, t_end=4.0, open_loop=True, rtol=1e-7, atol=1e-9)
    e_ol = ee_errors(model, man, ts, X)
    after = ts >= 2.5
    assert e_cl[after].max() * 10 < e_ol[after].max()
    assert e_cl.max() < 0.05


