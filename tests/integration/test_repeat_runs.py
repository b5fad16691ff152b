"""Clean teardown (issue 13 item 3): 20 runs of ``flexrobot run maneuver --stop 0.05`` in
subprocesses all exit 0. A heap corruption at interpreter exit (glibc ``corrupted
double-linked list``, rc 134) is timing-dependent, so one run proves nothing: this repeats it.
Runs in CI (marked integration, not slow); two at a time, the budget is 2 minutes in all (the
wall time is printed, not asserted; the per-run timeout only guards against a hang)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

pytestmark = pytest.mark.integration
RUNS = 20


def test_twenty_runs_of_maneuver_exit_0(tmp_path, capsys):
    from flexrobot.build import ensure_built
    from flexrobot.runner.structure import parse_scene
    from flexrobot.runner.scenes import resolve_scene

    for c in parse_scene(resolve_scene("maneuver")).components:      # build once, not in the runs
        ensure_built(os.path.splitext(os.path.basename(c.source))[0])
    env = dict(os.environ, MPLBACKEND="Agg")

    def one(i: int):
        cmd = [sys.executable, "-m", "flexrobot", "run", "maneuver", "--stop", "0.05", "--quiet",
               "--out", str(tmp_path / f"run{i}")]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
        return p.returncode, p.stderr[-2000:]

    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(one, range(RUNS)))
    wall = time.perf_counter() - t0
    codes = [rc for rc, _ in results]
    with capsys.disabled():
        print(f"\n{RUNS} runs of 'flexrobot run maneuver --stop 0.05', 2 at a time: exit codes {codes}, "
              f"{wall:.1f} s wall in all, load average {os.getloadavg()[0]:.1f}")
    bad = [(i, rc, err) for i, (rc, err) in enumerate(results) if rc != 0]
    assert not bad, f"{len(bad)} of {RUNS} runs failed; first: run {bad[0][0]} rc {bad[0][1]}:\n{bad[0][2]}"
    for i in range(RUNS):
        assert (tmp_path / f"run{i}" / "maneuver.csv").is_file()


FMPY_HOST = """
import sys
from fmpy.ssp.simulation import simulate_ssp
r = simulate_ssp(sys.argv[1], stop_time=0.05, step_size=0.01)
assert len(r) >= 5, len(r)
print("rows", len(r))
"""


def test_twenty_fmpy_hosted_runs_of_the_packed_maneuver_exit_0(tmp_path, capsys):
    """The same in an fmpy host (fmpy.ssp.simulate_ssp in a fresh interpreter per run): the FMUs'
    teardown at that interpreter's exit must not corrupt the heap either."""
    from flexrobot.runner.api import pack_scene

    ssp = pack_scene("maneuver", tmp_path / "maneuver.ssp")
    script = tmp_path / "host.py"
    script.write_text(FMPY_HOST)

    def one(i: int):
        p = subprocess.run([sys.executable, str(script), str(ssp)], capture_output=True, text=True, timeout=300,
                           cwd=tmp_path)
        return p.returncode, (p.stdout + p.stderr)[-2000:]

    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(one, range(RUNS)))
    codes = [rc for rc, _ in results]
    with capsys.disabled():
        print(f"\n{RUNS} fmpy.ssp runs of the packed maneuver: exit codes {codes}")
    bad = [(i, rc, out) for i, (rc, out) in enumerate(results) if rc != 0 or "rows" not in out]
    assert not bad, f"{len(bad)} of {RUNS} runs failed; first: run {bad[0][0]} rc {bad[0][1]}:\n{bad[0][2]}"

