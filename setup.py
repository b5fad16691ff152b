"""Build of flexrobot's compiled kernel; everything else is declared in pyproject.toml.

``fmus/kernel/planar.c`` becomes a plain shared library ``flexrobot/kernel/_planar.so``
(``.dll`` on Windows): a C ABI loaded through ctypes, with no ``Python.h``, no ``PyInit_``
symbol and no Python version tag in its name, so one build serves every CPython 3 host on the
platform. The extension is ``optional``: without a C compiler the install still succeeds (one
"building extension ... failed" warning) and flexrobot runs on its numpy reference model,
saying so with a ``KernelFallbackWarning`` (``flexrobot.kernel``).

The SHA-256 of ``planar.c`` is compiled in; the loader refuses a library built from another
source (a stale in-place build).
"""

import hashlib
import os
import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = "fmus/kernel/planar.c"


def _sha256(path: str) -> str:
    with open(os.path.join(HERE, path), "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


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
        if self.compiler.compiler_type == "msvc":
            ext.extra_compile_args = ["/O2", "/fp:precise"]
        else:
            # no fused multiply-adds: the rounding follows the source, as numpy's does
            ext.extra_compile_args = ["-O2", "-ffp-contract=off", "-fvisibility=hidden", "-std=c99"]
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
        )
    ],
    cmdclass=cmdclass,
)
