"""Safe handling of ``.ssp`` archives (zip files).

:func:`safe_extract` refuses entries that would escape the target directory (``../``),
absolute paths (``/x``, ``C:\\x``) and symbolic links, and refuses an empty archive, before
writing anything. :func:`write_archive` writes an archive atomically.
"""

from __future__ import annotations

import os
import stat
import tempfile
import zipfile
from pathlib import Path, PurePosixPath, PureWindowsPath

from flexrobot.errors import InvalidSystemStructure, UnsafeArchive


def _entry_problem(info: zipfile.ZipInfo) -> str | None:
    name = info.filename
    if name.startswith(("/", "\\")) or PureWindowsPath(name).drive:
        return f"entry {name!r} is an absolute path"
    parts = PurePosixPath(name.replace("\\", "/")).parts
    if ".." in parts:
        return f"entry {name!r} escapes the target directory"
    mode = (info.external_attr >> 16) & 0xFFFF
    if stat.S_ISLNK(mode):
        return f"entry {name!r} is a symbolic link"
    return None


def check_archive(path: str | os.PathLike) -> list[zipfile.ZipInfo]:
    """Check an archive's entries without extracting it.

    Parameters
    ----------
    path : path-like
        The ``.ssp`` (zip) file.

    Returns
    -------
    list of zipfile.ZipInfo
        The entries (all safe).

    Raises
    ------
    InvalidSystemStructure
        The file is not a zip archive or it is empty.
    UnsafeArchive
        An entry is absolute, escapes the target directory or is a link (all are listed).
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
    except (zipfile.BadZipFile, OSError) as exc:
        raise InvalidSystemStructure(str(path), f"not a readable .ssp (zip) archive: {exc}") from None
    if not [i for i in infos if not i.is_dir()]:
        raise InvalidSystemStructure(str(path), "the archive is empty (no SystemStructure.ssd)")
    problems = [p for p in map(_entry_problem, infos) if p]
    if problems:
        raise UnsafeArchive(f"{path}: unsafe archive, refusing to extract: " + "; ".join(problems))
    return infos


def safe_extract(path: str | os.PathLike, target: str | os.PathLike) -> Path:
    """Extract an ``.ssp`` archive into ``target`` after checking every entry.

    Parameters
    ----------
    path : path-like
        The archive.
    target : path-like
        An existing directory.

    Returns
    -------
    pathlib.Path
        ``target``, resolved.
    """
    infos = check_archive(path)
    target = Path(target).resolve()
    with zipfile.ZipFile(path) as zf:
        for info in infos:
            dest = (target / info.filename).resolve()
            if target != dest and target not in dest.parents:  # belt and braces
                raise UnsafeArchive(f"{path}: entry {info.filename!r} escapes the target directory")
            zf.extract(info, target)
    return target


def write_archive(out: str | os.PathLike, members: dict[str, bytes | Path]) -> Path:
    """Write a zip archive atomically (:func:`flexrobot.runner.outcome.atomic_write`; the umask
    decides the mode).

    Parameters
    ----------
    out : path-like
        Destination ``.ssp`` file.
    members : dict
        Archive name -> bytes or a file to copy.

    Returns
    -------
    pathlib.Path
        The written archive.
    """
    from flexrobot.runner.outcome import atomic_write

    out = Path(out)
    with atomic_write(out, "wb") as fh, zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, content in members.items():
            if isinstance(content, (bytes, bytearray)):
                zf.writestr(name, content)
            else:
                zf.write(content, name)
    return out
