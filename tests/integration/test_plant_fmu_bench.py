"""The plant benchmark's machinery on a short horizon (no timing assertions)."""

import json

import numpy as np
import pytest

from flexrobot.build import ensure_built
from flexrobot.studies import plant_bench as bench
from flexrobot.robot.factories import model_for

pytestmark = pytest.mark.integration


@pytest.fixture()
def short(monkeypatch):
    monkeypatch.setattr(bench, "DURATION", 0.1)
    monkeypatch.setattr(bench, "VARIANTS", bench.VARIANTS[:1])
    monkeypatch.setattr(bench, "PERIODS", (0.01,))
    monkeypatch.setattr(bench, "QUICK_CONFIGS", (("DOP853", 1e-8, 0.0), ("RK4", None, 0.0)))


def test_fmu_run_against_reference(short):
    m = model_for("lim1992", 5, "quasi-comparison")
    path = ensure_built("plant_lim1992_n5_quasi-comparison")
    ref = bench.reference_ee(m, bench.reference(m), 0.01)
    wall, ee, failure = bench.fmu_run(path, m, "DOP853", 1e-9, 0.0, 0.01)
    assert failure is None and wall > 0
    assert ee.shape == ref.shape and np.max(np.hypot(*(ee - ref).T)) < 1e-7
    # explicit RK4 with one sub-step per 0.01 s is not accurate: the error must show it
    _, ee4, _ = bench.fmu_run(path, m, "RK4", None, 0.0, 0.01)
    assert ee4 is None or np.max(np.hypot(*(ee4 - ref).T)) > 1e-7


def test_bench_json_reports_the_measured_errors(short, capsys):
    """The JSON rows carry the configurations asked for and the errors the runs really have:
    recomputed here from a direct FMU run against the reference, the accurate run under 1e-7 m,
    the one-sub-step RK4 run visibly worse, and the fastest accurate run is the DOP853 one."""
    assert bench.main(["--json", "--quick"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["rhs_us"]) == {"lim1992"} and out["rhs_us"]["lim1992"] > 0
    runs = out["runs"]
    assert [(r["preset"], r["method"], r["rtol"], r["T"], r["sim_s"]) for r in runs] == [
        ("lim1992", "DOP853", 1e-8, 0.01, 0.1), ("lim1992", "RK4", None, 0.01, 0.1)]
    m = model_for("lim1992", 5, "quasi-comparison")
    path = ensure_built("plant_lim1992_n5_quasi-comparison")
    ref = bench.reference_ee(m, bench.reference(m), 0.01)
    dop, rk4 = runs
    _, ee, failure = bench.fmu_run(path, m, "DOP853", 1e-8, 0.0, 0.01)
    assert failure is None and dop["failure"] is None
    assert dop["ee_error_m"] == pytest.approx(float(np.max(np.hypot(*(ee - ref).T))), rel=1e-9, abs=1e-15)
    assert dop["ee_error_m"] < 1e-7
    assert rk4["failure"] is not None or rk4["ee_error_m"] > 1e-7
    assert out["fastest_meeting_target"]["lim1992"]["method"] == "DOP853"


def test_fastest_picks_the_cheapest_accurate_run():
    runs = [
        {"preset": "p", "T": 0.01, "wall_s": 1.0, "ee_error_m": 1e-9},
        {"preset": "p", "T": 0.01, "wall_s": 0.5, "ee_error_m": 1e-5},
        {"preset": "p", "T": 0.01, "wall_s": 0.7, "ee_error_m": 5e-7},
        {"preset": "p", "T": 0.001, "wall_s": 0.1, "ee_error_m": 1e-12},
    ]
    assert bench.fastest(runs)["p"]["wall_s"] == 0.7
