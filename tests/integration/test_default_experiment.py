"""Built discrete FMUs declare ``DefaultExperiment stepSize`` = their period and write the units
their ports declare (issue 13 item 1, partly): fmpy with its defaults then steps a source at its
period, to the stop time."""

from __future__ import annotations

import fmpy
import pytest
from fmpy import read_model_description

from flexrobot.build import ensure_built

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("name,period", [("target_eq71", 1e-3), ("sampler_chen1993", 0.01),
                                         ("tracker_chen1993", 1e-3)])
def test_step_size_is_the_period_and_units_are_written(name, period):
    md = read_model_description(str(ensure_built(name)))
    assert md.defaultExperiment is not None and float(md.defaultExperiment.stepSize) == period
    v = {x.name: x for x in md.modelVariables}
    assert float(v["period_s"].start) == period and v["period_s"].unit == "s"
    assert {u.name for u in md.unitDefinitions} >= {"s"}
    if name == "tracker_chen1993":
        assert v["T"].unit == "s" and v["beta"].unit == "1/s" and v["x_min"].unit == "m"
        assert [v[f"delta[{i}]"].unit for i in (1, 2, 3)] == ["m/s2", "m/s2", "rad/s2"]


@pytest.mark.parametrize("name,rows", [("target_eq71", 1001), ("sampler_chen1993", 101)])
def test_a_source_runs_to_the_stop_time_with_fmpys_defaults(name, rows):
    r = fmpy.simulate_fmu(str(ensure_built(name)))
    assert len(r) == rows and r["time"][-1] == pytest.approx(1.0)


@pytest.mark.parametrize("name", ["actuator_lim1992", "actuator_chen1993"])
def test_an_actuator_declares_its_step_limit_and_runs_with_fmpys_defaults(name):
    """A continuous-time lag refuses steps above tau/10; its DefaultExperiment says so (tau = 0.01 s
    at the start values), and fmpy's default run then reaches the stop time."""
    fmu = str(ensure_built(name))
    md = read_model_description(fmu)
    tau = float({x.name: x for x in md.modelVariables}["tau"].start)
    assert md.defaultExperiment is not None and float(md.defaultExperiment.stepSize) == pytest.approx(tau / 10)
    r = fmpy.simulate_fmu(fmu)
    assert len(r) == round(1.0 / (tau / 10)) + 1 and r["time"][-1] == pytest.approx(1.0)
