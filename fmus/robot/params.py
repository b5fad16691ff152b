"""Parameters of the planar flexible space robot.

The robot is a chain of four bodies (paper 1 §2, Fig. 1; paper 2 §2, Fig. 2):

====  ===============================  ==========================  ===========================
body  role                             paper 1 (Meirovitch & Lim)  paper 2 (Chen & Meirovitch)
====  ===============================  ==========================  ===========================
0     rigid base / platform            Body 1, θ1, (X, Y) at O1     Body 0, θ0, (x0, y0)
1     flexible arm A                   Body 2, θ2, η2               Body 1, θ1, ξ1
2     flexible arm B                   Body 3, θ3, η3               Body 2, θ2, ξ2
3     rigid end-effector / payload     Body 4, θ4                   Body 3, θ3
====  ===============================  ==========================  ===========================

All angles are absolute (measured from the inertial X axis); the tip slopes of the arms
enter only the hinge angles ψ (paper 1, Eq. 20). The configuration vector is
q = [X, Y, θ_base, θ_A, θ_B, θ_E, η_Aᵀ, η_Bᵀ]ᵀ (paper 1 §4; paper 2 Eq. 14).

Units are SI throughout: m, kg, kg·m², N·m², s, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from flexrobot.errors import InvalidParameter
from flexrobot.robot.shapes import FAMILIES

ACTUATOR_SETS = ("lim1992", "chen1993")


@dataclass(frozen=True)
class RobotParams:
    """Frozen, validated parameters of the planar robot.

    Parameters
    ----------
    preset : str
        Name of the preset these parameters come from (informational, part of the signature).
    base_mass : float
        Mass of the rigid base [kg] (paper 1: m1; paper 2: m0).
    base_Jxx, base_Jyy : float
        Second moments ∫ρx²dm and ∫ρy²dm of the base about its centroid [kg·m²]. Only their sum,
        the polar inertia, enters planar dynamics (paper 1: J1; paper 2: I_x + I_y).
    base_cx, base_cy : float
        Centroid of the base in its body axes, relative to the reference point (X, Y) [m]
        (paper 1: O1 is the centroid, Eq. 14's m13; paper 2: S_x = S_y = 0).
    hinge_x, hinge_y : float
        Position of the first hinge in the base's body axes [m] (paper 1: (d1, h1); paper 2:
        (0, L0), the hinge at L0 along the base's y axis).
    arm1_length, arm1_mass, arm1_EI, arm2_length, arm2_mass, arm2_EI : float
        Length [m], mass [kg] and bending stiffness [N·m²] of the uniform arms.
    ee_mass : float
        Mass of the end-effector/payload [kg].
    ee_cx : float
        Centroid of the end-effector along its body x axis, from the last hinge [m].
    ee_J : float
        Polar moment of inertia of the end-effector about its centroid [kg·m²].
    ee_length : float
        Distance from the last hinge to the end-effector point whose pose (xe, ye, θe) is tracked
        [m] (paper 1: L4; paper 2: L3 in Eq. 34).
    modes1, modes2 : int
        Number of shape functions per arm (0 makes that arm rigid).
    family : str
        Shape-function family, one of :data:`flexrobot.robot.shapes.FAMILIES`.
    normalized : bool
        Whether shape functions carry the factor 1/√L (paper 1 §8) or not (paper 2 Eq. 13).
    actuators : str
        Actuator set: ``"lim1992"`` (paper 1 Eqs. 19–25: Fx1, Fy1 along the platform body axes,
        M1…M8) or ``"chen1993"`` (paper 2 Eq. 18, A.7–A.8: Fx, Fy inertial, M0…M3, piezo
        moments τ1, τ2).
    torquer_positions : tuple of 4 floats
        lim1992 only: positions of the arm torquers M5, M6 (on arm A) and M7, M8 (on arm B) [m]
        (paper 1 text before Eq. 19, with "x4 = 2L3/3" read as x3; SEED-ERRATA.md).
    piezo_positions1, piezo_positions2 : tuple of floats
        chen1993 only: positions x_ij of the piezoelectric actuators on arms 1 and 2 [m], one per
        mode (paper 2, A.8; the seed does not give them).
    base_width, base_height : float
        Drawing size of the base rectangle [m] (not used by the dynamics).
    q_rigid0 : tuple of 6 floats
        Default initial rigid coordinates [X, Y, θ_base, θ_A, θ_B, θ_E].
    eta0 : float
        Default initial value of every elastic coordinate.
    """

    preset: str
    base_mass: float
    base_Jxx: float
    base_Jyy: float
    arm1_length: float
    arm1_mass: float
    arm1_EI: float
    arm2_length: float
    arm2_mass: float
    arm2_EI: float
    ee_mass: float
    ee_J: float
    ee_length: float
    base_cx: float = 0.0
    base_cy: float = 0.0
    hinge_x: float = 0.0
    hinge_y: float = 0.0
    ee_cx: float = 0.0
    modes1: int = 5
    modes2: int = 5
    family: str = "quasi-comparison"
    normalized: bool = True
    actuators: str = "lim1992"
    torquer_positions: tuple = ()
    piezo_positions1: tuple = ()
    piezo_positions2: tuple = ()
    base_width: float = 1.0
    base_height: float = 1.0
    q_rigid0: tuple = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    eta0: float = 0.0

    def __post_init__(self):
        where = f"RobotParams(preset={self.preset!r})"
        positive = ("base_mass", "arm1_length", "arm1_mass", "arm1_EI", "arm2_length", "arm2_mass",
                    "arm2_EI", "ee_mass", "ee_length")
        nonneg = ("base_Jxx", "base_Jyy", "ee_J", "base_width", "base_height")
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) or (isinstance(v, int) and not isinstance(v, bool)):
                if not math.isfinite(v):
                    raise InvalidParameter(f.name, v, "must be finite", where)
        for name in positive:
            if not getattr(self, name) > 0:
                raise InvalidParameter(name, getattr(self, name), "must be positive", where)
        for name in nonneg:
            if not getattr(self, name) >= 0:
                raise InvalidParameter(name, getattr(self, name), "must be non-negative", where)
        if self.base_Jxx + self.base_Jyy <= 0:
            raise InvalidParameter("base_Jxx + base_Jyy", self.base_Jxx + self.base_Jyy,
                                   "the base's polar inertia must be positive", where)
        for name in ("modes1", "modes2"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise InvalidParameter(name, v, "mode count must be an integer >= 0", where)
        if self.family not in FAMILIES:
            raise InvalidParameter("family", self.family, f"choose from {FAMILIES}", where)
        if self.actuators not in ACTUATOR_SETS:
            raise InvalidParameter("actuators", self.actuators, f"choose from {ACTUATOR_SETS}", where)
        if self.actuators == "lim1992":
            if len(self.torquer_positions) != 4:
                raise InvalidParameter("torquer_positions", self.torquer_positions,
                                       "lim1992 needs 4 positions (M5, M6 on arm A; M7, M8 on arm B)", where)
            for i, (x, L) in enumerate(zip(self.torquer_positions,
                                           (self.arm1_length,) * 2 + (self.arm2_length,) * 2)):
                if not 0 <= x <= L:
                    raise InvalidParameter(f"torquer_positions[{i}]", x, f"must lie on its arm, in [0, {L}]", where)
        else:
            for name, n, L in (("piezo_positions1", self.modes1, self.arm1_length),
                               ("piezo_positions2", self.modes2, self.arm2_length)):
                pos = getattr(self, name)
                if len(pos) != n:
                    raise InvalidParameter(name, pos, f"needs one position per mode ({n})", where)
                for i, x in enumerate(pos):
                    if not (math.isfinite(x) and 0 <= x <= L):
                        raise InvalidParameter(f"{name}[{i}]", x, f"must lie on the arm, in [0, {L}]", where)
        if len(self.q_rigid0) != 6:
            raise InvalidParameter("q_rigid0", self.q_rigid0, "needs 6 rigid coordinates", where)

    @property
    def n(self) -> int:
        """Number of generalized coordinates, 6 + modes1 + modes2."""
        return 6 + self.modes1 + self.modes2

    @property
    def base_J(self) -> float:
        """Polar inertia of the base about its centroid [kg·m²]."""
        return self.base_Jxx + self.base_Jyy
