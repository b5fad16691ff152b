"""The layering rules of DESIGN.md §1-2, as import contracts checked on the source.

Every ``import`` and ``from ... import`` statement of every module is parsed (module level and
inside functions alike, relative imports resolved), and each contract lists what a layer may
not import. ``import-linter`` cannot see this layout (the runner's package lives outside the
``flexrobot`` folder, ``package-dir`` in pyproject.toml), so this test is its equivalent; it
checks itself on deliberate violations (:func:`test_contracts_catch_a_deliberate_violation`).

The layers:

- physics and numerics: ``robot``, ``robot3d``, ``numerics``, ``kernel``;
- the FMU adapter base ``fmi`` and the adapters ``plant``, ``controllers``, ``blocks``;
- the builder ``build``;
- the generic master ``runner`` (knows no robotics);
- ``studies``, ``app`` and ``cli``: may import everything.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE_DIRS = {"flexrobot": ROOT / "fmus", "flexrobot.runner": ROOT / "runner"}

PHYSICS = ("flexrobot.robot", "flexrobot.robot3d", "flexrobot.numerics", "flexrobot.kernel")
ADAPTERS = ("flexrobot.fmi", "flexrobot.plant", "flexrobot.controllers", "flexrobot.blocks")
TOP = ("flexrobot.studies", "flexrobot.app", "flexrobot.cli", "flexrobot.__main__")

#: (name, modules the contract covers, forbidden imports, allowed exceptions)
CONTRACTS = [
    ("the runner imports nothing of flexrobot but flexrobot.errors",
     ("flexrobot.runner",), ("flexrobot",), ("flexrobot.runner", "flexrobot.errors")),
    ("physics imports no pythonfmu, runner, matplotlib, adapters, builder or studies",
     PHYSICS, ("pythonfmu", "matplotlib", "fmpy", "flexrobot.runner", "flexrobot.build", *ADAPTERS, *TOP), ()),
    ("adapters import physics and fmi, never studies, the runner or the CLI",
     ADAPTERS, ("flexrobot.runner", "flexrobot.build", "matplotlib", "fmpy", *TOP), ()),
    ("the builder imports no studies, runner or CLI",
     ("flexrobot.build",), ("flexrobot.runner", "matplotlib", *TOP), ()),
    ("errors import nothing of flexrobot", ("flexrobot.errors",), ("flexrobot",), ()),
]

#: modules allowed to call importlib.import_module, and why
STRING_IMPORTS = {
    "flexrobot.build": "the FMU registry's 'module:Class' entries (data, part of the scene format)",
    "flexrobot.studies.hooks": "a user's own metrics module outside flexrobot",
}


def _module_files():
    out = {}
    for pref, d in PACKAGE_DIRS.items():
        for p in d.rglob("*.py"):
            rel = p.relative_to(d).with_suffix("")
            parts = list(rel.parts)
            is_pkg = parts[-1] == "__init__"
            if is_pkg:
                parts = parts[:-1]
            name = ".".join([pref, *parts])
            if pref == "flexrobot" and parts[:1] == ["runner"]:
                continue
            out[name] = (p, is_pkg)
    return out


@functools.lru_cache(maxsize=None)
def imports_of(source: str, name: str, is_pkg: bool) -> tuple[tuple[str, int], ...]:
    """Absolute names imported by a module's source, with line numbers (parsed once per source)."""
    package = name if is_pkg else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                if node.level > 1:
                    base = base[: len(base) - (node.level - 1)]
                full = ".".join(base + ([node.module] if node.module else []))
            else:
                full = node.module or ""
            found.append((full, node.lineno))
            found += [(f"{full}.{a.name}", node.lineno) for a in node.names]
    return tuple(found)


def _within(name: str, prefixes) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def violations(modules: dict[str, tuple[str, bool]]) -> list[str]:
    """Every contract violation of ``{module: (source, is_package)}``."""
    out = []
    for cname, covered, forbidden, allowed in CONTRACTS:
        for mod, (src, is_pkg) in sorted(modules.items()):
            if not _within(mod, covered):
                continue
            for imp, line in imports_of(src, mod, is_pkg):
                if _within(imp, forbidden) and not _within(imp, allowed) and not _within(imp, (mod,)):
                    if imp.rpartition(".")[0] in modules and imp not in modules and not _within(
                            imp.rpartition(".")[0], forbidden):
                        continue  # `from allowed.pkg import name` (a name, not a module)
                    out.append(f"{cname}: {mod}:{line} imports {imp}")
    for mod, (src, _) in sorted(modules.items()):
        if "import_module(" in src and mod not in STRING_IMPORTS:
            out.append(f"no string-named imports: {mod} calls importlib.import_module")
        if "__import__(" in src:
            out.append(f"no string-named imports: {mod} calls __import__")
    return out


@pytest.fixture(scope="module")
def sources():
    return {m: (p.read_text(encoding="utf-8"), pkg) for m, (p, pkg) in _module_files().items()}


def test_every_layer_keeps_its_contract(sources):
    assert len(sources) > 60, sorted(sources)
    problems = violations(sources)
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("module, source, expect", [
    ("flexrobot.runner.structure", "from flexrobot.build import ensure_built\n", "the runner"),
    ("flexrobot.runner.api", "def f():\n    import flexrobot.studies.hooks\n", "the runner"),
    ("flexrobot.robot.model", "import pythonfmu\n", "physics"),
    ("flexrobot.robot.model", "from ..fmi import Port\n", "physics"),
    ("flexrobot.numerics.lqr", "import matplotlib.pyplot as plt\n", "physics"),
    ("flexrobot.controllers.docking.vibration_fmu", "from flexrobot.studies.docking import loop\n", "adapters"),
    ("flexrobot.plant.plant_fmu", "from ..runner import run_scene\n", "adapters"),
    ("flexrobot.blocks.target", "import importlib\nimportlib.import_module('flexrobot.robot')\n", "string-named"),
])
def test_contracts_catch_a_deliberate_violation(sources, module, source, expect):
    """Each contract fails on a violation planted in a copy of the real sources."""
    planted = dict(sources)
    src, pkg = planted[module]
    planted[module] = (src + "\n" + source, pkg)
    new = set(violations(planted)) - set(violations(sources))
    assert new, f"planted {source!r} in {module} was not caught"
    assert any(expect in v for v in new), new


def test_allowed_imports_pass(sources):
    planted = dict(sources)
    src, pkg = planted["flexrobot.runner.api"]
    planted["flexrobot.runner.api"] = (src + "\nfrom flexrobot.errors import FlexrobotError\n", pkg)
    src, pkg = planted["flexrobot.studies.bench_all"]
    planted["flexrobot.studies.bench_all"] = (src + "\nimport pythonfmu\nfrom flexrobot.runner import api\n", pkg)
    assert set(violations(planted)) == set(violations(sources))
