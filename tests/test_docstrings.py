"""Docstring meta-test of the public API (python-control's ``docstrings_test.py`` is the model).

The public API is
- every callable named in a module's ``__all__`` (``flexrobot`` and ``flexrobot.runner``),
- every FMU adapter class (a subclass of pythonfmu's ``Fmi2Slave`` defined in the package),
- every CLI command function (the ``func`` default of each ``flexrobot`` sub-command).

Each must have a numpydoc summary (a first docstring line), and every parameter of its
signature (of ``__init__`` for a class; ``self``/``cls`` and ``*args``/``**kwargs`` excepted)
must be documented in a ``Parameters`` (or ``Other Parameters``; for a class also
``Attributes``) section, as ``name : type`` or ``a, b : type``.

``docstrings_allowlist.txt`` lists today's exceptions, one ``module.qualname`` per line. It may
only shrink: a listed name that is now fully documented (or gone) fails the test as much as a
new undocumented name does.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import inspect
import pkgutil
import re
from pathlib import Path

import pytest

ALLOWLIST = Path(__file__).with_name("docstrings_allowlist.txt")
PACKAGES = ("flexrobot", "flexrobot.runner")
#: modules not imported: entry points whose import runs or needs something
SKIP_MODULES = {"flexrobot.__main__"}
_SECTIONS = {"Parameters", "Other Parameters", "Attributes"}
_UNDERLINE = re.compile(r"^\s*-{3,}\s*$")


def _modules():
    seen = {}
    for pkg_name in PACKAGES:
        pkg = importlib.import_module(pkg_name)
        seen[pkg_name] = pkg
        for info in pkgutil.walk_packages(pkg.__path__, prefix=pkg_name + "."):
            if info.name in SKIP_MODULES or info.name in seen:
                continue
            spec = importlib.util.find_spec(info.name)
            if spec is not None and spec.origin and not spec.origin.endswith(".py"):
                continue  # the compiled kernel: a C library loaded by ctypes, not a Python module
            seen[info.name] = importlib.import_module(info.name)
    return seen


def _key(obj) -> str:
    return f"{obj.__module__}.{obj.__qualname__}"


def public_api() -> dict[str, object]:
    """``{module.qualname: object}`` of the public API (see the module docstring)."""
    from pythonfmu import Fmi2Slave

    api: dict[str, object] = {}
    for name, mod in _modules().items():
        for attr in getattr(mod, "__all__", ()):
            obj = getattr(mod, attr)
            if (inspect.isclass(obj) or inspect.isfunction(obj)) and obj.__module__.startswith("flexrobot"):
                api.setdefault(_key(obj), obj)
        for obj in vars(mod).values():
            if inspect.isclass(obj) and issubclass(obj, Fmi2Slave) and obj.__module__ == name:
                api.setdefault(_key(obj), obj)
    for func in cli_commands():
        api.setdefault(_key(func), func)
    return api


def cli_commands() -> list:
    """The function behind every ``flexrobot`` sub-command (and each bench/report target)."""
    from flexrobot.cli import build_parser

    out = []
    parser = build_parser()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                func = sub.get_default("func")
                if func is None:
                    continue
                closure = inspect.getclosurevars(func).nonlocals if inspect.isfunction(func) else {}
                table = closure.get("table")
                if isinstance(table, dict):      # a target dispatcher: its targets are the commands
                    out.extend(table.values())
                else:
                    out.append(func)
    return out


def documented_parameters(doc: str, sections=_SECTIONS) -> set[str]:
    """Names documented in the numpydoc ``sections`` of a docstring.

    >>> sorted(documented_parameters('''Summary.
    ...
    ... Parameters
    ... ----------
    ... a, b : float
    ...     Two.
    ... c
    ...     Untyped.
    ... **kwargs : dict
    ...
    ... Returns
    ... -------
    ... d : int
    ... '''))
    ['a', 'b', 'c', 'kwargs']
    """
    lines = inspect.cleandoc(doc).splitlines()
    names: set[str] = set()
    section = None
    for i, line in enumerate(lines):
        if i + 1 < len(lines) and _UNDERLINE.match(lines[i + 1]) and line.strip():
            section = line.strip()
            continue
        if _UNDERLINE.match(line) or section not in sections:
            continue
        if line and not line[0].isspace():
            head = line.split(" : ")[0] if " : " in line else line.rstrip(":")
            for name in head.split(","):
                name = name.strip().lstrip("*")
                if name.isidentifier():
                    names.add(name)
    return names


def _own_doc(obj) -> str | None:
    doc = obj.__dict__.get("__doc__") if inspect.isclass(obj) else obj.__doc__
    if doc and inspect.isclass(obj) and doc.startswith(obj.__name__ + "("):
        return None                           # the signature dataclasses write, not a docstring
    return doc


def problems_of(obj) -> list[str]:
    """What is missing in ``obj``'s docstring (empty: fully documented)."""
    doc = _own_doc(obj)
    if not doc or not inspect.cleandoc(doc).splitlines()[0].strip():
        return ["no numpydoc summary"]
    if inspect.isclass(obj):
        init = obj.__dict__.get("__init__")
        target = init if init is not None else obj
        docs = documented_parameters(doc) | documented_parameters((init.__doc__ or "") if init else "")
    else:
        target, docs = obj, documented_parameters(doc)
    try:
        sig = inspect.signature(target)
    except (TypeError, ValueError):
        return []
    missing = [p.name for p in sig.parameters.values()
               if p.name not in ("self", "cls") and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
               and p.name not in docs]
    return [f"parameter {m!r} not documented" for m in missing]


def _allowlist() -> set[str]:
    return {ln.strip() for ln in ALLOWLIST.read_text().splitlines() if ln.strip() and not ln.startswith("#")}


@pytest.fixture(scope="module")
def api():
    return public_api()


def test_the_api_is_found(api):
    """The collection itself: the runner's entry points, an adapter class, a CLI command."""
    for name in ("flexrobot.runner.api.run_scene", "flexrobot.plant.plant_fmu.PlantFmu",
                 "flexrobot.runner.commands.cmd_run", "flexrobot.runner.structure.load_structure"):
        assert name in api, name


def test_public_api_is_documented(api):
    allowed = _allowlist()
    found = {name: problems_of(obj) for name, obj in sorted(api.items())}
    new = {n: p for n, p in found.items() if p and n not in allowed}
    assert not new, "undocumented public API (document it; do not add it to the allowlist):\n" + "\n".join(
        f"  {n}: {'; '.join(p)}" for n, p in new.items())


def test_allowlist_only_shrinks(api):
    allowed = _allowlist()
    stale = sorted(n for n in allowed if n not in api or not problems_of(api[n]))
    assert not stale, f"documented now (or gone): remove from {ALLOWLIST.name}:\n  " + "\n  ".join(stale)


def test_checker_catches_a_missing_parameter_and_summary():
    def f(a, b, *args, **kw):
        """Summary.

        Parameters
        ----------
        a : int
        """

    def g(x):
        pass

    assert problems_of(f) == ["parameter 'b' not documented"]
    assert problems_of(g) == ["no numpydoc summary"]
