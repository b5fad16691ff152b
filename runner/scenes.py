"""Scene names: how ``flexrobot run SCENE`` finds an SSD and a parameter set.

A *scene reference* is one of

- a **scene name** under the repository's ``ssp/`` folder (see the naming rule below);
- a **folder** holding ``SystemStructure.ssd``;
- an ``.ssd`` **file** (a structural variant), resolved relative to its folder;
- an ``.ssp`` **archive** (extracted safely into a temporary folder for the run).

Naming rule for ``ssp/`` (what ``flexrobot scenes`` lists)
---------------------------------------------------------
For every folder ``ssp/<folder>/``:

``<folder>``
    ``ssp/<folder>/SystemStructure.ssd`` -- the scene itself.
``<folder>-<stem>`` (structural variant)
    every other ``ssp/<folder>/<stem>.ssd``, e.g. ``uncontrolled.ssd`` gives
    ``maneuver-uncontrolled`` (the same scene with a controller swapped for a pass-through).
``<folder>-<stem>`` (parameter variant)
    every ``ssp/<folder>/<stem>.ssv`` that no ``.ssd`` of the folder references through a
    ``ParameterBinding source=...``, e.g. ``alpha1.ssv`` gives ``maneuver-alpha1``: the scene's
    ``SystemStructure.ssd`` run with the *named parameter set* ``alpha1``. Parameter names in
    such a file are ``<instance>.<variable>``.

A structural variant wins over a parameter variant of the same stem. The one-line
description is the ``description`` attribute of the SSD's ``ssd:System`` (for a parameter
variant, of its ``ssv:ParameterSet`` if it has one).

The named scenes' folder is the application's ``scene_root`` (flexrobot: the checkout's ``ssp/``,
or the installed package's own copy, ``flexrobot/ssp/``), else ``ssp/`` in the current working
directory.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from lxml import etree

from flexrobot.errors import InvalidSystemStructure

SSD_NAME = "SystemStructure.ssd"
_NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}


@dataclass(frozen=True)
class SceneRef:
    """Where a scene lives.

    Attributes
    ----------
    name : str
        Scene name (used for the default output folder ``results/<name>/``).
    ssd : pathlib.Path
        The SSD file to run.
    root : pathlib.Path
        Folder that relative references (``resources/x.fmu``, ``x.ssv``) start from.
    parameter_set : str or None
        Named parameter set implied by the scene name (parameter variants).
    description : str
        One-line description.
    archive : pathlib.Path or None
        The ``.ssp`` the scene came from, if any.
    """

    name: str
    ssd: Path
    root: Path
    parameter_set: str | None = None
    description: str = ""
    archive: Path | None = None


def ssp_dir() -> Path:
    """Return the folder of the named scenes: the application's
    :attr:`~flexrobot.runner.extensions.Extensions.scene_root` if it is a folder, else ``./ssp``."""
    from flexrobot.runner.extensions import current

    here = current().scene_root
    if here is not None and Path(here).is_dir():
        return Path(here)
    return Path.cwd() / "ssp"


def _describe(path: Path, xpath: str) -> str:
    try:
        root = etree.parse(str(path)).getroot()
    except (etree.XMLSyntaxError, OSError):
        return "(unreadable)"
    el = root if xpath == "." else root.find(xpath, _NS)
    desc = (el.get("description") if el is not None else None) or root.get("description") or ""
    return " ".join(desc.split())


def _regular(paths) -> list[Path]:
    """The regular files among ``paths``: a FIFO named ``x.ssd`` would block its reader forever."""
    return [p for p in paths if p.is_file()]


def _bound_sources(folder: Path) -> set[str]:
    used: set[str] = set()
    for ssd in _regular(folder.glob("*.ssd")):
        try:
            root = etree.parse(str(ssd)).getroot()
        except (etree.XMLSyntaxError, OSError):
            continue
        for b in root.iter("{%s}ParameterBinding" % _NS["ssd"]):
            if b.get("source"):
                used.add(os.path.normpath(b.get("source")))
    return used


def scenes_in(folder: Path) -> list[SceneRef]:
    """List the runnable scenes of one scene folder (see the module's naming rule)."""
    folder = Path(folder)
    base = folder / SSD_NAME
    out: list[SceneRef] = []
    if base.is_file():
        out.append(SceneRef(folder.name, base, folder, None, _describe(base, "ssd:System")))
    stems = set()
    for ssd in sorted(_regular(folder.glob("*.ssd"))):
        if ssd.name == SSD_NAME:
            continue
        stems.add(ssd.stem)
        out.append(SceneRef(f"{folder.name}-{ssd.stem}", ssd, folder, None, _describe(ssd, "ssd:System")))
    if base.is_file():
        bound = _bound_sources(folder)
        for ssv in sorted(_regular(folder.glob("*.ssv"))):
            if ssv.stem in stems or os.path.normpath(ssv.name) in bound:
                continue
            desc = _describe(ssv, ".") or f"{folder.name} with parameter set {ssv.stem}"
            out.append(SceneRef(f"{folder.name}-{ssv.stem}", base, folder, ssv.stem, desc))
    return out


def list_scenes(root: Path | None = None) -> list[SceneRef]:
    """List every runnable scene under ``root`` (default :func:`ssp_dir`).

    Parameters
    ----------
    root : pathlib.Path, optional
        The folder whose sub-folders are scene folders (default :func:`ssp_dir`).

    Returns
    -------
    list of SceneRef
        The scenes of each sub-folder (:func:`scenes_in`), folders in name order; empty when
        ``root`` is not a folder.
    """
    root = ssp_dir() if root is None else Path(root)
    if not root.is_dir():
        return []
    out: list[SceneRef] = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        out.extend(scenes_in(folder))
    return out


def resolve_scene(ref: str | os.PathLike, extract_dir: Path | None = None) -> SceneRef:
    """Resolve a scene reference (name, folder, ``.ssd`` or ``.ssp``).

    Parameters
    ----------
    ref : str or path-like
        The reference given on the command line.
    extract_dir : pathlib.Path, optional
        Where to extract an ``.ssp`` archive (required for archives).

    Returns
    -------
    SceneRef

    Raises
    ------
    InvalidSystemStructure
        Nothing of that name exists.
    """
    p = Path(ref)
    if p.is_dir():
        ssd = p / SSD_NAME
        if not ssd.is_file():
            raise InvalidSystemStructure(str(p), f"folder has no {SSD_NAME}")
        return SceneRef(p.resolve().name, ssd, p, None, _describe(ssd, "ssd:System"))
    if p.is_file() and p.suffix == ".ssd":
        name = p.parent.resolve().name + ("" if p.name == SSD_NAME else f"-{p.stem}")
        return SceneRef(name, p, p.parent, None, _describe(p, "ssd:System"))
    if p.is_file() and p.suffix == ".ssp":
        from flexrobot.runner.archive import safe_extract

        if extract_dir is None:
            raise InvalidSystemStructure(str(p), "an .ssp archive needs an extraction folder")
        root = safe_extract(p, extract_dir)
        ssd = root / SSD_NAME
        if not ssd.is_file():
            raise InvalidSystemStructure(str(p), f"archive has no {SSD_NAME} at its top level")
        return SceneRef(p.stem, ssd, root, None, _describe(ssd, "ssd:System"), archive=p)
    if p.exists():
        raise InvalidSystemStructure(str(p), "not a scene: expected a folder, an .ssd or an .ssp file")
    known = list_scenes()
    for s in known:
        if s.name == str(ref):
            return s
    import difflib

    names = ", ".join(s.name for s in known) or "(none found in %s)" % ssp_dir()
    near = difflib.get_close_matches(str(ref), [s.name for s in known], n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    raise InvalidSystemStructure(str(ref), f"no such scene, file or folder{hint} (known scenes: {names})")
