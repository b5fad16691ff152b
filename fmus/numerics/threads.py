"""Thread limits for the small dense linear algebra of the laws and the plant.

Inside an FMU, which may import only numpy, scipy and pythonfmu, :func:`blas_single_thread`
limits OpenBLAS per calling thread (the FMI base applies it once per thread that initializes or
steps the FMU). Outside FMUs (CLI, benches, tests) use ``threadpoolctl.threadpool_limits``
(:func:`flexrobot.cli.main` does), which acts process-wide and is scoped.
"""

from __future__ import annotations

import ctypes
import threading

_BLAS_LOCAL = threading.local()
_BLAS_SETTERS: list | None = None

__all__ = ["blas_single_thread"]


def blas_single_thread() -> None:
    """Run this thread's OpenBLAS calls single-threaded (``openblas_set_num_threads_local``).

    The matrices here are 20x20 to 30x30; on a loaded 2-core machine OpenBLAS's threading
    makes expm 20x and the DARE 7x slower (measured: expm 4.0 ms -> 0.2 ms, DARE 12 ms ->
    1.6 ms). The setting is thread-local, so a host's other threads are not affected. A no-op
    where OpenBLAS is not found.
    """
    global _BLAS_SETTERS
    if getattr(_BLAS_LOCAL, "done", False):
        return
    if _BLAS_SETTERS is None:
        _BLAS_SETTERS = []
        try:
            with open("/proc/self/maps") as fh:
                libs = {line.split()[-1] for line in fh if "openblas" in line.lower() and ".so" in line}
            for lib in sorted(libs):
                try:
                    fn = ctypes.CDLL(lib).openblas_set_num_threads_local
                    fn.argtypes, fn.restype = [ctypes.c_int], ctypes.c_int
                    _BLAS_SETTERS.append(fn)
                except (OSError, AttributeError):
                    pass
        except OSError:
            pass
    for fn in _BLAS_SETTERS:
        fn(1)
    _BLAS_LOCAL.done = True
