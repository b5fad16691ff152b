"""``flexrobot sweep``'s PNG panels show the headline metrics (issue 16, sweep): those the scene's
metrics hook (or the study, or ``--metric``) declares, in that order, then ``wall_s``; not the
first six alphabetically."""

from __future__ import annotations

import matplotlib.axes
import pytest

from flexrobot.cli import main
from flexrobot.runner import sweep as sw
from flexrobot.runner.sspwriter import Comp

R = "Real"


def hook_with_headline(result):
    """A metrics hook whose alphabetical first five are not the ones that matter."""
    x = [float(v) for v in result.series["integ.x"]]
    return {"a_count": len(x), "b_first": x[0], "c_mean": sum(x) / len(x), "d_min": min(x), "e_rms": 0.0,
            "peak_x": max(abs(v) for v in x), "x_final": x[-1]}


hook_with_headline.headline = ("x_final", "peak_x", "not_produced")


def hook_without_headline(result):
    """The same metrics, no headline declared."""
    return hook_with_headline(result)


def _scene(scene, function):
    return scene(
        f"panels-{function}", base_step=0.05, stop=0.5,
        components=[Comp("gain", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R}, params={"k": -2.0}),
                    Comp("integ", "resources/integrator.fmu", inputs={"u": R}, outputs={"x": R},
                         params={"x0": 1.0})],
        connections=[("integ", "x", "gain", "u"), ("gain", "y", "integ", "u")],
        metrics={"module": __name__, "function": function, "record": "integ.x"})


@pytest.fixture
def titles(monkeypatch):
    """The panel titles of every figure drawn (``Axes.set_title`` is each panel's metric name)."""
    seen: list[str] = []
    original = matplotlib.axes.Axes.set_title

    def record(self, label, *a, **k):
        seen.append(label)
        return original(self, label, *a, **k)

    monkeypatch.setattr(matplotlib.axes.Axes, "set_title", record)
    return seen


@pytest.mark.parametrize("grid", [["gain.k=-1,-2"], ["gain.k=-1,-2", "integ.x0=1,2"]], ids=["curves", "heat-maps"])
def test_panels_are_the_hooks_headline_then_wall_s(scene, tmp_path, titles, grid):
    folder = _scene(scene, "hook_with_headline")
    argv = ["sweep", str(folder), *[a for g in grid for a in ("--grid", g)], "--workers", "1",
            "--out", str(tmp_path / "o"), "--quiet"]
    assert main(argv) == 0
    assert titles == ["x_final", "peak_x", "wall_s"]  # declared order; 'not_produced' skipped
    assert (tmp_path / "o" / "sweep.png").is_file()


def test_without_a_headline_the_first_five_kept_metrics(scene, tmp_path, titles):
    folder = _scene(scene, "hook_without_headline")
    assert main(["sweep", str(folder), "--grid", "gain.k=-1,-2", "--workers", "1", "--out", str(tmp_path / "o"),
                 "--quiet"]) == 0
    assert titles == ["a_count", "b_first", "c_mean", "d_min", "e_rms", "wall_s"]  # today's fallback


def test_metric_flags_are_the_users_headline(scene, tmp_path, titles):
    folder = _scene(scene, "hook_with_headline")
    assert main(["sweep", str(folder), "--grid", "gain.k=-1,-2", "--metric", "d_min", "--metric", "peak_x",
                 "--workers", "1", "--out", str(tmp_path / "o"), "--quiet"]) == 0
    assert titles == ["d_min", "peak_x", "wall_s"]


def test_a_studys_headline_wins_over_the_hooks(scene, tmp_path, titles, monkeypatch):
    from flexrobot.studies import sweeps

    folder = _scene(scene, "hook_with_headline")
    study = sw_study(scene=str(folder), headline=("c_mean", "x_final"))
    monkeypatch.setitem(sweeps.STUDIES, "panels-test", study)  # the CLI installs the shipped studies
    assert main(["sweep", "--study", "panels-test", "--workers", "1", "--out", str(tmp_path / "o"),
                 "--quiet"]) == 0
    assert titles == ["c_mean", "x_final", "wall_s"]


def sw_study(scene, headline):
    from flexrobot.studies.sweeps import Study

    return Study("panels-test", scene, grid=("gain.k=-1,-2",), headline=headline)


def test_panel_metrics_rules():
    recs = [{"metrics": {"z": 1.0, "a": 2.0, "s": None, "txt": "x"}}, {"metrics": {"z": 3.0, "a": None, "s": None}}]
    assert sw.panel_metrics(recs, headline=("s", "z", "missing", "z")) == ["s", "z", "wall_s"]
    assert sw.panel_metrics(recs) == ["a", "z", "wall_s"]  # numeric only, sorted; 's' is never a number
    assert sw.panel_metrics(recs, metrics=("z", "a", "wall_s")) == ["z", "a", "wall_s"]
    many = [{"metrics": {f"m{i}": float(i) for i in range(12)}}]
    assert len(sw.panel_metrics(many, headline=[f"m{i}" for i in range(12)])) == 9  # 8 + wall_s


# --------------------------------------------------------------------------- the shipped hooks
def test_shipped_hooks_and_studies_declare_what_matters():
    from flexrobot.studies import sweeps
    from flexrobot.studies.docking.metrics import scene_metrics as docking
    from flexrobot.studies.docking3d.metrics import scene_metrics as docking3d
    from flexrobot.studies.maneuver.metrics import maneuver

    want = {"ee_error_max_m", "force_peak_N", "torque_peak_Nm", "tip_deflection_peak_m"}
    assert want <= set(maneuver.headline) and want <= set(sweeps.maneuver_metrics.headline)
    assert {"applied_force_peak_N", "applied_torque_peak_Nm", "peak_tip_deflection_m",
            "settle_time_s.x"} <= set(sweeps.docking_metrics.headline)
    assert "peak_tip_deflection_m" in docking.headline and "peak_tip_uz_m" in docking3d.headline
    for name, study in sweeps.STUDIES.items():  # a study's panels are in its table
        hook = sweeps.maneuver_metrics if study.scene.startswith("maneuver") else sweeps.docking_metrics
        head = study.headline or hook.headline
        assert set(head) <= set(study.metrics), (name, set(head) - set(study.metrics))
        assert len(head) >= 4, name


def test_the_scenes_hook_headline_is_resolved_from_the_scene():
    """The hook a shipped sweep scene names (its flexrobot:Metrics annotation) declares the panels."""
    import re
    import types
    from pathlib import Path

    ssd = (Path(__file__).resolve().parents[2] / "ssp" / "maneuver" / "actuators.ssd").read_text()
    module, function = re.search(r'<flexrobot:Metrics module="([^"]+)" function="([^"]+)"', ssd).groups()
    hook = types.SimpleNamespace(module=module, function=function)
    assert sw.headline_metrics(hook) == ("ee_error_max_m", "ee_error_settling_max_m", "force_peak_N",
                                         "torque_peak_Nm", "tip_deflection_peak_m")
    assert sw.headline_metrics(None) == ()
    assert sw.headline_metrics(types.SimpleNamespace(module="flexrobot.runner.sweep_metrics",
                                                     function="summary")) == ()  # declares none
