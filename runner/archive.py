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


_SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
_SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"


def bind_parameter_set(ssd: bytes, ssv: bytes, root: str | os.PathLike = ".") -> bytes:
    """Merge a named parameter set into the components' own ParameterBindings.

    libcosim reads component-level bindings only, and of them the first set; a name it
    cannot apply is skipped with only a warning. So each value ``<instance>.<variable>`` of
    the set goes into the *first* ``ssd:ParameterBinding`` of component ``<instance>``, as
    the component-relative name ``<variable>`` (minus that binding's ``prefix``), replacing a
    value of the same name. A component without bindings gets one inline binding; a first
    binding that references an external ``.ssv`` (``source=``) is inlined with that file's
    values first. The parameter elements (their type and unit) are copied as written.

    Parameters
    ----------
    ssd : bytes
        The ``SystemStructure.ssd`` text.
    ssv : bytes
        The parameter set (an ``ssv:ParameterSet`` document, names ``<instance>.<variable>``).
    root : path-like
        Folder that a binding's ``source`` is relative to.

    Returns
    -------
    bytes
        The SSD with the values bound (UTF-8, with an XML declaration).

    Raises
    ------
    InvalidSystemStructure
        A value names no component of the SSD, has no ``.`` in its name, or does not start
        with the ``prefix`` of the binding it must go into.
    """
    from lxml import etree

    tree = etree.fromstring(ssd)
    pset = etree.fromstring(ssv)
    comps = {c.get("name"): c for c in tree.iter(f"{{{_SSD}}}Component")}
    problems: list[str] = []
    by_comp: dict[str, list] = {}
    for p in pset.iter(f"{{{_SSV}}}Parameter"):
        comp, dot, var = (p.get("name") or "").partition(".")
        if not dot or not var:
            problems.append(f"parameter set {pset.get('name')!r}: {p.get('name')!r} is not <instance>.<variable>")
        elif comp not in comps:
            problems.append(f"parameter set {pset.get('name')!r}: no component {comp!r} (for {p.get('name')})")
        else:
            by_comp.setdefault(comp, []).append((var, p))
    for comp, items in by_comp.items():
        el = comps[comp]
        bindings = el.find(f"{{{_SSD}}}ParameterBindings")
        if bindings is None:
            bindings = etree.Element(f"{{{_SSD}}}ParameterBindings")
            after = [el.find(f"{{{_SSD}}}{n}") for n in ("Connectors", "ElementGeometry")]
            after = [a for a in after if a is not None]
            if after:
                after[-1].addnext(bindings)
            else:
                el.insert(0, bindings)
        first = bindings.find(f"{{{_SSD}}}ParameterBinding")
        if first is None:
            first = etree.SubElement(bindings, f"{{{_SSD}}}ParameterBinding")
        values = first.find(f"{{{_SSD}}}ParameterValues")
        if values is None:
            values = etree.Element(f"{{{_SSD}}}ParameterValues")
            first.insert(0, values)
            src = first.attrib.pop("source", None)
            if src:
                inner = etree.parse(str(Path(root) / src)).getroot()
            else:
                inner = etree.Element(f"{{{_SSV}}}ParameterSet", version="1.0", name=f"{comp}-parameters")
            values.append(inner)
        inner = values.find(f"{{{_SSV}}}ParameterSet")
        params = inner.find(f"{{{_SSV}}}Parameters")
        if params is None:
            params = etree.SubElement(inner, f"{{{_SSV}}}Parameters")
        prefix = first.get("prefix") or ""
        for var, p in items:
            if not var.startswith(prefix):
                problems.append(f"parameter set {pset.get('name')!r}: {comp}.{var} does not start with the "
                                f"prefix {prefix!r} of {comp}'s first ParameterBinding")
                continue
            name = var[len(prefix):]
            for old in params.findall(f"{{{_SSV}}}Parameter"):
                if old.get("name") == name:
                    params.remove(old)
            new = etree.fromstring(etree.tostring(p))
            new.set("name", name)
            new.tail = None
            params.append(new)
    if problems:
        raise InvalidSystemStructure("parameter set", problems)
    return etree.tostring(tree, xml_declaration=True, encoding="UTF-8")
