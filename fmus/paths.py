"""Where flexrobot finds its scenes and puts its FMUs, in a checkout and in an installed package.

Two layouts:

- **a source checkout** (an editable install, ``pip install -e .``, or the tree on
  ``sys.path``): the package folder ``fmus/`` sits beside flexrobot's own ``pyproject.toml``.
  The scenes are the checkout's ``ssp/`` (what ``python -m flexrobot.studies.scenes``
  writes); FMUs are built into ``build/fmus/`` at the checkout's root.
- **an installed package** (``pip install .`` or a wheel): the scenes are the package data
  ``flexrobot/ssp/`` (``pyproject.toml`` maps the package ``flexrobot.ssp`` to ``ssp/``, so a
  wheel carries every scene file); FMUs are built into the user's cache folder,
  ``$XDG_CACHE_HOME/flexrobot/fmus`` (default ``~/.cache/flexrobot/fmus``), never into
  the current directory nor into ``site-packages``.

This module imports only the standard library (``flexrobot --help`` stays light).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["PACKAGE", "checkout_root", "scene_root", "fmu_cache_dir"]

#: the ``flexrobot`` package folder (``fmus/`` in a checkout, ``site-packages/flexrobot`` installed)
PACKAGE = Path(__file__).resolve().parent


def checkout_root(package: Path | None = None) -> Path | None:
    """The source checkout the package runs from, or None for an installed package.

    Parameters
    ----------
    package : pathlib.Path, optional
        The package folder to test (default :data:`PACKAGE`).

    Returns
    -------
    pathlib.Path or None
        The folder above ``package`` when it holds flexrobot's ``pyproject.toml``
        (``name = "flexrobot"``), else None.
    """
    root = (PACKAGE if package is None else Path(package)).parent
    pyproject = root / "pyproject.toml"
    try:
        if pyproject.is_file() and 'name = "flexrobot"' in pyproject.read_text(encoding="utf-8"):
            return root
    except OSError:
        pass
    return None


def scene_root(package: Path | None = None) -> Path:
    """The folder of the shipped scenes (``flexrobot scenes`` lists its sub-folders).

    Parameters
    ----------
    package : pathlib.Path, optional
        The package folder (default :data:`PACKAGE`).

    Returns
    -------
    pathlib.Path
        ``<checkout>/ssp`` in a source checkout, else the package data ``<package>/ssp``.
    """
    package = PACKAGE if package is None else Path(package)
    root = checkout_root(package)
    return root / "ssp" if root is not None else package / "ssp"


def fmu_cache_dir() -> Path:
    """The user's FMU cache folder, ``$XDG_CACHE_HOME/flexrobot/fmus``.

    Returns
    -------
    pathlib.Path
        ``$XDG_CACHE_HOME/flexrobot/fmus``, or ``~/.cache/flexrobot/fmus`` when
        ``XDG_CACHE_HOME`` is unset, empty or relative (the XDG base-directory specification
        says to ignore a relative path).
    """
    cache = os.environ.get("XDG_CACHE_HOME", "").strip()
    if not cache or not os.path.isabs(cache):
        cache = str(Path.home() / ".cache")
    return Path(cache) / "flexrobot" / "fmus"
