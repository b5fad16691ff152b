"""Resolve the metrics hooks that scenes name in their ``flexrobot:Metrics`` annotation.

A scene names its hook by module and function (``<flexrobot:Metrics module="..."
function="..."/>``). These names are part of the scene format: packed ``.ssp`` files carry them.
:func:`resolve` maps them to functions through real imports (no string-named import of a
project module); names from before the restructuring of the package layout resolve through
:data:`ALIASES` with a deprecation message. A module outside ``flexrobot`` (a user's own hook)
is imported by name.
"""

from __future__ import annotations

import importlib
import sys
import warnings
from typing import Callable

__all__ = ["ALIASES", "MODULES", "resolve"]

#: module paths of earlier releases -> their current module
ALIASES = {
    "flexrobot.controllers.maneuver_metrics": "flexrobot.studies.maneuver.metrics",
    "flexrobot.controllers.docking_metrics": "flexrobot.studies.docking.metrics",
    "flexrobot.controllers.docking3d_metrics": "flexrobot.studies.docking3d.metrics",
    "flexrobot.runner.sweep_studies": "flexrobot.studies.sweeps",
}


def _maneuver():
    from flexrobot.studies.maneuver import metrics

    return metrics


def _docking():
    from flexrobot.studies.docking import metrics

    return metrics


def _docking3d():
    from flexrobot.studies.docking3d import metrics

    return metrics


def _sweeps():
    from flexrobot.studies import sweeps

    return sweeps


def _runner_sweep_metrics():
    from flexrobot.runner import sweep_metrics

    return sweep_metrics


#: current hook modules of the project -> loader
MODULES: dict[str, Callable] = {
    "flexrobot.runner.sweep_metrics": _runner_sweep_metrics,
    "flexrobot.studies.maneuver.metrics": _maneuver,
    "flexrobot.studies.docking.metrics": _docking,
    "flexrobot.studies.docking3d.metrics": _docking3d,
    "flexrobot.studies.sweeps": _sweeps,
}

_WARNED: set = set()


def resolve(module: str, function: str) -> Callable:
    """Return the hook function ``module:function``.

    Parameters
    ----------
    module : str
        The annotation's ``module`` (a current name, an old name in :data:`ALIASES`, or a
        module outside ``flexrobot``).
    function : str
        The annotation's ``function``.

    Returns
    -------
    callable
        ``hook(result) -> dict``.

    Raises
    ------
    LookupError
        ``module`` names no known project module.
    AttributeError
        The module has no such function.
    """
    if module in ALIASES:
        new = ALIASES[module]
        if module not in _WARNED:
            _WARNED.add(module)
            msg = (f"metrics hook module {module!r} is deprecated; it moved to {new!r} "
                   f"(regenerate or edit the scene's flexrobot:Metrics annotation)")
            warnings.warn(msg, DeprecationWarning, stacklevel=2)
            print(f"flexrobot: warning: {msg}", file=sys.stderr)
        module = new
    if module.split(".")[0] == "flexrobot":
        if module not in MODULES:
            raise LookupError(f"unknown flexrobot metrics module {module!r}; known: {sorted(MODULES)}")
        mod = MODULES[module]()
    else:
        mod = importlib.import_module(module)
    return getattr(mod, function)
