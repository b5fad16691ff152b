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
STIFFENED = (("RK4", 2.5e-3, 0.0, None),)
DURATION = 0.3


@pytest.fixture(scope="module")
def torque_json():
    """One bench run on the tiny ladders (linear and stiffened), its JSON."""
    import contextlib
    import io

    buf = io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(buf):
        mp.setattr(bench, "TORQUE_LADDER", LADDER)
        mp.setattr(bench, "TORQUE_STIFFENED_LADDER", STIFFENED)
        mp.setattr(bench, "TORQUE_BENCH_DURATION", DURATION)
        assert bench.main(["--case", "torque", "--json", "--repeats", "1"]) == 0
    return json.loads(buf.getvalue())


def test_torque_json_keys_and_recomputed_errors(torque_json):
    out = torque_json
    assert out["case"] == "torque" and out["duration_s"] == DURATION and out["repeats"] == 1
    assert len(out["loadavg_before"]) == 3 and len(out["loadavg_after"]) == 3
    assert out["reference"]["reference_check_m"] < 1e-8
    assert out["exudyn"]["available"] is False and out["exudyn"]["reason"]
    keys = {"mode", "method", "T", "max_step", "cpu_s_per_sim_s", "ee_error_m", "model", "model_error_m"}
    assert all(keys <= set(r) for r in out["runs"])
    stiff = [r for r in out["runs"] if r["model"] == "stiffened"]
    runs = [r for r in out["runs"] if r["model"] == "linear"]
    assert len(runs) + len(stiff) == len(out["runs"])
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


def test_torque_quick_runs_the_short_ladders(monkeypatch, capsys):
    """--case torque --quick: the short ladders (input_hold first against zero), same keys."""
    seen = {}

    def fake(**kw):
        seen.update(kw)
        return {"case": "torque", "runs": []}

    monkeypatch.setattr(bench, "torque_bench", fake)
    assert bench.main(["--case", "torque", "--quick", "--json", "--repeats", "1"]) == 0
    assert seen["ladder"] == bench.TORQUE_QUICK_LADDER and seen["stiffened_ladder"] == bench.TORQUE_QUICK_STIFFENED_LADDER
    assert set(bench.TORQUE_QUICK_LADDER) < set(bench.TORQUE_LADDER)
    seen.clear()
    assert bench.main(["--case", "torque", "--json", "--repeats", "1"]) == 0
    assert "ladder" not in seen and "stiffened_ladder" not in seen     # the full bench's defaults
    capsys.readouterr()


def test_torque_bench_model_error_column(torque_json):
    """The stiffened plant's rows and the model-error column: recomputed from direct runs
    against the committed exact reference (``flexrobot.studies.exact.references``)."""
    from flexrobot.robot.configs import configuration
    from flexrobot.studies.exact.references import model_error, torque_exact

    exact = torque_exact()
    assert exact is not None, "tests/data/exact/torque_ancf.csv is committed"
    out = torque_json
    assert out["exact"]["path"] == exact["path"] and out["fmu_stiffened"] == bench.TORQUE_FMU_STIFFENED
    assert out["reference"]["reference_check_stiffened_m"] < 1e-8
    stiff = [r for r in out["runs"] if r["model"] == "stiffened"]
    assert [(r["mode"], r["input_hold"]) for r in stiff] == [
        ("inprocess", "zero"), ("inprocess", "exact"), ("fmu", "zero"), ("fmu", "first")]
    assert all(r["failure"] is None and r["model_error_m"] is not None for r in out["runs"])
    method, T, max_step, rtol = STIFFENED[0]
    t = np.arange(1, round(DURATION / T) + 1) * T
    for name, stiffening, fmu in (("linear", "none", bench.TORQUE_FMU),
                                  ("stiffened", "foreshortening", bench.TORQUE_FMU_STIFFENED)):
        model = model_for(*bench.TORQUE_MODEL, stiffening=stiffening)
        from flexrobot import kernel
        assert model.kernel == ("compiled" if kernel.status()["compiled"] else "numpy")   # stiffened too
        q0 = configuration(model, "initial")
        _, _, ee, failure = bench.torque_fmu_run(ensure_built(fmu), model, method, T, max_step, rtol, "zero", DURATION)
        assert failure is None
        [row] = [r for r in out["runs"] if (r["model"], r["mode"], r["input_hold"], r["T"]) == (name, "fmu", "zero", T)]
        assert row["model_error_m"] == pytest.approx(model_error(t, ee, exact, (q0[0], q0[1])), rel=1e-9, abs=1e-15)
        assert 0.0 < row["ee_error_m"] < 1e-3      # RK4 at 2.5 ms, held input (its recomputation: above)
    # the table prints the column
    text = bench.format_torque_table(out)
    assert "model_err_m" in text and "stiffened" in text and exact["path"] in text
    assert f"{stiff[0]['model_error_m']:.2e}" in text
