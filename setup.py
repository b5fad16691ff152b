"""Build of flexrobot's compiled parts; everything else is declared in pyproject.toml.

``fmus/kernel/planar.c`` becomes a plain shared library ``flexrobot/kernel/_planar.so``
(``.dll`` on Windows): a C ABI loaded through ctypes, with no ``Python.h``, no ``PyInit_``
symbol and no Python version tag in its name, so one build serves every CPython 3 host on the
platform. The extension is ``optional``: without a C compiler the install still succeeds (one
"building extension ... failed" warning) and flexrobot runs on its numpy reference model,
saying so with a ``KernelFallbackWarning`` (``flexrobot.kernel``).

The SHA-256 of ``planar.c`` is compiled in; the loader refuses a library built from another
source (a stale in-place build).

``fmus/fmi/export/`` (pythonfmu 0.7.0's C++ FMI export layer with flexrobot's patches: error-level
messages reach the host whatever ``loggingOn`` says, no double free after fmi2Fatal) becomes
``flexrobot/fmi/_pythonfmu_export.so`` with the system C++ compiler, linked like pythonfmu's own
(no libpython: the host provides Python's symbols). :mod:`flexrobot.build` ships it in every
Linux FMU in place of pythonfmu's ``binaries/linux64`` library. Also ``optional``: without a C++
compiler the install succeeds, and the build ships pythonfmu's binary with a warning. The
SHA-256 of its sources is compiled in, and the builder refuses a stale library.

``fmus/fmi/export/loader/loader.c`` becomes ``flexrobot/fmi/_pythonfmu_loader.so``: the model
library of every Linux FMU, which loads libpython when the host has no Python interpreter (the
``ecos`` command-line tool, FMU checkers) and forwards every FMI call to the export library
shipped beside it. Optional too: without it the FMUs carry the export library alone, loadable by
Python hosts only.
"""

import hashlib
import os
import sys

from setuptools import Extension, setup
from setuptools.errors import CompileError
from setuptools.command.build_ext import build_ext

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = "fmus/kernel/planar.c"
SOURCE3D = "fmus/kernel/chain3d.c"        # the 3-D chain: a second plain library, _chain3d.so
EXPORT_DIR = "fmus/fmi/export"
EXPORT_SOURCES = [f"{EXPORT_DIR}/pythonfmu/fmi2.cpp", f"{EXPORT_DIR}/pythonfmu/PySlaveInstance.cpp"]
LOADER_SOURCE = f"{EXPORT_DIR}/loader/loader.c"


def _sha256(path: str) -> str:
    with open(os.path.join(HERE, path), "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def _export_sha256() -> str:
    """SHA-256 over the export library's sources (the same digest as ``flexrobot.build``'s)."""
    h = hashlib.sha256()
    root = os.path.join(HERE, EXPORT_DIR)
    for folder in ("fmi", "pythonfmu"):
        for name in sorted(os.listdir(os.path.join(root, folder))):
            if name.endswith((".h", ".hpp", ".cpp")):
                with open(os.path.join(root, folder, name), "rb") as f:
                    h.update(f"{folder}/{name}".encode() + b"\0" + f.read() + b"\0")
    return h.hexdigest()


class build_plain_library(build_ext):
    """build_ext for a plain C shared library (loaded by ctypes, not imported by Python)."""

    def get_ext_filename(self, fullname):
        parts = fullname.split(".")
        suffix = ".dll" if sys.platform == "win32" else ".so"
        return os.path.join(*parts[:-1], parts[-1] + suffix)

    def get_export_symbols(self, ext):
        return []                       # no PyInit_<name>: the symbols are marked FR_API in the source

    def get_libraries(self, ext):
        return list(ext.libraries)      # never link libpython

    def build_extension(self, ext):
        if ext.language == "c++":
            if self.compiler.compiler_type == "msvc" or sys.platform != "linux":
                # FMUs carry the patched library for linux64 only; elsewhere pythonfmu's own serves
                # (an optional extension: setuptools reports this as one "failed" warning)
                raise CompileError(f"{ext.name}: built on Linux only; FMUs keep pythonfmu's export library")
            # visibility hidden: only the FMI functions (FMI2_Export) are exported
            # Py_LIMITED_API: the stable ABI, as pythonfmu builds it, so that an FMU runs in any
            # CPython >= 3.8 host; -g0: no debug information (pythonfmu's is 0.35 MB)
            ext.extra_compile_args = ["-O2", "-g0", "-std=c++17", "-fvisibility=hidden", "-fvisibility-inlines-hidden",
                                      "-DPy_LIMITED_API=0x03080000"]
            ext.libraries = []
        elif ext.name.endswith("_pythonfmu_loader"):
            if self.compiler.compiler_type == "msvc" or sys.platform != "linux":
                raise CompileError(f"{ext.name}: built on Linux only (the FMUs' loader for hosts without Python)")
            ext.extra_compile_args = ["-O2", "-g0", "-std=gnu99", "-fvisibility=hidden"]
            ext.libraries = ["dl", "pthread"]
        elif self.compiler.compiler_type == "msvc":
            ext.extra_compile_args = ["/O2", "/fp:precise"]
        else:
            # no fused multiply-adds: the rounding follows the source, as numpy's does
            # the 3-D chain at -O3: its contiguous inner loops vectorize (bit-identical results
            # without contraction: 15 -> 12 us per right-hand side of the docking-3d plant)
            opt = "-O3" if ext.name.endswith("._chain3d") else "-O2"
            ext.extra_compile_args = [opt, "-ffp-contract=off", "-fvisibility=hidden", "-std=c99"]
            ext.libraries = ["m"]
        super().build_extension(ext)


cmdclass = {"build_ext": build_plain_library}
try:                                    # the library does not depend on the Python version:
    from setuptools.command.bdist_wheel import bdist_wheel      # setuptools >= 70.1
except ImportError:                     # tag the wheel py3-none-<platform>
    try:
        from wheel.bdist_wheel import bdist_wheel
    except ImportError:
        bdist_wheel = None
if bdist_wheel is not None:
    class bdist_wheel_plain(bdist_wheel):
        def get_tag(self):
            return ("py3", "none", super().get_tag()[2])

    cmdclass["bdist_wheel"] = bdist_wheel_plain


setup(
    ext_modules=[
        Extension(
            "flexrobot.kernel._planar",
            sources=[SOURCE],
            define_macros=[("FR_SOURCE_SHA256", '"%s"' % _sha256(SOURCE))],
            optional=True,
        ),
        Extension(
            "flexrobot.kernel._chain3d",
            sources=[SOURCE3D],
            define_macros=[("FR3_SOURCE_SHA256", '"%s"' % _sha256(SOURCE3D))],
            optional=True,
        ),
        Extension(
            "flexrobot.fmi._pythonfmu_export",
            sources=EXPORT_SOURCES,
            include_dirs=[EXPORT_DIR, f"{EXPORT_DIR}/pythonfmu"],
            define_macros=[("FR_EXPORT_SHA256", '"%s"' % _export_sha256())],
            language="c++",
            optional=True,
        ),
        Extension(
            "flexrobot.fmi._pythonfmu_loader",
            sources=[LOADER_SOURCE],
            include_dirs=[f"{EXPORT_DIR}/fmi"],
            define_macros=[("FR_LOADER_SHA256", '"%s"' % _sha256(LOADER_SOURCE))],
            optional=True,
        ),
    ],
    cmdclass=cmdclass,
)
