"""The CLI's conventions (issue 16, "The CLI"): help for every command, plain-text help with every
option described, ``python -m flexrobot``, a light ``--help``, "did you mean", one spelling."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from flexrobot.cli import BENCH_TARGETS, REPORT_TARGETS, build_parser, main

COMMANDS = ["run", "scenes", "validate", "pack", "sweep", "modes", "build", "bench", "report"]
TARGETS = [("bench", t) for t in sorted(BENCH_TARGETS)] + [("report", t) for t in sorted(REPORT_TARGETS)]


class _Captured(Exception):
    pass


def target_parser(kind: str, target: str, monkeypatch) -> argparse.ArgumentParser:
    """The argparse parser a bench/report target's main builds (captured at parse_args)."""
    seen = []

    def capture(self, *a, **k):
        seen.append(self)
        raise _Captured

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", capture)
    with pytest.raises(_Captured):
        (BENCH_TARGETS if kind == "bench" else REPORT_TARGETS)[target]([])
    monkeypatch.undo()
    return seen[0]


def all_parsers(monkeypatch):
    top = build_parser()
    out = [("flexrobot", top)]
    for action in top._actions:
        if isinstance(action, argparse._SubParsersAction):
            out += [(f"flexrobot {name}", p) for name, p in action.choices.items()]
    out += [(f"flexrobot {k} {t}", target_parser(k, t, monkeypatch)) for k, t in TARGETS]
    return out


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_prints_its_help(command, capsys):
    assert main([command, "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: flexrobot {command}")


@pytest.mark.parametrize("kind, target", TARGETS)
def test_every_target_prints_its_help(kind, target, capsys):
    assert main([kind, target, "--help"]) == 0
    assert f"usage: flexrobot {kind} {target}" in capsys.readouterr().out


def test_bench_and_report_without_a_target_list_the_targets(capsys):
    assert main(["bench"]) == 2
    out = capsys.readouterr().out
    assert all(t in out for t in BENCH_TARGETS)
    assert main(["report", "manuver"]) == 2
    assert "did you mean 'maneuver'?" in capsys.readouterr().err


def test_help_is_plain_text_and_every_option_is_described(monkeypatch):
    undescribed, markup = [], []
    for name, parser in all_parsers(monkeypatch):
        text = parser.format_help()
        if "``" in text or ":func:`" in text or ":class:`" in text:
            markup.append(name)
        for a in parser._actions:
            if a.option_strings and not (a.help and a.help.strip()) and a.help != argparse.SUPPRESS:
                undescribed.append(f"{name} {'/'.join(a.option_strings)}")
    assert markup == []
    assert undescribed == [], undescribed


def test_python_dash_m_flexrobot():
    r = subprocess.run([sys.executable, "-m", "flexrobot", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("flexrobot "), r.stderr
    r = subprocess.run([sys.executable, "-m", "flexrobot", "run", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "usage: flexrobot run" in r.stdout


HEAVY = ("scipy", "matplotlib", "fmpy", "lxml")


@pytest.mark.parametrize("args", [["--help"], ["--version"], []])
def test_help_and_version_import_nothing_heavy(args):
    code = ("import sys\nfrom flexrobot.cli import main\n"
            "try:\n    rc = main(%r)\nexcept SystemExit as e:\n    rc = e.code\n"
            "print([m for m in %r if m in sys.modules])\n" % (args, HEAVY))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]"


def test_modes_choices_match_the_physics():
    from flexrobot.robot.presets import PRESETS
    from flexrobot.robot.shapes import FAMILIES
    from flexrobot.studies import modes

    assert list(modes.PRESET_NAMES) == list(PRESETS)
    assert list(modes.FAMILY_NAMES) == list(FAMILIES)


def test_mistyped_scene_name_gets_did_you_mean(capsys):
    assert main(["run", "manuver"]) == 2
    err = capsys.readouterr().err
    assert "did you mean 'maneuver'?" in err and "Traceback" not in err


def test_repeats_is_the_one_spelling_and_repeat_an_alias(monkeypatch):
    for kind, target in TARGETS:
        p = target_parser(kind, target, monkeypatch)
        flags = {s for a in p._actions for s in a.option_strings}
        assert "--repeat" not in flags or "--repeats" in flags, (kind, target)
    p = target_parser("bench", "plant", monkeypatch)
    assert p.parse_args(["--repeat", "3"]).repeat == p.parse_args(["--repeats", "3"]).repeat == 3


# ------------------------------------------------------------------ progress, metrics, output
def test_progress_shows_simulated_time_and_redraws_by_time():
    import io
    import time

    from flexrobot.runner.results import Progress

    buf = io.StringIO()
    bar = Progress(400, desc="maneuver", step=0.01, interval=0.05, delay=0.0, file=buf, force=True)
    for k in range(1, 401):
        bar(k)
        if k in (100, 200):
            time.sleep(0.1)  # a redraw is due
    bar.close()
    text = buf.getvalue()
    assert "maneuver: t = 1/4 s simulated" in text or "maneuver: t = 1.01/4 s simulated" in text, text
    assert "t = 2" in text


def test_progress_redraws_within_a_simulated_second():
    """A run shorter than one simulated second still redraws by wall time (the bar's unit is the
    simulated second: a minimum of one unit between clock checks showed nothing until t = 1 s)."""
    import io
    import time

    from flexrobot.runner.results import Progress

    buf = io.StringIO()
    bar = Progress(50, desc="short", step=0.01, interval=0.05, delay=0.0, file=buf, force=True)
    for k in range(1, 51):  # 0.5 s simulated in about 0.5 s of wall time
        time.sleep(0.01)
        bar(k)
    text = buf.getvalue()
    bar.close()
    draws = [t for t in text.split("\r") if "simulated" in t]
    assert len(draws) >= 3, text  # the first draw and at least two redraws before the end
    assert any("t = 0.2" in d or "t = 0.3" in d for d in draws), draws


def test_the_master_reports_progress_every_few_steps(scene, tmp_path, monkeypatch):
    import flexrobot.runner.api as api
    from flexrobot.runner.sspwriter import Comp

    calls = []

    class Recorder:
        def __init__(self, *a, **k):
            pass

        def __call__(self, k):
            calls.append(k)

        def close(self):
            pass

    monkeypatch.setattr(api, "Progress", Recorder)
    folder = scene("p", base_step=0.1, stop=1.0,
                   components=[Comp("src", "resources/source.fmu", outputs={"y": "Real"})])
    api.run_scene(folder)
    assert calls == list(range(1, 11))  # not once per 2000 steps: a 400-step scene showed nothing


def test_stable_is_unknown_when_the_run_is_too_short():
    import numpy as np

    from flexrobot.studies.sweeps import stable_flag

    t = np.linspace(0.0, 1.0, 101)
    rising = t ** 2  # the arm is still driven: energy rises
    assert stable_flag(t, rising, settle_from=2.5) is None  # stopped before the maneuver ended
    assert stable_flag(t[:1], rising[:1]) is None  # one sample
    t4 = np.linspace(0.0, 4.0, 401)
    ringdown = np.where(t4 < 2.5, t4, 2.5 * np.exp(-(t4 - 2.5)))
    assert stable_flag(t4, ringdown, settle_from=2.5) is True
    assert stable_flag(t4, np.exp(t4), settle_from=2.5) is False
    assert stable_flag(t4, np.where(t4 > 3, np.nan, 1.0)) is False


def test_ee_error_final_m_has_a_truthful_name_and_stays_as_an_alias():
    import types

    import numpy as np

    from flexrobot.studies.maneuver.metrics import maneuver, planned

    t = np.arange(401) * 0.01
    fake = types.SimpleNamespace(time=t, series={}, parameters={})
    _, ref = planned(fake, t)
    err = np.where(t >= 2.5, 0.01 * np.exp(-(t - 2.5)), 0.05 * np.sin(t))  # largest just after t_f
    series = {"plant.xe": ref[:, 0] + err, "plant.ye": ref[:, 1], "plant.u12": 0 * t, "plant.u23": 0 * t,
              "controller.Fx1": 0 * t + 1.0, "controller.M1": 0 * t + 2.0}
    m = maneuver(types.SimpleNamespace(time=t, series=series, parameters={}))
    assert m["ee_error_settling_max_m"] == pytest.approx(0.01, rel=1e-12)  # the max over 2.5-4 s
    assert m["ee_error_final_m"] == m["ee_error_settling_max_m"]  # the old key, an alias
    assert m["ee_error_end_m"] == pytest.approx(0.01 * np.exp(-1.5), rel=1e-9)  # the error at t = 4 s


def test_human_output_is_aligned_lines_with_units(scene, tmp_path, capsys):
    from flexrobot.runner.commands import format_metrics

    lines = format_metrics({"ee_error_max_m": 0.0256, "torque_peak_Nm": 14.87, "stable": None,
                            "ok": True, "detail": {"t_settle_s": 1.5}, "ee_error_settling_max_m": None})
    rows = [("ee_error_max_m", "0.0256", " m"), ("torque_peak_Nm", "14.87", " N m"), ("stable", "unknown", ""),
            ("ok", "yes", ""), ("detail.t_settle_s", "1.5", " s"),
            ("ee_error_settling_max_m", "unknown", "")]  # no unit after unknown
    assert lines == [f"  {k:<23}  {v:>7}{u}" for k, v, u in rows]
    assert not any("{" in line for line in lines)  # no dict reprs


def test_plot_pattern_matching_nothing_is_an_error_before_the_run(scene, tmp_path, capsys):
    from flexrobot.runner.sspwriter import Comp

    folder = scene("pl", base_step=0.1, stop=1.0,
                   components=[Comp("src", "resources/source.fmu", outputs={"y": "Real"})])
    out = tmp_path / "o"
    code = main(["run", str(folder), "--out", str(out), "--plot", "src.y,src.why*"])
    err = capsys.readouterr().err
    assert code == 2 and "--plot: 'src.why*'" in err and "matches no variable" in err
    assert not out.exists() or list(out.iterdir()) == []  # nothing ran, nothing written


def test_plot_axes_carry_units_from_the_model_description(tmp_path):
    import types
    import zipfile

    from flexrobot.runner.results import variable_units

    fmu = tmp_path / "x.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", """<fmiModelDescription>
          <ModelVariables>
            <ScalarVariable name="M1" description="command M1: platform torquer [N m] (paper 1, Eq. 19)"><Real/></ScalarVariable>
            <ScalarVariable name="xe" description="end-effector x [m]"><Real/></ScalarVariable>
            <ScalarVariable name="th"><Real unit="rad"/></ScalarVariable>
            <ScalarVariable name="n" description="a count"><Integer/></ScalarVariable>
          </ModelVariables></fmiModelDescription>""")
    comp = types.SimpleNamespace(name="ctrl", fmu=types.SimpleNamespace(path=fmu))
    units = variable_units(types.SimpleNamespace(components=[comp]))
    assert units == {"ctrl.M1": "N m", "ctrl.xe": "m", "ctrl.th": "rad"}


def test_plot_without_pattern_uses_the_scenes_curated_set():
    from flexrobot.studies.docking.metrics import scene_metrics
    from flexrobot.studies.maneuver.metrics import maneuver

    # error (end-effector position / tracking error), effort, tip deflections
    assert maneuver.plot.split(",")[:2] == ["plant.xe", "plant.ye"] and "plant.u12" in maneuver.plot
    assert "controller.M*" in maneuver.plot
    assert "controller.e[[]*" in scene_metrics.plot and "plant.u23" in scene_metrics.plot


def test_sweep_accepts_stop_and_step_like_run(scene, tmp_path, capsys):
    import csv as _csv

    from flexrobot.runner.sspwriter import Comp

    folder = scene("sw", base_step=0.1, stop=1.0,
                   components=[Comp("src", "resources/source.fmu", outputs={"y": "Real"}),
                               Comp("f", "resources/failing.fmu", inputs={"u": "Real"}, outputs={"y": "Real"},
                                    params={"fail_at": 0.75})],
                   connections=[("src", "y", "f", "u")])
    out = tmp_path / "o"
    # stopped at 0.5 s, both points end before fail_at: ok; with the scene's stop (1 s) they fail
    code = main(["sweep", str(folder), "--grid", "src.offset=1,2", "--stop", "0.5", "--step", "0.05",
                 "--workers", "1", "--out", str(out), "--quiet"])
    assert code == 0, capsys.readouterr().err
    with open(out / "sweep.csv") as fh:
        assert [r["status"] for r in _csv.DictReader(fh)] == ["ok", "ok"]
    control = main(["sweep", str(folder), "--grid", "src.offset=1,2", "--workers", "1",
                    "--out", str(tmp_path / "c"), "--quiet"])
    assert control == 1  # the scene's own stop (1 s) passes fail_at: --stop took effect above
    code = main(["sweep", str(folder), "--grid", "@stop=0.5,1", "--stop", "0.5", "--out", str(out / "x")])
    assert code == 2 and "@stop is also swept by --grid" in capsys.readouterr().err


def hook_reads_integ_x(result):
    """A metrics hook (for the --record test): it reads a column the user did not ask for."""
    return {"x_final": float(result.series["integ.x"][-1])}


def test_record_adds_what_the_metrics_need_and_says_which(scene, tmp_path, capsys):
    import json as _json

    from flexrobot.runner.sspwriter import Comp

    folder = scene("rec", base_step=0.05, stop=1.0,
                   components=[Comp("gain", "resources/gain.fmu", inputs={"u": "Real"}, outputs={"y": "Real"},
                                    params={"k": -2.0}),
                               Comp("integ", "resources/integrator.fmu", inputs={"u": "Real"},
                                    outputs={"x": "Real"}, params={"x0": 1.0})],
                   connections=[("integ", "x", "gain", "u"), ("gain", "y", "integ", "u")],
                   metrics={"module": __name__, "function": "hook_reads_integ_x"})
    out = tmp_path / "o"
    code = main(["run", str(folder), "--record", "gain.y", "--out", str(out), "--json"])
    stdout, err = capsys.readouterr()
    assert code == 0, err  # today: MetricsFailed KeyError 'integ.x'
    s = _json.loads(stdout)
    assert s["recorded"] == {"asked": ["gain.y"], "for_metrics": ["integ.x"]}
    assert s["metrics"]["x_final"] == pytest.approx(0.9 ** 20, rel=1e-12)  # explicit Euler
    assert (out / "rec.csv").read_text().splitlines()[0] == "time,gain.y,integ.x"
    code = main(["run", str(folder), "--record", "gain.y", "--out", str(out)])
    assert "1 column(s) asked for by --record and 1 more the metrics hook reads (integ.x)" in capsys.readouterr().out
    assert main(["run", str(folder), "--record", "gain.zz", "--out", str(out)]) == 2
    assert "--record: 'gain.zz'" in capsys.readouterr().err


def test_a_variables_own_name_selects_it_even_with_brackets():
    """``--record plant.q[11]`` means that variable: as a pure fnmatch pattern ``[11]`` is a
    character class, and the error used to say "did you mean 'plant.q[11]'?" to its own name."""
    from types import SimpleNamespace as NS

    from flexrobot.errors import UsageError
    from flexrobot.runner.results import check_patterns, matches

    assert matches("plant.q[11]", "plant.q[11]") and matches("plant.q[11]", "plant.q*")
    assert not matches("plant.q[12]", "plant.q[11]")
    variables = {n: NS(name=n, type="Real") for n in ("q[1]", "q[11]", "q1")}
    structure = NS(name="s", components=[NS(name="plant", fmu=NS(variables=variables))])
    check_patterns(structure, "plant.q[11],plant.q[[]1]", "--record")  # literal name; escaped pattern
    with pytest.raises(UsageError, match=r"'plant.q\[7\]'"):
        check_patterns(structure, "plant.q[7]", "--record")


def test_mistyped_command_option_choice_component_and_variable_get_did_you_mean(scene, capsys):
    """Every name the user types is checked against the known ones, with the nearest offered
    (scene names above; bench/report targets and studies in their own tests)."""
    from flexrobot.runner.sspwriter import Comp

    assert main(["rn", "maneuver"]) == 2
    assert "invalid choice: 'rn'" in (err := capsys.readouterr().err) and "did you mean 'run'?" in err
    folder = scene("names", base_step=0.1, stop=0.2,
                   components=[Comp("gain", "resources/gain.fmu", inputs={"u": "Real"}, outputs={"y": "Real"},
                                    params={"k": 2.0}),
                               Comp("src", "resources/source.fmu", outputs={"y": "Real"})],
                   connections=[("src", "y", "gain", "u")])
    assert main(["run", str(folder), "--algorithm", "jacobbi"]) == 2
    assert "did you mean 'jacobi'?" in capsys.readouterr().err
    assert main(["run", str(folder), "--set", "gian.k=1", "--replace", "scr=x.fmu", "--order", "gain,sorce",
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--set: no component 'gian'; did you mean 'gain'?" in err
    assert "--replace scr=...: no component 'scr'; did you mean 'src'?" in err
    assert "--order: no component 'sorce'; did you mean 'src'?" in err
    assert main(["run", str(folder), "--set", "gain.kk=1", "--quiet"]) == 2
    assert "unknown variable gain.kk (= '1'); did you mean gain.k?" in capsys.readouterr().err
