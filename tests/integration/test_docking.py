"""Paper 2 docking scenes through the built FMUs and the runner (short horizons; the full 5 s
runs are in ``flexrobot report docking`` / ``flexrobot bench docking``)."""

import math

import numpy as np
import pytest

from flexrobot.studies.docking import loop as D
from flexrobot.studies.docking.metrics import as_simresult
from flexrobot.blocks.target import eq71
from flexrobot.controllers.docking.tracker import LiapunovTracker, TrackerParams, rigid_dynamics_from
from flexrobot.errors import StepFailed
from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset
from flexrobot.runner import run_scene

pytestmark = pytest.mark.integration
#: the paper's zero-delay idealization (master-specific; see flexrobot.runner.api.zero_delay)
ZERO_DELAY = ("controller", "plant", "target")


def test_scene_equals_the_monolithic_loop():
    """docking-case2 (FMUs) under the zero-delay override (Gauss-Seidel controller -> plant ->
    target) reproduces the in-process loop of flexrobot.studies.docking.loop to round-off."""
    r = run_scene("docking-case2", stop=0.1, order=ZERO_DELAY)
    s = as_simresult(r)
    m = D.simulate(case=2, stop=0.1)
    k = len(s.t)
    assert k == 100
    np.testing.assert_allclose(s.t, m.t[:k], atol=1e-12)
    assert np.abs(s.series["e"] - m.series["e"][:k]).max() < 1e-9
    assert np.abs(s.series["F"] - m.series["F"][:k]).max() < 1e-3      # forces are O(1e4) N
    # the plant's tip deflections, aligned to the tracker's sample times (row before)
    assert np.abs(s.series["qu"] - m.series["qu"][:k]).max() < 1e-9       # a sample off: ~4e-4 m
    assert r.metrics["peak_elastic_energy_J"] < 100.0


def test_naive_parameter_set_diverges_with_a_timed_error():
    with pytest.raises(StepFailed) as info:
        run_scene("docking-case2", stop=0.05, parameter_set="naive", order=ZERO_DELAY)
    assert info.value.t <= 0.003
    # the vibration control's guard, the plant's energy guard or a non-finite state
    assert any(w in str(info.value) for w in ("diverged", "non-finite", "exceeds the divergence bound"))


def test_target_outside_workspace_is_a_timed_error():
    """x_t = 10 sin(πt/10) leaves the box x <= 0.5 m at t = 0.1594 s."""
    with pytest.raises(StepFailed) as info:
        run_scene("docking-case1", stop=0.3, params={"controller.x_max": 0.5})
    assert info.value.component == "controller"
    assert math.isclose(info.value.t, 0.16, abs_tol=1e-9)
    assert "fmi2Discard" in str(info.value)                  # pythonfmu 0.7 cannot return fmi2Error
    assert "t = 0.16 s" in str(info.value) and "outside the workspace" in str(info.value)
    # the adapter logs it with status fmi2Error
    msg = _adapter_failure({"x_max": 0.5}, 0.16, yt=eq71(0.16)[0])
    assert "t = 0.16 s" in msg and "outside the workspace" in msg


def test_original_law_singularity_is_a_timed_error():
    flex = RobotModel(preset("chen1993"))
    y, yd, _ = eq71(0.0)
    qu = np.array(flex.tip_deflections(flex.q0))         # Eq. 72: the plant starts deflected
    z = LiapunovTracker(TrackerParams(), rigid_dynamics_from(flex), 1e-3).errors(
        flex.q0[:6], np.zeros(6), qu, np.zeros(2), y, yd)[4]
    params = {"controller.law": "original", "controller.w": "constant",
              **{f"controller.w_const[{i + 1}]": float(v) for i, v in enumerate((z[1], -z[0], 0.0, 0.0, 0.0, 0.0))}}
    with pytest.raises(StepFailed) as info:
        run_scene("docking-case1", stop=0.01, params=params)
    assert info.value.component == "controller" and info.value.t == 0.0
    assert "zᵀJw" in str(info.value) and "t = 0 s" in str(info.value)
    msg = _adapter_failure({"law": "original", "w": "constant", "w_const": np.array([z[1], -z[0], 0, 0, 0, 0])},
                           0.0, qr=flex.q0[:6], qu=qu, yt=y, ydt=yd)
    assert "t = 0 s" in msg and "zᵀJw" in msg and "vanishes" in msg


def _adapter_failure(params, t, **inputs):
    """Step the tracker adapter directly (no FMU) once; return its logged error message."""
    from flexrobot.controllers.docking.tracker_fmu import TrackerFmu
    from flexrobot.fmi import instantiate

    s = instantiate(TrackerFmu, TrackerFmu.resolve_constants({}), instance_name="tracker")
    for k, v in params.items():
        if isinstance(v, np.ndarray):
            getattr(s, k)[:] = v
        else:
            setattr(s, k, v)
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    for k, v in inputs.items():
        getattr(s, k)[:] = v
    assert s.do_step(t, 0.001) is False
    return s.log_queue[-1].msg


@pytest.mark.parametrize("case", [1, 2])
def test_modified_tracker_reaches_the_eps_neighbourhood_by_ts(case):
    """Eq. 30: with the modified tracker (and modified vibration control) |z_i| <= sqrt(2 ε)
    by t_s = 2.5 s and to the end of the run (3 s here; the 5 s runs are in the report)."""
    r = D.simulate(case=case, stop=3.0)
    assert r.failure is None
    z = np.abs(r.series["z"])
    after = r.t >= 2.5
    assert np.all(z[after] <= math.sqrt(2 * 1e-3))
    st = D.settling_times(r)
    assert all(st[k]["t"] is not None and st[k]["t"] < 1.0 for k in D.COMPONENTS)   # "less than one second"


def test_bench_docking_reports_errors_against_its_reference(capsys):
    """``flexrobot bench docking`` on a short run: every row measured against the reference,
    the shipped plant within 1e-6 of it, the coarse RK4 plant visibly worse."""
    import json

    from flexrobot.studies.docking.bench import main

    assert main(["--stop", "0.05", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["samples"] == 50 and "load_average_1min" in res
    rows = {r["run"].split(" (")[0]: r for r in res["runs"]}
    shipped = rows["scene, plant DOP853-fixed 1 ms"]
    assert rows["scene, plant DOP853 rtol 1e-6"]["max_e_err_whole_run"] < 1e-6
    assert shipped["max_e_err_whole_run"] < 1e-6 and shipped["max_ed_err_whole_run"] < 1e-6
    assert rows["scene, plant RK4 0.5 ms"]["max_ed_err_whole_run"] > 10 * shipped["max_ed_err_whole_run"]
    assert res["riccati"]["fallbacks"] == 0 and res["riccati"]["max_rel_err_P"] < 1e-7
