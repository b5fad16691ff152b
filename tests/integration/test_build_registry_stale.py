"""An edit of the FMU registry (a row's constants or parameter defaults) makes its FMUs stale.

The registry is build-time data, not a bundled source: before issue 14 an FMU built before
a change of its row's ``defaults`` (the lim1992 plants' DOP853-fixed defaults) stayed in use
with the old defaults, silently."""

import os
from pathlib import Path

import pytest

import flexrobot.build as fb

pytestmark = pytest.mark.integration


def test_an_fmu_older_than_the_registry_is_stale(tmp_path):
    path = fb.ensure_built("demo_oscillator", tmp_path)
    registry = Path(fb.__file__).with_name("registry.py")
    newest = max(p.stat().st_mtime for p in fb._bundled_sources(path) + [Path(fb.__file__)])
    saved = registry.stat()
    try:
        # the FMU newer than its sources and this module, the registry older: up to date
        os.utime(registry, (saved.st_atime, newest))
        os.utime(path, (newest + 10, newest + 10))
        assert not fb.is_stale("demo_oscillator", tmp_path)
        # the registry edited after the build: stale
        os.utime(registry, (saved.st_atime, newest + 20))
        assert fb.is_stale("demo_oscillator", tmp_path)
    finally:
        os.utime(registry, (saved.st_atime, saved.st_mtime))
