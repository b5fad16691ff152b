"""flexrobot sweep on mock scenes: grid checks, CSV, resume, failures, process pool vs Dask."""

from __future__ import annotations

import csv
import json

import pytest

from flexrobot.errors import InvalidSystemStructure
from flexrobot.runner import sweep as sw
from flexrobot.cli import main
from flexrobot.runner.sspwriter import Comp

R = "Real"
METRICS = "flexrobot.runner.sweep_metrics"


@pytest.fixture
def loop_scene(scene):
    """integrator.x -> gain(k) -> integrator.u, with a metrics hook (final and max |x|)."""
    return scene(
        "loop", base_step=0.05, stop=1.0,
        components=[Comp("gain", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R}, params={"k": -2.0}),
                    Comp("integ", "resources/integrator.fmu", inputs={"u": R}, outputs={"x": R},
                         params={"x0": 1.0})],
        connections=[("integ", "x", "gain", "u"), ("gain", "y", "integ", "u")],
        metrics={"module": METRICS, "function": "summary", "record": "integ.x"})


@pytest.fixture
def failing_scene(scene):
    return scene(
        "fails", base_step=0.1, stop=1.0,
        components=[Comp("src", "resources/source.fmu", outputs={"y": R}, params={"slope": 1.0}),
                    Comp("f", "resources/failing.fmu", inputs={"u": R}, outputs={"y": R}, params={"fail_at": 0.5})],
        connections=[("src", "y", "f", "u")])


def rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_metrics_hook_values():
    """``sweep_metrics.summary``: final value, peak |s| and RMS of every recorded series."""
    import importlib
    import math
    from types import SimpleNamespace

    summary = getattr(importlib.import_module(METRICS), "summary")
    result = SimpleNamespace(series={"b.y": [1.0, -3.0, 2.0], "a.x": [0.5], "c.n": []})
    assert summary(result) == {
        "a.x:final": 0.5, "a.x:max_abs": 0.5, "a.x:rms": 0.5,
        "b.y:final": 2.0, "b.y:max_abs": 3.0, "b.y:rms": math.sqrt(14.0 / 3.0),
    }


# ------------------------------------------------------------------ bad input, before any run
@pytest.mark.parametrize("items, needle", [
    ([], "empty grid"),
    (["gain.k="], "empty list"),
    (["gain.k=1,abc"], "not a number"),
    (["gain.k=1,nan"], "not finite"),
    (["gaink=1"], "expected comp.var"),
    (["@foo=1"], "unknown setting"),
    (["gain.k=1", "gain.k=2"], "given twice"),
    (["@algorithm=fast"], "expected one of"),
])
def test_bad_grid_syntax(items, needle):
    with pytest.raises(InvalidSystemStructure, match=needle):
        sw.parse_grid(items)


def test_unknown_variable_fails_before_any_run(loop_scene, tmp_path, monkeypatch):
    ran = []
    monkeypatch.setattr(sw, "run_point", lambda spec: ran.append(spec))
    for items, needle in ((["gain.kk=1,2"], "unknown variable gain.kk"),
                          (["nope.k=1"], "no component 'nope'"),
                          (["gain.k=1", "integ.@period=0.07"], "not a whole number of base steps")):
        with pytest.raises(InvalidSystemStructure, match=needle):
            sw.sweep(str(loop_scene), sw.parse_grid(items), out=tmp_path / "o", workers=1)
    assert ran == []
    assert not (tmp_path / "o" / sw.JOURNAL).exists()


def test_cli_bad_grid_is_a_clear_error(loop_scene, tmp_path, capsys):
    rc = main(["sweep", str(loop_scene), "--grid", "gain.k=1,x", "--out", str(tmp_path / "o")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "gain.k='x': not a number" in err and "Traceback" not in err


# ------------------------------------------------------------------ running
def test_grid_values_csv_and_resume(loop_scene, tmp_path):
    out = tmp_path / "o"
    grid = sw.parse_grid(["gain.k=-1,-2", "@algorithm=gauss-seidel,jacobi"])
    res = sw.sweep(str(loop_scene), grid, out=out, workers=1)
    assert (res.total, res.ran, res.skipped, res.failed) == (4, 4, 0, 0)
    table = rows(res.csv)
    assert [(r["gain.k"], r["@algorithm"]) for r in table] == [
        ("-1", "gauss-seidel"), ("-1", "jacobi"), ("-2", "gauss-seidel"), ("-2", "jacobi")]
    # Gauss-Seidel: explicit Euler x_k = (1 + k h)^k exactly
    for r in table:
        a = -float(r["gain.k"])
        if r["@algorithm"] == "gauss-seidel":
            assert float(r["integ.x:final"]) == pytest.approx((1 - a * 0.05) ** 20, rel=1e-12)
        assert r["status"] == "ok" and r["error"] == ""
    assert res.png and res.png[0].stat().st_size > 1000
    # resume: nothing runs again; a bigger grid runs only the new points
    again = sw.sweep(str(loop_scene), grid, out=out, workers=1, plot=False)
    assert (again.ran, again.skipped) == (0, 4)
    bigger = sw.sweep(str(loop_scene), sw.parse_grid(["gain.k=-1,-2,-3", "@algorithm=gauss-seidel,jacobi"]),
                      out=out, workers=1, plot=False)
    assert (bigger.ran, bigger.skipped) == (2, 4)
    # another fixed context does not reuse the points
    other = sw.sweep(str(loop_scene), grid, fixed={"integ.x0": "2.0"}, out=out, workers=1, plot=False)
    assert other.ran == 4
    assert float(rows(other.csv)[0]["integ.x:final"]) == pytest.approx(2 * float(table[0]["integ.x:final"]))


def test_period_pseudo_variable_sets_decimation(loop_scene, tmp_path):
    res = sw.sweep(str(loop_scene), sw.parse_grid(["gain.@period=0.05,0.1"]), out=tmp_path / "o", workers=1)
    t = rows(res.csv)
    assert [r["status"] for r in t] == ["ok", "ok"]
    assert t[0]["integ.x:final"] != t[1]["integ.x:final"]


def test_failing_point_is_recorded_and_the_sweep_goes_on(failing_scene, tmp_path):
    grid = sw.parse_grid(["f.fail_at=0.3,2.0"])
    res = sw.sweep(str(failing_scene), grid, out=tmp_path / "o", workers=1)
    t = rows(res.csv)
    assert [r["status"] for r in t] == ["failed", "ok"]
    assert "StepFailed" in t[0]["error"] and "'f'" in t[0]["error"]
    assert float(t[0]["t_fail_s"]) == pytest.approx(0.3) and t[1]["t_fail_s"] == ""
    assert res.failed == 1
    # failed points are skipped on resume unless --retry-failed
    assert sw.sweep(str(failing_scene), grid, out=tmp_path / "o", workers=1).ran == 0
    assert sw.sweep(str(failing_scene), grid, out=tmp_path / "o", workers=1, retry_failed=True).ran == 1


def test_cli_json_summary(loop_scene, tmp_path, capsys):
    rc = main(["sweep", str(loop_scene), "--grid", "gain.k=-1,-2", "--metric", "integ.x:final",
               "--workers", "1", "--out", str(tmp_path / "o"), "--json"])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["status"] == "ok" and s["points"] == 2 and s["failed"] == 0
    assert list(rows(s["csv"])[0]) == ["gain.k", "status", "error", "t_fail_s", "wall_s", "integ.x:final"]


def _strip_wall(path):
    lines = open(path).read().splitlines()
    head = lines[0].split(",")
    i = head.index("wall_s")
    return [",".join(c for j, c in enumerate(line.split(",")) if j != i) for line in lines]


def test_dask_local_cluster_and_process_pool_agree_bit_for_bit(loop_scene, tmp_path):
    pytest.importorskip("distributed")
    grid = sw.parse_grid(["gain.k=-1,-2.5,-3", "integ.x0=0.5,1,1.5"])
    pool = sw.sweep(str(loop_scene), grid, out=tmp_path / "pool", workers=2, plot=False)
    dask = sw.sweep(str(loop_scene), grid, out=tmp_path / "dask", workers=2, scheduler="local", plot=False)
    assert pool.failed == dask.failed == 0 and pool.ran == dask.ran == 9
    a, b = _strip_wall(pool.csv), _strip_wall(dask.csv)
    assert a[0] == b[0] and sorted(a[1:]) == sorted(b[1:])
    assert len(a) == 10
