"""Documentation examples are tests (issue 16): every command of the README's recipes runs here.

Each task has its own heading in README.md. This module reads the ``sh`` and ``python`` blocks
under each heading *from the README itself* and runs them in a temporary folder:

- ``## Quick start``: the main job, ``flexrobot run maneuver``, in full; its printed lines must
  be the README's generated block under it, to the printed precision (the install half of the
  line is this environment: ``flexrobot`` must import from this checkout);
- ``## Swap a controller FMU``: ``pythonfmu build`` of the third-party PD controller, then the
  run with ``--replace``;
- ``## Load an FMU or a packed scene into fmpy, libcosim or Ecos``: ``flexrobot build
  --if-stale``, ``flexrobot pack``, then the three Python blocks in one namespace (the Ecos
  block skips, with its reason, where ecospy cannot load);
- ``## Run a sample-period study``: the own grid (shortened) in every run; the study itself as
  written in the slow tier (``FLEXROBOT_SLOW=1``: each maneuver point designs its LQR over the
  whole maneuver, about 3 s at T = 10 ms, so a shorter stop does not make it short);
- ``## Add a scene``: the generator and the sync test it names.

The commands are pinned in :data:`RECIPES` as well, so that a README edit without this test
fails, as a command that breaks does. A recipe too long for CI runs a shortened variant whose
difference from the README text is exactly the stop time, and that is asserted: ``--stop S``
appended to a ``flexrobot`` command (:data:`SHORT_STOP`), or the ``STOP = ...`` line of a
Python block. One more difference, also asserted: the scene generator writes into a temporary
``--out`` folder instead of the checkout's ``ssp/`` (a test must not rewrite the source tree),
and its output is compared with ``ssp/`` file by file.

``flexrobot`` commands run in-process (``flexrobot.cli.main``, the console script's entry point,
with the temporary folder as the working directory); ``python -m ...`` and ``pythonfmu`` run as
subprocesses of this interpreter's environment.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import logging
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

import flexrobot
from flexrobot.cli import main
from flexrobot.studies.docs import BLOCK, END

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"

QUICK = "Quick start"
SWAP = "Swap a controller FMU"
LOAD = "Load an FMU or a packed scene into fmpy, libcosim or Ecos"
STUDY = "Run a sample-period study"
ADD = "Add a scene"

#: heading -> the commands of its sh blocks (one per line, ``&&`` splits a line), as argv
RECIPES = {
    QUICK: [["python3", "-m", "pip", "install", "-e", "."], ["flexrobot", "run", "maneuver"],
            ["python3", "-m", "pip", "install", "-e", ".[test]"], ["python3", "-m", "pytest", "-q"]],
    SWAP: [["pythonfmu", "build", "-f", "tests/integration/thirdparty/pd_controller.py", "-d", "my_fmus"],
           ["flexrobot", "run", "maneuver", "--replace", "controller=my_fmus/ThirdPartyPdController.fmu"]],
    LOAD: [["flexrobot", "build", "--if-stale"], ["flexrobot", "pack", "maneuver", "-o", "maneuver.ssp"]],
    STUDY: [["flexrobot", "sweep", "--study", "maneuver-nodelay", "--workers", "2"],
            ["flexrobot", "sweep", "--study", "maneuver-coarse-rate", "--grid", "study.T=0.02,0.05",
             "--grid", "actuator.tau=0,0.02", "--grid", "study.alpha_ref=0.1"]],
    ADD: [["python", "-m", "flexrobot.studies.scenes"],
          ["python", "-m", "pytest", "tests/integration/test_scenes_sync.py"]],
}
#: the stop time [s] of the shortened variants (the scenes' own: 4 s)
SHORT_STOP = {SWAP: "1", STUDY: "0.1"}
PY_STOP = "STOP = 0.5  # s, the scene's stop time"


# --------------------------------------------------------------------------- reading the README
def section(heading: str) -> str:
    """The README's text under ``## heading``, up to the next ``## ``."""
    text = README.read_text(encoding="utf-8")
    marker = f"\n## {heading}\n"
    assert marker in text, f"README.md has no heading '## {heading}'"
    return text.split(marker, 1)[1].split("\n## ", 1)[0]


def blocks(heading: str, lang: str) -> list[str]:
    """The ``lang`` code blocks under ``heading``, in order."""
    return re.findall(r"^```%s\n(.*?)^```" % re.escape(lang), section(heading), flags=re.S | re.M)


def commands(heading: str) -> list[list[str]]:
    """Every command of the ``sh`` blocks under ``heading``: one per line, ``&&`` splitting a
    line, comments dropped, as argv lists."""
    out = []
    for block in blocks(heading, "sh"):
        for line in block.splitlines():
            words = shlex.split(line, comments=True)
            while words:
                cut = words.index("&&") if "&&" in words else len(words)
                out.append(words[:cut])
                words = words[cut + 1:]
    return out


def shortened(argv: list[str], stop: str) -> list[str]:
    """``argv`` with ``--stop stop`` appended; exactly that is the difference from the README."""
    short = [*argv, "--stop", stop]
    assert short[:len(argv)] == argv and short[len(argv):] == ["--stop", stop]
    return short


# --------------------------------------------------------------------------- running commands
@contextlib.contextmanager
def cwd(folder: Path):
    old = Path.cwd()
    os.chdir(folder)
    try:
        yield
    finally:
        os.chdir(old)


def flexrobot_cmd(argv: list[str], folder: Path) -> int:
    """A ``flexrobot ...`` command, in-process, in ``folder``; returns its exit status."""
    assert argv[0] == "flexrobot"
    with cwd(folder):
        return main(argv[1:])


def subprocess_cmd(argv: list[str], folder: Path) -> subprocess.CompletedProcess:
    """A ``python ...`` or ``pythonfmu ...`` command of this environment, in ``folder``."""
    exe = {"python": sys.executable, "python3": sys.executable,
           "pythonfmu": str(Path(sys.executable).with_name("pythonfmu"))}[argv[0]]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run([exe, *argv[1:]], cwd=folder, capture_output=True, text=True, env=env)


# --------------------------------------------------------------------------- the recipes
def test_every_task_has_its_heading_and_its_commands_are_the_pinned_ones():
    text = README.read_text(encoding="utf-8")
    contents = section("Contents")
    for heading, cmds in RECIPES.items():
        assert commands(heading) == cmds, f"README '## {heading}' changed: update RECIPES and the test"
        if heading != QUICK:
            assert f"[{heading}](#" in contents, f"'{heading}' is missing from the table of contents"
    # .ci/run takes the second sh block of Quick start: exactly two there
    assert len(blocks(QUICK, "sh")) == 2
    assert "## Quick start" in text


#: metrics whose exact value is zero (the robot at rest: the end-effector error and the energy
#: at the end of the run): what is printed is round-off, 1e-13 m and 1e-24 J, which changes in
#: its leading digit with the last bit of any intermediate result (the kernel, the time grid)
_NOISE_FLOOR = {"m": 1e-9, "J": 1e-12}


def _noise_free(line: str) -> str:
    """``line`` with a metric below its unit's round-off floor written as ``~0``."""
    m = re.match(r"^(\s+\S+\s+)(\S+)( (\S+))?$", line)
    if m and m.group(4) in _NOISE_FLOOR:
        try:
            if abs(float(m.group(2))) < _NOISE_FLOOR[m.group(4)]:
                return f"{m.group(1).strip()} ~0 {m.group(4)}"
        except ValueError:
            pass
    return line


def test_quick_start_main_job_prints_the_readme_block(tmp_path, capsys):
    install, run = RECIPES[QUICK][:2]
    assert install == ["python3", "-m", "pip", "install", "-e", "."]
    # the install half is this environment: an editable install of this checkout
    assert Path(flexrobot.__file__).resolve().is_relative_to(ROOT), flexrobot.__file__
    sec = section(QUICK)
    start = BLOCK.format(name="main-job")
    shown = sec[sec.index(start) + len(start):sec.index(END)].strip("\n").splitlines()
    shown = [ln for ln in shown if ln and not ln.startswith("```")]
    assert shown[0] == "$ " + " ".join(run)  # the block shows the Quick start's command
    capsys.readouterr()
    assert flexrobot_cmd(run, tmp_path) == 0
    printed = [re.sub(r"in [0-9.]+ s wall", "in <wall> s wall", ln)
               for ln in capsys.readouterr().out.splitlines() if ln.strip()]
    assert [_noise_free(ln) for ln in printed] == [_noise_free(ln) for ln in shown[1:]]
    # and the comparison still sees every printed digit of every other number
    assert sum("~0" in _noise_free(ln) for ln in shown) <= 2
    assert (tmp_path / "results" / "maneuver" / "maneuver.csv").is_file()  # where it said, under the cwd


def test_swap_a_controller(tmp_path, capsys, caplog):
    build, run = RECIPES[SWAP]
    (tmp_path / "tests").symlink_to(ROOT / "tests")  # the recipe runs from the checkout's root
    r = subprocess_cmd(build, tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "my_fmus" / "ThirdPartyPdController.fmu").is_file()
    with caplog.at_level(logging.WARNING, logger="flexrobot.runner"):
        code = flexrobot_cmd(shortened(run, SHORT_STOP[SWAP]), tmp_path)
    out = capsys.readouterr().out
    assert code == 0, out
    assert "maneuver: 100 steps to t = 1 s" in out
    # the scene's LQR bindings the PD controller lacks: dropped, one warning each, naming it
    dropped = [rec.getMessage() for rec in caplog.records if "dropped" in rec.getMessage()]
    assert dropped and all("ThirdPartyPdController.fmu has no variable" in d for d in dropped)


def _ecos_unavailable() -> str | None:
    if importlib.util.find_spec("ecospy") is None:
        return "ecospy is not installed"
    try:
        import ecospy  # noqa: F401
    except (ImportError, OSError) as exc:
        return f"ecospy does not load: {exc}"
    return None


@pytest.fixture(scope="module")
def packed(tmp_path_factory):
    """The Load recipe's two commands, run in a fresh folder; returns (folder, what build printed)."""
    folder = tmp_path_factory.mktemp("load")
    build, pack = RECIPES[LOAD]
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert flexrobot_cmd(build, folder) == 0
        assert flexrobot_cmd(pack, folder) == 0
    assert (folder / "maneuver.ssp").is_file()
    return folder, buf.getvalue()


def python_blocks() -> list[str]:
    """The Load recipe's Python blocks, the first one with the shortened stop time."""
    py = blocks(LOAD, "python")
    assert len(py) == 3 and py[0].splitlines()[0] == "STOP = 4.0  # s, the scene's stop time"
    first = PY_STOP + "\n" + py[0].split("\n", 1)[1]
    diff = [(a, b) for a, b in zip(py[0].splitlines(), first.splitlines()) if a != b]
    assert diff == [(py[0].splitlines()[0], PY_STOP)] and len(first.splitlines()) == len(py[0].splitlines())
    return [first, py[1], py[2]]


def run_blocks(codes: list[str], folder: Path, ns: dict) -> dict[str, float]:
    """Run Python blocks in the namespace ``ns`` in ``folder``; returns the printed ``<master>: xe = v``."""
    import io

    buf = io.StringIO()
    with cwd(folder), contextlib.redirect_stdout(buf):
        for i, code in enumerate(codes):
            exec(compile(code, f"README.md ({LOAD}), python block {i + 1}", "exec"), ns)
    return {k: float(v) for k, v in re.findall(r"^(.*): xe = (\S+)$", buf.getvalue(), flags=re.M)}


@pytest.fixture(scope="module")
def loaded(packed):
    """The first two Python blocks (fmpy, libcosim), run once: (folder, namespace, printed values)."""
    folder, _ = packed
    first, cosim, _ = python_blocks()
    ns: dict = {"__name__": "__readme__"}
    return folder, ns, run_blocks([first, cosim], folder, ns)


def test_load_build_says_where_and_pack_writes_the_archive(packed):
    folder, printed = packed
    paths = [Path(p) for p in printed.split()]
    plant = [p for p in paths if p.name == "plant_lim1992_n5_quasi-comparison.fmu"]
    assert plant and plant[0].is_file()  # the folder the Python block takes from default_out_dir()
    from flexrobot.build import default_out_dir

    assert plant[0].parent == default_out_dir()


def test_load_into_fmpy_and_libcosim(loaded):
    _, _, values = loaded
    assert set(values) == {"fmpy, the plant alone", "fmpy.ssp", "libcosim"}
    assert all(abs(v) < 10 for v in values.values()), values  # finite: a position, m


def test_load_into_ecos(loaded):
    reason = _ecos_unavailable()
    if reason:
        pytest.skip(f"the README's Ecos block cannot run here: {reason}")
    folder, ns, before = loaded
    values = run_blocks([python_blocks()[2]], folder, ns)  # after the first two, as in one session
    assert set(values) == {"Ecos"}
    # two Jacobi masters, one scene: the same end-effector position (to the ulp-level differences
    # an adaptive plant integrator amplifies: ~2e-8 relative between libcosim and ours, test_masters)
    assert values["Ecos"] == pytest.approx(before["libcosim"], rel=1e-6)


def _sweep_table(folder: Path) -> list[dict]:
    with open(folder / "sweep.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_sample_period_study_own_grid(tmp_path, capsys):
    """The README's own grid, shortened: a maneuver point costs its LQR design over the whole
    maneuver (about a second at T = 20 ms) whatever the stop time, so the recipe's grid is small."""
    _, grid = RECIPES[STUDY]
    code = flexrobot_cmd(shortened(grid, SHORT_STOP[STUDY]), tmp_path)
    assert code == 0, capsys.readouterr().err[-3000:]
    where = tmp_path / "results" / "sweeps" / "maneuver-coarse-rate"  # "under results/sweeps/", in the cwd
    table = _sweep_table(where)
    assert [(r["study.T"], r["actuator.tau"], r["study.alpha_ref"]) for r in table] == [
        ("0.02", "0", "0.1"), ("0.02", "0.02", "0.1"), ("0.05", "0", "0.1"), ("0.05", "0.02", "0.1")]
    assert {r["status"] for r in table} == {"ok"}
    assert (where / "sweep.png").is_file()


@pytest.mark.slow
def test_sample_period_study_as_written(tmp_path, capsys):
    """The README's study command exactly as written (10 points; about a minute on 2 cores: at
    T = 2.5 ms the LQR design alone takes some 15 s, so a shortened stop saves nothing). Where
    the sampled loop diverges (alpha_ref = 1 at every T, as paper 1's alpha = 1 does; alpha_ref =
    0.1 from T = 20 ms on, measured) the point fails with the time and the cause: a failed point
    is part of the answer, and the sweep exits 1 saying so."""
    study, _ = RECIPES[STUDY]
    code = flexrobot_cmd(study, tmp_path)
    err = capsys.readouterr().err
    table = _sweep_table(tmp_path / "results" / "sweeps" / "maneuver-nodelay")
    assert len(table) == 10
    failed = [r for r in table if r["status"] != "ok"]
    assert code == (1 if failed else 0), err[-2000:]
    for r in failed:
        assert "divergence bound" in r["error"] and float(r["t_fail_s"]) > 0, r
    # paper 1's loop (alpha = 0.1) at its own T = 10 ms and faster: the maneuver within 3 cm
    fine = [r for r in table if r["study.alpha_ref"] == "0.1" and float(r["study.T"]) <= 0.01]
    assert len(fine) == 3 and all(r["status"] == "ok" and float(r["ee_error_max_m"]) < 0.03 for r in fine)
    assert (tmp_path / "results" / "sweeps" / "maneuver-nodelay" / "sweep.png").is_file()


def test_add_a_scene(tmp_path):
    generate, check = RECIPES[ADD]
    out = tmp_path / "ssp"
    variant = [*generate, "--out", str(out)]  # not the checkout's ssp/: exactly this differs
    assert variant[:len(generate)] == generate
    r = subprocess_cmd(variant, ROOT)
    assert r.returncode == 0, r.stderr
    written = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    committed = sorted(p.relative_to(ROOT / "ssp").as_posix() for p in (ROOT / "ssp").rglob("*") if p.is_file())
    assert written == committed
    for rel in written:
        assert (out / rel).read_bytes() == (ROOT / "ssp" / rel).read_bytes(), rel
    r = subprocess_cmd(check, ROOT)  # exactly as written, from the checkout's root
    assert r.returncode == 0, r.stdout[-2000:]
    assert re.search(r"\d+ passed", r.stdout), r.stdout[-2000:]
