"""The ``actuators-nodelay`` variants: the controllers publish when their step starts, so the
variant at actuator tau = 0 is the plain scene (no computational delay), while the
``actuators`` variant (publish at the end) carries one controller sample of delay.

The default suite runs the first 0.5 s of the maneuver; the docking comparison (about a
minute) is ``slow``: ``FLEXROBOT_SLOW=1 python3 -m pytest -m slow tests/integration/test_publish_nodelay.py``.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from flexrobot.runner import run_scene
from flexrobot.studies.maneuver.scenes import ZERO_DELAY as MANEUVER_ZERO_DELAY
from flexrobot.studies.docking.bench import ZERO_DELAY as DOCKING_ZERO_DELAY

pytestmark = pytest.mark.integration
SLOW = pytest.mark.skipif(not os.environ.get("FLEXROBOT_SLOW"), reason="long run: set FLEXROBOT_SLOW=1 (and -m slow)")


def _on_grid(fine, coarse, key):
    """``fine[key]`` at the times of ``coarse`` (both on exact tick grids)."""
    hf = fine.structure.base_step
    idx = np.searchsorted(np.round(fine.time / hf).astype(int), np.round(coarse.time / hf).astype(int))
    assert np.allclose(fine.time[idx], coarse.time, rtol=0, atol=1e-12)
    return np.asarray(fine[key])[idx]


def test_maneuver_nodelay_at_tau0_is_the_plain_scene():
    stop = 0.5
    # the portable scene declares no order (one sample of delay, predicted); the variant keeps
    # the zero-delay order, so the plain scene runs under the same override
    plain = run_scene("maneuver", stop=stop, order=MANEUVER_ZERO_DELAY)
    nodelay = run_scene("maneuver-actuators-nodelay", stop=stop, params={"actuator.tau": "0"})
    # publish at the end (the libcosim default): the same structure is one sample late and
    # diverges (the plant's energy guard stops it at t = 0.415 s)
    delayed = run_scene("maneuver-actuators", stop=0.3, params={"actuator.tau": "0"})
    assert nodelay.structure.component("controller").publish == "start"
    assert nodelay.structure.component("controller").decimation == 10
    for key in ("plant.xe", "plant.ye", "plant.u12", "plant.u23"):
        ref = np.asarray(plain[key])
        # the plant is restarted every 1 ms instead of every 10 ms (DOP853, rtol 1e-8): measured 1e-12 m
        assert np.max(np.abs(_on_grid(nodelay, plain, key) - ref)) < 1e-9, key
    # the commands themselves are the same samples
    np.testing.assert_allclose(_on_grid(nodelay, plain, "controller.M2")[1:], np.asarray(plain["controller.M2"])[1:],
                               rtol=0, atol=1e-6)
    early = plain.time <= 0.3 + 1e-12
    hd = delayed.structure.base_step
    idx = np.round(plain.time[early] / hd).astype(int)
    gap = np.max(np.abs(np.asarray(delayed["plant.u12"])[idx] - np.asarray(plain["plant.u12"])[early]))
    assert gap > 1e-4, gap


#: the same plant settings on both sides (RK4 at 0.25 ms sub-steps, the docking scenes' own)
_DOCKING_PLANT = {"plant.method": "RK4", "plant.max_step": "0.00025"}


def _docking_point(scene, stop):
    """The docking study's point T = 1 ms, tau = 0, modified law: base step 0.5 ms, so the
    tracker and the vibration control are decimated by 2 (at the variant's own 1 ms base step
    they are not decimated and there is no delay to remove)."""
    from flexrobot.runner.api import run_structure
    from flexrobot.runner.sweep import RunSpec, prepare
    from flexrobot.studies.sweeps import expand_docking

    spec = RunSpec(scene, {"study.T": "0.001", "actuator.tau": "0"},
                   {"study.law": "modified", "@stop": repr(stop), **_DOCKING_PLANT},
                   expand=expand_docking)
    structure, algorithm = prepare(spec)
    assert structure.component("tracker").decimation == 2
    return run_structure(structure, algorithm=algorithm, quiet=True)


@pytest.mark.slow
@SLOW
def test_docking_nodelay_at_tau0_is_the_plain_scene():
    from flexrobot.errors import StepFailed

    stop = 0.5
    # the portable scene (one combined controller FMU, no order) under the zero-delay override
    plain = run_scene("docking-case2", stop=stop, params=_DOCKING_PLANT, order=DOCKING_ZERO_DELAY)
    nodelay = _docking_point("docking-case2-actuators-nodelay", stop)
    assert nodelay.structure.component("tracker").publish == "start"
    for key in ("plant.q[1]", "plant.q[2]", "plant.q[4]", "plant.q[7]", "plant.u12", "plant.u23"):
        ref = np.asarray(plain[key])
        # the plant (RK4, 0.25 ms sub-steps) sees the same held inputs, restarted every 0.5 ms
        assert np.max(np.abs(_on_grid(nodelay, plain, key) - ref)) < 1e-6, key
    with pytest.raises(StepFailed):  # with the delay the vibration control diverges at once
        _docking_point("docking-case2-actuators", stop)
