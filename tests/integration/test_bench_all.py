"""``flexrobot bench all``: table layout, JSON keys, PNGs, errors measured against a reference,
failing configurations as rows, bad input as exit status 2.

One ``--quick`` run on a 0.1 s stop (a maneuver scene and a docking scene) serves every check.
No timing thresholds: wall times belong to the benchmark output only.
"""

from __future__ import annotations

import json

import pytest

from flexrobot.studies import bench_all
from flexrobot import cli

pytestmark = pytest.mark.integration

SCENES = ("maneuver", "docking-case2")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench_all")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = bench_all.main(["--quick", "--stop", "0.1", "--scenes", ",".join(SCENES), "--out", str(out), "--json"])
    return rc, json.loads(buf.getvalue()), out


def _row(rows, scene, config):
    [r] = [r for r in rows if r["scene"] == scene and r["config"] == config]
    return r


def test_rows_keys_and_files(quick):
    rc, rows, out = quick
    assert rc == 0
    assert [r["scene"] for r in rows] == ["maneuver"] * 4 + ["docking-case2"] * 3
    # each configuration's name is its settings, and each row's outcome is the known one
    expected = {  # (scene, config): (method, rtol, atol, max_step, status, monolithic_status)
        ("maneuver", "DOP853:1e-12"): ("DOP853", 1e-12, 1e-14, 0.0, "ok", "ok"),
        ("maneuver", "DOP853:1e-08"): ("DOP853", 1e-08, 1e-10, 0.0, "ok", "ok"),
        ("maneuver", "RK4:h=1.0e-03"): ("RK4", None, None, 1e-3, "ok", "n/a"),   # solve_ivp has no RK4
        ("maneuver", "RK4:h=T"): ("RK4", None, None, 0.0, "failed", "n/a"),      # unstable: discarded
        ("docking-case2", "DOP853:1e-12"): ("DOP853", 1e-12, 1e-14, 0.0, "ok", "ok"),
        ("docking-case2", "DOP853:1e-08"): ("DOP853", 1e-08, 1e-10, 0.0, "ok", "ok"),
        ("docking-case2", "RK4:h=T"): ("RK4", None, None, 0.0, "ok", "ok"),
    }
    assert [(r["scene"], r["config"]) for r in rows] == list(expected)
    for r in rows:
        assert tuple(r) == bench_all.ROW_KEYS
        assert r["stop_s"] == 0.1 and r["repeats"] == 1
        got = (r["method"], r["rtol"], r["atol"], r["max_step"], r["status"], r["monolithic_status"])
        assert got == expected[(r["scene"], r["config"])], (r["scene"], r["config"])
        assert r["is_reference"] == (r["config"] == "DOP853:1e-12")
    for s in SCENES:
        png = out / f"{s}.png"
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((out / "rows.json").read_text()) == rows
    table = (out / "table.txt").read_text().splitlines()
    assert table[0].startswith("flexrobot bench all --quick --stop 0.1:") and "load average" in table[0]
    assert table[1].split() == ["scene", "config", "method", "rtol", "max_step", "stop[s]", "wall[s]", "cpu[s]",
                                "error", "kind", "mono[s]", "ratio", "model_err", "status", "note"]
    body = table[2:2 + len(rows)]
    head = bench_all._HEAD
    for line, r in zip(body, rows):
        assert line.split()[:2] == [r["scene"], r["config"]]
        assert line[head.index("status"):].startswith(r["status"])
        # the table prints the rows' values: wall time and error, blank where there is none
        wall = line[head.index("stop[s]") + 7:head.index("wall[s]") + 7].strip()
        cpu = line[head.index("wall[s]") + 7:head.index("cpu[s]") + 6].strip()
        err = line[head.index("cpu[s]") + 6:head.index("error") + 5].strip()
        assert wall == ("" if r["wall_s"] is None else f"{r['wall_s']:.3f}")
        assert cpu == ("" if r["cpu_s"] is None else f"{r['cpu_s']:.3f}")
        if r["status"] == "ok":  # the process's CPU time of the same run: positive, measured
            assert r["cpu_s"] > 0.0
        assert err == ("" if r["error"] is None else f"{r['error']:.1e}")
        # no exact reference exists for these scenes: the model-error column says so
        assert r["model_error"] is None and r["model_error_reference"] is None
        assert line[head.index("ratio") + 5:head.index("model_err") + 9].strip() == "-"


def test_errors_are_against_the_reference(quick):
    _, rows, _ = quick
    for s, kind in (("maneuver", "ee_max"), ("docking-case2", "e_whole")):
        ref = _row(rows, s, "DOP853:1e-12")
        assert ref["is_reference"] and ref["status"] == "ok"
        assert ref["error"] == 0.0 and ref["error_kind"] == kind
        tight = _row(rows, s, "DOP853:1e-08")
        assert tight["status"] == "ok" and 0.0 < tight["error"] < 1e-9
    # coarse fixed-step RK4 is measurably worse than DOP853 at rtol 1e-8
    assert _row(rows, "maneuver", "RK4:h=1.0e-03")["error"] > 100 * _row(rows, "maneuver", "DOP853:1e-08")["error"]
    assert _row(rows, "docking-case2", "RK4:h=T")["error"] > 100 * _row(rows, "docking-case2", "DOP853:1e-08")["error"]
    # the monolithic run at the same configuration is the same equations: it lands near the scene
    mono = _row(rows, "maneuver", "DOP853:1e-08")
    assert mono["monolithic_status"] == "ok" and mono["monolithic_error"] < 1e-9
    assert mono["ratio_to_monolithic"] == pytest.approx(mono["wall_s"] / mono["monolithic_wall_s"])
    dock = _row(rows, "docking-case2", "RK4:h=T")
    assert dock["monolithic_status"] == "ok"
    assert dock["monolithic_error"] == pytest.approx(dock["error"], rel=1e-3)
    assert dock["error_whole_run"] == dock["error"] and dock["error_ed"] is not None


def test_failing_configuration_is_a_row(quick):
    _, rows, _ = quick
    r = _row(rows, "maneuver", "RK4:h=T")        # one RK4 step per 10 ms: unstable, the plant discards
    assert r["status"] == "failed" and "fmi2Discard" in r["message"]
    assert r["wall_s"] is None and r["error"] is None and r["ratio_to_monolithic"] is None
    rk = _row(rows, "maneuver", "RK4:h=1.0e-03")  # solve_ivp monolithic has no RK4: blank ratio
    assert rk["monolithic_status"] == "n/a" and rk["ratio_to_monolithic"] is None


@pytest.mark.parametrize("args, field", [
    (["--scenes", "nope"], "--scenes: unknown scene 'nope'"),
    (["--scenes", ","], "--scenes: no scene"),
    (["--stop", "-1"], "--stop: '-1'"),
    (["--stop", "0.0015", "--scenes", "maneuver"], "--stop: 0.0015 s is not a positive multiple"),
    (["--repeats", "0"], "--repeats: 0"),
])
def test_bad_input_exit_2(args, field, capsys, tmp_path):
    assert cli.main(["bench", "all", *args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert field in err
    assert not any(tmp_path.iterdir())
