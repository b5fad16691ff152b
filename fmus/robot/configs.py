"""Named configurations of the presets (paper 1 §8, paper 2 Eq. 72)."""

from __future__ import annotations

import numpy as np

from flexrobot.errors import InvalidParameter
from flexrobot.robot.presets import LIM1992_POSE_FINAL, LIM1992_POSE_INITIAL, rigid_ik

CONFIGS = ("initial", "final")


def configuration(model, at: str = "initial") -> np.ndarray:
    """q at a named configuration with zero deflection.

    lim1992: ``initial``/``final`` end-effector poses of paper 1 §8, by inverse kinematics with
    the platform fixed at the origin. chen1993: ``initial`` is Eq. 72's rigid configuration
    (its elastic coordinates are set to zero here: the frequencies are those about the
    undeformed robot).
    """
    p = model.params
    q = np.zeros(model.n)
    if p.preset == "lim1992" or p.actuators == "lim1992":
        if at not in CONFIGS:
            raise InvalidParameter("--at", at, f"choose from {CONFIGS}")
        q[:6] = rigid_ik(p, LIM1992_POSE_INITIAL if at == "initial" else LIM1992_POSE_FINAL)
    else:
        if at != "initial":
            raise InvalidParameter("--at", at, "chen1993 defines only 'initial' (paper 2, Eq. 72)")
        q[:6] = p.q_rigid0
    return q
