"""Paper 1's closed loop with an exact first-order actuator lag and no computational delay,
in one process (no FMI, no runner): the independent reference for the ``maneuver-lag`` study.

At t_k = kT the LQR command u_k = F0 + F1o + G_k(x_k − x0_k) is computed and held; the plant
and the lag τ ẏ + y = u_k (y the force applied to the plant, y(0) = 0) are integrated together
over [t_k, t_{k+1}] by DOP853. Slow (about 10 s per run):
``FLEXROBOT_SLOW=1 python3 -m pytest -m slow tests/unit/test_maneuver_lag.py``.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from scipy.integrate import solve_ivp

SLOW = pytest.mark.skipif(not os.environ.get("FLEXROBOT_SLOW"), reason="long run: set FLEXROBOT_SLOW=1 (and -m slow)")
T = 0.01


@pytest.fixture(scope="module")
def loop():
    from flexrobot.controllers.maneuver.plan import Maneuver
    from flexrobot.controllers.maneuver.lqr_design import design
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset

    model, man = RobotModel(preset("lim1992")), Maneuver()
    return model, man, design(model, man, T)


def ee_error_with_lag(model, man, d, tau, t_end=4.0):
    """|(xe, ye) − planned| at every sample (inf once the energy exceeds 1e6 J)."""
    N = model.n
    x = d.x0[0].copy()
    y = np.zeros(len(model.input_names))
    K = int(round(t_end / T))
    err = np.full(K + 1, np.inf)
    for k in range(K + 1):
        pose, ref = model.end_effector(x[:N]), man.pose(k * T)[0]
        err[k] = np.hypot(pose[0] - ref[0], pose[1] - ref[1])
        if k == K:
            break
        u = d.command(k * T, x)

        def f(t, z, u=u):
            return np.concatenate([model.derivatives(t, z[:2 * N], z[2 * N:]), (u - z[2 * N:]) / tau])

        z = solve_ivp(f, (k * T, (k + 1) * T), np.concatenate([x, y]), method="DOP853", rtol=1e-8,
                      atol=1e-10).y[:, -1]
        x, y = z[:2 * N], z[2 * N:]
        if not (np.all(np.isfinite(x)) and model.energy(x[:N], x[N:]) < 1e6):
            break
    return err


@pytest.mark.slow
@SLOW
def test_lag_of_2ms_is_small_and_5ms_destabilizes(loop):
    model, man, d = loop
    e2 = ee_error_with_lag(model, man, d, 0.002)
    assert e2.max() < 0.027 and e2[-1] < 1e-6        # measured: 25.65 mm, 5.8e-12 m at 4 s
    e5 = ee_error_with_lag(model, man, d, 0.005)
    assert e5[:251].max() < 0.027                    # the maneuver itself looks unchanged ...
    assert not e5[-1] < 0.1                          # ... but the loop rings up: 6.0 m at 4 s (measured)
