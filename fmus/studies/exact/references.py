"""The committed geometrically exact references, and a run's model error against them.

The torque case of issue 15 (:mod:`flexrobot.studies.exact.exudyn_planar`: paper 2's robot
from rest, M1 = 100 s sin(πt) N·m for t ≤ 2 s, then 0) has a converged Exudyn ANCF run committed
beside the tests, written by ``python -m flexrobot.studies.exact.make_reference``:

=========================================  ==========================================
``tests/data/exact/torque_ancf.csv``       s = 1 (the case itself)
``tests/data/exact/torque_ancf_s0.1.csv``  s = 0.1 (the s² law: ``--torque-scale 0.1``)
=========================================  ==========================================

They start with the base at the origin; a run that starts elsewhere (the bench's torque case
starts at Eq. 72, base at y0 = −15 m) is compared after the rigid translation of its initial
base position (the robot floats without gravity, so the motion is translation invariant).
The files live in the source checkout (``tests/data``), not in an installed wheel:
:func:`torque_exact` returns None where they are absent, and the benches say so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["DATA_DIR", "torque_exact", "torque_exact_path", "model_error"]

#: the committed references (a source checkout: tests/data/exact beside fmus/)
DATA_DIR = Path(__file__).resolve().parents[3] / "tests" / "data" / "exact"


def torque_exact_path(torque_scale: float = 1.0) -> Path:
    """The path of the torque case's exact reference at torque scale s (it may not exist).

    Parameters
    ----------
    torque_scale : float
        s: 1 (``torque_ancf.csv``) or another scale (``torque_ancf_s<s>.csv``).

    Returns
    -------
    Path
    """
    return DATA_DIR / ("torque_ancf.csv" if torque_scale == 1.0 else f"torque_ancf_s{torque_scale:g}.csv")


def torque_exact(torque_scale: float = 1.0) -> dict | None:
    """The committed exact reference of the torque case, or None if this install lacks it.

    Parameters
    ----------
    torque_scale : float
        s (see :func:`torque_exact_path`).

    Returns
    -------
    dict of ndarray or None
        Columns ``t`` [s], ``ee_x``, ``ee_y``, ``u12``, ``u23``, ``a12``, ``a23`` [m],
        ``theta1``, ``theta2`` [rad] (base at the origin at t = 0), and ``path`` (str).
    """
    from .make_reference import load_reference

    path = torque_exact_path(torque_scale)
    if not path.is_file():
        return None
    ref = load_reference(path)
    ref["path"] = str(path)
    return ref


def model_error(t, ee, exact: dict, base0=(0.0, 0.0)) -> float:
    """Largest end-effector distance of a run from the exact reference over their common times.

    Parameters
    ----------
    t : array_like (K,)
        The run's sample times [s] (matched to the reference's to 1 ns).
    ee : array_like (K, 2)
        The run's end-effector position (xe, ye) [m].
    exact : dict
        :func:`torque_exact`.
    base0 : (float, float)
        The run's initial base position (x0, y0) [m]; the reference starts at the origin.

    Returns
    -------
    float
        max |ee − (ee_exact + base0)| [m] over the common times.

    Raises
    ------
    ValueError
        The run and the reference share no sample time.
    """
    ta = np.round(np.asarray(t, float) / 1e-9).astype(np.int64)
    tb = np.round(np.asarray(exact["t"], float) / 1e-9).astype(np.int64)
    _, ia, ib = np.intersect1d(ta, tb, return_indices=True)
    if len(ia) == 0:
        raise ValueError("the run and the exact reference share no sample time")
    ee = np.asarray(ee, float)
    dx = ee[ia, 0] - (exact["ee_x"][ib] + base0[0])
    dy = ee[ia, 1] - (exact["ee_y"][ib] + base0[1])
    return float(np.max(np.hypot(dx, dy)))
