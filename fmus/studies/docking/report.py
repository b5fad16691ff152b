"""``flexrobot report docking [--out DIR] [--json] [--quick]``: paper 2 reproduced, side by side.

Regenerates into one folder (default ``build/report/docking``) with an ``index.md``:

- **Fig. 3, bursting**: the original coupled law (Eqs. 29-33, w = J_rᵀz) and the decoupled
  law (Eqs. 39-53, Case 2) at T = 1 ms against a close-to-continuous run (T = 0.25 ms on the
  rigid robot over the whole 5 s; T = 0.25 ms on the flexible robot over the first
  ``NEAR_CONT_STOP`` s), with the chattering detector of :mod:`.docking`; the boundary layer
  sat(z/φ) (φ = 0.05) against sgn; the q̈_u options of Eq. 43.
- **Secs. 5-6, instability**: naive compensation (Eq. 55) against the modified one (Eq. 64),
  with the divergence test of :mod:`.docking`.
- **Figs. 4-9**: time-lapse pictures (Case 1, Case 2), tracking errors e, ė (x, y, θ), tip
  deflections, rigid-body forces and torques, disturbance-rejection and LQR piezo torques
  (Case 2); settling times per component and case.

All runs are the in-process loop :func:`flexrobot.studies.docking.loop.simulate`, which equals
the ``docking-case*`` scenes to 1e-12 in the tracking errors (tested in
``tests/integration/test_docking.py``). ``--json`` prints the summary of the issue (keys
``bursting``, ``naive_divergence_time_s``, ``modified_peak_tip_deflection_m``,
``settle_time_s``). ``--quick`` shortens every horizon (for a smoke test; the numbers then do
not describe the paper's 5 s runs).
"""

from __future__ import annotations

import argparse
import sys
import json
import math
import time
from pathlib import Path

import numpy as np

from flexrobot.studies.docking import loop as D
from flexrobot.controllers.docking.tracker import TrackerParams
from flexrobot.controllers.docking.vibration import VibrationParams

NEAR_CONT_STOP = 1.5


def _chat(r):
    c = D.force_chattering(r)
    return {k: v for k, v in c.items() if k != "per_channel"}


def _runs(quick: bool, log):
    stop = 1.0 if quick else 5.0
    nc_stop = 0.3 if quick else NEAR_CONT_STOP
    runs = {}

    def run(name, **kw):
        t0 = time.perf_counter()
        r = D.simulate(**kw)
        runs[name] = r
        log(f"  {name}: {time.perf_counter() - t0:.1f} s wall" + (f", stopped: {r.failure}" if r.failure else ""))
        return r

    run("case1", case=1, stop=stop)
    run("case2", case=2, stop=stop)
    run("case2_boundary", case=2, stop=stop, tracker_params=TrackerParams(phi=0.05))
    run("original", case=1, tracker="original", stop=stop)
    run("naive", case=2, compensation="naive", stop=min(stop, 0.1))
    run("naive_first_ur", case=2, compensation="naive", stop=min(stop, 0.1),
        vibration_params=VibrationParams(naive_first="ur"))
    run("none", case=2, vibration=False, stop=min(stop, 0.1))
    run("qddu_previous", case=2, stop=min(stop, 1.0), tracker_params=TrackerParams(qdd_u="previous"))
    run("original_qddu_previous", case=1, tracker="original", stop=min(stop, 1.0),
        tracker_params=TrackerParams(qdd_u="previous"))
    run("original_qddu_previous_fine", case=1, tracker="original", stop=min(stop, 1.0), T=2.5e-4,
        tracker_params=TrackerParams(qdd_u="previous"))
    run("original_T5ms", case=1, tracker="original", stop=min(stop, 3.0), T=5e-3)
    run("case2_T5ms", case=2, stop=min(stop, 3.0), T=5e-3)
    run("original_T10ms", case=1, tracker="original", stop=min(stop, 3.0), T=1e-2)
    run("original_qddu_fd", case=1, tracker="original", stop=min(stop, 1.0), tracker_params=TrackerParams(qdd_u="fd"))
    run("qddu_fd", case=2, stop=min(stop, 1.0), tracker_params=TrackerParams(qdd_u="fd"))
    # close to continuous time
    run("original_fine", case=1, tracker="original", stop=nc_stop, T=2.5e-4)
    run("case2_fine", case=2, stop=nc_stop, T=2.5e-4)
    run("rigid_original", case=1, tracker="original", stop=stop, rigid=True)
    run("rigid_original_fine", case=1, tracker="original", stop=stop, rigid=True, T=2.5e-4)
    run("rigid_decoupled", case=2, stop=stop, rigid=True)
    run("rigid_decoupled_fine", case=2, stop=stop, rigid=True, T=2.5e-4)
    run("case2_clamped_free_basis", case=2, stop=min(stop, 1.5), model=D.model_for_docking(family="clamped-free"))
    run("case2_alpha_per_component", case=2, stop=min(stop, 1.5), tracker_params=TrackerParams(alpha="per-component"))
    return runs


def _vs(a, b, ch=0):
    """Compare run a (coarse, period T_a) with b (fine) over b's window: peaks and means on each
    run's own samples; differences against b's block means over each coarse period
    [t_k, t_k + T_a) (sampling b at the coarse instants would alias its chattering)."""
    tb = b.t[-1]
    Ta = a.params["T"]
    k = a.t <= tb - Ta + 1e-12
    Fa = a.series["F"][k, ch]
    idx = np.floor((b.t + 1e-12) / Ta).astype(int)
    nb = int(k.sum())
    sel = idx < nb
    sums = np.bincount(idx[sel], weights=b.series["F"][sel, ch], minlength=nb)
    cnt = np.bincount(idx[sel], minlength=nb)
    Fb_blocks = sums / np.maximum(cnt, 1)
    Fb = b.series["F"][b.t <= tb, ch]
    return {"window_s": float(tb), "peak_coarse": float(np.max(np.abs(Fa))), "peak_fine": float(np.max(np.abs(Fb))),
            "mean_coarse": float(np.mean(Fa)), "mean_fine": float(np.mean(Fb)),
            "mean_abs_diff": float(np.mean(np.abs(Fa - Fb_blocks))),
            "max_abs_diff_rel_peak": float(np.max(np.abs(Fa - Fb_blocks)) / max(np.max(np.abs(Fb)), 1e-300))}


def _conditioning() -> dict:
    """Eigenvalue range of M_ee at Eq. 72 and cond(G_1) per shape basis (5 functions per arm)."""
    out = {}
    for fam in ("interleaved", "clamped-free", "quasi-comparison"):
        m = D.model_for_docking(family=fam)
        w = np.linalg.eigvalsh(m.mass_matrix(m.q0)[6:, 6:])
        out[fam] = {"Mee_eig_min": float(w[0]), "Mee_eig_max": float(w[-1]), "Mee_cond": float(w[-1] / w[0]),
                    "G1_cond": float(np.linalg.cond(m.G1)), "G2_cond": float(np.linalg.cond(m.G2))}
    return out


def summarize(runs) -> dict:
    st1 = D.settling_times(runs["case1"])
    st2 = D.settling_times(runs["case2"])
    stb = D.settling_times(runs["case2_boundary"])
    out = {
        "bursting": {"original": {"intervals": _chat(runs["original"])["intervals"],
                                  "peak_force": _chat(runs["original"])["peak_force"]},
                     "decoupled": {"intervals": _chat(runs["case2"])["intervals"],
                                   "peak_force": _chat(runs["case2"])["peak_force"]}},
        "naive_divergence_time_s": D.divergence_time(runs["naive"]),
        "modified_peak_tip_deflection_m": float(np.max(np.abs(runs["case2"].series["qu"]))),
        "settle_time_s": {"case1": {k: st1[k]["t"] for k in D.COMPONENTS},
                          "case2": {k: st2[k]["t"] for k in D.COMPONENTS}},
    }
    detail = {
        "chattering": {name: _chat(runs[name]) for name in ("original", "case1", "case2", "case2_boundary",
                                                             "original_fine", "case2_fine", "rigid_original",
                                                             "rigid_original_fine", "rigid_decoupled",
                                                             "rigid_decoupled_fine", "qddu_previous", "qddu_fd",
                                                             "original_qddu_previous", "original_qddu_previous_fine",
                                                             "original_qddu_fd", "original_T5ms", "case2_T5ms",
                                                             "original_T10ms")},
        "coarse_vs_fine_Fx": {"original_flexible": _vs(runs["original"], runs["original_fine"]),
                              "original_flexible_T5ms": _vs(runs["original_T5ms"], runs["original_fine"]),
                              "decoupled_flexible_T5ms": _vs(runs["case2_T5ms"], runs["case2_fine"]),
                              "decoupled_flexible": _vs(runs["case2"], runs["case2_fine"]),
                              "original_rigid": _vs(runs["rigid_original"], runs["rigid_original_fine"]),
                              "decoupled_rigid": _vs(runs["rigid_decoupled"], runs["rigid_decoupled_fine"])},
        "settling": {"case1": st1, "case2": st2, "case2_boundary": stb,
                     "case2_alpha_per_component (1.5 s run)": D.settling_times(runs["case2_alpha_per_component"]),
                     "case2_clamped_free_basis (1.5 s run)": D.settling_times(runs["case2_clamped_free_basis"]),
                     "original": D.settling_times(runs["original"])},
        "divergence": {name: {"time_s": D.divergence_time(runs[name]), "failure": runs[name].failure,
                              "peak_elastic_energy_J": float(np.max(runs[name].series["Ee"]))
                              if len(runs[name].series["Ee"]) else None}
                       for name in ("naive", "naive_first_ur", "none", "case1", "case2", "qddu_previous", "qddu_fd",
                                    "original_T5ms", "case2_T5ms", "original_T10ms",
                                    "case2_clamped_free_basis")},
        "initial": {"V0": float(runs["case2"].series["V"][0].sum()),
                    "sigma": float(math.log(runs["case2"].series["V"][0].sum() / 1e-3) / 2.5),
                    "F0": runs["case2"].series["F"][0].tolist(),
                    "error_norm_m": float(np.linalg.norm(runs["case2"].series["e"][0][:2]))},
        "peak_elastic_energy_J": {n: float(np.max(runs[n].series["Ee"])) for n in ("case1", "case2")},
        "conditioning": _conditioning(),
        "wall_s": {n: r.wall_s for n, r in runs.items()},
        "riccati": {n: runs[n].riccati_stats for n in ("case1", "case2")},
    }
    return out, detail


def _figures(runs, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = []

    def save(fig, name, caption):
        p = out / name
        fig.savefig(p, dpi=110, bbox_inches="tight")
        plt.close(fig)
        figs.append((name, caption))

    # Fig. 3: bursting
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex="col")
    for j, (coarse, fine, title) in enumerate((("original", "original_fine", "original law (Eqs. 29-33)"),
                                               ("case2", "case2_fine", "decoupled law (Eqs. 39-53), Case 2"))):
        for i, ch in enumerate((0, 1)):
            ax = axes[i, j]
            a, b = runs[coarse], runs[fine]
            ax.plot(a.t, a.series["F"][:, ch], "--", lw=0.8, label="T = 1 ms")
            ax.plot(b.t, b.series["F"][:, ch], "-", lw=0.8, label="T = 0.25 ms")
            ax.set_ylabel(("Fx", "Fy")[ch] + " [N]")
            ax.set_title(title if i == 0 else "")
            ax.set_xlim(0, b.t[-1])
            ax.legend(fontsize=7)
        axes[1, j].set_xlabel("t [s]")
    save(fig, "fig3_bursting.png", "Fig. 3: base thrusts, T = 1 ms (dashed) against T = 0.25 ms (solid)")
    fig, axes = plt.subplots(2, 1, figsize=(12, 6), sharex=True)
    for ax, name, title in ((axes[0], "original_T5ms", "original law, T = 5 ms"),
                            (axes[1], "case2_T5ms", "decoupled law (Case 2), T = 5 ms")):
        ax.step(runs[name].t, runs[name].series["F"][:, 0], where="post", lw=0.7, label="Fx, T = 5 ms")
        ax.plot(runs["original"].t if "original" in name else runs["case2"].t,
                (runs["original"] if "original" in name else runs["case2"]).series["F"][:, 0], lw=0.6,
                label="Fx, T = 1 ms")
        ax.set_title(title)
        ax.set_ylabel("Fx [N]")
        ax.set_ylim(-4000, 4000)
        ax.set_xlim(0, runs[name].t[-1])
        ax.legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    save(fig, "fig3_bursting_T5ms.png", "Fig. 3 conditions: the original law bursts at T = 5 ms (y clipped to 4 kN)")
    # rigid robot, whole run
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.5))
    for ax, (c, f, title) in zip(axes, (("rigid_original", "rigid_original_fine", "rigid robot, original law"),
                                        ("rigid_decoupled", "rigid_decoupled_fine", "rigid robot, decoupled law"))):
        ax.plot(runs[c].t, runs[c].series["F"][:, 0], "--", lw=0.8, label="T = 1 ms")
        ax.plot(runs[f].t, runs[f].series["F"][:, 0], "-", lw=0.6, label="T = 0.25 ms")
        ax.set_title(title)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("Fx [N]")
        ax.legend(fontsize=7)
    save(fig, "fig3_rigid.png", "Bursting study on the rigid robot, whole run")
    # boundary layer
    fig, ax = plt.subplots(figsize=(10, 3.5))
    ax.plot(runs["case2"].t, runs["case2"].series["F"][:, 0], lw=0.6, label="sgn (paper)")
    ax.plot(runs["case2_boundary"].t, runs["case2_boundary"].series["F"][:, 0], lw=0.8, label="sat(z/0.05)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Fx [N]")
    ax.set_ylim(-3000, 3000)
    ax.legend()
    save(fig, "chattering_boundary_layer.png", "Case 2: Fx with sgn(z) δ against the boundary layer sat(z/φ) δ")
    # Fig. 4: time lapse
    for case in (1, 2):
        r = runs[f"case{case}"]
        fig, ax = plt.subplots(figsize=(6, 6))
        for bx, by in zip(r.series["body_x"], r.series["body_y"]):
            ax.plot(bx, by, "k-", lw=0.6)
        ax.plot(r.series["yt"][:, 0], r.series["yt"][:, 1], "r--", lw=0.8, label="target")
        ax.plot(r.series["ye"][:, 0], r.series["ye"][:, 1], "b-", lw=0.8, label="end-effector")
        ax.set_aspect("equal")
        ax.legend()
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        save(fig, f"fig4_timelapse_case{case}.png", f"Fig. 4{'ab'[case - 1]}: time-lapse, Case {case} (every 0.25 s)")
    r = runs["case2"]
    # Fig. 5
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for i, name in enumerate(("x [m]", "y [m]", "theta [rad]")):
        axes[i].plot(r.t, r.series["e"][:, i], label="e")
        axes[i].plot(r.t, r.series["ed"][:, i], label="de/dt")
        axes[i].set_ylabel(name)
        axes[i].legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    save(fig, "fig5_errors_case2.png", "Fig. 5a-c: tracking errors e and ė, Case 2")
    fig, ax = plt.subplots(figsize=(9, 3.5))
    ax.plot(r.t, r.series["qu"][:, 0], label="u12 (arm 1)")
    ax.plot(r.t, r.series["qu"][:, 1], label="u23 (arm 2)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("tip deflection [m]")
    ax.legend()
    save(fig, "fig6_tip_case2.png", "Fig. 6: tip elastic displacements, Case 2")
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    names = ("Fx [N]", "Fy [N]", "M0 [N m]", "M1 [N m]", "M2 [N m]", "M3 [N m]")
    for i in range(3):
        for j in (2 * i, 2 * i + 1):
            axes[i].plot(r.t, r.series["F"][:, j], lw=0.7, label=names[j])
        axes[i].legend(fontsize=7)
        axes[i].set_yscale("symlog", linthresh=100)
    axes[-1].set_xlabel("t [s]")
    save(fig, "fig7_forces_case2.png", "Fig. 7a-c: rigid-body forces and torques, Case 2 (symlog scale)")
    for key, fname, cap in (("tau_er", "fig8_tau_disturbance_case2.png", "Fig. 8: disturbance-rejection piezo torques"),
                            ("tau_ee", "fig9_tau_lqr_case2.png", "Fig. 9: LQR piezo torques")):
        fig, ax = plt.subplots(figsize=(9, 3.5))
        for j in range(r.series[key].shape[1]):
            ax.plot(r.t, r.series[key][:, j], lw=0.6, label=f"tau{1 + j // 5}[{1 + j % 5}]")
        ax.set_yscale("symlog", linthresh=10)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("N m")
        ax.legend(fontsize=6, ncol=5)
        save(fig, fname, cap + ", Case 2 (symlog scale)")
    return figs


def _fmt(v, nd=3):
    if v is None:
        return "never"
    if isinstance(v, float):
        return f"{v:.{nd}g}"
    return str(v)


def _index(summary, detail, figs, quick) -> str:
    L = ["# Paper 2 (Chen & Meirovitch): docking, reproduced", ""]
    if quick:
        L += ["**--quick: shortened horizons; these numbers do not describe the 5 s runs.**", ""]
    L += ["Generated by `flexrobot report docking`. Definitions (chattering detector, divergence test,",
          "settling time): `flexrobot.studies.docking.loop` module docstring.", "",
          "## Initial transient (paper's own design, not clipped)", "",
          f"- V0 = {detail['initial']['V0']:.4g}, σ = {detail['initial']['sigma']:.3g} 1/s, |e(0)| (x, y) = "
          f"{detail['initial']['error_norm_m']:.3g} m",
          "- F(0) = [Fx, Fy, M0, M1, M2, M3] = " + ", ".join(f"{v:.3g}" for v in detail["initial"]["F0"]), "",
          "## Fig. 3, bursting", "",
          "| run | chattering intervals | chattering time [s] | longest [s] | first [s] | peak |Fx|,|Fy| [N] |",
          "|---|---|---|---|---|---|"]
    for name, c in detail["chattering"].items():
        L.append(f"| {name} | {c['intervals']} | {c['chattering_time_s']:.3g} | {c['longest_s']:.3g} | "
                 f"{_fmt(c['first_s'])} | {c['peak_force']:.4g} |")
    L += ["", "Coarse (T = 1 ms, or 5 ms where named) against fine runs (T = 0.25 ms), Fx over the fine run's window "
          "(differences against the fine run's mean over each coarse period):", "",
          "| law | window [s] | peak coarse | peak fine | mean coarse | mean fine | mean abs diff | max diff / peak |",
          "|---|---|---|---|---|---|---|---|"]
    for name, c in detail["coarse_vs_fine_Fx"].items():
        L.append(f"| {name} | {c['window_s']:.3g} | {c['peak_coarse']:.4g} | {c['peak_fine']:.4g} | "
                 f"{c['mean_coarse']:.4g} | {c['mean_fine']:.4g} | {c['mean_abs_diff']:.3g} | "
                 f"{c['max_abs_diff_rel_peak']:.3g} |")
    L += ["", "## Secs. 5-6, instability (divergence: non-finite state or elastic energy > 1e4 J)", "",
          "| run | divergence time [s] | peak elastic energy [J] | stopped by |", "|---|---|---|---|"]
    for name, d in detail["divergence"].items():
        L.append(f"| {name} | {_fmt(d['time_s'])} | {_fmt(d['peak_elastic_energy_J'])} | {d['failure'] or '-'} |")
    L += ["", "## Settling (V_i = z_i²/2 stays <= ε = 1e-3 afterwards; |e_i|, |ė_i| at that time)", "",
          "| run | x: t [s] (|e|, |ė|) | y | θ |", "|---|---|---|---|"]
    for name, st in detail["settling"].items():
        cells = []
        for k in D.COMPONENTS:
            s = st[k]
            cells.append("never" if s["t"] is None else f"{s['t']:.3f} ({s['e']:.3g}, {s['ed']:.3g})")
        L.append(f"| {name} | " + " | ".join(cells) + " |")
    L += ["", "## Conditioning (M_ee at Eq. 72; piezo blocks G_i at the segment midpoints)", "",
          "| basis | eig(M_ee) min | max | cond | cond G1 | cond G2 |", "|---|---|---|---|---|---|"]
    for fam, c in detail["conditioning"].items():
        L.append(f"| {fam} | {c['Mee_eig_min']:.3g} | {c['Mee_eig_max']:.3g} | {c['Mee_cond']:.3g} | "
                 f"{c['G1_cond']:.3g} | {c['G2_cond']:.3g} |")
    L += ["", f"Peak tip deflection (Case 2): {summary['modified_peak_tip_deflection_m']:.4g} m; peak elastic "
          f"energy: " + ", ".join(f"{k} {v:.3g} J" for k, v in detail["peak_elastic_energy_J"].items()), "",
          "## Figures", ""]
    for name, cap in figs:
        L += [f"![{cap}]({name})", "", f"*{cap}*", ""]
    L += ["## Summary (`--json`)", "", "```json", json.dumps(summary, indent=1), "```", ""]
    return "\n".join(L)


def main(argv=None) -> int:
    from flexrobot.runner.cli import PlainHelpFormatter

    ap = argparse.ArgumentParser(prog="flexrobot report docking", description=__doc__.split("\n\n")[0],
                                 formatter_class=PlainHelpFormatter)
    ap.add_argument("--out", default=None, help="output folder (default results/report/docking; with --docs "
                    "docs/results/docking)")
    ap.add_argument("--docs", action="store_true", help="write the results page under docs/results/docking")
    ap.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    ap.add_argument("--quick", action="store_true", help="short horizons (smoke test)")
    ns = ap.parse_args(list(argv or []))
    from flexrobot.studies.docs import report_root, stamp_page

    root = report_root(ns.docs, "flexrobot report docking --docs")  # before any work
    out = Path(ns.out) if ns.out else root / "docking"
    if ns.out is None and not ns.docs and Path("build/report/docking").is_dir():
        print("flexrobot report docking: note: the report moved from build/report/docking/ to "
              "results/report/docking/", file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)

    def log(msg):
        if not ns.json:
            print(msg, flush=True)

    log("flexrobot report docking: running ...")
    runs = _runs(ns.quick, log)
    summary, detail = summarize(runs)
    figs = _figures(runs, out)
    (out / "summary.json").write_text(json.dumps({"summary": summary, "detail": detail}, indent=1, default=float))
    (out / "index.md").write_text(_index(summary, detail, figs, ns.quick))
    if ns.docs:
        stamp_page(out / "index.md", "flexrobot report docking --docs")
    if ns.json:
        print(json.dumps(summary))
    else:
        print(f"wrote {out / 'index.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
