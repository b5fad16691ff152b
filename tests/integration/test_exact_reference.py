"""The geometrically exact reference of the torque case (issue 15, item 3).

``tests/data/exact/torque_ancf.csv`` is the converged Exudyn ANCF run written by
``python -m flexrobot.studies.exact.make_reference`` (its header records the study). Here:

* a coarse Exudyn run (8 elements per arm, h = 5 ms) is compared with the committed
  reference, to guard the model (geometry, loads, frames) at a small CPU cost;
* the paper's planar plant with the foreshortening option, integrated in process, is held
  within 1 mm (end-effector) and 3 mm (tip deflections) of the reference over 0–5 s, where
  the paper's linear model is ~9.7 mm and ~16 mm off (the test checks that too, so that it
  sees the option's effect).
"""

import pathlib

import numpy as np
import pytest

from flexrobot.studies.exact.make_reference import load_reference, max_diff
from flexrobot.studies.exact.torque_case import simulate_plant_torque_case

REF = pathlib.Path(__file__).resolve().parents[1] / "data" / "exact" / "torque_ancf.csv"

try:
    import exudyn  # noqa: F401
    HAVE_EXUDYN = True
except ImportError:
    HAVE_EXUDYN = False


@pytest.fixture(scope="module")
def reference():
    return load_reference(REF)


def test_reference_file_starts_at_the_issue_geometry(reference):
    """With the base at the origin the end-effector starts at (2.120483, 23.889242) m."""
    assert reference["t"][0] == 0.0 and reference["t"][-1] == pytest.approx(5.0)
    assert reference["ee_x"][0] == pytest.approx(2.120483, abs=1e-6)
    assert reference["ee_y"][0] == pytest.approx(23.889242, abs=1e-6)


@pytest.mark.skipif(not HAVE_EXUDYN, reason="exudyn is not importable (pip install 'flexrobot[test]')")
def test_coarse_exudyn_run_reproduces_the_committed_reference(reference):
    """8 elements per arm, h = 5 ms (CPU ~5 s): the end-effector within 0.5 mm and the tip
    deflections within 5 mm of the converged run (the convergence study in the CSV header
    puts the coarse model's own error there); a wrong load, frame or mass is centimetres off."""
    from flexrobot.studies.exact.exudyn_planar import EE_START, simulate_torque_case
    r = simulate_torque_case(n_el=8, h=5e-3, stop=5.0, sample=0.01)
    assert (r["ee_x"][0], r["ee_y"][0]) == pytest.approx(EE_START, abs=1e-6)
    d = max_diff(r, reference)
    print("coarse Exudyn vs reference [mm]:", {k: round(v * 1e3, 4) for k, v in d.items()})
    assert d["ee"] < 0.5e-3
    assert d["u12"] < 5e-3 and d["u23"] < 5e-3


def test_stiffened_plant_against_the_exact_reference(reference):
    """The foreshortening model with 7 interleaved functions per arm: end-effector within
    1 mm, tips within 3 mm over 0–5 s (measured 0.21 mm, 1.8 mm, 1.2 mm). With the preset's 5
    functions the end-effector is as close (0.22 mm) but the tips are 3.7 mm and 2.2 mm off:
    the remaining tip error is mostly the modal truncation (it halves from 5 to 7 functions)."""
    t = reference["t"]
    stf = simulate_plant_torque_case(t, "foreshortening", modes=7, rtol=1e-8, atol=1e-10)
    d = max_diff(stf, reference)
    print("stiffened plant vs reference [mm]:", {k: round(v * 1e3, 4) for k, v in d.items()})
    assert d["ee"] < 1e-3
    assert d["u12"] < 3e-3 and d["u23"] < 3e-3
    # the shortening itself: the reference's a12 is foreshortening plus axial strain (EA 1e9)
    assert np.max(np.abs(stf["a12"] - reference["a12"])) < 0.2 * np.max(np.abs(reference["a12"]))


@pytest.mark.slow
def test_linear_plant_misses_the_reference_by_about_a_centimetre(reference):
    t = reference["t"]
    lin = simulate_plant_torque_case(t, "none", rtol=1e-8, atol=1e-10)
    d = max_diff(lin, reference)
    print("linear plant vs reference [mm]:", {k: round(v * 1e3, 4) for k, v in d.items()})
    assert 5e-3 < d["ee"] < 20e-3
