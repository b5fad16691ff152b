"""``flexrobot modes``: free-floating elastic frequencies and discrete open-loop poles."""

from __future__ import annotations

import json

#: the choices of ``--preset`` and ``--family``, spelled out so that building the parser imports
#: no physics (scipy); a test checks them against ``flexrobot.robot.presets.PRESETS`` and
#: ``flexrobot.robot.shapes.FAMILIES``
PRESET_NAMES = ("lim1992", "chen1993")
FAMILY_NAMES = ("clamped-free", "quasi-comparison", "interleaved", "eq13-literal")


def sampling_period(text: str) -> float:
    """Parse ``--T``: a positive finite sampling period.

    Parameters
    ----------
    text : str
        The argument as typed (s).

    Returns
    -------
    float
        The period, s.

    Raises
    ------
    argparse.ArgumentTypeError
        Not a number, NaN, infinite, zero or negative (a usage error, exit 2).
    """
    import argparse
    import math

    try:
        T = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (a sampling period in s)") from None
    if not (math.isfinite(T) and T > 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive finite sampling period (s)")
    return T


def register(sub) -> None:
    """Add ``flexrobot modes`` to the CLI (imports no physics until the command runs)."""
    p = sub.add_parser("modes", help="free-floating elastic natural frequencies (rad/s) of the linearized robot",
                       description="Print the free-floating elastic natural frequencies of the linearized "
                                   "robot and, with --T, its discrete open-loop poles z = exp(sT).")
    p.add_argument("--preset", required=True, choices=PRESET_NAMES, help="robot parameters (paper 1: lim1992, "
                   "paper 2: chen1993)")
    p.add_argument("--at", default="initial", help="configuration: initial|final (lim1992), initial (chen1993)")
    p.add_argument("--T", type=sampling_period, default=None, metavar="S",
                   help="sampling period [s]: also print the poles exp(sT)")
    p.add_argument("--modes", type=int, default=None, help="shape functions per arm (preset default: 5)")
    p.add_argument("--family", default=None, choices=FAMILY_NAMES, help="shape-function family (preset default)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run_modes)


def modes_report(preset_name: str, at: str = "initial", T: float | None = None,
                 modes: int | None = None, family: str | None = None) -> dict:
    """The data behind ``flexrobot modes`` (also used by tests and the README)."""
    import numpy as np

    from flexrobot.robot.configs import configuration
    from flexrobot.robot.linear import elastic_frequencies, open_loop_poles
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset

    model = RobotModel(preset(preset_name, modes=modes, family=family))
    q = configuration(model, at)
    w = elastic_frequencies(model, q)
    out = {"preset": preset_name, "family": model.params.family, "modes": model.nA,
           "at": at, "frequencies_rad_s": [float(v) for v in w], "poles": [],
           "basis": list(model.basisA.names),
           "modal_mass_condition": [model.modA.condition, model.modB.condition]}
    if T is not None:
        z = open_loop_poles(model, q, T)
        z = z[np.lexsort((z.imag, -np.abs(np.angle(z))))]
        out["T"] = T
        out["poles"] = [[float(v.real), float(v.imag)] for v in z]
    return out


def run_modes(ns) -> int:
    """Run ``flexrobot modes`` (see :func:`register`).

    Parameters
    ----------
    ns : argparse.Namespace
        The parsed ``modes`` arguments: ``preset``, ``at`` (configuration), ``T`` (sample
        period for the discrete poles, s, or None), ``modes`` (per arm, or None),
        ``family`` (or None) and ``json``.

    Returns
    -------
    int
        0 after the natural frequencies (rad/s and Hz), and the discrete open-loop poles when
        ``T`` is given, are printed (or the JSON object with ``--json``).
    """
    import numpy as np

    r = modes_report(ns.preset, ns.at, ns.T, ns.modes, ns.family)
    if ns.json:
        print(json.dumps(r))
        return 0
    print(f"preset {r['preset']}  family {r['family']}  modes/arm {r['modes']}  at {r['at']}")
    print(f"basis {', '.join(r['basis'])}; condition number of the modal mass matrix "
          f"{r['modal_mass_condition'][0]:.3g} / {r['modal_mass_condition'][1]:.3g}")
    print(f"{'#':>3} {'omega [rad/s]':>14} {'f [Hz]':>10}")
    for i, w in enumerate(r["frequencies_rad_s"], 1):
        print(f"{i:>3} {w:>14.4f} {w / (2 * np.pi):>10.4f}")
    if r["poles"]:
        print(f"discrete open-loop poles z = exp(sT), T = {r['T']} s:")
        for i, (re, im) in enumerate(r["poles"], 1):
            print(f"{i:>3} {re:>9.4f} {im:+9.4f}i   |z| = {abs(complex(re, im)):.4f}")
    return 0
