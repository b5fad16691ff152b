"""``flexrobot bench budget``: every FMI call of every component is counted and its CPU charged
to that component (mock FMUs on an exact time grid; no timing is asserted, only where the time
goes and how often each call is made)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flexrobot.runner.sspwriter import Comp

R = "Real"

BUSY_SRC = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class FlexrobotMockBusy(Fmi2Slave):
    """y = u + 1 after ``work`` iterations of arithmetic per step (CPU, not sleep)."""

    description = "busy pass-through"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.work = 20000.0
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("work", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        s = 0.0
        for i in range(int(self.work)):
            s += i * 1e-9
        self.y = self.u + 1.0 + 0.0 * s
        return True
'''


@pytest.fixture(scope="module")
def busy_fmu(tmp_path_factory) -> Path:
    from pythonfmu.builder import FmuBuilder

    from flexrobot.build import replace_export_library

    d = tmp_path_factory.mktemp("busy")
    (d / "flexrobot_mock_busy.py").write_text(BUSY_SRC)
    fmu = Path(FmuBuilder.build_FMU(d / "flexrobot_mock_busy.py", dest=d))
    replace_export_library(fmu)  # flexrobot's export library, as every built FMU carries
    return fmu


@pytest.fixture
def busy_scene(tmp_path, mock_fmus, busy_fmu):
    from flexrobot.runner.sspwriter import write_scene

    folder = tmp_path / "busy"
    write_scene(folder, "busy", fmus={"resources/source.fmu": mock_fmus["source"], "resources/busy.fmu": busy_fmu},
                base_step=0.01, stop=0.5,
                components=[Comp("src", "resources/source.fmu", outputs={"y": R}),
                            Comp("busy", "resources/busy.fmu", inputs={"u": R}, outputs={"y": R})],
                connections=[("src", "y", "busy", "u")])
    return folder


def test_every_call_is_counted_and_charged_to_its_component(busy_scene):
    from flexrobot.runner.budget import measure

    b = measure(busy_scene)
    assert b["samples"] == 50 and b["simulated_s"] == pytest.approx(0.5)
    src, busy = b["components"]["src"], b["components"]["busy"]
    assert src["do_step"]["calls"] == busy["do_step"]["calls"] == 50
    assert busy["set"]["calls"] == 50 and src["set"]["calls"] == 0      # src has no inputs
    assert src["get"]["calls"] == busy["get"]["calls"] == 51              # the initial outputs, then each step
    # the busy FMU's Python loop runs inside fmi2DoStep: its CPU is charged there
    assert busy["do_step"]["cpu_s"] > 10 * max(src["do_step"]["cpu_s"], 1e-6)
    assert busy["total"]["cpu_s"] == pytest.approx(sum(busy[k]["cpu_s"] for k in ("do_step", "set", "get")))
    assert b["startup_cpu_s"] > 0.0 and b["teardown_cpu_s"] >= 0.0
    parts = b["startup_cpu_s"] + b["teardown_cpu_s"] + b["master_cpu_s"] + src["total"]["cpu_s"] + busy["total"]["cpu_s"]
    assert parts == pytest.approx(b["cpu_s"], abs=0.05)  # the budget adds up (scene parsing aside)


def test_stop_and_parameters_reach_the_run(busy_scene):
    from flexrobot.runner.budget import measure

    light = measure(busy_scene, stop=0.2, params={"busy.work": 1.0})
    assert light["samples"] == 20 and light["components"]["busy"]["do_step"]["calls"] == 20


def test_the_cli_prints_a_table_and_json(busy_scene, capsys):
    from flexrobot.runner.budget import main

    assert main([str(busy_scene), "--stop", "0.1"]) == 0
    out = capsys.readouterr().out
    assert "busy" in out and "doStep µs" in out and "load average" in out and "start-up" in out
    assert main([str(busy_scene), "--stop", "0.1", "--repeats", "2", "--json", "--set", "busy.work=10"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["repeats"] == 2 and d["samples"] == 10 and len(d["load_average"]) == 3
    assert d["components"]["busy"]["do_step"]["calls"] == 10
