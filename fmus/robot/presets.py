"""The two robots of the seed as presets.

``lim1992`` — paper 1 §8 (Meirovitch & Lim), the maneuvering robot
    L1 = 1 m (platform side), d1 = 0.5 m, L2 = L3 = 5 m, L4 = 1.66 m, m1 = 10 kg,
    m2 = m3 = 1 kg, m4 = 0.1 kg, J1 = 20 kg·m², J2 = 3 kg·m², EI2 = EI3 = 122.28 N·m²;
    five normalized shape functions per arm, CF1, CF2, CC1, CC2, CC3 (the text's family).
    Choices where the seed is silent (README, "Modelling choices"):

    * h1 = 0 (not given; the hinge then sits at the middle of the platform's right edge,
      d1 = L1/2; results are insensitive to it, SEED-ERRATA.md);
    * the platform's centroid is at O1 (Eq. 14's m13);
    * J2 = 3 kg·m² is the end-effector/payload's centroidal inertia, and its mass m4 sits at
      the end-effector point x4 = L4 (``ee_cx = L4``);
    * torquers M5…M8 at L2/3, 2L2/3, L3/3, 2L3/3 ("x4 = 2L3/3" read as x3).

    The default initial state is paper 1's initial maneuver configuration, at rest with zero
    deflection: the platform fixed at the origin and the end-effector at (9.757 m, 1.914 m, 0),
    found by inverse kinematics (elbow branch :data:`LIM1992_ELBOW`).

``chen1993`` — paper 2 §7 (Chen & Meirovitch), the docking robot, Eq. 70
    m0 = 40 kg, m1 = m2 = 10 kg, m3 = 2 kg, L0 = 2.5 m, L1 = L2 = 10 m, L3 = 2 m,
    S_x = S_y = 0, I_x = 83.333, I_y = 333.333 kg·m², EI1 = EI2 = 10⁴ N·m²; five
    unnormalized interleaved functions per arm, CF1, CC1, CF2, CC2, CF3 (Eq. 13,
    SEED-ERRATA.md). Choices where the seed is silent:

    * the end-effector is a uniform rigid rod of length L3: centroid at L3/2, centroidal
      inertia m3 L3²/12;
    * the piezoelectric actuators sit at the midpoints of m equal segments of each arm,
      x_ij = (j − ½) L_i / m (:func:`default_piezo_positions`);
    * the base is drawn as a 10 m × 5 m rectangle (I_y = ∫ρy² and I_x = ∫ρx² of a uniform plate
      with the hinge on its top edge); only I_x + I_y enters the planar dynamics.

    The default initial state is Eq. 72: q_r(0) = [0, −15, 0, 0.5π, 0.4775π, 0.25π],
    q_e(0) = 0.01, all rates zero.
"""

from __future__ import annotations

import dataclasses
import math

from flexrobot.errors import InvalidParameter
from flexrobot.robot.params import RobotParams

PRESETS = ("lim1992", "chen1993")

#: Derived presets: ``name -> (base preset, RobotParams overrides)``. ``preset(name)`` is the
#: base preset with the overrides (and ``preset = name``), so a build constant
#: ``preset="lim1992tiny"`` gives every FMU of a variant set (plant, maneuver generator, LQR)
#: the same model and hence the same ``model_signature``; explicit overrides still win.
#:
#: ``lim1992tiny``: paper 1's robot with a tiny payload, m4 = 1e-4 kg and its centroidal
#: inertia scaled by the same factor 1e-3 (J2 = 3e-3 kg m²): the near-singular mass matrix
#: hard case of issue 6.
DERIVED_PRESETS = {
    "lim1992tiny": ("lim1992", {"ee_mass": 1e-4, "ee_J": 3e-3}),
}

#: elbow branch of the lim1992 inverse kinematics: +1 puts the first arm above the line from
#: the hinge to the wrist (θ2 > θ3)
LIM1992_ELBOW = +1

#: paper 1 §8 end-effector poses (X, Y, θ4)
LIM1992_POSE_INITIAL = (9.757, 1.914, 0.0)
LIM1992_POSE_FINAL = (5.000, 1.914, -math.pi / 2)


def default_piezo_positions(L: float, m: int) -> tuple:
    """Midpoints of m equal segments of an arm of length L."""
    return tuple((j + 0.5) * L / m for j in range(m))


def two_link_ik(hinge, wrist, L1: float, L2: float, elbow: int = +1) -> tuple[float, float]:
    """Absolute angles (θ_A, θ_B) of two rigid links from ``hinge`` to ``wrist`` (inertial).

    Raises :class:`InvalidParameter` if the wrist is out of reach.
    """
    dx, dy = wrist[0] - hinge[0], wrist[1] - hinge[1]
    d = math.hypot(dx, dy)
    c = (d * d + L1 * L1 - L2 * L2) / (2 * L1 * d) if d > 0 else 2.0
    if not -1.0 <= c <= 1.0:
        raise InvalidParameter("end-effector pose", tuple(wrist),
                               f"wrist is {d:.4g} m from the first hinge, outside the arms' reach "
                               f"[{abs(L1 - L2):.4g}, {L1 + L2:.4g}] m")
    phi = math.atan2(dy, dx)
    beta = math.acos(c)
    thA = phi + elbow * beta
    # second link from the elbow to the wrist
    ex, ey = hinge[0] + L1 * math.cos(thA), hinge[1] + L1 * math.sin(thA)
    thB = math.atan2(wrist[1] - ey, wrist[0] - ex)
    return thA, thB


def rigid_ik(p: RobotParams, pose, base=(0.0, 0.0, 0.0), elbow: int = LIM1992_ELBOW) -> tuple:
    """Rigid coordinates [X, Y, θ_base, θ_A, θ_B, θ_E] placing the end-effector point at
    ``pose`` = (x, y, θ) with the base at ``base`` = (X, Y, θ_base) (paper 1 §6, zero deflection)."""
    X, Y, th0 = base
    c0, s0 = math.cos(th0), math.sin(th0)
    hinge = (X + c0 * p.hinge_x - s0 * p.hinge_y, Y + s0 * p.hinge_x + c0 * p.hinge_y)
    xe, ye, the = pose
    wrist = (xe - p.ee_length * math.cos(the), ye - p.ee_length * math.sin(the))
    thA, thB = two_link_ik(hinge, wrist, p.arm1_length, p.arm2_length, elbow)
    return (X, Y, th0, thA, thB, the)


def _lim1992(**kw) -> RobotParams:
    L2 = L3 = 5.0
    base = dict(
        preset="lim1992",
        base_mass=10.0, base_Jxx=10.0, base_Jyy=10.0,          # J1 = 20 kg m² (polar)
        base_width=1.0, base_height=1.0,                       # L1 = 1 m
        hinge_x=0.5, hinge_y=0.0,                              # d1 = 0.5 m, h1 = 0 (not given)
        arm1_length=L2, arm1_mass=1.0, arm1_EI=122.28,
        arm2_length=L3, arm2_mass=1.0, arm2_EI=122.28,
        ee_mass=0.1, ee_cx=1.66, ee_J=3.0, ee_length=1.66,     # m4, J2, L4
        modes1=5, modes2=5, family="quasi-comparison", normalized=True,
        actuators="lim1992",
        torquer_positions=(L2 / 3, 2 * L2 / 3, L3 / 3, 2 * L3 / 3),
        eta0=0.0,
    )
    base.update(kw)
    if "q_rigid0" not in kw:
        proto = RobotParams(**{**base, "q_rigid0": (0.0,) * 6})
        base["q_rigid0"] = rigid_ik(proto, LIM1992_POSE_INITIAL)
    return RobotParams(**base)


def _chen1993(**kw) -> RobotParams:
    L1 = L2 = 10.0
    m = kw.get("modes1", 5), kw.get("modes2", 5)
    base = dict(
        preset="chen1993",
        base_mass=40.0, base_Jxx=83.333, base_Jyy=333.333,     # I_x, I_y of Eq. 70
        base_width=10.0, base_height=5.0,
        hinge_x=0.0, hinge_y=2.5,                              # L0 along the base's y axis
        arm1_length=L1, arm1_mass=10.0, arm1_EI=1.0e4,
        arm2_length=L2, arm2_mass=10.0, arm2_EI=1.0e4,
        ee_mass=2.0, ee_cx=1.0, ee_J=2.0 * 2.0**2 / 12, ee_length=2.0,   # uniform rod of L3 = 2 m
        modes1=5, modes2=5, family="interleaved", normalized=False,
        actuators="chen1993",
        piezo_positions1=default_piezo_positions(L1, m[0]),
        piezo_positions2=default_piezo_positions(L2, m[1]),
        q_rigid0=(0.0, -15.0, 0.0, 0.5 * math.pi, 0.4775 * math.pi, 0.25 * math.pi),  # Eq. 72
        eta0=0.01,
    )
    base.update(kw)
    return RobotParams(**base)


def preset(name: str, modes: int | None = None, family: str | None = None, **overrides) -> RobotParams:
    """Parameters of a named preset, optionally with ``modes`` per arm, a ``family`` and any
    :class:`RobotParams` field overridden.

    >>> preset("lim1992").n
    16
    >>> preset("chen1993", modes=3).piezo_positions1
    (1.6666666666666667, 5.0, 8.333333333333334)
    """
    if modes is not None:
        overrides.setdefault("modes1", modes)
        overrides.setdefault("modes2", modes)
    if family is not None:
        overrides["family"] = family
    unknown = set(overrides) - {f.name for f in dataclasses.fields(RobotParams)}
    if unknown:
        raise InvalidParameter(sorted(unknown)[0], overrides[sorted(unknown)[0]], "not a RobotParams field")
    if name in DERIVED_PRESETS:
        base, derived = DERIVED_PRESETS[name]
        overrides = {"preset": name, **derived, **overrides}
        name = base
    if name == "lim1992":
        return _lim1992(**overrides)
    if name == "chen1993":
        if "piezo_positions1" not in overrides:
            overrides["piezo_positions1"] = default_piezo_positions(
                overrides.get("arm1_length", 10.0), overrides.get("modes1", 5))
        if "piezo_positions2" not in overrides:
            overrides["piezo_positions2"] = default_piezo_positions(
                overrides.get("arm2_length", 10.0), overrides.get("modes2", 5))
        return _chen1993(**overrides)
    raise InvalidParameter("preset", name, f"unknown preset; choose from {PRESETS + tuple(DERIVED_PRESETS)}")
