"""flexrobot.runner: generic SSP-driven fixed-step co-simulation master (knows nothing of robotics).

Layers (as libcosim splits its master):

- :mod:`~flexrobot.runner.scenes` / :mod:`~flexrobot.runner.structure` -- find, parse and
  validate an SSD into frozen plain data;
- :mod:`~flexrobot.runner.algorithm` -- ticks, ordering (Gauss--Seidel / Jacobi), transfers;
- :mod:`~flexrobot.runner.execution` -- FMU instances from instantiation to freeing;
- :mod:`~flexrobot.runner.results` -- CSV, JSON summary, plots, progress, metrics hook;
- :mod:`~flexrobot.runner.api` -- :func:`run_scene` and friends; :mod:`~flexrobot.runner.commands`
  -- the CLI sub-commands; :mod:`~flexrobot.runner.bench` -- ``flexrobot bench runner``.
"""

#: public name -> module; imported on first use (PEP 562) so that ``flexrobot --help`` and
#: ``import flexrobot.runner.cli`` import no numpy, lxml or fmpy
_EXPORTS = {
    "run_scene": "api", "run_structure": "api", "load_scene": "api", "open_scene": "api",
    "pack_scene": "api", "validate_path": "api", "Result": "results", "SceneRef": "scenes",
    "list_scenes": "scenes", "resolve_scene": "scenes", "SystemStructure": "structure",
    "load_structure": "structure",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str):
    where = _EXPORTS.get(name)
    if where == "api":
        from flexrobot.runner import api as module
    elif where == "results":
        from flexrobot.runner import results as module
    elif where == "scenes":
        from flexrobot.runner import scenes as module
    elif where == "structure":
        from flexrobot.runner import structure as module
    else:
        raise AttributeError(f"module 'flexrobot.runner' has no attribute {name!r}")
    value = getattr(module, name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
