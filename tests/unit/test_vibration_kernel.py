"""The vibration controller's partition (paper 2, Eqs. 22-24, Appendix B) through the compiled
kernel (``fr_planar_partition``) against the numpy reference (``RobotModel._virtual_batch`` and
``h_qd_jacobian_elastic``), at random rigid states of paper 2's robot."""

from __future__ import annotations

import numpy as np
import pytest

from flexrobot import kernel as K
from flexrobot.controllers.docking import vibration as V
from flexrobot.robot.factories import model_for_docking
from flexrobot.robot.model import RobotModel

needs_kernel = pytest.mark.skipif(K.load() is None, reason=f"compiled kernel unavailable: {K.status()['reason']}")


@pytest.fixture(scope="module")
def models():
    mc = model_for_docking()
    return mc, RobotModel(mc.params, kernel="numpy")


def _states(n, seed=3):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        qr = np.concatenate([rng.normal(0, 0.5, 2), rng.uniform(-np.pi, np.pi, 4)])
        yield qr, rng.normal(0, 0.5, 6), rng.normal(0, 2.0, 6)


@needs_kernel
def test_the_compiled_partition_is_the_numpy_one(models):
    mc, mn = models
    assert mc.kernel == "compiled" and mn.kernel == "numpy"
    for qr, qdr, acc in _states(20):
        pc, pn = V.partition(mc, qr, qdr, acc), V.partition(mn, qr, qdr, acc)
        assert set(pc) == set(pn)
        for k in pn:
            scale = max(np.max(np.abs(pn[k])), 1e-300)
            # K: central differences with s = 1e-3 amplify the summation-order round-off of
            # M q̈ + h (a few ulps of entries up to ~1e3 here) by 1/(2 s) = 500, against a K of
            # order 1e2 (measured up to 1.8e-11 relative); the other blocks are plain sums
            tol = 1e-10 if k in ("Ke", "Kre") else 1e-13
            assert np.max(np.abs(pc[k] - pn[k])) <= tol * scale, (k, np.max(np.abs(pc[k] - pn[k])) / scale)


@needs_kernel
def test_the_compiled_partition_refuses_a_bad_step(models):
    mc, _ = models
    with pytest.raises(ValueError, match="fd_step"):
        mc._kernel.partition(np.zeros(6), np.zeros(6), np.zeros(6), 0.0)


@needs_kernel
def test_the_controller_gives_the_same_command_on_both_paths(models):
    """One sample of the modified scheme (Eqs. 64, 67-68, 61), exact DARE: the piezo moments of
    the two paths agree to round-off."""
    mc, mn = models
    p = V.VibrationParams(riccati="exact")
    rng = np.random.default_rng(7)
    q = np.concatenate([[0.1, -0.2, 0.3, 0.4, -0.5, 0.6], rng.normal(0, 1e-3, mc.n - 6)])
    qd = np.concatenate([[0.05, 0.02, 0.1, -0.2, 0.3, 0.0], rng.normal(0, 1e-2, mc.n - 6)])
    ur = np.array([1.0, -2.0, 0.5, 0.3, -0.1, 0.2])
    out = [V.VibrationController(m, p, 1e-3).step(0.0, q, qd, np.zeros(mc.n), ur, 0.1, -0.2) for m in (mc, mn)]
    tau_c, tau_n = out[0]["tau"], out[1]["tau"]
    assert np.max(np.abs(tau_c - tau_n)) <= 1e-9 * np.max(np.abs(tau_n)), (tau_c, tau_n)
