"""scipy's DOP853 tableau (Dormand & Prince's 8th-order pair, the coefficients of
``scipy.integrate.DOP853``) without importing ``scipy.integrate``.

The plant's fixed-step ``DOP853-fixed`` method and the compiled kernel's whole step use the
tableau's first ``N_STAGES`` rows: ``A = A[:12, :12]``, ``B``, ``C = C[:12]``, as
``scipy.integrate.DOP853`` defines them. Importing ``scipy.integrate`` runs its package
initialization, which imports ``scipy.special``, ``scipy.optimize`` and more: 0.22 s of CPU in
every FMU host process, measured here, of a docking scene's 0.9 s start-up. The coefficients
live in a plain module of scipy's (``scipy/integrate/_ivp/dop853_coefficients.py``, which imports
only numpy); it is loaded from its file here, so the values are scipy's own, not a copy. When
that file is not where scipy 1.x keeps it, the regular import serves.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

__all__ = ["dop853"]

_CACHE: list = []


def _coefficients_module():
    spec = importlib.util.find_spec("scipy")
    if spec is not None and spec.origin:
        path = Path(spec.origin).parent / "integrate" / "_ivp" / "dop853_coefficients.py"
        if path.is_file():
            mspec = importlib.util.spec_from_file_location("_flexrobot_scipy_dop853_coefficients", path)
            mod = importlib.util.module_from_spec(mspec)
            mspec.loader.exec_module(mod)
            if hasattr(mod, "N_STAGES") and hasattr(mod, "A"):
                return mod
    from scipy.integrate._ivp import dop853_coefficients  # pragma: no cover - another layout

    return dop853_coefficients  # pragma: no cover


def dop853() -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """The DOP853 tableau as ``scipy.integrate.DOP853`` uses it.

    Returns
    -------
    (int, ndarray, ndarray, ndarray)
        ``n_stages`` (12), ``A`` (12 × 12), ``B`` (12,), ``C`` (12,), float64, C-contiguous
        (shared, read-only arrays: copy before changing them).
    """
    if not _CACHE:
        mod = _coefficients_module()
        n = int(mod.N_STAGES)
        arrays = [np.ascontiguousarray(a, dtype=np.float64) for a in (mod.A[:n, :n], mod.B, mod.C[:n])]
        for a in arrays:
            a.setflags(write=False)
        _CACHE.append((n, *arrays))
    return _CACHE[0]
