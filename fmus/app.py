"""The flexrobot application: plugs the robotics into the generic master.

:func:`install` gives the runner (:mod:`flexrobot.runner.extensions`) what it must not import
itself: the FMU builder as its resolver for ``resources/<name>.fmu``, the metrics-hook
resolver (:func:`flexrobot.studies.hooks.resolve`), the shipped scenes' folder, the sweep
studies and the version. The ``flexrobot`` CLI calls it first; scripts and notebooks that use
:mod:`flexrobot.runner` directly call it once::

    import flexrobot.app
    flexrobot.app.install()
"""

from __future__ import annotations

from pathlib import Path

from flexrobot import __version__

__all__ = ["install", "fmu_resolver", "scene_root"]


def fmu_resolver(source: str, root: Path) -> Path | None:
    """Build ``resources/<name>.fmu`` on demand when ``name`` is a registered FMU.

    Parameters
    ----------
    source : str
        The component's ``source`` attribute in the SSD.
    root : Path
        The scene folder (unused: FMUs in the folder are found before this resolver).

    Returns
    -------
    Path or None
        The built FMU, or None if ``source`` names no registered FMU.
    """
    p = Path(source)
    if p.suffix != ".fmu":
        return None
    from flexrobot.build import REGISTRY, ensure_built

    if p.stem not in REGISTRY:
        return None
    return Path(ensure_built(p.stem))


def scene_root() -> Path:
    """Return the shipped scenes' folder (``ssp/`` beside the package source).

    Returns
    -------
    Path
    """
    return Path(__file__).resolve().parent.parent / "ssp"


def install() -> None:
    """Install the application's extensions into the runner (idempotent)."""
    from flexrobot.runner.extensions import Extensions, install as _install
    from flexrobot.studies.hooks import resolve
    from flexrobot.studies.sweeps import STUDIES

    _install(Extensions(fmu_resolver=fmu_resolver, metrics_resolver=resolve, scene_root=scene_root(),
                        studies=dict(STUDIES), version=__version__))
