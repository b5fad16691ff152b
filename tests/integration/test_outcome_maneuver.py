"""The outcome contract on the real failing scene: ``maneuver-alpha1`` diverges at t = 0.22 s.

(Under the portable semantics of the shipped scene, with the LQR's one-sample delay
compensation; under the paper's zero-delay override it diverges at 0.24 s, as
``flexrobot report maneuver`` shows.)"""

import json

import numpy as np
import pytest

from flexrobot.cli import main
from flexrobot.runner import outcome

pytestmark = pytest.mark.integration


def test_maneuver_alpha1_fails_with_exit_1_a_partial_csv_and_a_failed_summary(tmp_path, capsys):
    out = tmp_path / "a1"
    code = main(["run", "maneuver-alpha1", "--out", str(out), "--json"])
    stdout, err = capsys.readouterr()
    assert code == 1, err
    obj = json.loads(stdout)
    assert obj["status"] == "failed" and obj["component"] == "plant"
    assert obj["t_fail_s"] == pytest.approx(0.22, abs=1e-12)
    assert sorted(p.name for p in out.iterdir()) == ["maneuver-alpha1.csv.partial", "maneuver-alpha1.json"]
    part = out / "maneuver-alpha1.csv.partial"
    assert part.read_text().splitlines()[0].startswith("# partial: failed at t = 0.22 s: component 'plant'")
    data = np.loadtxt(part, delimiter=",", skiprows=2)
    np.testing.assert_allclose(data[:, 0], np.arange(23) * 0.01, atol=1e-12)  # rows t = 0 .. 0.22 s
    assert np.isfinite(data).all()
    summary = json.loads((out / "maneuver-alpha1.json").read_text())
    assert summary["status"] == "failed" and summary["t_fail_s"] == obj["t_fail_s"]
    assert summary["error"] == obj["error"] and summary["steps_done"] == 22
    assert outcome.read_partial_header(part)["t_fail_s"] == pytest.approx(0.22)


@pytest.mark.parametrize("name", ["maneuver", "docking-case2"])
def test_every_curated_plot_pattern_matches_the_scene(name):
    from flexrobot.runner.api import load_scene, open_scene
    from flexrobot.runner.extensions import current
    from flexrobot.runner.results import check_patterns, plot_patterns

    with open_scene(name) as ref:
        structure = load_scene(ref)
    hook = structure.metrics
    curated = current().metrics_resolver(hook.module, hook.function).plot
    assert plot_patterns(structure, "@default") == curated  # none dropped
    check_patterns(structure, curated, "--plot")


def test_record_adds_exactly_what_the_maneuver_hook_reads_and_the_metrics_are_unchanged(tmp_path, capsys):
    """``--record plant.xe,plant.ye`` (the issue's example): the hook's declared ``reads`` columns
    are added, not every default column, and the metrics equal those of the default selection."""
    from flexrobot.studies.maneuver.metrics import maneuver

    runs = {}
    for label, extra in (("default", []), ("asked", ["--record", "plant.xe,plant.ye"])):
        code = main(["run", "maneuver-uncontrolled", "--stop", "0.5", "--json", "--out", str(tmp_path / label), *extra])
        out = capsys.readouterr().out
        assert code == 0, out
        runs[label] = json.loads(out)
    rec = runs["asked"]["recorded"]
    assert rec["asked"] == ["plant.xe", "plant.ye"]
    need = rec["for_metrics"]
    assert {"plant.u12", "plant.u23", "controller.Fx1", "controller.M8", "plant.q[16]"} <= set(need)
    assert not [c for c in need if c.startswith("generator.")]  # the hook does not read those
    assert runs["asked"]["metrics"] == runs["default"]["metrics"]  # nothing the hook needs is missing
    assert "cond_M_max" in runs["asked"]["metrics"]
    header = (tmp_path / "asked" / "maneuver-uncontrolled.csv").read_text().split("\n", 1)[0].split(",")
    assert header == ["time", "plant.xe", "plant.ye", *need]
    assert all(any(__import__("fnmatch").fnmatchcase(c, p) for p in maneuver.reads.split(",")) for c in need)
