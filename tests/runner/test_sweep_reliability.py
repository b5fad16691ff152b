"""Issue 17: sweeps that meet a hung or crashing point, an unreachable or failing Dask cluster, or a
second sweep into their folder.

- On the process pool (:mod:`flexrobot.runner.sweep_pool`) a point whose worker segfaults or
  whose FMI call outlasts ``--step-timeout`` is journalled failed with one line naming the
  component, the call and the time; the other points run and the sweep ends (exit 1).
- ``--scheduler`` connects first, within ``--connect-timeout``: unreachable, it exits 2 with one
  line and writes nothing.
- A Dask worker killed mid-sweep: its points are recomputed elsewhere or journalled failed, each
  exactly once.
- Two sweeps into one folder: the second fails at once naming the first's pid; the journal holds
  one record per point.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flexrobot.runner import sweep as sw
from flexrobot.runner.sspwriter import Comp, write_scene
from _procs import env_with_tmpdir as _env, live_in as _live_in

R = "Real"
MOCKS = Path(__file__).parent / "mocks"


@pytest.fixture(scope="module")
def bad_fmus(tmp_path_factory) -> dict[str, Path]:
    from pythonfmu.builder import FmuBuilder

    out = tmp_path_factory.mktemp("bad_fmus")
    return {k: Path(FmuBuilder.build_FMU(MOCKS / f"flexrobot_mock_{k}.py", dest=out))
            for k in ("hanging", "segfault", "slow")}


def _journal(path: Path) -> list[dict]:
    text = path.read_text(encoding="utf-8")
    assert text.endswith("\n")
    return [json.loads(ln) for ln in text.splitlines()]


@pytest.fixture
def crash_hang_scene(tmp_path, mock_fmus, bad_fmus):
    """src -> seg (SIGSEGV at t >= crash_at) -> hang (blocks at t >= hang_at), h = 0.1 s, 1 s."""
    folder = tmp_path / "ch"
    write_scene(folder, "ch", fmus={"resources/source.fmu": mock_fmus["source"],
                                    "resources/seg.fmu": bad_fmus["segfault"],
                                    "resources/hang.fmu": bad_fmus["hanging"]},
                base_step=0.1, stop=1.0,
                components=[Comp("src", "resources/source.fmu", outputs={"y": R}),
                            Comp("seg", "resources/seg.fmu", inputs={"u": R}, outputs={"y": R}),
                            Comp("hang", "resources/hang.fmu", inputs={"u": R}, outputs={"y": R})],
                connections=[("src", "y", "seg", "u"), ("seg", "y", "hang", "u")])
    return folder


def test_a_crashing_and_a_hung_point_fail_alone_on_the_process_pool(crash_hang_scene, tmp_path):
    """Four points on two workers: one segfaults at t = 0.5 s, two hang at t = 0.3 s (step timeout
    1 s), one runs through. Before: the segfault broke the pool (every pending point failed
    with BrokenProcessPool) and a hang blocked the sweep for ever."""
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    p = subprocess.run([sys.executable, "-m", "flexrobot", "sweep", str(crash_hang_scene),
                        "--grid", "seg.crash_at=0.5,100", "--grid", "hang.hang_at=0.3,100",
                        "--workers", "2", "--step-timeout", "1", "--out", str(out), "--quiet"],
                       env=_env(tmpdir), capture_output=True, text=True, timeout=240)
    assert p.returncode == 1, p.stderr
    assert "Traceback" not in p.stderr, p.stderr
    recs = _journal(out / "sweep.jsonl")
    keys = [json.dumps(sorted(r["point"].items())) for r in recs]
    assert len(keys) == len(set(keys)) == 4  # each point once
    by = {(r["point"]["seg.crash_at"], r["point"]["hang.hang_at"]): r for r in recs}
    assert by[("100", "100")]["status"] == "ok"
    crash = by[("0.5", "100")]
    assert crash["status"] == "failed" and "\n" not in crash["error"]
    assert crash["error"].startswith("ComponentCrashed: component 'seg' crashed with SIGSEGV"), crash["error"]
    assert "fmi2DoStep at t = 0.5 s" in crash["error"], crash["error"]
    for key in (("0.5", "0.3"), ("100", "0.3")):  # the hang at 0.3 s comes before the crash at 0.5 s
        r = by[key]
        assert r["status"] == "failed" and r["error"].startswith("StepTimeout: component 'hang' did not return "
                                                                 "from fmi2DoStep at t = 0.3 s"), r["error"]
        assert "1 s (--step-timeout)" in r["error"], r["error"]
    rows = (out / "sweep.csv").read_text().splitlines()
    head = rows[0].split(",")
    t_fail = {tuple(r.split(",")[:2]): r.split(",")[head.index("t_fail_s")] for r in rows[1:]}
    assert t_fail == {("0.5", "0.3"): "0.3", ("0.5", "100"): "0.5", ("100", "0.3"): "0.3", ("100", "100"): ""}
    assert _live_in(tmpdir) == []
    assert list(tmpdir.iterdir()) == []  # the pool's folder (monitors, extracted FMUs) is gone


def test_an_unreachable_scheduler_exits_2_within_the_connect_timeout_and_writes_nothing(scene, tmp_path, capsys):
    pytest.importorskip("distributed")
    from flexrobot.runner.sspwriter import Comp as C
    from flexrobot.cli import main

    folder = scene(name="sc", components=[C("src", "resources/source.fmu", outputs={"y": R}),
                                          C("gain", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R},
                                            params={"k": 2.0})],
                   connections=[("src", "y", "gain", "u")], base_step=0.1, stop=0.5)
    out = tmp_path / "o"
    t0 = time.monotonic()
    rc = main(["sweep", str(folder), "--grid", "gain.k=1,2", "--scheduler", "tcp://127.0.0.1:9",
                   "--connect-timeout", "1", "--out", str(out), "--quiet"])
    took = time.monotonic() - t0
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "tcp://127.0.0.1:9" in lines[0] and "1 s" in lines[0] and "nothing was written" in lines[0], lines[0]
    assert not out.exists()  # no folder, no journal, no header-only CSV
    assert took < 60  # the connect timeout bounds it (the old default waited 30 s, then a traceback)


def test_a_second_sweep_into_the_same_folder_fails_fast_naming_the_first(tmp_path, mock_fmus, bad_fmus):
    """The first sweep holds the folder lock while its points run; the second exits 2 at once,
    naming the first's pid; the journal then holds exactly one record per point."""
    folder = tmp_path / "lk"
    write_scene(folder, "lk", fmus={"resources/source.fmu": mock_fmus["source"], "resources/slow.fmu": bad_fmus["slow"]},
                base_step=0.1, stop=1.0,
                components=[Comp("src", "resources/source.fmu", outputs={"y": R}),
                            Comp("slow", "resources/slow.fmu", inputs={"u": R}, outputs={"y": R})],
                connections=[("src", "y", "slow", "u")])
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    argv = [sys.executable, "-m", "flexrobot", "sweep", str(folder), "--grid", "slow.delay=0.05,0.051,0.052",
            "--workers", "1", "--out", str(out), "--quiet"]
    first = subprocess.Popen(argv, env=_env(tmpdir), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t_end = time.monotonic() + 60
        while not (out / "sweep.jsonl").exists() and time.monotonic() < t_end:  # the first holds the lock
            assert first.poll() is None, first.communicate()
            time.sleep(0.05)
        second = subprocess.run(argv, env=_env(tmpdir), capture_output=True, text=True, timeout=60)
        assert first.poll() is None  # the second did not wait for the first
    finally:
        o, e = first.communicate(timeout=120)
    assert second.returncode == 2, second.stderr
    assert "Traceback" not in second.stderr
    assert str(first.pid) in second.stderr, second.stderr
    assert first.returncode == 0, e
    recs = _journal(out / "sweep.jsonl")
    keys = [json.dumps(sorted(r["point"].items())) for r in recs]
    assert len(keys) == len(set(keys)) == 3 and all(r["status"] == "ok" for r in recs)


def test_a_dask_worker_killed_mid_sweep_loses_and_duplicates_no_point(tmp_path, mock_fmus, bad_fmus):
    """LocalCluster of two workers; SIGKILL one once the first point is back. Dask reschedules what
    the dead worker held; every point is journalled exactly once, and the table equals an
    in-process sweep's (apart from wall_s) for every point that is ok."""
    pytest.importorskip("distributed")
    from distributed import Client, LocalCluster

    folder = tmp_path / "dk"
    write_scene(folder, "dk", fmus={"resources/source.fmu": mock_fmus["source"], "resources/slow.fmu": bad_fmus["slow"]},
                base_step=0.1, stop=2.0,
                components=[Comp("src", "resources/source.fmu", outputs={"y": R}),
                            Comp("slow", "resources/slow.fmu", inputs={"u": R}, outputs={"y": R})],
                connections=[("src", "y", "slow", "u")])
    grid = sw.parse_grid(["slow.delay=0.02,0.021,0.022,0.023,0.024,0.025"])
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    try:
        client = Client(cluster)
        pids = client.run(os.getpid)
        killed = []

        def kill_one(rec):
            if not killed:  # a worker with points in progress or queued
                busy = {w: ts for w, ts in client.processing().items() if ts}
                addr = sorted(busy)[0]
                os.kill(pids[addr], signal.SIGKILL)
                killed.append((addr, len(busy[addr])))

        res = sw.sweep(str(folder), grid, scheduler=cluster.scheduler_address, out=tmp_path / "dask", plot=False,
                       on_record=kill_one)
        client.close()
    finally:
        cluster.close()
    assert killed and killed[0][1] >= 1  # the killed worker held at least one point
    recs = _journal(tmp_path / "dask" / "sweep.jsonl")
    keys = [json.dumps(sorted(r["point"].items())) for r in recs]
    assert len(keys) == len(set(keys)) == 6
    for r in recs:
        assert r["status"] == "ok" or r["error"].startswith("dask: KilledWorker"), r
    ref = sw.sweep(str(folder), grid, workers=1, out=tmp_path / "ref", plot=False)
    ok = {k: r["metrics"] for k, r in zip(keys, recs) if r["status"] == "ok"}
    want = {json.dumps(sorted(r["point"].items())): r["metrics"] for r in ref.records}
    assert ok and all(ok[k] == want[k] for k in ok)
    assert res.total == 6


@pytest.mark.parametrize("args, needle", [(["--step-timeout", "-1"], "--step-timeout"),
                                          (["--step-timeout", "nan"], "--step-timeout"),
                                          (["--connect-timeout", "0"], "--connect-timeout"),
                                          (["--connect-timeout", "inf"], "--connect-timeout")])
def test_bad_sweep_timeouts_are_refused_before_anything_runs(scene, tmp_path, capsys, args, needle):
    from flexrobot.cli import main

    folder = scene(name="st", components=[Comp("src", "resources/source.fmu", outputs={"y": R})],
                   base_step=0.1, stop=0.5)
    out = tmp_path / "o"
    assert main(["sweep", str(folder), "--grid", "src.slope=1,2", "--out", str(out), "--quiet", *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err, err
    assert not out.exists()
