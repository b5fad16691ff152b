"""The compiled planar kernel (flexrobot.kernel) against the numpy reference model.

Tolerances are issue 14's: M and h within 1e-13 relative to their largest entry; q̈ by its
backward error ‖M q̈ + h + K q − E F‖ ≤ 1e-13 (‖M‖‖q̈‖ + ‖h‖ + ‖K q‖ + ‖E F‖) (M has cond ~1e6:
two correct summation orders give q̈ differing by ~5e-11 relative, so q̈ is not compared
entry by entry); trajectories within 1e-9 m over the torque case and the maneuver's input
history. Under FLEXROBOT_REQUIRE_KERNEL=1 a missing compiled kernel fails these tests instead
of skipping them.


Long-horizon physics checks split from tests/unit/test_kernel.py (no FMU; seconds of CPU each): test_maneuver_input_history_trajectory, test_torque_case_trajectory.
"""

import os

import numpy as np
import pytest

from flexrobot import kernel
from flexrobot.kernel.bench import torque_case
from flexrobot.numerics.integrator import Stepper
from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset

REQUIRED = os.environ.get(kernel.ENV_REQUIRE, "").strip() not in ("", "0")

#: (preset, modes1, modes2, family): both presets, several mode counts and every family


def _pair(params):
    """(numpy reference, compiled) models; skips, or fails when the kernel is required, if the
    compiled kernel is unavailable."""
    st = kernel.status()
    if not st["compiled"]:
        if REQUIRED:
            pytest.fail(f"FLEXROBOT_REQUIRE_KERNEL=1 but the compiled kernel is unavailable: {st['reason']}")
        pytest.skip(f"compiled kernel unavailable: {st['reason']}")
    ref, comp = RobotModel(params, kernel="numpy"), RobotModel(params, kernel="compiled")
    assert ref.kernel == "numpy" and comp.kernel == "compiled"
    return ref, comp


@pytest.mark.parametrize("method, T", [("RK4", 2.5e-3), ("DOP853-fixed", 5e-3)])
def test_torque_case_trajectory(method, T):
    """The torque case (chen1993: from rest at Eq. 72's rigid configuration, M1 = 100 sin(πt)
    N·m for t ≤ 2 s, then 0, 5 s): end-effector within 1e-9 m of the numpy reference."""
    ref, comp = _pair(preset("chen1993"))
    t, Xr, eer = torque_case(ref, method, T)
    _, Xc, eec = torque_case(comp, method, T)
    assert t[-1] == pytest.approx(5.0)
    assert np.max(np.hypot(*(eer - eec).T)) <= 1e-9
    # the case moves the robot: the end-effector travels 0.65 m, the arms deflect
    assert np.ptp(eer, axis=0).max() > 0.5
    assert np.max(np.abs(Xr[:, 6:ref.n])) > 1e-4


def test_maneuver_input_history_trajectory():
    """Paper 1's maneuver (lim1992): the closed loop's plant input history, from the scene's
    design and law run on the compiled model, replayed open-loop on both models with
    DOP853-fixed (2 sub-steps per 10 ms sample): end-effector within 1e-9 m."""
    from flexrobot.controllers.maneuver.plan import Maneuver
    from flexrobot.controllers.maneuver.lqr_design import design
    from flexrobot.studies.maneuver.loop import simulate

    ref, comp = _pair(preset("lim1992"))
    d = design(comp, Maneuver())
    ts, Xs, F = simulate(comp, d, t_end=4.0)
    assert np.max(np.abs(F[:, 0])) > 0.0 and np.max(np.abs(F[:, 2:])) > 0.0    # thrusters and torquers
    T = d.T
    ee = {}
    for m in (ref, comp):
        st = Stepper(m.derivatives, method="DOP853-fixed", max_step=T / 2, whole_step=m.whole_step)
        st.reset(0.0, Xs[0])
        pts = [m.end_effector(Xs[0][:m.n])[:2]]
        for k in range(len(ts) - 1):
            st.t = ts[k]
            x = st.step(T, F[k])
            pts.append(m.end_effector(x[:m.n])[:2])
        ee[m.kernel] = np.array(pts)
    assert np.max(np.hypot(*(ee["numpy"] - ee["compiled"]).T)) <= 1e-9
    # the replay is the maneuver: it follows the closed loop's adaptive run to its accuracy
    ee_s = np.array([comp.end_effector(x[:comp.n])[:2] for x in Xs])
    assert np.max(np.hypot(*(ee["compiled"] - ee_s).T)) < 1e-5
    assert np.ptp(ee_s[:, 0]) > 4.0                                    # 9.757 m -> 5.000 m


