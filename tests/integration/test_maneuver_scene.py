"""Paper 1's maneuver scenes through the runner and the built FMUs."""

import json

import numpy as np
import pytest

from flexrobot.build import ensure_built
from flexrobot.runner import run_scene
from flexrobot.cli import main

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def runs():
    # maneuver under the paper's zero-delay override (Gauss-Seidel controller -> plant ->
    # generator, delay_compensation = none); maneuver-uncontrolled declares it
    return {"maneuver": run_scene("maneuver", order=("controller", "plant", "generator")),
            "maneuver-uncontrolled": run_scene("maneuver-uncontrolled")}


def test_lqr_final_error_at_least_ten_times_below_uncontrolled(runs):
    lqr, unc = runs["maneuver"].metrics, runs["maneuver-uncontrolled"].metrics
    assert lqr["ee_error_final_m"] * 10 <= unc["ee_error_final_m"]
    # "relatively small during the maneuver and vanish soon after" (paper 1 §8)
    assert lqr["ee_error_maneuver_m"] < 0.05 and lqr["ee_error_final_m"] < 0.02
    s = runs["maneuver"].series
    t = runs["maneuver"].time
    assert np.hypot(s["plant.xe"][-1] - 5.0, s["plant.ye"][-1] - 1.914) < 1e-3 and t[-1] == pytest.approx(4.0)


def test_scene_is_the_monolithic_law(runs):
    """The FMU scene and the monolithic run of the same law agree (sample-and-hold,
    Gauss–Seidel, zero delay)."""
    from flexrobot.controllers.maneuver.plan import Maneuver
    from flexrobot.controllers.maneuver.lqr_design import design
    from flexrobot.studies.maneuver.loop import simulate
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset
    m = RobotModel(preset("lim1992"))
    ts, X, _ = simulate(m, design(m, Maneuver()), t_end=1.0)
    s = runs["maneuver"].series
    for i in (1, 4, 7, 12):
        assert np.allclose(s[f"plant.q[{i}]"][: len(ts)], X[:, i - 1], atol=1e-6)


def test_replace_swaps_the_controller(tmp_path):
    passthrough = ensure_built("maneuver_passthrough_lim1992_n5_quasi-comparison")
    out = tmp_path / "swapped"
    assert main(["run", "maneuver", "--replace", f"controller={passthrough}", "--stop", "1.0",
                 "--json", "--quiet", "--out", str(out)]) == 0
    swapped = json.loads((out / "maneuver.json").read_text())["metrics"]
    base = run_scene("maneuver", stop=1.0).metrics
    # open loop: the arms flex far more and the end-effector misses by far more
    assert swapped["tip_deflection_peak_m"] > 5 * base["tip_deflection_peak_m"]
    assert swapped["ee_error_max_m"] > 5 * base["ee_error_max_m"]


def test_alpha1_parameter_set_applies():
    r = run_scene("maneuver", parameter_set="alpha1", stop=0.05)
    assert r.parameters["controller.alpha"] == 1.0


def test_bad_maneuver_input_is_a_clear_timed_error(capsys):
    # T that does not divide t_f (integer ticks), an unreachable pose
    assert main(["run", "maneuver", "--set", "controller.tf=2.505", "--set", "generator.tf=2.505",
                 "--stop", "0.02", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "must divide t_f" in err and "Traceback" not in err
    assert main(["run", "maneuver", "--set", "generator.xe_f=30", "--set", "controller.xe_f=30",
                 "--stop", "0.02", "--quiet"]) == 2
    assert "unreachable at t = " in capsys.readouterr().err


def test_jacobi_one_sample_delay_destabilizes_the_lqr_without_prediction():
    """Under Jacobi ordering every connection carries one sample of delay: the plant gets the
    command a sample late. The α = 0.1 LQR without its one-step prediction
    (delay_compensation = none) then diverges; the plant reports it with the time (not a
    generator/LQR mismatch). With the default (predict) it meets the figures (test_masters)."""
    from flexrobot.errors import StepFailed
    with pytest.raises(StepFailed) as e:
        run_scene("maneuver", algorithm="jacobi", stop=1.5, params={"controller.delay_compensation": "none"})
    assert e.value.component == "plant" and 0.1 < e.value.t < 1.5
