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

from flexrobot.runner.api import load_scene, open_scene, pack_scene, run_scene, run_structure, validate_path
from flexrobot.runner.results import Result
from flexrobot.runner.scenes import SceneRef, list_scenes, resolve_scene
from flexrobot.runner.structure import SystemStructure, load_structure

__all__ = ["run_scene", "run_structure", "load_scene", "open_scene", "pack_scene", "validate_path",
           "Result", "SceneRef", "list_scenes", "resolve_scene", "SystemStructure", "load_structure"]
