"""What an application plugs into the generic master.

The runner knows nothing of robotics: it never imports a flexrobot module other than
:mod:`flexrobot.errors` (an import contract checks this). What it needs from the application
is injected here, once, by the application's entry point (``flexrobot.app.install``, called by
the ``flexrobot`` CLI):

- ``fmu_resolver(source, root) -> Path | None``: an FMU that is not in the scene folder, e.g.
  ``resources/<name>.fmu`` built on demand;
- ``metrics_resolver(module, function) -> callable``: the function named by a scene's
  ``flexrobot:Metrics`` annotation (module references held in scene data are part of the
  scene format: the resolver keeps old names working);
- ``scene_root``: the folder whose sub-folders are the named scenes (``flexrobot scenes``);
- ``studies``: ``{name: study}`` for ``flexrobot sweep --study``; a study has ``scene``,
  ``grid``, ``fixed``, ``metrics`` and an optional ``expand(settings) -> settings`` callable;
- ``version``: the application's version string.

Without an application, the master still runs scenes whose FMUs sit in the scene folder or an
archive; a metrics hook then fails with a clear message.

Each field is a plain picklable value or a module-level function, so that sweep workers in
other processes (the process pool, Dask) receive the same extensions with their task.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping

__all__ = ["Extensions", "install", "current"]


@dataclass(frozen=True)
class Extensions:
    """The application's hooks into the master (see the module docstring).

    Parameters
    ----------
    fmu_resolver : callable, optional
        ``fmu_resolver(source, root) -> Path | None`` for FMUs not found in the scene folder.
    metrics_resolver : callable, optional
        ``metrics_resolver(module, function) -> callable`` for ``flexrobot:Metrics`` hooks.
    scene_root : Path, optional
        Folder of the named scenes.
    studies : Mapping, optional
        Named sweep studies.
    version : str
        Version string printed by ``--version`` and recorded in result summaries.
    """

    fmu_resolver: Callable[[str, Path], Path | None] | None = None
    metrics_resolver: Callable[[str, str], Callable] | None = None
    scene_root: Path | None = None
    studies: Mapping[str, Any] = field(default_factory=dict)
    version: str = "unknown"


_CURRENT = Extensions()


def install(ext: Extensions | None = None, **changes) -> Extensions:
    """Install ``ext`` (or the current extensions with ``changes``); returns the previous ones.

    Parameters
    ----------
    ext : Extensions, optional
        The new extensions; default: the current ones.
    **changes
        Fields to replace in ``ext``.

    Returns
    -------
    Extensions
        The extensions in force before the call (to restore them).
    """
    global _CURRENT
    old = _CURRENT
    _CURRENT = replace(ext if ext is not None else _CURRENT, **changes)
    return old


def current() -> Extensions:
    """Return the extensions in force.

    Returns
    -------
    Extensions
        What :func:`install` set last (empty by default).
    """
    return _CURRENT
