"""The maneuver scenes' fixed-step plant (issue 14, item 3) against the adaptive integrator it
replaced.

Since issue 14 the maneuver scenes bind the plant's ``method = DOP853-fixed`` with a sub-step
``max_step`` (:mod:`flexrobot.studies.maneuver.scenes`): compiled whole steps instead of
scipy's adaptive DOP853 at rtol 1e-8 (the plant's default, 2,662 steps and 32,345 right-hand
sides for 4 s). Each test runs the shipped scene and the same scene with today's adaptive
settings restored (``plant.method = DOP853``, ``plant.max_step = 0``, the plant's default
tolerances) and holds every metric in metres, and the end-effector path, to 1e-6 m. The
reference is computed here, not pinned: a change of the plant, the kernel or the law moves both
runs alike, a change of the scenes' integrator settings moves only one.
"""

import functools

import numpy as np
import pytest

from flexrobot.runner import run_scene
from flexrobot.studies.maneuver import scenes

pytestmark = pytest.mark.integration

#: the adaptive DOP853 the maneuver scenes ran before issue 14 (rtol 1e-8, atol 1e-10: the
#: plant's defaults; max_step 0 = unlimited)
ADAPTIVE = {"plant.method": "DOP853", "plant.max_step": 0.0}
#: the bound of issue 14 item 3: the speed-up may move the scene metrics by at most 1e-6 m
TOL_M = 1e-6


@functools.lru_cache(maxsize=None)
def _adaptive(name: str):
    """The scene run with the adaptive settings (computed once per scene per session)."""
    return run_scene(name, params=ADAPTIVE)


def _metres(result) -> dict:
    return {k: v for k, v in result.metrics.items() if k.endswith("_m") and isinstance(v, float)}


def _gap(fast, slow) -> dict:
    """|fast - slow| of every metric in m and of the end-effector path (max over the samples)."""
    a, b = _metres(fast), _metres(slow)
    assert a and set(a) == set(b)
    gap = {k: abs(a[k] - b[k]) for k in a}
    assert np.array_equal(fast.time, slow.time)
    for c in ("plant.xe", "plant.ye"):
        gap[c] = float(np.max(np.abs(np.asarray(fast.series[c]) - np.asarray(slow.series[c]))))
    return gap


@pytest.mark.parametrize("name", ["maneuver", "maneuver-tiny-payload", "maneuver-uncontrolled",
                                  "maneuver-stiffened"])
def test_fixed_step_scene_matches_the_adaptive_run_to_1e_6_m(name):
    fast = run_scene(name)
    assert fast.parameters["plant.method"] == scenes.FIXED_METHOD
    slow = _adaptive(name)
    assert slow.parameters["plant.method"] == "DOP853"
    gap = _gap(fast, slow)
    worst = max(gap, key=gap.get)
    assert gap[worst] <= TOL_M, f"{name}: {worst} moved by {gap[worst]:.3g} m (> {TOL_M} m): {gap}"


def test_the_bound_catches_a_too_coarse_sub_step():
    """The 1e-6 m bound is tight enough to fail a coarser choice: one DOP853-fixed step per
    10 ms sample moves the maneuver's tip-deflection peak by ~3e-6 m."""
    coarse = run_scene("maneuver", params={"plant.max_step": 0.01})
    slow = _adaptive("maneuver")
    gap = _gap(coarse, slow)
    assert max(gap.values()) > TOL_M, gap


def test_alpha1_keeps_the_adaptive_integrator_and_its_divergence_time():
    """``alpha1`` diverges; its parameter set restores the adaptive DOP853, so the plant's
    energy guard reports the divergence at the same sample as before (t = 0.22 s; with the
    scenes' 2.5 ms fixed sub-steps it would be 0.20 s)."""
    from flexrobot.errors import StepFailed

    with pytest.raises(StepFailed) as e:
        run_scene("maneuver", parameter_set="alpha1")
    assert e.value.component == "plant" and e.value.t == pytest.approx(0.22, abs=1e-12)
