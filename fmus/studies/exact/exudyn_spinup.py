"""Geometrically exact reference of the spin-up manoeuvre (Kane, Ryan & Banerjee 1987):
Exudyn ``ObjectANCFCable2D`` elements, root rotation prescribed.

The beam (L = 10 m, ρA = 1.2 kg/m, EI = 14 000 N m²) is clamped at the origin on a hub of zero
radius whose angle follows θ(t) of :class:`flexrobot.robot3d.prescribed.SpinUp`
(Ω_s = 6 rad/s, T_s = 15 s). The axial stiffness is not given with the case; EA = 2.8e7 N is the
section E = 70 GPa, A = 4e-4 m² (I = 2e-7 m⁴, ρ = 3000 kg/m³) that matches the given ρA and EI;
:func:`convergence_study` shows the effect of 10 × EA (the inextensible limit).

Model
-----
* n_el ANCF cable elements (nodes ``NodePoint2DSlope1``: position and slope ∂r/∂x), exact
  kinematics of the centre line (large rotation, axial strain, curvature);
* root: position held at the origin (two coordinate constraints) and the root slope kept
  parallel to (cos θ, sin θ): −sin θ(t) r′_x + cos θ(t) r′_y = 0 (a ``CoordinateVectorConstraint``
  with a user function; the root axial strain stays free);
* generalized-α, spectral radius ρ∞ = 0.9, full Newton (no modified Newton), index-3
  constraints; Newton absolute tolerance 4 × the round-off floor 2.5e-14·EA·(n_el/16)^1.5;
* outputs sampled by a sensor (after each step, at the step's end time): the tip position,
  rotated into the hub frame: transverse deflection y_hub(L) (the linear/stiffened models'
  u_y(ℓ)) and axial displacement x_hub(L) − L (shortening plus stretch).

Convergence (measured 2026-12-16, Exudyn 1.13.6; max |Δ tip_transverse| over 0–20 s, peak
|tip| = 0.5738 m at t = 6.75 s; ``study`` reprints it):

    n_el   h [s]   EA [N]    max|Δ| [m]  against           CPU [s]
     16    1e-3    2.8e7     9.8e-7      n=64, h=1e-3       15.0
     32    1e-3    2.8e7     3.6e-7      n=64, h=1e-3       24.0
     32    2e-3    2.8e7     3.3e-5      n=32, h=5e-4       13.1
     32    1e-3    2.8e7     6.6e-6      n=32, h=5e-4       24.0
     32    1e-3    2.8e8     8.4e-5      the same, EA       21.8

so the committed reference (n_el = 64, h = 1e-3 s) is converged to ≈ 7e-6 m (time step; second
order: 3.3e-5 at 2e-3 s against 6.6e-6 at 1e-3 s, both against 5e-4 s), and the axial compliance of EA = 2.8e7 N moves
the tip by 8e-5 m against the nearly inextensible 2.8e8 N. (CPU times on a host with load ≈ 12.)

Exudyn is imported lazily: it is a ``test`` extra, never a runtime dependency.

Usage::

    python -m flexrobot.studies.exact.exudyn_spinup study --write tests/data/exact/spinup_ancf.csv
    python -m flexrobot.studies.exact.exudyn_spinup write <path>      # the reference run only
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

from flexrobot.errors import InvalidParameter
from flexrobot.robot3d.prescribed import SpinUp

#: the case (SI)
CASE = dict(length=10.0, mass_per_length=1.2, EI=14000.0, EA=2.8e7, rate=6.0, duration=15.0)
#: settings of the committed reference
REFERENCE = dict(n_el=64, h=1e-3, t_end=20.0, sample=0.05)
CSV_COLUMNS = ("t", "theta", "tip_transverse", "tip_axial")


def _exudyn():
    try:
        import exudyn
    except ImportError as e:                       # pragma: no cover - depends on the extra
        raise ImportError("the geometrically exact reference needs exudyn: pip install 'flexrobot[test]'") from e
    return exudyn


def newton_tolerance(EA: float, n_el: int) -> float:
    """Newton absolute tolerance: 4 × the residual round-off floor 2.5e-14·EA·(n_el/16)^1.5 [N]."""
    return 4.0 * 2.5e-14 * EA * (n_el / 16.0) ** 1.5


def spinup_reference(n_el: int = 32, h: float = 1e-3, t_end: float = 20.0, sample: float = 0.05,
                     EA: float | None = None, **case) -> dict:
    """Run the spin-up with Exudyn ANCF cable elements.

    Parameters
    ----------
    n_el : int        number of elements (≥ 1)
    h : float         time step [s]
    t_end : float     end time [s]
    sample : float    output period [s] (a multiple of h)
    EA : float        axial stiffness [N] (default :data:`CASE`)
    case              overrides of :data:`CASE` (length, mass_per_length, EI, rate, duration)

    Returns
    -------
    dict with arrays ``t``, ``theta`` (hub angle [rad]), ``tip_transverse`` (tip deflection
    normal to the hub axis [m]), ``tip_axial`` (x_hub(L) − L [m]), the ``settings`` and the CPU
    time ``cpu_s`` [s].
    """
    if not (isinstance(n_el, int) and n_el >= 1):
        raise InvalidParameter("n_el", n_el, "must be an integer >= 1", "spinup_reference")
    for name, val in (("h", h), ("t_end", t_end), ("sample", sample)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise InvalidParameter(name, val, "must be a positive number of seconds", "spinup_reference")
    every = round(sample / h)
    if every < 1 or abs(every * h - sample) > 1e-9 * sample:
        raise InvalidParameter("sample", sample, f"must be a multiple of h = {h}", "spinup_reference")
    c = dict(CASE, **case)
    if EA is not None:
        c["EA"] = EA
    exu = _exudyn()
    from exudyn.itemInterface import (CoordinateConstraint, CoordinateVectorConstraint, MarkerNodeCoordinate,
                                      MarkerNodeCoordinates, NodePoint2DSlope1, NodePointGround,
                                      ObjectANCFCable2D, SensorNode)
    L, mu, EI, EAv = c["length"], c["mass_per_length"], c["EI"], c["EA"]
    prof = SpinUp(c["rate"], c["duration"])
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    le = L / n_el
    nodes = [mbs.AddNode(NodePoint2DSlope1(referenceCoordinates=[k * le, 0.0, 1.0, 0.0]))
             for k in range(n_el + 1)]
    for k in range(n_el):
        mbs.AddObject(ObjectANCFCable2D(nodeNumbers=[nodes[k], nodes[k + 1]], length=le, massPerLength=mu,
                                        bendingStiffness=EI, axialStiffness=EAv))
    ng = mbs.AddNode(NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
    mg = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=ng, coordinate=0))
    for j in (0, 1):                                        # root position at the origin
        mc = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nodes[0], coordinate=j))
        mbs.AddObject(CoordinateConstraint(markerNumbers=[mg, mc]))
    mgs = mbs.AddMarker(MarkerNodeCoordinates(nodeNumber=ng))
    mroot = mbs.AddMarker(MarkerNodeCoordinates(nodeNumber=nodes[0]))

    def slope_constraint(mbs_, t, itemNumber, q, q_t, velocityLevel):
        th = prof(t)[0]                                    # q: reference + displacement coordinates
        return [-math.sin(th) * q[2] + math.cos(th) * q[3]]

    def slope_jacobian(mbs_, t, itemNumber, q, q_t, velocityLevel):
        th = prof(t)[0]
        J = np.zeros((1, 4))
        J[0, 2], J[0, 3] = -math.sin(th), math.cos(th)
        return J

    mbs.AddObject(CoordinateVectorConstraint(markerNumbers=[mgs, mroot], scalingMarker0=np.zeros((1, 4)),
                                             constraintUserFunction=slope_constraint,
                                             jacobianUserFunction=slope_jacobian))
    sens = mbs.AddSensor(SensorNode(nodeNumber=nodes[-1], storeInternal=True,
                                    outputVariableType=exu.OutputVariableType.Position))
    mbs.Assemble()
    s = exu.SimulationSettings()
    n_steps = int(round(t_end / h))
    ti = s.timeIntegration
    ti.numberOfSteps = n_steps
    ti.endTime = n_steps * h
    ti.generalizedAlpha.spectralRadius = 0.9
    ti.newton.useModifiedNewton = False
    ti.newton.absoluteTolerance = newton_tolerance(EAv, n_el)
    ti.verboseMode = 0
    s.linearSolver.solverType = exu.LinearSolverType.EigenSparse
    s.solution.file.write = False
    s.solution.sensors.writePeriod = every * h
    s.show.computationTime = False
    s.show.statistics = False
    cpu = time.process_time()
    ok = mbs.SolveDynamic(s)
    cpu = time.process_time() - cpu
    if ok is False:
        raise RuntimeError(f"Exudyn spin-up run failed (n_el={n_el}, h={h})")
    data = np.asarray(mbs.GetSensorStoredData(sens))      # columns t, x, y, z
    t = data[:, 0]
    keep = np.isclose(np.mod(t + 0.5 * sample, sample), 0.5 * sample, atol=0.25 * h)
    data = data[keep]
    t = data[:, 0]
    th = np.array([prof(tk)[0] for tk in t])
    x, y = data[:, 1], data[:, 2]
    ct, st = np.cos(th), np.sin(th)
    return dict(t=t, theta=th, tip_transverse=-st * x + ct * y, tip_axial=ct * x + st * y - L, cpu_s=cpu,
                settings=dict(c, n_el=n_el, h=h, t_end=t_end, sample=sample, rho_inf=0.9, newton="full",
                              newton_abs_tol=newton_tolerance(EAv, n_el), exudyn=exu.__version__,
                              element="ObjectANCFCable2D"))


def write_csv(path, res: dict) -> None:
    """Write a run as CSV with a ``#`` header recording the Exudyn version and the settings."""
    st = res["settings"]
    head = ["# spin-up reference (Kane, Ryan & Banerjee 1987 case), geometrically exact: Exudyn "
            f"{st['exudyn']} {st['element']}",
            "# made by: python -m flexrobot.studies.exact.exudyn_spinup study --write tests/data/exact/spinup_ancf.csv "
            "(or: write <path>)",
            "# settings: " + " ".join(f"{k}={st[k]}" for k in sorted(st)),
            "# tip_transverse, tip_axial: tip position in the hub frame (y, x - L) [m]; theta [rad]; t [s]",
            ",".join(CSV_COLUMNS)]
    arr = np.column_stack([res[c] for c in CSV_COLUMNS])
    with open(path, "w") as f:
        f.write("\n".join(head) + "\n")
        for row in arr:
            f.write(",".join(f"{v:.10g}" for v in row) + "\n")


def read_csv(path) -> dict:
    """Read a CSV written by :func:`write_csv`: the columns and the ``settings`` (strings)."""
    settings = {}
    with open(path) as f:
        lines = f.readlines()
    for ln in lines:
        if ln.startswith("# settings:"):
            for kv in ln.split(":", 1)[1].split():
                k, v = kv.split("=", 1)
                settings[k] = v
    body = [ln for ln in lines if not ln.startswith("#")]
    cols = body[0].strip().split(",")
    if tuple(cols) != CSV_COLUMNS:
        raise InvalidParameter("columns", cols, f"expected {CSV_COLUMNS}", str(path))
    arr = np.loadtxt(body[1:], delimiter=",", ndmin=2)
    out = {c: arr[:, k] for k, c in enumerate(cols)}
    out["settings"] = settings
    return out


#: convergence study: n_el at h = 1e-3 s, h at n_el = 32, and 10 × EA
STUDY_RUNS = ((16, 1e-3, None), (32, 1e-3, None), (64, 1e-3, None), (32, 2e-3, None), (32, 5e-4, None),
              (32, 1e-3, 10 * CASE["EA"]))


def convergence_study(t_end: float = 20.0, out=sys.stdout, write: str | None = None,
                      cache: str | None = None) -> list:
    """Tip deflection of the :data:`STUDY_RUNS` against the finest run of their dimension
    (n_el: 64 elements; h: 5e-4 s; EA: the same run with the nominal EA): max |Δ tip_transverse|
    over [0, t_end] [m]; prints a table. ``write``: also write the :data:`REFERENCE` run as CSV.
    ``cache``: a directory where each run is kept (``.npz``) and reused."""
    res = {}
    for n, h, EA in STUDY_RUNS + ((REFERENCE["n_el"], REFERENCE["h"], None),):
        key = (n, h, EA)
        if key in res:
            continue
        f = os.path.join(cache, f"spinup_n{n}_h{h:g}_EA{EA or CASE['EA']:g}_t{t_end:g}.npz") if cache else None
        if f and os.path.exists(f):
            z = np.load(f, allow_pickle=True)
            res[key] = {k: z[k] for k in z.files}
            res[key]["settings"] = res[key]["settings"].item()
            continue
        res[key] = spinup_reference(n_el=n, h=h, t_end=t_end, EA=EA)
        if f:
            os.makedirs(cache, exist_ok=True)
            np.savez(f, **{k: v for k, v in res[key].items()})
    if write:
        write_csv(write, res[(REFERENCE["n_el"], REFERENCE["h"], None)])
    rows = []
    print(f"{'n_el':>5} {'h [s]':>8} {'EA [N]':>9} {'max|tip| [m]':>13} {'max|d tip| [m]':>15} {'against':>16} "
          f"{'CPU [s]':>8}", file=out)
    for (n, h, EA) in STUDY_RUNS:
        r = res[(n, h, EA)]
        if EA:
            against = (n, h, None)
        elif h == 1e-3:
            against = (64, 1e-3, None)
        else:
            against = (32, 5e-4, None)
        name = f"n={against[0]},h={against[1]:g}"
        d = float(np.max(np.abs(r["tip_transverse"] - res[against]["tip_transverse"])))
        rows.append(dict(n_el=n, h=h, EA=EA or CASE["EA"], tip_max=float(np.max(np.abs(r["tip_transverse"]))),
                         diff=d, against=name, cpu_s=float(r["cpu_s"])))
        print(f"{n:5d} {h:8.1e} {EA or CASE['EA']:9.2e} {rows[-1]['tip_max']:13.6f} "
              f"{(d if (n, h, EA) != against else 0.0):15.3e} {name:>16} {float(r['cpu_s']):8.1f}", file=out)
    d = float(np.max(np.abs(res[(32, 1e-3, None)]["tip_transverse"] - res[(32, 5e-4, None)]["tip_transverse"])))
    print(f"time-step error of h = 1e-3 s (32 elements, against h = 5e-4 s): {d:.3e} m", file=out)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("write", help="run the reference settings and write the CSV")
    w.add_argument("path")
    st = sub.add_parser("study", help="print the convergence study (n_el, h, EA)")
    st.add_argument("--write", metavar="PATH", help="also write the reference run (n_el=64, h=1e-3) as CSV")
    st.add_argument("--cache", metavar="DIR", help="keep each run there (.npz) and reuse it")
    a = ap.parse_args(argv)
    if a.cmd == "write":
        res = spinup_reference(**REFERENCE)
        write_csv(a.path, res)
        print(f"wrote {a.path}: {len(res['t'])} rows, CPU {res['cpu_s']:.1f} s, "
              f"max |tip| {np.max(np.abs(res['tip_transverse'])):.6f} m")
    else:
        convergence_study(write=a.write, cache=a.cache)


if __name__ == "__main__":
    main()
