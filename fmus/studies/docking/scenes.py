"""Writes the paper 2 docking scenes ``ssp/docking-case1`` and ``ssp/docking-case2`` (and their
parameter sets) in the runner's SSP dialect. Run ``python -m flexrobot.studies.docking.scenes``
to regenerate them; the files are checked in.

Portable wiring, T = 1 ms, 5 s, Eq. 72: the tracker and the vibration control are one FMU
(``controller``, :mod:`flexrobot.controllers.docking.controller_fmu`), so the vibration law
cancels the tracker's command of the same sample in every master; the target publishes for
t + T. The scenes declare no step order (portable: every master gives the same result); the
zero-delay Gauss-Seidel override of the paper is ``--order controller,plant,target``.

    target.yt/ydt/yddt            -> controller.yt/ydt/yddt
    plant.q[1..6], qd[1..6]       -> controller.qr, controller.qdr
    plant.u12, u23 (+_dot, _ddot) -> controller.qu, qdu, qddu
    plant.q, qd, qdd              -> controller.q, qd, qdd
    controller.Fx, Fy, M0..M3     -> plant
    controller.tau1, tau2         -> plant

Parameter sets (variants of the same scene, ``<folder>-<stem>``): ``original`` (tracker
law = original, the bursting study), ``naive`` (compensation = naive, the instability),
``boundary`` (sat(z/φ) with φ = 0.05), ``exact`` (exact DARE at every sample).
"""

from __future__ import annotations

from pathlib import Path

from flexrobot.runner.sspwriter import Comp, ssd_xml, ssv_xml

N = 16
M = 5
PLANT = "plant_chen1993_n5_interleaved"
#: both laws in one FMU (tracker then vibration control in one step): the cascade's two paths
#: carry the same delay in every master (see flexrobot.controllers.docking.controller_fmu)
CONTROLLER = "docking_controller_chen1993_n5_interleaved"
#: the plant: one fixed step of the 8th-order Dormand-Prince tableau per 1 ms sample (the same error
#: against the rtol 1e-11 reference as adaptive DOP853 at rtol 1e-6, 9e-12, at 12 instead of 13.6
#: right-hand sides per sample and without the adaptive solver's overhead; `flexrobot bench docking`)
PLANT_PARAMS = {"method": "DOP853-fixed", "max_step": 1e-3}


CMDS = ("Fx", "Fy", "M0", "M1", "M2", "M3")


def components(case: int):
    real = "Real"
    tgt = Comp("target", "resources/target_eq71.fmu",
               outputs={**{f"yt[{i}]": real for i in range(1, 4)}, **{f"ydt[{i}]": real for i in range(1, 4)},
                        **{f"yddt[{i}]": real for i in range(1, 4)}},
               params={"T": 0.001})
    ctl_in = {**{f"qr[{i}]": real for i in range(1, 7)}, **{f"qdr[{i}]": real for i in range(1, 7)},
              **{f"{p}[{i}]": real for p in ("qu", "qdu", "qddu") for i in (1, 2)},
              **{f"{p}[{i}]": real for p in ("yt", "ydt", "yddt") for i in range(1, 4)},
              **{f"{p}[{i}]": real for p in ("q", "qd", "qdd") for i in range(1, N + 1)}}
    tau = {f"tau{a}[{j}]": real for a in (1, 2) for j in range(1, M + 1)}
    # declared, unconnected: what the metrics need (fmpy.ssp records declared connectors only)
    ctl_out = {**{k: real for k in CMDS}, **tau,
               **{f"{p}[{i}]": real for p in ("e", "ed", "V") for i in range(1, 4)}, "t_sample": real,
               "elastic_energy": real}
    ctl = Comp("controller", f"resources/{CONTROLLER}.fmu", inputs=ctl_in, outputs=ctl_out,
               params={"T": 0.001, "case": int(case)})
    pl_in = {**{k: real for k in CMDS}, **tau}
    pl_out = {**{f"{p}[{i}]": real for p in ("q", "qd", "qdd") for i in range(1, N + 1)},
              **{k: real for k in ("u12", "u23", "u12_dot", "u23_dot", "u12_ddot", "u23_ddot")}}
    plant = Comp("plant", f"resources/{PLANT}.fmu", inputs=pl_in, outputs=pl_out, params=dict(PLANT_PARAMS))
    return [tgt, ctl, plant]


def connections():
    c = []
    for p in ("yt", "ydt", "yddt"):
        c += [("target", f"{p}[{i}]", "controller", f"{p}[{i}]") for i in range(1, 4)]
    c += [("plant", f"q[{i}]", "controller", f"qr[{i}]") for i in range(1, 7)]
    c += [("plant", f"qd[{i}]", "controller", f"qdr[{i}]") for i in range(1, 7)]
    for k, tip in ((1, "u12"), (2, "u23")):
        c += [("plant", tip, "controller", f"qu[{k}]"), ("plant", f"{tip}_dot", "controller", f"qdu[{k}]"),
              ("plant", f"{tip}_ddot", "controller", f"qddu[{k}]")]
    for p in ("q", "qd", "qdd"):
        c += [("plant", f"{p}[{i}]", "controller", f"{p}[{i}]") for i in range(1, N + 1)]
    c += [("controller", k, "plant", k) for k in CMDS]
    c += [("controller", f"tau{a}[{j}]", "plant", f"tau{a}[{j}]") for a in (1, 2) for j in range(1, M + 1)]
    return c


VARIANTS = {
    "original": ({"controller.law": "original"}, "original coupled Liapunov law (Eqs. 29-33), w = J_r^T z"),
    "naive": ({"controller.compensation": "naive"}, "naive compensation (Eq. 55) with the Eq. 56 LQR model"),
    "boundary": ({"controller.phi": 0.05}, "boundary layer sat(z/phi), phi = 0.05, instead of sgn(z)"),
    "exact": ({"controller.riccati": "exact"}, "exact scipy DARE at every sample"),
}


def write(root: str | Path | None = None) -> list[Path]:
    root = Path(root) if root else Path(__file__).resolve().parents[3] / "ssp"
    out = []
    for case in (1, 2):
        folder = root / f"docking-case{case}"
        folder.mkdir(parents=True, exist_ok=True)
        xml = ssd_xml(f"docking-case{case}", components=components(case), connections=connections(),
                      base_step=0.001, stop=5.0, order=None,
                      metrics={"module": "flexrobot.studies.docking.metrics", "function": "scene_metrics",
                               "record": "controller.*,plant.u12,plant.u23,plant.q*"},
                      description=f"paper 2 docking, Case {case} (Eq. {73 + case}): decoupled Liapunov tracker + "
                                  f"modified vibration control, T = 1 ms, 5 s, Eq. 72")
        p = folder / "SystemStructure.ssd"
        p.write_text(xml)
        out.append(p)
        for stem, (params, desc) in VARIANTS.items():
            q = folder / f"{stem}.ssv"
            q.write_text(ssv_xml(stem, params, description=desc))
            out.append(q)
    return out


if __name__ == "__main__":
    for p in write():
        print(p)
