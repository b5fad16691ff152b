"""Build flexrobot's FMUs (``flexrobot build``) and keep them up to date (:func:`ensure_built`).

An FMI 2 model description is static, so every structural choice (plant preset, modes per
arm, shape family, ...) is fixed when an FMU is built. Each buildable FMU is one entry of
:data:`REGISTRY`: a name, an adapter class (``"module:Class"``) and build-time constants.

Building an entry
-----------------
1. The adapter's :meth:`~flexrobot.fmi.FlexrobotSlave.resolve_constants` completes the
   constants at build time (the plant precomputes its port table from the model), so the
   FMU's ``__init__`` stays cheap.
2. The import closure of the adapter inside the ``flexrobot`` namespace (found with
   :mod:`ast`, relative and absolute imports, parent packages included) is copied into a
   **bundled package** ``_fr_<hash>`` with every ``flexrobot.`` import rewritten. Imports
   outside the namespace must be the standard library, numpy, scipy or pythonfmu: a host
   needs only Python with numpy and scipy, no flexrobot install.
3. A generated script ``flexrobot_<slug>_<hash8>.py`` defines the FMU class
   ``Flexrobot<CamelName>`` as a subclass of the adapter with the constants embedded.
4. pythonfmu packs the FMU (``canGetAndSetFMUstate`` and ``canSerializeFMUstate`` true); the
   model description comes out validation-clean from :meth:`FlexrobotSlave.to_xml`, and
   ``fmpy.validation.validate_fmu`` is run on the result (any problem is a
   :class:`~flexrobot.errors.BuildFailed`). A checked-hash ``.pyc`` is added beside every
   bundled source, so a host does not compile the bundle at each load (:func:`_add_bytecode`).
   On Linux, pythonfmu's ``binaries/linux64`` library is replaced by flexrobot's patched build of
   it (:func:`export_library`: error-level messages reach the host whatever ``loggingOn`` says,
   no double free after fmi2Fatal); without it, pythonfmu's ships with an
   :class:`ExportFallbackWarning`.
5. The file is written atomically to ``<out>/<name>.fmu`` (default ``build/fmus/`` at the
   repository root of a source checkout, else ``$XDG_CACHE_HOME/flexrobot/fmus``:
   :func:`default_out_dir`).

Why unique names: in one Python host the FMU script and every bundled module are imported by
name, and the first import wins: two FMUs bundling the same module name would share one copy
(DESIGN.md §4). The hash covers the bundled sources, the resolved constants, the adapter and
the pythonfmu version, so two different builds never share a module.

Naming scheme
-------------
========================  =================================================
FMU file and modelName    ``<name>.fmu``; plants: ``plant_<preset>_n<modes>_<family>``,
                          e.g. ``plant_lim1992_n5_quasi-comparison.fmu``
modelIdentifier / class   ``Flexrobot`` + CamelCase of the name, hyphenated words as
                          initials: ``FlexrobotPlantLim1992N5Qc``
slave script (module)     ``flexrobot_plant_lim1992_n5_qc_<hash8>.py``
bundled core package      ``_fr_<hash10>``
========================  =================================================

Registering an FMU: one row of the table :data:`flexrobot.build.registry.TABLE` (data; read by
:func:`load_registry` when this module is imported)::

    {"name": "lqr_lim1992_n5", "adapter": "flexrobot.controllers.lqr_fmu:LqrFmu",
     "constants": {"preset": "lim1992", "modes": 5}}

``constants`` are the build-time constants (JSON-compatible values); ``"default": False`` keeps an
entry out of a plain ``flexrobot build``. :func:`add_fmu` registers one at run time.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import dataclasses
import hashlib
import importlib
import importlib.machinery
import importlib.util
import json
import os
import re
import shutil
import sys
import tempfile
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

from flexrobot.errors import BuildFailed, InvalidParameter, UsageError

__all__ = ["FmuSpec", "REGISTRY", "add_fmu", "add_plant", "plant_name", "build", "ensure_built",
           "default_out_dir", "plan", "register", "main", "load_registry", "export_library", "loader_library", "python_config", "replace_export_library",
           "ExportFallbackWarning", "EXPORT_LIBRARY"]

NAMESPACE = "flexrobot"
#: modules outside the flexrobot namespace that a bundled FMU may import
ALLOWED_EXTERNAL = frozenset({"numpy", "scipy", "pythonfmu"}) | frozenset(sys.stdlib_module_names)
#: bump when the generated layout changes (part of the build hash)
BUILD_FORMAT = 2
_NAME_RE = re.compile(r"^[a-z][a-z0-9]*([_-][a-z0-9]+)*$")

#: flexrobot's build of pythonfmu's FMI export library (``setup.py`` compiles it from
#: ``fmus/fmi/export``), shipped in every FMU in place of ``binaries/linux64`` of pythonfmu's
EXPORT_LIBRARY = Path(__file__).resolve().parents[1] / "fmi" / "_pythonfmu_export.so"
_EXPORT_SOURCES = Path(__file__).resolve().parents[1] / "fmi" / "export"
_EXPORT_MARK = b"FLEXROBOT_EXPORT_SHA256="
#: the FMUs' model library (``setup.py`` compiles ``fmus/fmi/export/loader/loader.c``): it loads
#: libpython when the host has none and forwards every FMI call to the export library beside it
LOADER_LIBRARY = Path(__file__).resolve().parents[1] / "fmi" / "_pythonfmu_loader.so"
_LOADER_SOURCE = _EXPORT_SOURCES / "loader" / "loader.c"
_LOADER_MARK = b"FLEXROBOT_LOADER_SHA256="
#: the names, in ``binaries/linux64``, of the export library and of the loader's Python settings
EXPORT_NAME_IN_FMU = "_pythonfmu_export.so"
PYTHON_CONFIG_NAME = "flexrobot-python.cfg"


class ExportFallbackWarning(RuntimeWarning):
    """An FMU is built with pythonfmu's own export library (no C++ compiler at install, or a stale
    build): its error messages reach a host only if the host enables logging, and a Python
    exception in the FMU (fmi2Fatal) corrupts the heap at fmi2FreeInstance."""


def _export_sources_sha256() -> str | None:
    """SHA-256 over the export library's sources, as ``setup.py`` compiles it in (None: no sources)."""
    if not _EXPORT_SOURCES.is_dir():
        return None
    h = hashlib.sha256()
    for folder in ("fmi", "pythonfmu"):
        for f in sorted((_EXPORT_SOURCES / folder).iterdir(), key=lambda p: p.name):
            if f.name.endswith((".h", ".hpp", ".cpp")):
                h.update(f"{folder}/{f.name}".encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def export_library() -> tuple[Path | None, str]:
    """The patched export library to ship, or None and why pythonfmu's own is shipped instead.

    The library is used when it exists and was built from the sources in ``fmus/fmi/export``
    (their SHA-256 is compiled in; an in-place build older than the sources is refused). Only
    the ``linux64`` binary is replaced; ``FLEXROBOT_PYTHONFMU_EXPORT=pythonfmu`` forces
    pythonfmu's own (for comparisons).

    Returns
    -------
    (Path or None, str)
        The library and ``"flexrobot"``, or None and the reason.
    """
    if os.environ.get("FLEXROBOT_PYTHONFMU_EXPORT", "").strip() == "pythonfmu":
        return None, "FLEXROBOT_PYTHONFMU_EXPORT=pythonfmu"
    if not sys.platform.startswith("linux"):
        return None, f"the patched library is built on Linux only (platform {sys.platform})"
    if not EXPORT_LIBRARY.is_file():
        return None, (f"{EXPORT_LIBRARY.name} was not built (no C++ compiler at install? reinstall with "
                      f"`pip install -e .` once g++ is present)")
    data = EXPORT_LIBRARY.read_bytes()
    at = data.find(_EXPORT_MARK)
    built = data[at + len(_EXPORT_MARK):at + len(_EXPORT_MARK) + 64].decode("ascii", "replace") if at >= 0 else None
    want = _export_sources_sha256()
    if want is not None and built != want:
        return None, f"{EXPORT_LIBRARY.name} is stale (built from {built}, sources are {want}): reinstall"
    return EXPORT_LIBRARY, "flexrobot"


def loader_library() -> tuple[Path | None, str]:
    """The FMUs' loader library, or None and why an FMU carries the export library alone.

    Returns
    -------
    (Path or None, str)
        The library and ``"flexrobot"``, or None and the reason (not built, stale, another
        platform).
    """
    if not sys.platform.startswith("linux"):
        return None, f"the loader is built on Linux only (platform {sys.platform})"
    if not LOADER_LIBRARY.is_file():
        return None, f"{LOADER_LIBRARY.name} was not built (no C compiler at install?)"
    data = LOADER_LIBRARY.read_bytes()
    at = data.find(_LOADER_MARK)
    built = data[at + len(_LOADER_MARK):at + len(_LOADER_MARK) + 64].decode("ascii", "replace") if at >= 0 else None
    if _LOADER_SOURCE.is_file():
        want = hashlib.sha256(_LOADER_SOURCE.read_bytes()).hexdigest()
        if built != want:
            return None, f"{LOADER_LIBRARY.name} is stale (built from {built}, source is {want}): reinstall"
    return LOADER_LIBRARY, "flexrobot"


def python_config() -> str:
    """``flexrobot-python.cfg``: where a host without Python finds the interpreter that builds the FMU.

    ``libpython=`` the shared CPython library (empty for a statically linked interpreter),
    ``home=`` its prefix (PYTHONHOME), ``path=`` the folders of the installed packages
    (PYTHONPATH: numpy, scipy, pythonfmu). The loader uses them only when the host has no Python;
    ``FLEXROBOT_LIBPYTHON``, ``PYTHONHOME`` and ``PYTHONPATH`` override them.

    Returns
    -------
    str
        The file's text.
    """
    import site
    import sysconfig

    lib = ""
    libdir, soname = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME")
    if libdir and soname and sysconfig.get_config_var("Py_ENABLE_SHARED") and (Path(libdir) / soname).is_file():
        lib = str(Path(libdir) / soname)
    paths = []
    for p in [*site.getsitepackages(), sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]:
        if p not in paths and Path(p).is_dir():
            paths.append(p)
    return (f"# written by flexrobot.build: the Python the FMU's loader embeds in a host without one\n"
            f"libpython={lib}\nhome={sys.base_prefix}\npath={os.pathsep.join(paths)}\n")


def replace_export_library(fmu: Path | str) -> str:
    """Swap ``binaries/linux64/*.so`` of a pythonfmu FMU for :data:`EXPORT_LIBRARY` (in place).

    :func:`build` does this for every FMU; tests use it on FMUs packed by pythonfmu directly.
    Without a usable patched library (:func:`export_library`) the FMU is left as it is, with an
    :class:`ExportFallbackWarning` (none when ``FLEXROBOT_PYTHONFMU_EXPORT=pythonfmu`` asks for it).

    Parameters
    ----------
    fmu : path-like
        The FMU archive.

    Returns
    -------
    str
        The library the FMU now carries: ``"flexrobot"`` or ``"pythonfmu"``.

    Raises
    ------
    BuildFailed
        The archive does not hold exactly one ``binaries/linux64/*.so``.
    """
    fmu = Path(fmu)
    import warnings
    import zipfile

    lib, why = export_library()
    if lib is None:
        if why != "FLEXROBOT_PYTHONFMU_EXPORT=pythonfmu":
            warnings.warn(f"{fmu.name}: shipping pythonfmu's own export library: {why}; error messages then "
                          f"reach a host only with logging on", ExportFallbackWarning, stacklevel=3)
        return "pythonfmu"
    data = lib.read_bytes()
    loader, _ = loader_library()
    tmp = fmu.with_suffix(".swap")
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w") as zout:
        swapped = 0
        binaries = [n for n in zin.namelist() if n.startswith("binaries/")]
        for item in zin.infolist():
            body = zin.read(item.filename)
            if item.filename.startswith("binaries/linux64/") and item.filename.endswith(".so"):
                swapped += 1
                if loader is not None:  # the loader is the model library; the export library beside it
                    body = loader.read_bytes()
                    zout.writestr(zipfile.ZipInfo("binaries/linux64/" + EXPORT_NAME_IN_FMU, item.date_time), data)
                    zout.writestr(zipfile.ZipInfo("binaries/linux64/" + PYTHON_CONFIG_NAME, item.date_time),
                                  python_config())
                else:
                    body = data
            zout.writestr(item, body)
    if swapped != 1:
        tmp.unlink()
        raise BuildFailed(f"{fmu.name}: expected one binaries/linux64/*.so from pythonfmu, found {swapped} "
                          f"(binaries: {binaries})")
    os.replace(tmp, fmu)
    return "flexrobot"


# ---------------------------------------------------------------------------------------
# registry
@dataclass(frozen=True)
class FmuSpec:
    """One buildable FMU.

    Parameters
    ----------
    name : str
        FMU file stem and ``modelName`` (lower case, digits, ``_`` and ``-``).
    adapter : str
        ``"package.module:Class"`` of a :class:`flexrobot.fmi.FlexrobotSlave` subclass inside
        the ``flexrobot`` namespace.
    constants : Mapping
        Build-time constants (JSON-compatible), passed to ``resolve_constants``.
    description : str
    default : bool
        Built by a plain ``flexrobot build``.
    """

    name: str
    adapter: str
    constants: Mapping[str, Any] = field(default_factory=lambda: types.MappingProxyType({}))
    description: str = ""
    default: bool = True

    @property
    def module(self) -> str:
        return self.adapter.split(":")[0]

    @property
    def class_attr(self) -> str:
        return self.adapter.split(":")[1]


#: name -> spec of every buildable FMU
REGISTRY: dict[str, FmuSpec] = {}


def add_fmu(name: str, adapter: str, *, description: str = "", default: bool = True,
            **constants: Any) -> FmuSpec:
    """Register a buildable FMU (see the module docstring); returns its spec.

    Re-registering a name with identical content is a no-op; with different content it is an
    error (names must stay stable for scenes).

    Parameters
    ----------
    name : str
        The FMU name (file ``<name>.fmu``): lower-case words of ``[a-z0-9]`` joined by ``_``
        or ``-``.
    adapter : str
        ``"flexrobot.<module>:<Class>"``, the adapter class (a
        :class:`flexrobot.fmi.FlexrobotSlave` subclass).
    description : str
        The FMU's description.
    default : bool
        Built by a plain ``flexrobot build`` (re-registering with True promotes an entry
        registered with False).
    **constants
        Build-time constants (JSON-compatible), completed by the adapter's
        ``resolve_constants`` when the FMU is built.

    Returns
    -------
    FmuSpec
        The registered spec.

    Raises
    ------
    InvalidParameter
        A bad name or adapter, or the name is registered already with another adapter or
        other constants.
    TypeError
        A constant is not JSON-compatible.
    """
    if not _NAME_RE.match(name):
        raise InvalidParameter("name", name, "FMU names are lower case words of [a-z0-9] joined by _ or -",
                               "flexrobot.build")
    if adapter.count(":") != 1 or not adapter.startswith(NAMESPACE + "."):
        raise InvalidParameter("adapter", adapter, f"expected '{NAMESPACE}.<module>:<Class>'", "flexrobot.build")
    json.dumps(constants)  # must be JSON-compatible (raises TypeError otherwise)
    spec = FmuSpec(name, adapter, types.MappingProxyType(dict(constants)), description, default)
    old = REGISTRY.get(name)
    if old is None:
        REGISTRY[name] = spec
    elif (old.adapter, dict(old.constants)) != (adapter, dict(constants)):
        raise InvalidParameter("name", name, f"already registered with {old.adapter} {dict(old.constants)}",
                               "flexrobot.build")
    elif default and not old.default:
        REGISTRY[name] = dataclasses.replace(old, default=True)
    return REGISTRY[name]


def plant_name(preset: str, modes: int, family: str) -> str:
    """The plant variant's FMU name: ``plant_<preset>_n<modes>_<family>``.

    Parameters
    ----------
    preset : str
        The robot preset (``lim1992``, ``chen1993``).
    modes : int
        Shape functions per arm.
    family : str
        Shape-function family (``clamped-free``, ``quasi-comparison``, ``interleaved``).

    Returns
    -------
    str
        E.g. ``plant_lim1992_n5_quasi-comparison``.
    """
    return f"plant_{preset}_n{int(modes)}_{family}"


def add_plant(preset: str, modes: int, family: str, *, default: bool = True, **constants) -> FmuSpec:
    """Register the plant FMU variant (preset, modes per arm, shape family).

    Parameters
    ----------
    preset : str
        The robot preset (``lim1992``, ``chen1993``).
    modes : int
        Shape functions per arm.
    family : str
        Shape-function family (``clamped-free``, ``quasi-comparison``, ``interleaved``).
    default : bool
        Built by a plain ``flexrobot build``.
    **constants
        Further build constants of the plant, e.g. ``defaults`` (parameter start values).

    Returns
    -------
    FmuSpec
        The spec of :func:`plant_name` ``(preset, modes, family)``, adapter
        ``flexrobot.plant.plant_fmu:PlantFmu`` (see :func:`add_fmu`).
    """
    return add_fmu(plant_name(preset, modes, family), "flexrobot.plant.plant_fmu:PlantFmu",
                   description=f"flexible space robot plant: preset {preset}, {modes} modes per arm, "
                               f"{family} shape functions",
                   default=default, preset=preset, modes=int(modes), family=family, **constants)


# ---------------------------------------------------------------------------------------
# names
def _words(name: str) -> list[str]:
    """``plant_lim1992_n5_quasi-comparison`` -> ``["plant", "lim1992", "n5", "qc"]``."""
    out = []
    for part in name.split("_"):
        sub = part.split("-")
        out.append(sub[0] if len(sub) == 1 else "".join(s[0] for s in sub if s))
    return out


def class_name(name: str) -> str:
    return "Flexrobot" + "".join(w[:1].upper() + w[1:] for w in _words(name))


def script_stem(name: str, digest: str) -> str:
    return "flexrobot_" + "_".join(_words(name)) + "_" + digest[:8]


def package_name(digest: str) -> str:
    return "_fr_" + digest[:10]


# ---------------------------------------------------------------------------------------
# import closure
def _locate(modname: str) -> tuple[Path, bool] | None:
    """(file, is_package) of an importable module, or None: a Python source, or a compiled
    extension module (which :func:`closure` refuses: a bundle carries Python sources, plus the
    compiled kernel's ctypes library as data, see :func:`_data_files`)."""
    try:
        spec = importlib.util.find_spec(modname)
    except (ImportError, ValueError, AttributeError):
        return None
    if spec is None or not spec.origin:
        return None
    if not spec.origin.endswith(".py") and not spec.origin.endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES)):
        return None
    return Path(spec.origin), spec.submodule_search_locations is not None


def _imports(tree: ast.AST, modname: str, is_pkg: bool):
    """Yield (absolute module candidates, top-level external name or None, lazy) per import."""
    package = modname if is_pkg else modname.rpartition(".")[0]
    def walk(node, lazy):
        for child in ast.iter_child_nodes(node):
            inner = lazy or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.Import):
                for alias in child.names:
                    yield [alias.name], alias.name, inner
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".")
                    if child.level > 1:
                        base = base[: len(base) - (child.level - 1)]
                    full = ".".join(base + ([child.module] if child.module else []))
                else:
                    full = child.module or ""
                yield [full] + [f"{full}.{a.name}" for a in child.names], full, inner
            yield from walk(child, inner)

    yield from walk(tree, False)


_IMPORTS_CACHE: dict[tuple, list] = {}


def _file_imports(path: Path, modname: str, is_pkg: bool) -> list:
    """:func:`_imports` of one source file, parsed once per process for each version of the
    file (keyed by its modification time and size): every FMU's closure and staleness check
    walks the same shared modules."""
    st = path.stat()
    key = (str(path), st.st_mtime_ns, st.st_size, modname, is_pkg)
    hit = _IMPORTS_CACHE.get(key)
    if hit is None:
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        hit = _IMPORTS_CACHE[key] = list(_imports(tree, modname, is_pkg))
    return hit


def closure(root_module: str) -> tuple[dict[str, tuple[Path, bool]], list[str], list[str]]:
    """Modules of the ``flexrobot`` namespace needed by ``root_module``.

    Returns ``(modules, external_problems, warnings)`` where ``modules`` maps module name to
    (source file, is_package); parents of every module are included.
    """
    modules: dict[str, tuple[Path, bool]] = {}
    problems: list[str] = []
    warnings: list[str] = []
    todo = [NAMESPACE, root_module]
    while todo:
        name = todo.pop()
        if name in modules:
            continue
        loc = _locate(name)
        if loc is None:
            problems.append(f"cannot locate module {name!r}")
            continue
        if loc[0].suffix != ".py":
            problems.append(f"module {name!r} is compiled ({loc[0].name}): an FMU bundle carries Python "
                            f"sources only (the compiled kernel is a ctypes library, bundled as data)")
            continue
        modules[name] = loc
        parts = name.split(".")
        for i in range(1, len(parts)):
            todo.append(".".join(parts[:i]))
        for candidates, top, lazy in _file_imports(loc[0], name, loc[1]):
            if top.split(".")[0] == NAMESPACE:
                for cand in candidates:
                    if cand not in modules and _locate(cand) is not None:
                        todo.append(cand)
            else:
                root = top.split(".")[0]
                if root and root not in ALLOWED_EXTERNAL:
                    msg = f"{name} imports {top!r}, which a host with only numpy and scipy lacks"
                    (warnings if lazy else problems).append(msg + (" (inside a function)" if lazy else ""))
    return modules, problems, warnings


def _bundle_path(modname: str, is_pkg: bool) -> str:
    parts = modname.split(".")[1:]
    return "/".join(parts + ["__init__.py"]) if is_pkg else "/".join(parts[:-1] + [parts[-1] + ".py"])


_IMPORT_RE = re.compile(rf"^(\s*(?:from|import)\s+){NAMESPACE}(?=[\s.])", re.MULTILINE)


def rewrite_imports(source: str, package: str, filename: str = "<bundle>") -> str:
    """Rewrite ``from flexrobot.x import`` / ``import flexrobot.x as`` to the bundled package.

    Raises :class:`BuildFailed` if any reference to ``flexrobot`` remains in the code.
    """
    out = _IMPORT_RE.sub(lambda m: m.group(1) + package, source)
    tree = ast.parse(out, filename=filename)
    for node in ast.walk(tree):
        bad = None
        if isinstance(node, ast.Import):
            bad = next((a.name for a in node.names if a.name.split(".")[0] == NAMESPACE), None)
            bad = bad or next((a.name for a in node.names
                               if a.name.startswith(package + ".") and a.asname is None), None)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").split(".")[0] == NAMESPACE:
            bad = node.module
        elif isinstance(node, ast.Name) and node.id == NAMESPACE:
            bad = node.id
        if bad:
            raise BuildFailed(f"{filename}:{getattr(node, 'lineno', '?')}: cannot bundle the reference to "
                              f"{bad!r}; use 'from flexrobot.x import y' or relative imports")
    return out


# ---------------------------------------------------------------------------------------
# planning
@dataclass(frozen=True)
class BuildPlan:
    spec: FmuSpec
    digest: str
    package: str
    script: str
    class_name: str
    constants: dict
    sources: dict  # bundle relative path -> source Path
    warnings: tuple

    @property
    def newest_source_mtime(self) -> float:
        files = list(self.sources.values()) + [Path(__file__)]
        return max(p.stat().st_mtime for p in files)


def _adapter_class(spec: FmuSpec):
    try:
        module = importlib.import_module(spec.module)
        return getattr(module, spec.class_attr)
    except (ImportError, AttributeError) as exc:
        raise BuildFailed(f"FMU {spec.name!r}: cannot import adapter {spec.adapter}: {exc}") from exc


def _data_files(spec: FmuSpec, modules) -> tuple[dict[str, Path], list[str]]:
    """Non-Python files of the closure: the compiled kernel's library and source when
    ``flexrobot.kernel`` is bundled. A kernel that is imported but cannot be bundled is a build
    error, unless ``FLEXROBOT_KERNEL=numpy`` asks for numpy-only FMUs (then a warning)."""
    if "flexrobot.kernel" not in modules:
        return {}, []
    from flexrobot import kernel

    if os.environ.get(kernel.ENV_KERNEL, "").strip() == "numpy":
        return {}, [f"FMU {spec.name!r}: {kernel.ENV_KERNEL}=numpy: the compiled kernel is not bundled "
                    f"(the FMU runs the numpy reference model)"]
    if not kernel.library_path().exists() and os.environ.get(kernel.ENV_REQUIRE, "").strip() not in ("1", "true"):
        # no compiled kernel was ever built here (no C compiler at install): the FMU runs the
        # numpy model, as the in-process model does; a present but stale library stays an error
        return {}, [f"FMU {spec.name!r}: the compiled kernel is not built on this machine "
                    f"({kernel.library_path().name} missing): the FMU runs the numpy model"]
    try:
        files = kernel.bundle_files()
    except kernel.KernelUnavailable as exc:
        raise BuildFailed(f"FMU {spec.name!r} imports flexrobot.kernel but cannot bundle it: {exc} "
                          f"(set {kernel.ENV_KERNEL}=numpy to build numpy-only FMUs)") from exc
    return {f"kernel/{name}": path for name, path in files.items()}, []


def _sources(spec: FmuSpec) -> tuple[dict[str, Path], list[str]]:
    modules, problems, warnings = closure(spec.module)
    if problems:
        raise BuildFailed(f"FMU {spec.name!r} cannot be bundled:\n  - " + "\n  - ".join(problems))
    sources = {_bundle_path(m, pkg): path for m, (path, pkg) in sorted(modules.items())}
    data, more = _data_files(spec, modules)
    sources.update(data)
    return sources, warnings + more


def plan(name: str, *, resolve: bool = True) -> BuildPlan:
    """What building ``name`` would produce (names, hash, sources). KeyError if unknown.

    Parameters
    ----------
    name : str
        A registered FMU name.
    resolve : bool
        Complete the constants with the adapter's ``resolve_constants`` (default True; it
        may be costly, e.g. the plant's port table). The hash covers the constants as
        completed or not.

    Returns
    -------
    BuildPlan
        The spec, hash, bundled package, script and class names, constants and sources.

    Raises
    ------
    KeyError
        Unknown name.
    """
    spec = REGISTRY[name]
    sources, warnings = _sources(spec)
    constants = dict(spec.constants)
    if resolve:
        constants = _adapter_class(spec).resolve_constants(constants)
    import pythonfmu

    h = hashlib.sha256()
    lib, _ = export_library()
    h.update(json.dumps({"name": spec.name, "adapter": spec.adapter, "constants": constants,
                         "pythonfmu": pythonfmu.__version__, "format": BUILD_FORMAT,
                         "export": None if lib is None else hashlib.sha256(lib.read_bytes()).hexdigest()},
                        sort_keys=True).encode())
    for rel, path in sorted(sources.items()):
        h.update(rel.encode() + b"\0" + path.read_bytes() + b"\0")
    digest = h.hexdigest()
    return BuildPlan(spec, digest, package_name(digest), script_stem(spec.name, digest), class_name(spec.name),
                     constants, sources, tuple(warnings))


_SCRIPT = '''"""{name}: FMI 2.0 co-simulation FMU generated by flexrobot.build -- do not edit.

Adapter {adapter}; build {digest}; bundled core package {package}.
"""
import json as _json

from {package}{module_rel} import {cls} as _Adapter

# pythonfmu 0.7's C++ loader (findClass) executes this file again at every instantiation and then
# Py_DECREFs the module's globals dict, a *borrowed* reference. Without an extra reference per
# execution the dict is freed after the first load and the next load in the same process
# segfaults. This line adds exactly one reference per execution (a self-cycle kept for the
# lifetime of the module).
globals().setdefault("_PYTHONFMU_GLOBALS_REFS", []).append(globals())


class {class_name}(_Adapter):
    FMU_NAME = {name!r}
    FMU_DESCRIPTION = {description!r}
    BUILD_ID = {digest!r}
    CONSTANTS = _json.loads({constants!r})
'''


def _write_stage(p: BuildPlan, stage: Path) -> Path:
    pkgdir = stage / p.package
    for rel, src in p.sources.items():
        dst = pkgdir / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        if rel.endswith(".py"):
            dst.write_text(rewrite_imports(src.read_text(encoding="utf-8"), p.package, str(src)), encoding="utf-8")
        else:                                           # the compiled kernel: bytes as built
            shutil.copyfile(src, dst)
    module_rel = "." + ".".join(p.spec.module.split(".")[1:])
    script = stage / f"{p.script}.py"
    script.write_text(_SCRIPT.format(
        name=p.spec.name, adapter=p.spec.adapter, digest=p.digest, package=p.package, module_rel=module_rel,
        cls=p.spec.class_attr, class_name=p.class_name, description=p.spec.description or p.spec.name,
        constants=json.dumps(p.constants, sort_keys=True, allow_nan=False)), encoding="utf-8")
    return script


def _add_bytecode(fmu: Path) -> None:
    """Add a hash-checked bytecode file beside every Python source under ``resources/``.

    A host compiles every bundled module each time it loads an FMU: the extraction folder is
    new per run, zip extraction does not keep modification times, and ``PYTHONDONTWRITEBYTECODE``
    hosts never cache. Compiling the ~20 modules of a controller bundle cost about 0.15 s of CPU
    per instance. PEP 552 *checked-hash* ``.pyc`` files are valid whatever the file times: the
    interpreter hashes the source, uses the bytecode when it matches and otherwise compiles the
    source as before; an interpreter of another version ignores them (its cache tag differs).
    pythonfmu's builder skips ``__pycache__``, so they are added to the archive afterwards.
    """
    import py_compile
    import zipfile

    tag = sys.implementation.cache_tag
    if tag is None:  # pragma: no cover - an interpreter without bytecode caching
        return
    with tempfile.TemporaryDirectory(prefix="flexrobot_pyc_") as tmp, zipfile.ZipFile(fmu, "a") as zf:
        names = set(zf.namelist())
        for name in sorted(names):
            if not (name.startswith("resources/") and name.endswith(".py")):
                continue
            folder, _, leaf = name.rpartition("/")
            arc = f"{folder}/__pycache__/{leaf[:-3]}.{tag}.pyc"
            if arc in names:
                continue
            src = Path(tmp) / "src.py"
            src.write_bytes(zf.read(name))
            out = Path(tmp) / "out.pyc"
            try:
                py_compile.compile(str(src), cfile=str(out), dfile=name, doraise=True,
                                   invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH)
            except py_compile.PyCompileError as exc:
                raise BuildFailed(f"{fmu.name}: {name} does not compile: {exc.msg}") from None
            zf.write(out, arcname=arc, compress_type=zipfile.ZIP_DEFLATED)


def default_out_dir() -> Path:
    """Where FMUs are built when no folder is given.

    In a source checkout (the repository root holds flexrobot's ``pyproject.toml``):
    ``build/fmus`` at that root. In an installed package: the user's cache folder,
    ``$XDG_CACHE_HOME/flexrobot/fmus`` (default ``~/.cache/flexrobot/fmus``), never the
    current directory.

    Returns
    -------
    Path
    """
    from flexrobot.paths import checkout_root, fmu_cache_dir

    root = checkout_root()
    return root / "build" / "fmus" if root is not None else fmu_cache_dir()


_FOLDER_LOCKS: dict[tuple[int, int], list] = {}  # (st_dev, st_ino) -> [fd, depth]


@contextlib.contextmanager
def _lock(folder: Path):
    """Hold an exclusive ``flock`` on the output folder's own descriptor (waits for others).

    One lock per folder and no lock file: nothing is left behind and nothing is unlinked after
    unlocking (which races). Re-entrant within a process (:func:`build` under
    :func:`ensure_built`). Same scheme as :class:`flexrobot.runner.outcome.FolderLock`, which the
    builder may not import. Zero-byte ``.<name>.lock`` files of the former per-FMU scheme are
    removed while the lock is held.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - non-POSIX
        yield
        return
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_CLOEXEC", 0))
    st = os.fstat(fd)
    key = (st.st_dev, st.st_ino)
    if key in _FOLDER_LOCKS:
        os.close(fd)
        _FOLDER_LOCKS[key][1] += 1
    else:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except BaseException:
            os.close(fd)
            raise
        _FOLDER_LOCKS[key] = [fd, 1]
        for old in folder.glob(".*.lock"):  # the former per-FMU lock files
            with contextlib.suppress(OSError):
                if old.is_file() and old.stat().st_size == 0:
                    old.unlink()
    try:
        yield
    finally:
        entry = _FOLDER_LOCKS[key]
        entry[1] -= 1
        if entry[1] == 0:
            del _FOLDER_LOCKS[key]
            os.close(entry[0])  # releases the flock


def build(name: str, out_dir: Path | str | None = None, *, validate: bool = True) -> Path:
    """Build the registered FMU ``name`` into ``out_dir`` now; return the FMU path.

    Parameters
    ----------
    name : str
        A registered FMU name.
    out_dir : path-like, optional
        The output folder, created if missing (default :func:`default_out_dir`); it is
        locked while the FMU is built.
    validate : bool
        Run ``fmpy.validation.validate_fmu`` on the result (default True).

    Returns
    -------
    pathlib.Path
        ``<out_dir>/<name>.fmu``, written atomically.

    Raises
    ------
    KeyError
        Unknown name.
    BuildFailed
        Bundling, packing or validation failed.
    """
    _installed_pythonfmu()
    p = plan(name)
    out = Path(out_dir) if out_dir is not None else default_out_dir()
    out.mkdir(parents=True, exist_ok=True)
    final = out / f"{p.spec.name}.fmu"
    saved_path = list(sys.path)
    from pythonfmu import FmuBuilder

    here = Path(sys.modules[FmuBuilder.__module__].__file__).parent
    if not any((here / "resources" / "binaries").rglob("*.so")) and not any((here / "resources" / "binaries").rglob("*.dll")):
        # an FMU loaded in this process before pythonfmu was imported puts its resources folder
        # first on sys.path, and its bundled copy of pythonfmu (no binaries) becomes the process's
        raise BuildFailed(f"FMU {name!r}: pythonfmu was imported from {here}, a copy without its binaries (an "
                          f"FMU's bundled copy, imported because an FMU was loaded before pythonfmu); import "
                          f"pythonfmu before loading FMUs in a process that builds")

    try:
        with _lock(out), tempfile.TemporaryDirectory(prefix="flexrobot_build_") as tmp:
            stage = Path(tmp) / "stage"
            stage.mkdir()
            script = _write_stage(p, stage)
            tmp_fmu = Path(tmp) / f"{p.spec.name}.fmu"
            try:
                FmuBuilder.build_FMU(script, dest=tmp_fmu, project_files=[stage / p.package],
                                     canGetAndSetFMUstate=True, canSerializeFMUstate=True)
            except (ValueError, TypeError, OSError, ImportError, AttributeError, RuntimeError) as exc:
                raise BuildFailed(f"FMU {name!r}: pythonfmu failed: {type(exc).__name__}: {exc}") from exc
            _add_bytecode(tmp_fmu)
            replace_export_library(tmp_fmu)
            if validate:
                from fmpy.validation import validate_fmu

                problems = validate_fmu(str(tmp_fmu))
                if problems:
                    raise BuildFailed(f"FMU {name!r} fails fmpy validation:\n  - " + "\n  - ".join(problems))
            part = out / f".{p.spec.name}.{os.getpid()}.part"
            shutil.copyfile(tmp_fmu, part)
            os.replace(part, final)
    finally:
        sys.path[:] = saved_path
        for mod in [m for m in sys.modules if m == p.script or m == p.package or m.startswith(p.package + ".")]:
            del sys.modules[mod]
    return final


def _installed_pythonfmu():
    """Make ``sys.modules["pythonfmu"]`` the installed pythonfmu, not an FMU's embedded copy.

    Every pythonfmu FMU carries pythonfmu's ``.py`` files in ``resources/pythonfmu/`` (without
    the ``resources/binaries`` its builder copies into each FMU). An FMU loaded in this process
    before pythonfmu was imported here imports that copy as ``pythonfmu``; building with it
    writes FMUs with no ``binaries/`` at all, which no host can load ("Cannot find shared
    library"): seen after ``run_scene`` then ``build`` in one process. The installed package is
    then imported afresh (FMUs already loaded keep the objects they hold).
    """
    mod = sys.modules.get("pythonfmu")
    if mod is not None and (Path(mod.__file__).parent / "resources" / "binaries").is_dir():
        return mod
    import importlib.metadata
    import importlib.util

    init = Path(importlib.metadata.distribution("pythonfmu").locate_file("pythonfmu/__init__.py"))
    if not (init.parent / "resources" / "binaries").is_dir():
        raise BuildFailed(f"pythonfmu at {init.parent} has no resources/binaries: cannot build FMUs")
    for m in [m for m in sys.modules if m == "pythonfmu" or m.startswith("pythonfmu.")]:
        del sys.modules[m]
    spec = importlib.util.spec_from_file_location("pythonfmu", init, submodule_search_locations=[str(init.parent)])
    mod = importlib.util.module_from_spec(spec)
    sys.modules["pythonfmu"] = mod
    spec.loader.exec_module(mod)
    return mod


def is_stale(name: str, out_dir: Path | str | None = None) -> bool:
    """True if the FMU is missing or older than any of its bundled sources (or this module, or
    the registry table), or carries another export library than :func:`export_library`'s."""
    spec = REGISTRY[name]
    out = Path(out_dir) if out_dir is not None else default_out_dir()
    fmu = out / f"{spec.name}.fmu"
    if not fmu.is_file():
        return True
    built = fmu.stat().st_mtime
    sources = _bundled_sources(fmu)
    if sources is None:
        return True
    # the registry's rows (constants, parameter defaults) enter the build too
    if any(not f.is_file() or f.stat().st_mtime > built
           for f in sources + [Path(__file__), Path(__file__).with_name("registry.py")]):
        return True
    return _carries_other_export_library(fmu)


def _carries_other_export_library(fmu: Path) -> bool:
    """True when the patched export library is available but the FMU carries another one."""
    import zipfile

    lib, _ = export_library()
    if lib is None:
        return False
    loader, _ = loader_library()
    try:
        with zipfile.ZipFile(fmu) as zf:
            names = [n for n in zf.namelist() if n.startswith("binaries/linux64/") and n.endswith(".so")]
            if loader is None:
                return len(names) != 1 or zf.read(names[0]) != lib.read_bytes()
            inner = "binaries/linux64/" + EXPORT_NAME_IN_FMU
            model = [n for n in names if n != inner]
            return (len(names) != 2 or len(model) != 1 or zf.read(model[0]) != loader.read_bytes()
                    or zf.read(inner) != lib.read_bytes()
                    or zf.read("binaries/linux64/" + PYTHON_CONFIG_NAME).decode() != python_config())
    except (OSError, KeyError, zipfile.BadZipFile):
        return True


def _bundled_sources(fmu: Path) -> list[Path] | None:
    """The source files an existing FMU bundled, from its archive's listing: each
    ``resources/_fr_<hash>/<rel>`` is ``<flexrobot package>/<rel>``, the slave script excluded
    (it is generated). None when the archive is unreadable or holds no bundle.

    This is how :func:`is_stale` avoids recomputing the import closure (which imports the whole
    physics into the host) at every run. It is complete: a module newly imported since the build
    is imported from a bundled file, which then is newer than the FMU.
    """
    import zipfile

    root = Path(__file__).resolve().parents[1]  # the flexrobot package folder
    try:
        with zipfile.ZipFile(fmu) as zf:
            names = zf.namelist()
    except (OSError, zipfile.BadZipFile):
        return None
    files = []
    for n in names:
        parts = n.split("/")
        if (len(parts) > 2 and parts[0] == "resources" and parts[1].startswith("_fr_")
                and "__pycache__" not in parts):
            files.append(root.joinpath(*parts[2:]))
    return files or None


def ensure_built(name: str, out_dir: Path | None = None, announce=None) -> Path:
    """Path of the FMU ``name``, (re)built first if missing or older than its sources.

    Parameters
    ----------
    name : str
        A registered FMU name.
    out_dir : pathlib.Path, optional
        The output folder (default :func:`default_out_dir`).
    announce : callable, optional
        ``announce(name, out_dir)``, called just before a (re)build starts (the CLI says
        there which folder the FMU goes to); not called when the FMU is up to date.

    Returns
    -------
    pathlib.Path
        ``<out_dir>/<name>.fmu``.

    Raises
    ------
    KeyError
        Unknown name.
    BuildFailed
        The build failed.
    """
    if name not in REGISTRY:
        raise KeyError(f"unknown FMU {name!r}; registered: {sorted(REGISTRY)}")
    out = Path(out_dir) if out_dir is not None else default_out_dir()
    fmu = out / f"{name}.fmu"
    with _lock(out):
        if is_stale(name, out):
            if announce is not None:
                announce(name, out)
            build(name, out)
    return fmu


# ---------------------------------------------------------------------------------------
# CLI
PLANT_DEFAULTS = {"lim1992": (5, "quasi-comparison"), "chen1993": (5, "interleaved")}


def register(subparsers) -> None:
    """Add ``flexrobot build`` to the CLI.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``flexrobot`` sub-parsers, from ``ArgumentParser.add_subparsers``.
    """
    p = subparsers.add_parser(
        "build", help="build FMUs (into build/fmus/ of a checkout, else ~/.cache/flexrobot/fmus)",
        description="Build every registered FMU (default), the named ones, or one plant variant "
                    "(--preset/--modes/--family).")
    p.add_argument("names", nargs="*", metavar="NAME", help="registered FMU names (default: all default ones)")
    p.add_argument("--out", type=Path, default=None, help="output directory (default: build/fmus/ of a source checkout, "
                        "else $XDG_CACHE_HOME/flexrobot/fmus, i.e. ~/.cache/flexrobot/fmus)")
    p.add_argument("--preset", help="build the plant variant of this preset (lim1992, chen1993)")
    p.add_argument("--modes", type=int, default=None, help="shape functions per arm (plant variant)")
    p.add_argument("--family", default=None,
                   help="shape family: clamped-free, quasi-comparison, interleaved (plant variant)")
    p.add_argument("--list", action="store_true", help="list the registered FMUs and exit")
    p.add_argument("--if-stale", action="store_true", help="only rebuild FMUs older than their sources")
    p.set_defaults(func=_cli)


def _cli(ns) -> int:
    """``flexrobot build [NAME ...]``: build FMUs and print their paths, or list the registry.

    Parameters
    ----------
    ns : argparse.Namespace
        The parsed ``build`` arguments: ``names``, ``out``, ``preset``, ``modes``,
        ``family``, ``list``, ``if_stale`` (see :func:`register`).

    Returns
    -------
    int
        0 (every named FMU built).

    Raises
    ------
    UsageError
        ``--modes``/``--family`` without ``--preset``, a preset without defaults and no
        modes or family, or an unknown FMU name.
    BuildFailed
        A build failed.
    """
    if ns.list:
        for name, spec in sorted(REGISTRY.items()):
            print(f"{name:45s} {'default' if spec.default else 'extra  '} {spec.adapter}  {dict(spec.constants)}")
        return 0
    if ns.preset is None and (ns.modes is not None or ns.family is not None):
        raise UsageError("--modes/--family need --preset")
    names = list(ns.names)
    if ns.preset is not None:
        d_modes, d_family = PLANT_DEFAULTS.get(ns.preset, (None, None))
        modes = ns.modes if ns.modes is not None else d_modes
        family = ns.family or d_family
        if modes is None or family is None:
            raise UsageError(f"preset {ns.preset!r}: give --modes and --family")
        names.append(add_plant(ns.preset, modes, family, default=False).name)
    if not names:
        names = [n for n, s in sorted(REGISTRY.items()) if s.default]
    unknown = [n for n in names if n not in REGISTRY]
    if unknown:
        raise UsageError(f"unknown FMU(s) {unknown}; registered: {sorted(REGISTRY)}")
    for name in names:
        if ns.if_stale:
            path = ensure_built(name, ns.out)
        else:
            path = build(name, ns.out)
        print(path)
    return 0


def main(argv: Iterable[str] | None = None) -> int:
    """Run ``flexrobot build`` with the arguments ``argv`` (a stand-alone parser of its own).

    Parameters
    ----------
    argv : iterable of str, optional
        The ``build`` arguments (without the word ``build``); None: none.

    Returns
    -------
    int
        The exit status of the command (0).
    """
    parser = argparse.ArgumentParser(prog="flexrobot")
    register(parser.add_subparsers(dest="command", required=True))
    ns = parser.parse_args(["build", *(argv or [])])
    return _cli(ns)


# ---------------------------------------------------------------------------------------
# the registry: read from its table (flexrobot.build.registry, data only)
def load_registry(table=None) -> None:
    """Register every row of :data:`flexrobot.build.registry.TABLE` (see there for the keys).

    Parameters
    ----------
    table : sequence of dict, optional
        Rows to register instead of the shipped table (keys ``name``, ``adapter``,
        ``constants``, ``description``, ``default``, ``plant``).

    Raises
    ------
    InvalidParameter
        A row has an unknown key.
    """
    from flexrobot.build.registry import TABLE

    for row in (TABLE if table is None else table):
        unknown = set(row) - {"name", "adapter", "constants", "description", "default", "plant"}
        if unknown:
            raise InvalidParameter("row", sorted(unknown), "unknown keys in an FMU registry row",
                                   "flexrobot.build.registry")
        c = dict(row.get("constants", {}))
        if row.get("plant"):
            extra = {k: v for k, v in c.items() if k not in ("preset", "modes", "family")}
            add_plant(c["preset"], c["modes"], c["family"], default=row.get("default", True), **extra)
        else:
            add_fmu(row["name"], row["adapter"], description=row.get("description", ""),
                    default=row.get("default", True), **c)


load_registry()
