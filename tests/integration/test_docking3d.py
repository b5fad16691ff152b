"""The ``docking-3d`` scene through the built FMUs and the runner, and its adapters.

Default suite (short horizons):
- the planar-target scene reproduces the planar ``docking-case2`` loop
  (:func:`flexrobot.studies.docking.loop.simulate`, equal to the docking-case2 scene to
  round-off) through the onset of the sgn(z)δ switching, in the tracking errors and the tip
  deflections, and commands exactly nothing out of the plane;
- the out-of-plane target (``outofplane.ssv``): the out-of-plane components z, pitch, roll
  are inside ε within 0.05 s and stay there over 0.2 s;
- a target leaving the workspace stops the scene with the component and the time.
(The adapters instantiated directly: tests/adapters/test_docking3d_adapters.py.)

Slow (``FLEXROBOT_SLOW=1 python3 -m pytest -m slow tests/integration/test_docking3d.py``):
the full 5 s runs (planar reproduction over the whole run; out-of-plane target: V_i <= ε after
t_s = 2.5 s for all six components).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from flexrobot.studies.docking import loop as D
from flexrobot.studies.docking3d.metrics import series6
from flexrobot.errors import StepFailed
from flexrobot.runner import run_scene

pytestmark = pytest.mark.integration
SLOW = pytest.mark.skipif(not os.environ.get("FLEXROBOT_SLOW"), reason="long run: set FLEXROBOT_SLOW=1 (and -m slow)")
EPS = 1e-3
#: onset of the sgn(z)δ switching in docking-case2 (README: 0.403 s); the short comparison runs past it
STOP_SHORT = 0.42


def _compare(stop):
    r = run_scene("docking-3d", stop=stop)
    t, s = series6(r)
    ref = D.simulate(case=2, stop=stop)
    n = len(t)
    assert n == int(round(stop / 1e-3))
    np.testing.assert_allclose(t, ref.t[:n], atol=1e-12)
    return t, s, ref, n


def test_planar_target_reproduces_docking_case2():
    """Tracking errors (x, y, yaw = θ) to 1e-9 m or rad and tip deflections u12, u23 to 1e-9 m
    up to 0.42 s, past the switching onset; out of the plane exactly zero (the plant keeps the
    out-of-plane coordinates zero to the bit and sgn(0) = 0)."""
    t, s, ref, n = _compare(STOP_SHORT)
    assert D.force_chattering(ref)["first_s"] is not None              # the window holds the onset
    assert np.abs(s["e"][:, [0, 1, 3]] - ref.series["e"][:n]).max() < 1e-9
    assert np.abs(s["ed"][:, [0, 1, 3]] - ref.series["ed"][:n]).max() < 1e-7
    assert np.abs(s["tip_uy"] - ref.series["qu"][:n]).max() < 1e-9
    assert np.abs(ref.series["qu"]).max() > 0.01                      # the tips do deflect
    assert np.all(s["e"][:, [2, 4, 5]] == 0.0) and np.all(s["tip_uz"] == 0.0)


def test_out_of_plane_target_short():
    """Eq. 71 + z_t = 2 sin(πt/10) m: V_z starts at ½(0.2π)² = 0.197 (ż_t(0) = 0.2π m/s) and is
    inside ε by 0.05 s, as are pitch and roll, to the end of the 0.2 s run; the base pushes
    along z and the arms bend out of the plane, under control."""
    r = run_scene("docking-3d", parameter_set="outofplane", stop=0.2)
    t, s = series6(r)
    V = s["V"]
    assert V[0, 2] == pytest.approx(0.5 * (0.2 * np.pi) ** 2, rel=1e-9)
    late = t >= 0.05
    assert np.all(V[late][:, [2, 4, 5]] <= EPS)
    assert np.abs(np.asarray(r.series["tracker.Fz"], float)).max() > 100.0
    uz = np.abs(s["tip_uz"]).max()
    assert 1e-5 < uz < 0.02


@SLOW
@pytest.mark.slow
def test_planar_target_whole_run():
    """5 s: the tracking errors and tip deflections agree with docking-case2 to 1e-6 m or rad
    over the whole run (the sgn switching from 0.403 s can amplify round-off; the tolerance
    leaves 1e-6 of the 0.06 m error at settling) and the settling times to the sample."""
    t, s, ref, n = _compare(5.0)
    assert np.abs(s["e"][:, [0, 1, 3]] - ref.series["e"][:n]).max() < 1e-6
    assert np.abs(s["tip_uy"] - ref.series["qu"][:n]).max() < 1e-6
    st = D.settling_times(ref)
    from flexrobot.studies.docking3d.loop import settling_times6

    st6 = settling_times6(t, s["V"])
    assert st6["x"] == st["x"]["t"] and st6["y"] == st["y"]["t"] and st6["yaw"] == st["theta"]["t"]


@SLOW
@pytest.mark.slow
@pytest.mark.parametrize("pset", ["outofplane", "outofplane-tilt"])
def test_out_of_plane_target_meets_the_criterion(pset):
    """The tracking criterion of the planar scene: V_i <= ε after t_s = 2.5 s, all 6 components."""
    r = run_scene("docking-3d", parameter_set=pset)
    t, s = series6(r)
    assert t[-1] == pytest.approx(4.999)
    assert np.all(s["V"][t >= 2.5] <= EPS), np.max(s["V"][t >= 2.5], axis=0)
    assert r.metrics["all_settled"]


def test_scene_failure_is_timed():
    """A target leaving the z box stops the scene with the component and the time."""
    with pytest.raises(StepFailed) as info:
        run_scene("docking-3d", parameter_set="outofplane", stop=0.2, params={"tracker.z_max": 0.1})
    # z_t = 2 sin(πt/10) > 0.1 m from t = 0.15923 s: the sample at 0.16 s
    assert info.value.component == "tracker"
    assert info.value.t == pytest.approx(0.16, abs=1e-9)
    assert "outside the workspace" in str(info.value)
