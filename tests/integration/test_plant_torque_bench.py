"""``flexrobot bench plant --case torque`` on a tiny ladder and a short horizon (no timing
assertions): its JSON keys, and errors that direct runs recompute."""

import json

import numpy as np
import pytest

from flexrobot.build import ensure_built
from flexrobot.robot.factories import model_for
from flexrobot.studies import plant_bench as bench

pytestmark = pytest.mark.integration

LADDER = (("RK4", 1e-2, 2.5e-3, None), ("RK4", 2.5e-3, 0.0, None))
DURATION = 0.3


@pytest.fixture()
def tiny(monkeypatch):
    monkeypatch.setattr(bench, "TORQUE_LADDER", LADDER)
    monkeypatch.setattr(bench, "TORQUE_BENCH_DURATION", DURATION)


def test_torque_json_keys_and_recomputed_errors(tiny, capsys):
    assert bench.main(["--case", "torque", "--json", "--repeats", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["case"] == "torque" and out["duration_s"] == DURATION and out["repeats"] == 1
    assert len(out["loadavg_before"]) == 3 and len(out["loadavg_after"]) == 3
    assert out["reference"]["reference_check_m"] < 1e-8
    assert out["exudyn"]["available"] is False and out["exudyn"]["reason"]
    runs = out["runs"]
    keys = {"mode", "method", "T", "max_step", "cpu_s_per_sim_s", "ee_error_m"}
    assert all(keys <= set(r) for r in runs)
    assert [(r["mode"], r["input_hold"], r["method"], r["T"], r["max_step"]) for r in runs] == [
        (mode, hold, m, T, h) for m, T, h, _ in LADDER
        for mode, hold in (("inprocess", "zero"), ("inprocess", "exact"), ("fmu", "zero"), ("fmu", "first"))]
    assert all(r["failure"] is None and r["cpu_s_per_sim_s"] > 0 for r in runs)

    model = model_for(*bench.TORQUE_MODEL)
    path = ensure_built(bench.TORQUE_FMU)
    ref = bench.torque_reference(model, DURATION)
    by = {(r["mode"], r["input_hold"], r["T"]): r for r in runs}
    for method, T, max_step, rtol in LADDER:
        t = np.arange(1, round(DURATION / T) + 1) * T
        for hold in ("zero", "first"):
            _, _, ee, failure = bench.torque_fmu_run(path, model, method, T, max_step, rtol, hold, DURATION)
            assert failure is None
            err = float(np.max(np.hypot(*(ee - ref(t)).T)))
            assert by[("fmu", hold, T)]["ee_error_m"] == pytest.approx(err, rel=1e-9, abs=1e-15)
        _, _, ee_in, _ = bench.torque_inprocess_run(model, method, T, max_step, rtol, DURATION)
        # the same integrator on the same held input: the FMU and the in-process run agree
        _, _, ee_fmu, _ = bench.torque_fmu_run(path, model, method, T, max_step, rtol, "zero", DURATION)
        assert np.max(np.abs(ee_in - ee_fmu)) < 1e-9
        assert by[("inprocess", "zero", T)]["ee_error_m"] == pytest.approx(
            float(np.max(np.hypot(*(ee_in - ref(t)).T))), rel=1e-9, abs=1e-15)
    _, _, ee_ex, _ = bench.torque_inprocess_run(model, "RK4", 2.5e-3, 0.0, None, DURATION, "exact")
    t = np.arange(1, len(ee_ex) + 1) * 2.5e-3
    assert by[("inprocess", "exact", 2.5e-3)]["ee_error_m"] == pytest.approx(
        float(np.max(np.hypot(*(ee_ex - ref(t)).T))), rel=1e-9, abs=1e-15)
    # without the hold error only the integration error is left: far below the held runs'
    assert by[("inprocess", "exact", 2.5e-3)]["ee_error_m"] < 0.1 * by[("inprocess", "zero", 2.5e-3)]["ee_error_m"]
    # the hold error dominates at T = 10 ms: the linear extrapolation must reduce it
    assert by[("fmu", "first", 1e-2)]["ee_error_m"] < 0.5 * by[("fmu", "zero", 1e-2)]["ee_error_m"]


def test_default_bench_keys_stay(monkeypatch, capsys):
    """Without --case the JSON has today's keys (the run itself is tested in test_plant_fmu_bench)."""
    monkeypatch.setattr(bench, "run", lambda **kw: {"rhs_us": {}, "runs": [], "model_us": {},
                                                     "fastest_meeting_target": {}})
    assert bench.main(["--json", "--quick"]) == 0
    assert set(json.loads(capsys.readouterr().out)) == {"rhs_us", "runs", "model_us", "fastest_meeting_target"}
