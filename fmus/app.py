"""The flexrobot application: plugs the robotics into the generic master.

:func:`install` gives the runner (:mod:`flexrobot.runner.extensions`) what it must not import
itself: the FMU builder as its resolver for ``resources/<name>.fmu``, the metrics-hook
resolver (:func:`flexrobot.studies.hooks.resolve`), the shipped scenes' folder (the checkout's
``ssp/`` or, installed, the package's own copy: :mod:`flexrobot.paths`), the sweep
studies and the version. The ``flexrobot`` CLI calls it first; scripts and notebooks that use
:mod:`flexrobot.runner` directly call it once::

    import flexrobot.app
    flexrobot.app.install()
"""

from __future__ import annotations

import sys
from pathlib import Path

from flexrobot import __version__

__all__ = ["install", "fmu_resolver", "announce_build", "scene_root"]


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
    return Path(ensure_built(p.stem, announce=announce_build))


def announce_build(name: str, out_dir: Path) -> None:
    """Say on stderr which FMU is being built and into which folder (a first use takes seconds).

    Parameters
    ----------
    name : str
        The registered FMU name.
    out_dir : Path
        The folder it is built into (:func:`flexrobot.build.default_out_dir`: ``build/fmus`` of
        a checkout, else ``$XDG_CACHE_HOME/flexrobot/fmus``).
    """
    print(f"flexrobot: building {name}.fmu into {out_dir}", file=sys.stderr, flush=True)


def scene_root() -> Path:
    """Return the shipped scenes' folder: ``ssp/`` of the source checkout, or in an installed
    package its own copy, the package data ``flexrobot/ssp/`` (:func:`flexrobot.paths.scene_root`).

    Returns
    -------
    Path
    """
    from flexrobot.paths import scene_root as _scene_root

    return _scene_root()


def install() -> None:
    """Install the application's extensions into the runner (idempotent)."""
    from flexrobot.runner.extensions import Extensions, install as _install
    from flexrobot.studies.hooks import resolve
    from flexrobot.studies.sweeps import STUDIES

    _install(Extensions(fmu_resolver=fmu_resolver, metrics_resolver=resolve, scene_root=scene_root(),
                        studies=dict(STUDIES), version=__version__))
