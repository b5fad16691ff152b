"""The physics' and numerics' docstring examples run (``doctest`` on every module of
``flexrobot.robot``, ``flexrobot.robot3d`` and ``flexrobot.numerics``; the runner's:
tests/runner/test_doctests.py)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

PACKAGES = ("flexrobot.robot", "flexrobot.robot3d", "flexrobot.numerics")
MODULES = sorted(m.name for p in PACKAGES
                 for m in pkgutil.iter_modules(importlib.import_module(p).__path__, prefix=p + "."))


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"


def test_the_preset_examples_run():
    result = doctest.testmod(importlib.import_module("flexrobot.robot.presets"))
    assert result.attempted >= 2 and result.failed == 0
