"""Safe handling of ``.ssp`` archives (zip files).

:func:`safe_extract` refuses entries that would escape the target directory (``../``),
absolute paths (``/x``, ``C:\\x``) and symbolic links, refuses an empty archive, and refuses a
*zip bomb* -- more than :data:`MAX_BYTES` uncompressed in all, or an entry of more than
:data:`RATIO_FLOOR` bytes compressed more than :data:`MAX_RATIO` times -- before writing
anything. The limits are overridden by the environment variables ``FLEXROBOT_SSP_MAX_BYTES``
and ``FLEXROBOT_SSP_MAX_RATIO`` (``0``: no limit) or by :func:`check_archive`'s arguments.
:func:`write_archive` writes an archive atomically.
"""

from __future__ import annotations

import os
import stat
import tempfile
import zipfile
import zlib
from pathlib import Path, PurePosixPath, PureWindowsPath

from flexrobot.errors import InvalidSystemStructure, UnsafeArchive


#: default cap on the uncompressed size of an archive (bytes): 1 GiB
MAX_BYTES = 1 << 30
#: default cap on an entry's compression ratio (uncompressed / compressed)
MAX_RATIO = 200
#: entries up to this uncompressed size (bytes) are not held to :data:`MAX_RATIO`
RATIO_FLOOR = 1 << 20


def archive_limits(max_bytes: int | None = None, max_ratio: float | None = None) -> tuple[int, float]:
    """The zip-bomb limits: the arguments, else the environment, else the defaults.

    Parameters
    ----------
    max_bytes : int, optional
        Cap on the total uncompressed size (bytes); else ``FLEXROBOT_SSP_MAX_BYTES``, else
        :data:`MAX_BYTES`. 0: no cap.
    max_ratio : float, optional
        Cap on an entry's compression ratio; else ``FLEXROBOT_SSP_MAX_RATIO``, else
        :data:`MAX_RATIO`. 0: no cap.

    Returns
    -------
    (int, float)
        ``(max_bytes, max_ratio)``.

    Raises
    ------
    UsageError
        An environment value that is not a non-negative number.
    """
    from flexrobot.errors import UsageError

    def pick(arg, env, default, kind):
        if arg is not None:
            return kind(arg)
        raw = os.environ.get(env)
        if raw is None or raw.strip() == "":
            return default
        try:
            v = kind(float(raw))
        except ValueError:
            v = -1
        if v < 0:
            raise UsageError(f"{env}={raw!r}: expected a non-negative number (0: no limit)")
        return v

    return (pick(max_bytes, "FLEXROBOT_SSP_MAX_BYTES", MAX_BYTES, int),
            pick(max_ratio, "FLEXROBOT_SSP_MAX_RATIO", MAX_RATIO, float))


def _bomb_problems(infos: list[zipfile.ZipInfo], max_bytes: int, max_ratio: float) -> list[str]:
    problems = []
    total = sum(i.file_size for i in infos)
    if max_bytes and total > max_bytes:
        problems.append(f"{total} bytes uncompressed, more than the limit of {max_bytes} "
                        f"(FLEXROBOT_SSP_MAX_BYTES)")
    if max_ratio:
        for i in infos:
            ratio = i.file_size / max(i.compress_size, 1)
            if i.file_size > RATIO_FLOOR and ratio > max_ratio:
                problems.append(f"entry {i.filename!r} expands {ratio:.0f} times ({i.compress_size} -> "
                                f"{i.file_size} bytes), more than the limit of {max_ratio:g} "
                                f"(FLEXROBOT_SSP_MAX_RATIO)")
    return problems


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


def check_archive(path: str | os.PathLike, *, max_bytes: int | None = None,
                  max_ratio: float | None = None) -> list[zipfile.ZipInfo]:
    """Check an archive's entries without extracting it.

    Parameters
    ----------
    path : path-like
        The ``.ssp`` (zip) file.
    max_bytes, max_ratio : optional
        Zip-bomb limits (see :func:`archive_limits`).

    Returns
    -------
    list of zipfile.ZipInfo
        The entries (all safe).

    Raises
    ------
    InvalidSystemStructure
        The file is not a zip archive or it is empty.
    UnsafeArchive
        An entry is absolute, escapes the target directory or is a link, or the archive
        exceeds the zip-bomb limits (all are listed).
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
    problems += _bomb_problems(infos, *archive_limits(max_bytes, max_ratio))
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
            try:  # zipfile stops at the declared size, and a lying entry fails its CRC check
                zf.extract(info, target)
            except (zipfile.BadZipFile, EOFError, zlib.error) as exc:
                raise InvalidSystemStructure(str(path), f"entry {info.filename!r} is corrupt: {exc}") from None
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
