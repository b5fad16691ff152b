"""A non-editable install ships the scenes and runs from any folder (issue 16, Packaging).

- fast: ``pip wheel .`` of this checkout holds every file of ``ssp/`` as package data
  (``flexrobot/ssp/...``, byte for byte), and the wheel's tree, unpacked and put first on
  ``sys.path``, finds its own scenes (``flexrobot scenes`` from an unrelated folder), builds
  FMUs into ``$XDG_CACHE_HOME/flexrobot/fmus`` and writes sweep results under the current
  folder, never into ``site-packages``;
- slow (``FLEXROBOT_SLOW=1``): ``pip install .`` into a fresh virtual environment, then the
  console script ``flexrobot run maneuver`` from an empty folder builds its FMUs into the cache
  folder, says where, and writes its results there.

Both are offline: the build uses this environment's setuptools (``--no-build-isolation``) and
the fresh environment sees this one's dependencies through a ``.pth`` line (no download); the
editable install of this environment is not visible in it (a ``.pth`` file of a directory added
by a ``.pth`` line is not executed).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]


def tracked(under: str = "") -> list[str]:
    """The checkout's files, tracked or new but not ignored (git's list in a clone), relative to the root."""
    try:
        out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard",
                              *([under] if under else [])], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.split("\0")
        out = [p for p in out if p and (ROOT / p).is_file()]
        if out:
            return sorted(out)
    except (OSError, subprocess.CalledProcessError):
        pass
    skip = {".git", "build", "results", "dist", "__pycache__", ".pytest_cache"}
    base = ROOT / under if under else ROOT
    return sorted(p.relative_to(ROOT).as_posix() for p in base.rglob("*")
                  if p.is_file() and not skip & set(p.relative_to(ROOT).parts) and p.suffix not in (".so", ".fmu"))


def ssp_files() -> list[str]:
    """The scene files of the checkout, relative to ``ssp/``."""
    return [p[len("ssp/"):] for p in tracked("ssp")]


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    """A copy of the checkout's tracked files (as a fresh clone has them): the builds below write
    their ``build/`` and ``*.egg-info`` there, not into this checkout."""
    src = tmp_path_factory.mktemp("src")
    for rel in tracked():
        dest = src / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, dest)
    return src


def pip(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, "-m", "pip", "--disable-pip-version-check", "--no-input", *args],
                       cwd=cwd, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r


@pytest.fixture(scope="module")
def wheel(tmp_path_factory, source) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    pip("wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), str(source))
    (whl,) = out.glob("flexrobot-*.whl")
    return whl


def test_the_wheel_ships_every_scene_file(wheel):
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        files = ssp_files()
        assert {"maneuver/SystemStructure.ssd", "docking-case2/SystemStructure.ssd"} <= set(files)
        missing = [f for f in files if f"flexrobot/ssp/{f}" not in names]
        assert missing == [], f"scene files missing from {wheel.name}: {missing}"
        for f in files:
            assert zf.read(f"flexrobot/ssp/{f}") == (ROOT / "ssp" / f).read_bytes(), f
        assert not [n for n in names if n.startswith("ssp/")]  # package data, not a top-level folder
        assert "flexrobot/runner/api.py" in names and "flexrobot/paths.py" in names


def installed_env(site: Path, tmp: Path) -> dict:
    """Environment for a subprocess that imports flexrobot from ``site`` (an unpacked wheel)."""
    return {**os.environ, "PYTHONPATH": str(site), "XDG_CACHE_HOME": str(tmp / "cache"), "MPLBACKEND": "Agg",
            "HOME": str(tmp / "home")}


def test_the_unpacked_wheel_finds_its_own_scenes_from_any_folder(wheel, tmp_path):
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as zf:
        zf.extractall(site)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = installed_env(site, tmp_path)
    code = ("import flexrobot, flexrobot.app, flexrobot.build, flexrobot.paths\n"
            "from flexrobot.runner.sweep import _default_out\n"
            "print(flexrobot.__file__)\n"
            "print(flexrobot.paths.checkout_root())\n"
            "print(flexrobot.app.scene_root())\n"
            "print(flexrobot.build.default_out_dir())\n"
            "print(_default_out('maneuver', None).resolve())\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=elsewhere, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    package, checkout, scenes, fmus, sweeps = r.stdout.splitlines()
    assert Path(package).resolve().is_relative_to(site.resolve())  # the wheel's copy, not this checkout
    assert checkout == "None"
    assert Path(scenes) == (site / "flexrobot" / "ssp").resolve()
    assert Path(fmus) == tmp_path / "cache" / "flexrobot" / "fmus"
    assert Path(sweeps) == (elsewhere / "results" / "sweeps" / "maneuver").resolve()
    r = subprocess.run([sys.executable, "-m", "flexrobot", "scenes"], cwd=elsewhere, env=env,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    listed = {ln.split()[0] for ln in r.stdout.splitlines() if ln.strip()}
    assert {"maneuver", "maneuver-alpha1", "docking-case1", "docking-case2", "docking-3d"} <= listed
    assert list(elsewhere.iterdir()) == []  # listing writes nothing


def test_xdg_cache_home_relative_or_unset_falls_back_to_home(monkeypatch, tmp_path):
    from flexrobot.paths import fmu_cache_dir

    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert fmu_cache_dir() == tmp_path / "xdg" / "flexrobot" / "fmus"
    for value in ("", "relative/cache"):  # the XDG spec: ignore a relative path
        monkeypatch.setenv("XDG_CACHE_HOME", value)
        assert fmu_cache_dir() == tmp_path / ".cache" / "flexrobot" / "fmus"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert fmu_cache_dir() == tmp_path / ".cache" / "flexrobot" / "fmus"


def test_checkout_and_installed_layouts(tmp_path):
    from flexrobot import paths

    assert paths.checkout_root() == ROOT  # this test runs from the checkout
    assert paths.scene_root() == ROOT / "ssp"
    pkg = tmp_path / "site-packages" / "flexrobot"
    pkg.mkdir(parents=True)
    assert paths.checkout_root(pkg) is None
    assert paths.scene_root(pkg) == pkg / "ssp"
    (tmp_path / "site-packages" / "pyproject.toml").write_text('[project]\nname = "other"\n')
    assert paths.checkout_root(pkg) is None  # someone else's project above


@pytest.mark.slow
def test_pip_install_into_a_fresh_venv_runs_the_main_job_from_any_folder(tmp_path, source):
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    py = env_dir / "bin" / "python"
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    Path(purelib, "_flexrobot_test_deps.pth").write_text("\n".join(sorted(deps)) + "\n")
    pip("--python", str(py), "install", "--no-deps", "--no-build-isolation", "-q", str(source))
    work = tmp_path / "anywhere"
    work.mkdir()
    env = {**installed_env(tmp_path / "nothing", tmp_path), "PYTHONPATH": ""}
    where = subprocess.run([str(py), "-c", "import flexrobot; print(flexrobot.__file__)"], cwd=work, env=env,
                           capture_output=True, text=True, check=True).stdout.strip()
    assert Path(where).is_relative_to(purelib), where  # the installed copy
    r = subprocess.run([str(env_dir / "bin" / "flexrobot"), "run", "maneuver", "--stop", "0.5"], cwd=work,
                       env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    cache = tmp_path / "cache" / "flexrobot" / "fmus"
    assert f"into {cache}" in r.stderr  # it says where
    assert sorted(p.name for p in cache.glob("*.fmu")) == [
        "maneuver_generator_lim1992_n5_quasi-comparison.fmu", "maneuver_lqr_lim1992_n5_quasi-comparison.fmu",
        "plant_lim1992_n5_quasi-comparison.fmu"]
    assert "maneuver: 50 steps to t = 0.5 s" in r.stdout
    assert (work / "results" / "maneuver" / "maneuver.csv").is_file()
    assert sorted(p.name for p in work.iterdir()) == ["results"]
    # the installed scenes are the generator's output, byte for byte
    r = subprocess.run([str(py), "-m", "flexrobot.studies.scenes", "--check"], cwd=work, env=env,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]


@pytest.mark.parametrize("target", ["maneuver", "docking", "all"])
def test_report_docs_needs_a_checkout_and_reports_go_under_the_cwd(target, monkeypatch, tmp_path, capsys):
    import flexrobot.paths
    from flexrobot.cli import main
    from flexrobot.studies.docs import report_root

    assert report_root(False) == Path("results") / "report"  # relative: under the current folder
    monkeypatch.setattr(flexrobot.paths, "checkout_root", lambda package=None: None)  # an installed package
    monkeypatch.chdir(tmp_path)
    assert main(["report", target, "--docs"]) == 2
    err = capsys.readouterr().err
    assert "--docs rewrites docs/results/ and README.md of a source checkout" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # refused before any work
