"""Write the exact reference trajectory of the torque case, ``tests/data/exact/torque_ancf.csv``.

    python -m flexrobot.studies.exact.make_reference [--out PATH] [--quick]
    python -m flexrobot.studies.exact.make_reference --torque-scale 0.1 [--out PATH]

Runs the convergence study of :func:`~flexrobot.studies.exact.exudyn_planar.simulate_torque_case`
(n_el = 8, 16, 32, 64 at the reference step; steps h, h/2 at the reference n_el; EA = 1e9
against 1e10), the s² check against the paper's (linear) model (torque × 0.1), and writes
the reference run decimated to 10 ms with a header of '#' comment lines recording the Exudyn
version, the settings and every figure of the study. CPU: a few minutes (one core).

``--torque-scale s`` writes the reference run at the torque scaled by s instead (default path
``tests/data/exact/torque_ancf_s<s>.csv``, see :mod:`flexrobot.studies.exact.references`),
with the linear and stiffened models' differences from it and, when the s = 1 reference is
committed, the s² law at the reference settings (one Exudyn run, ~50 s CPU).
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys

import numpy as np

from .exudyn_planar import newton_abs_tolerance, simulate_torque_case
from .torque_case import simulate_plant_torque_case

#: the reference run's settings
N_EL = 32
H = 1e-3
STOP = 5.0
EA = 1e9
SAMPLE = 0.01
COLUMNS = ("t", "ee_x", "ee_y", "u12", "u23", "a12", "a23", "theta1", "theta2")


def max_diff(a: dict, b: dict, keys=("ee", "u12", "u23")) -> dict:
    """Largest differences over the common sample times: ``ee`` the end-effector distance,
    the other keys the absolute difference of that series [m]."""
    ta, tb = np.round(a["t"] / 1e-9).astype(np.int64), np.round(b["t"] / 1e-9).astype(np.int64)
    common, ia, ib = np.intersect1d(ta, tb, return_indices=True)
    out = {}
    for k in keys:
        if k == "ee":
            out[k] = float(np.max(np.hypot(a["ee_x"][ia] - b["ee_x"][ib], a["ee_y"][ia] - b["ee_y"][ib])))
        else:
            out[k] = float(np.max(np.abs(a[k][ia] - b[k][ib])))
    return out


def _fmt(d: dict) -> str:
    return ", ".join(f"{k} {v * 1e3:.4f} mm" for k, v in d.items())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="default tests/data/exact/torque_ancf.csv "
                                                "(torque_ancf_s<s>.csv with --torque-scale)")
    ap.add_argument("--quick", action="store_true",
                    help="a shorter study: n_el 16 and h 2e-3 only, no EA = 1e10, s^2 check at n_el 16, h 2e-3")
    ap.add_argument("--torque-scale", type=float, default=1.0,
                    help="write the reference run at this torque scale only (no convergence study)")
    args = ap.parse_args(argv)
    import exudyn

    lines = []

    def log(s):
        print(s, flush=True)
        lines.append(s)

    if args.torque_scale != 1.0:
        return _scaled(args.torque_scale, args.out, log, lines, exudyn.__version__)
    args.out = args.out or "tests/data/exact/torque_ancf.csv"

    log(f"Exact reference of the torque case (issue 15): Exudyn {exudyn.__version__} ObjectANCFCable2D, "
        f"flexrobot.studies.exact.exudyn_planar")
    log("M1 = 100 sin(pi t) N m for t <= 2 s, then 0; chen1993 robot from rest, undeformed, base at the origin")
    log(f"reference: n_el = {N_EL} per arm, h = {H} s, EA = {EA:.0e} N, generalized-alpha rho_inf = 0.9, "
        f"full Newton, abs tol = {newton_abs_tolerance(EA, N_EL):.3g}, stop = {STOP} s, sampled every {SAMPLE} s")
    kw = dict(stop=STOP, sample=SAMPLE)
    ref = simulate_torque_case(n_el=N_EL, h=H, EA=EA, **kw)
    log(f"reference run: CPU {ref['cpu']:.1f} s")
    log("convergence in n_el (h = reference), max difference from the reference over 0-5 s:")
    for n in (16,) if args.quick else (8, 16, 64):
        r = simulate_torque_case(n_el=n, h=H, EA=EA, **kw)
        log(f"  n_el = {n:3d}: {_fmt(max_diff(r, ref))} (CPU {r['cpu']:.1f} s)")
    log(f"convergence in h (n_el = {N_EL}):")
    for hh in (2 * H,) if args.quick else (4 * H, 2 * H):
        r = simulate_torque_case(n_el=N_EL, h=hh, EA=EA, **kw)
        log(f"  h = {hh:.0e} s: {_fmt(max_diff(r, ref))} (CPU {r['cpu']:.1f} s)")
    if not args.quick:
        r = simulate_torque_case(n_el=N_EL, h=H, EA=1e10, **kw)
        log(f"EA = 1e10 N (abs tol {newton_abs_tolerance(1e10, N_EL):.3g}): {_fmt(max_diff(r, ref))} "
            f"(CPU {r['cpu']:.1f} s)")
    t = ref["t"]
    nkw = dict(rtol=1e-8, atol=1e-10)
    lin = simulate_plant_torque_case(t, "none", **nkw)
    stf = simulate_plant_torque_case(t, "foreshortening", **nkw)
    log(f"paper's (linear) model, 5 modes, DOP853 rtol 1e-8, against the reference: {_fmt(max_diff(lin, ref))}")
    log(f"foreshortening model, 5 modes, DOP853 rtol 1e-8, against the reference: {_fmt(max_diff(stf, ref))}")
    ns, hs = (16, 2 * H) if args.quick else (N_EL, H)
    log(f"s^2 check (n_el = {ns}, h = {hs:.0e} s): the exact model's difference from the linear one, "
        "torque x 1 -> x 0.1")
    r1 = ref if (ns, hs) == (N_EL, H) else simulate_torque_case(n_el=ns, h=hs, EA=EA, **kw)
    r01 = simulate_torque_case(n_el=ns, h=hs, EA=EA, torque_scale=0.1, **kw)
    lin01 = simulate_plant_torque_case(t, "none", torque_scale=0.1, **nkw)
    d1, d01 = max_diff(lin, r1), max_diff(lin01, r01)
    log("  " + ", ".join(f"{k}: {d1[k] * 1e3:.4f} -> {d01[k] * 1e3:.5f} mm (ratio {d1[k] / d01[k]:.1f})"
                         for k in d1))
    _write(args.out, lines, ref)
    return 0


def _write(path, lines, ref) -> None:
    out = pathlib.Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    t = ref["t"]
    with out.open("w") as f:
        for s in lines:
            f.write("# " + s + "\n")
        f.write("# columns: t [s], end-effector x, y [m], tip deflections u12, u23 normal to the root tangents [m], "
                "tip displacements along the root tangents minus L, a12, a23 [m], root-tangent angles theta1, "
                "theta2 [rad]\n")
        f.write(",".join(COLUMNS) + "\n")
        for i in range(len(t)):
            f.write(",".join(f"{ref[c][i]:.10g}" if c != "t" else f"{t[i]:.4f}" for c in COLUMNS) + "\n")
    print(f"wrote {out}", file=sys.stderr)


def _scaled(scale: float, path, log, lines, version: str) -> int:
    """The reference run at torque scale ``scale`` (reference settings), the models against it,
    the s² law against the committed s = 1 reference; written to ``path``."""
    from .references import torque_exact, torque_exact_path

    log(f"Exact reference of the torque case (issue 15) at torque scale s = {scale:g}: Exudyn {version} "
        f"ObjectANCFCable2D, flexrobot.studies.exact.exudyn_planar")
    log(f"M1 = {scale:g} x 100 sin(pi t) N m for t <= 2 s, then 0; chen1993 robot from rest, undeformed, base at "
        "the origin")
    log(f"reference: n_el = {N_EL} per arm, h = {H} s, EA = {EA:.0e} N, generalized-alpha rho_inf = 0.9, "
        f"full Newton, abs tol = {newton_abs_tolerance(EA, N_EL):.3g}, stop = {STOP} s, sampled every {SAMPLE} s "
        "(the settings of torque_ancf.csv; its header holds the convergence study)")
    ref = simulate_torque_case(n_el=N_EL, h=H, EA=EA, stop=STOP, sample=SAMPLE, torque_scale=scale)
    log(f"reference run: CPU {ref['cpu']:.1f} s")
    t = ref["t"]
    nkw = dict(rtol=1e-8, atol=1e-10)
    lin = simulate_plant_torque_case(t, "none", torque_scale=scale, **nkw)
    stf = simulate_plant_torque_case(t, "foreshortening", torque_scale=scale, **nkw)
    dl, ds = max_diff(lin, ref), max_diff(stf, ref)
    log(f"paper's (linear) model, 5 modes, DOP853 rtol 1e-8, against this reference: {_fmt(dl)}")
    log(f"foreshortening model, 5 modes, DOP853 rtol 1e-8, against this reference: {_fmt(ds)}")
    one = torque_exact(1.0)
    if one is not None:
        lin1 = simulate_plant_torque_case(one["t"], "none", **nkw)
        d1 = max_diff(lin1, one)
        log(f"s^2 law at the reference settings: the exact model's difference from the linear one, torque x 1 -> "
            f"x {scale:g} (expected ratio {1 / scale ** 2:.0f}):")
        log("  " + ", ".join(f"{k}: {d1[k] * 1e3:.4f} -> {dl[k] * 1e3:.5f} mm (ratio {d1[k] / dl[k]:.1f})"
                             for k in d1))
    _write(path or torque_exact_path(scale), lines, ref)
    return 0


def load_reference(path) -> dict:
    """Read a CSV written by :func:`main`: a dict of column arrays."""
    with open(path) as f:
        rows = [ln.strip() for ln in f if ln.strip() and not ln.startswith("#")]
    names = rows[0].split(",")
    data = np.array([[float(v) for v in r.split(",")] for r in rows[1:]])
    return {n: data[:, i].copy() for i, n in enumerate(names)}


if __name__ == "__main__":
    raise SystemExit(main())
