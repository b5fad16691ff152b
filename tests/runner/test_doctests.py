"""The runner's docstring examples run (``doctest`` on every module of ``flexrobot.runner``).

:mod:`flexrobot.runner.api`'s examples build a small pythonfmu FMU and run real scenes, so a
wrong value in an example fails here.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import flexrobot.runner

MODULES = sorted(m.name for m in pkgutil.iter_modules(flexrobot.runner.__path__, prefix="flexrobot.runner."))


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"


def test_the_api_examples_are_not_skipped():
    finder = doctest.DocTestFinder()
    examples = [ex for t in finder.find(importlib.import_module("flexrobot.runner.api")) for ex in t.examples]
    assert len(examples) >= 10
    assert not [ex.source for ex in examples if ex.options.get(doctest.SKIP)]
