"""The CLI: results, bad input (clear message, exit 2, no traceback), pack/validate/scenes."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from flexrobot.cli import main
from flexrobot.runner.sspwriter import Comp, ssv_xml

R = "Real"


def basic(scene, name="basic", **kw):
    return scene(name, base_step=0.1, stop=1.0,
                 components=[Comp("src", "resources/source.fmu", outputs={"y": R}, params={"offset": 2.0}),
                             Comp("gain", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R},
                                  params={"k": 3.0})],
                 connections=[("src", "y", "gain", "u")], **kw)


def cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_clean_error(code, err, *needles, rc=2):
    """One clear line, no traceback, and the exit code of the outcome contract: 2 for bad input
    found before the run (the default), 1 for a run that failed."""
    assert code == rc, err
    assert "Traceback" not in err
    assert err.startswith("flexrobot: error:")
    for n in needles:
        assert n in err, (n, err)


def test_run_writes_csv_and_json(scene, tmp_path, capsys):
    folder = basic(scene)
    out = tmp_path / "out"
    code, stdout, err = cli(capsys, "run", folder, "--out", out, "--json", "--set", "gain.k=5")
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["scene"] == "basic" and summary["steps"] == 10
    assert summary["final"] == {"src.y": 2.0, "gain.y": 10.0}
    assert set(summary) >= {"scene", "wall_s", "steps", "final", "files", "metrics"}
    csv = Path(summary["files"]["csv"])
    lines = csv.read_text().splitlines()
    assert lines[0] == "time,src.y,gain.y"
    assert len(lines) == 12
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 0], np.arange(11) * 0.1, atol=0)
    assert json.loads(Path(summary["files"]["json"]).read_text())["steps"] == 10
    assert not list(out.glob("*.tmp"))


def test_run_default_out_dir_record_and_plot(scene, tmp_path, capsys, monkeypatch):
    folder = basic(scene)
    monkeypatch.chdir(tmp_path)
    code, _, err = cli(capsys, "run", folder, "--quiet", "--record", "gain.*", "--plot", "gain.y")
    assert code == 0, err
    csv = tmp_path / "results" / "basic" / "basic.csv"
    assert csv.read_text().splitlines()[0] == "time,gain.k,gain.u,gain.y"
    assert (tmp_path / "results" / "basic" / "basic.png").stat().st_size > 1000


def test_replace_on_the_cli_changes_the_result(scene, tmp_path, capsys, mock_fmus):
    folder = basic(scene)
    _, a, _ = cli(capsys, "run", folder, "--out", tmp_path / "a", "--json")
    code, b, err = cli(capsys, "run", folder, "--out", tmp_path / "b", "--json",
                       "--replace", f"gain={mock_fmus['neg_gain']}")
    assert code == 0, err
    assert json.loads(a)["final"]["gain.y"] == 6.0
    assert json.loads(b)["final"]["gain.y"] == -6.0


def test_malformed_xml(scene, capsys):
    folder = basic(scene)
    (folder / "SystemStructure.ssd").write_text("<ssd:SystemStructureDescription")
    assert_clean_error(*cli(capsys, "run", folder)[::2], "malformed XML")


def test_schema_violation(scene, capsys):
    folder = basic(scene)
    p = folder / "SystemStructure.ssd"
    p.write_text(p.read_text().replace('kind="input"', 'kind="sideways"'))
    assert_clean_error(*cli(capsys, "run", folder)[::2], "schema violation", "sideways")


def test_missing_fmu(scene, capsys):
    folder = basic(scene)
    (folder / "resources" / "gain.fmu").unlink()
    assert_clean_error(*cli(capsys, "run", folder)[::2], "'gain'", "resources/gain.fmu", "not found")


def test_unknown_variable_and_all_problems_at_once(scene, capsys):
    folder = scene("bad", base_step=0.1, stop=1.0,
                   components=[Comp("src", "resources/source.fmu", outputs={"y": R, "nope": R}),
                               Comp("gain", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R},
                                    params={"kk": 1.0})],
                   connections=[("src", "y", "gain", "u")])
    code, _, err = cli(capsys, "run", folder)
    assert_clean_error(code, err, "connector 'nope'", "unknown variable gain.kk", "2 problem(s)")


def test_type_mismatch(scene, capsys):
    folder = scene("tm", base_step=0.1, stop=1.0,
                   components=[Comp("cnt", "resources/counter.fmu", inputs={"u": R}, outputs={"n": "Integer"}),
                               Comp("gain", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R})],
                   connections=[("gain", "y", "cnt", "u"), ("cnt", "n", "gain", "u")])
    assert_clean_error(*cli(capsys, "run", folder)[::2], "type mismatch", "Integer output to Real input")
    # a connector declared with the wrong type
    folder2 = scene("tm2", base_step=0.1, stop=1.0,
                    components=[Comp("src", "resources/source.fmu", outputs={"y": "Integer"}),
                                Comp("gain", "resources/gain.fmu", inputs={"u": R})],
                    connections=[("src", "y", "gain", "u")])
    assert_clean_error(*cli(capsys, "run", folder2)[::2], "declared Integer but the variable is Real")


def test_two_sources_and_unconnected_input(scene, capsys):
    folder = scene("two", base_step=0.1, stop=1.0,
                   components=[Comp("a", "resources/source.fmu", outputs={"y": R}),
                               Comp("b", "resources/source.fmu", outputs={"y": R}),
                               Comp("g", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R}),
                               Comp("h", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R})],
                   connections=[("a", "y", "g", "u"), ("b", "y", "g", "u"), ("a", "y", "zz", "u")])
    assert_clean_error(*cli(capsys, "run", folder)[::2], "input g.u has two sources",
                       "end element 'zz' does not exist", "input connector h.u is not connected")


def test_set_unknown_variable_and_bad_values(scene, capsys):
    folder = basic(scene)
    assert_clean_error(*cli(capsys, "run", folder, "--set", "gain.gian=2")[::2], "unknown variable gain.gian")
    assert_clean_error(*cli(capsys, "run", folder, "--set", "nobody.k=2")[::2], "no component 'nobody'")
    assert_clean_error(*cli(capsys, "run", folder, "--set", "gain.k=nan")[::2], "not finite")
    assert_clean_error(*cli(capsys, "run", folder, "--set", "gain.k")[::2], "comp.var=value")
    assert_clean_error(*cli(capsys, "run", folder, "--parameter-set", "zz")[::2], "no such parameter set")
    assert_clean_error(*cli(capsys, "run", folder, "--order", "gain,ghost")[::2], "no component 'ghost'")
    assert_clean_error(*cli(capsys, "run", folder, "--step", "0.3")[::2], "not a whole number")


def test_non_finite_parameter_in_ssd(scene, capsys):
    folder = basic(scene)
    p = folder / "SystemStructure.ssd"
    p.write_text(p.read_text().replace('value="3.0"', 'value="INF"'))
    assert_clean_error(*cli(capsys, "run", folder)[::2], "gain.k", "not finite")


def test_fmu_failing_mid_run(scene, tmp_path, capsys):
    folder = scene("fails", base_step=0.1, stop=1.0,
                   components=[Comp("src", "resources/source.fmu", outputs={"y": R}),
                               Comp("bad", "resources/failing.fmu", inputs={"u": R}, outputs={"y": R},
                                    params={"fail_at": 0.5})],
                   connections=[("src", "y", "bad", "u")])
    out = tmp_path / "out"
    (out).mkdir()
    (out / "fails.csv").write_text("time\n0\n")  # a complete-looking result of an earlier run
    code, _, err = cli(capsys, "run", folder, "--out", out)
    # a run failure: exit 1 (not 2, which is bad input found before the run)
    assert_clean_error(code, err, "'bad'", "t = 0.5", "fmi2Discard", "deliberate failure at t=0.5", rc=1)
    assert sorted(p.name for p in out.iterdir()) == ["fails.csv.partial", "fails.json"]
    lines = (out / "fails.csv.partial").read_text().splitlines()
    assert lines[0].startswith("# partial: failed at t = 0.5 s: component 'bad' failed at t = 0.5 s")
    assert lines[1] == "time,src.y,bad.y"
    data = np.loadtxt(out / "fails.csv.partial", delimiter=",", skiprows=2, ndmin=2)
    np.testing.assert_allclose(data[:, 0], np.arange(6) * 0.1, atol=1e-15)  # rows t = 0 .. 0.5 s
    summary = json.loads((out / "fails.json").read_text())
    assert summary["status"] == "failed" and summary["component"] == "bad"
    assert summary["t_fail_s"] == 0.5 and "deliberate failure" in summary["error"]
    assert summary["files"]["partial"] == str(out / "fails.csv.partial")


def test_signature_mismatch(scene, capsys):
    def make(sig_b):
        return scene("sig" + sig_b, base_step=0.1, stop=0.3,
                     components=[Comp("src", "resources/source.fmu", outputs={"y": R}),
                                 Comp("a", "resources/signed.fmu", inputs={"u": R}, outputs={"y": R}),
                                 Comp("b", "resources/signed.fmu", inputs={"u": R}, outputs={"y": R},
                                      params={"model_signature": sig_b})],
                     connections=[("src", "y", "a", "u"), ("a", "y", "b", "u")])
    assert_clean_error(*cli(capsys, "run", make("sig-B"))[::2], "model_signature", "'sig-A'", "'sig-B'")
    assert cli(capsys, "run", make("sig-A"), "--quiet")[0] == 0


def test_archive_with_parent_entries(tmp_path, capsys):
    bad = tmp_path / "evil.ssp"
    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("SystemStructure.ssd", "<x/>")
        zf.writestr("../escape.txt", "boo")
    assert_clean_error(*cli(capsys, "run", bad)[::2], "escapes the target directory")
    assert not (tmp_path.parent / "escape.txt").exists()
    absolute = tmp_path / "abs.ssp"
    with zipfile.ZipFile(absolute, "w") as zf:
        zf.writestr("/etc/flexrobot-test", "boo")
    assert_clean_error(*cli(capsys, "run", absolute)[::2], "absolute path")
    link = tmp_path / "link.ssp"
    with zipfile.ZipFile(link, "w") as zf:
        info = zipfile.ZipInfo("resources/l.fmu")
        info.external_attr = (0o120777 << 16)
        zf.writestr(info, "/etc/passwd")
    assert_clean_error(*cli(capsys, "run", link)[::2], "symbolic link")


def test_empty_archive(tmp_path, capsys):
    empty = tmp_path / "empty.ssp"
    with zipfile.ZipFile(empty, "w"):
        pass
    assert_clean_error(*cli(capsys, "run", empty)[::2], "archive is empty")
    notzip = tmp_path / "junk.ssp"
    notzip.write_text("hello")
    assert_clean_error(*cli(capsys, "run", notzip)[::2], "not a readable .ssp")


def test_unknown_scene_name(capsys):
    assert_clean_error(*cli(capsys, "run", "no-such-scene-xyz")[::2], "no such scene")


def test_pack_and_run_archive(scene, tmp_path, capsys):
    folder = basic(scene)
    (folder / "hi.ssv").write_text(ssv_xml("hi", {"gain.k": 7.0}))
    ssp = tmp_path / "basic.ssp"
    code, _, err = cli(capsys, "pack", folder, "-o", ssp)
    assert code == 0, err
    names = set(zipfile.ZipFile(ssp).namelist())
    assert {"SystemStructure.ssd", "resources/source.fmu", "resources/gain.fmu", "hi.ssv"} <= names
    code, out, err = cli(capsys, "run", ssp, "--json", "--out", tmp_path / "o", "--parameter-set", "hi")
    assert code == 0, err
    assert json.loads(out)["final"]["gain.y"] == 14.0


def test_validate(scene, mock_fmus, capsys):
    folder = basic(scene)
    code, out, _ = cli(capsys, "validate", folder)
    assert code == 0 and "OK" in out
    (folder / "resources" / "gain.fmu").unlink()
    code, out, _ = cli(capsys, "validate", folder)
    assert code == 1 and "not found" in out


def _expected_validation(path) -> list[str]:
    """fmpy's own validation of an FMU: what ``flexrobot validate FMU`` prints before our checks."""
    from fmpy.validation import validate_fmu

    return [str(p) for p in validate_fmu(str(path))]


def test_validate_fmu_prints_every_problem(mock_fmus, tmp_path, capsys):
    gain = mock_fmus["gain"]
    fmpy_problems = _expected_validation(gain)
    code, out, _ = cli(capsys, "validate", gain)
    if fmpy_problems:   # pythonfmu 0.6 leaves ModelStructure/InitialUnknowns empty; fmpy says so
        assert code == 1
        assert out.splitlines() == [f"{gain}: {len(fmpy_problems)} problem(s):"] + [f"  - {p}" for p in fmpy_problems]
    else:
        assert (code, out) == (0, f"{gain}: OK\n")
    # a '.' in a variable name (pythonfmu cannot register it): our check adds exactly one problem
    bad = tmp_path / "dotted.fmu"
    with zipfile.ZipFile(gain) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                assert data.count(b'name="k"') == 1
                data = data.replace(b'name="k"', b'name="k.gain"')
            zout.writestr(item, data)
    code, out, _ = cli(capsys, "validate", bad)
    lines = out.splitlines()
    ours = "  - variable 'k.gain': '.' in FMI names breaks pythonfmu (use q[1] style)"
    assert code == 1 and ours in lines
    assert lines[0] == f"{bad}: {len(_expected_validation(bad)) + 1} problem(s):"


def test_scene_names(scene, tmp_path):
    from flexrobot.runner.scenes import list_scenes

    folder = basic(scene, name="maneuver", description="demo scene")
    basic(scene, name="maneuver", ssd_name="uncontrolled.ssd", description="no control")
    (folder / "alpha1.ssv").write_text(ssv_xml("alpha1", {"gain.k": 1.0}))
    names = {s.name: s for s in list_scenes(tmp_path)}
    assert set(names) == {"maneuver", "maneuver-uncontrolled", "maneuver-alpha1"}
    assert names["maneuver-alpha1"].parameter_set == "alpha1"
    assert names["maneuver-uncontrolled"].ssd.name == "uncontrolled.ssd"
    assert names["maneuver"].description == "demo scene"
    from flexrobot.runner import run_scene
    assert run_scene(names["maneuver-alpha1"]).final["gain.y"] == 2.0


def test_repository_resolver_uses_the_injected_fmu_resolver(scene, mock_fmus, capsys):
    """The runner builds nothing itself: FMUs not beside the SSD come from the application's
    resolver (flexrobot.runner.extensions), here a fake one."""
    import shutil

    from flexrobot.runner.extensions import install

    folder = basic(scene, name="repo")
    shutil.rmtree(folder / "resources")  # as in ssp/<scene>/: no FMUs next to the SSD
    calls = []

    def resolver(source, root):
        name = source.rsplit("/", 1)[-1].removesuffix(".fmu")
        calls.append(name)
        return mock_fmus.get(name)

    old = install(fmu_resolver=resolver)
    try:
        from flexrobot.runner import run_scene
        assert run_scene(folder).final["gain.y"] == 6.0
    finally:
        install(old)
    assert sorted(calls) == ["gain", "source"]
    p = folder / "SystemStructure.ssd"
    p.write_text(p.read_text().replace("resources/gain.fmu", "resources/unknown_thing.fmu"))
    assert_clean_error(*cli(capsys, "run", folder)[::2], "resources/unknown_thing.fmu", "not found")
