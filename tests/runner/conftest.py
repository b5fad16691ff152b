"""Fixtures for the runner tests: mock FMUs built once per session, scene writers."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

MOCKS = Path(__file__).parent / "mocks"

#: short name -> mock script (unique script and class names, DESIGN.md §4)
MOCK_SCRIPTS = {
    "source": "flexrobot_mock_source.py",
    "gain": "flexrobot_mock_gain.py",
    "neg_gain": "flexrobot_mock_neg_gain.py",
    "integrator": "flexrobot_mock_integrator.py",
    "noop": "flexrobot_mock_noop.py",
    "failing": "flexrobot_mock_failing.py",
    "signed": "flexrobot_mock_signed.py",
    "counter": "flexrobot_mock_counter.py",
}


@pytest.fixture(scope="session")
def mock_fmus(tmp_path_factory) -> dict[str, Path]:
    """Build every mock FMU once; return ``{short name: path}``."""
    from pythonfmu.builder import FmuBuilder

    out = tmp_path_factory.mktemp("mock_fmus")
    built = {}
    for key, script in MOCK_SCRIPTS.items():
        built[key] = Path(FmuBuilder.build_FMU(MOCKS / script, dest=out))
    return built


@pytest.fixture
def scene(tmp_path, mock_fmus):
    """``scene(components=..., connections=..., **ssd_kwargs) -> folder``.

    Components' sources ``resources/<key>.fmu`` are copied from the mocks (key = mock name).
    """
    from flexrobot.runner.sspwriter import write_scene

    def make(name="scene", *, components, connections=(), ssd_name="SystemStructure.ssd", **kw):
        folder = tmp_path / name
        fmus = {}
        for c in components:
            key = Path(c.source).stem
            if key in mock_fmus:
                fmus[c.source] = mock_fmus[key]
        write_scene(folder, name, fmus=fmus, components=list(components), connections=list(connections),
                    ssd_name=ssd_name, **kw)
        return folder

    return make


def copy_fmu(src: Path, dest: Path) -> Path:
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dest)
    return dest
