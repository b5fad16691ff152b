"""Frozen description of a 3-D chain of articulated bodies (paper 3 §2, Fig. 1).

A chain is a rigid first body (the free-floating base, body 1 of paper 3) followed by N − 1
bodies, each joined to its predecessor by a hinge of 1, 2 or 3 Euler-type rotations θ_ij
(paper 3, text after Eq. 6). A body is either rigid (:class:`RigidBody3D`, e.g. the
end-effector) or a slender flexible bar (:class:`FlexibleBody3D`) whose long axis x_i passes
through the hinges O_i and O_{i+1} in the undeformed state (paper 3, Eq. 2). A hinge on a
flexible predecessor sits at its tip, in the tip cross-section's axes (x'_i y'_i z'_i of paper 3
coincide with ξ_{i−1} η_{i−1} ζ_{i−1} at ℓ_{i−1}); a hinge on a rigid predecessor sits at
``offset`` in its body axes.

Units are SI throughout: m, kg, kg·m², N·m², N, s, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexrobot.errors import InvalidParameter
from flexrobot.robot.shapes import FAMILIES

THEORIES = ("euler-bernoulli", "timoshenko")
ATTITUDES = ("euler", "quaternion")
FORCE_FRAMES = ("body", "inertial")
HINGE_VELOCITIES = ("rates", "quasi")
PSI_BASES = ("auto", "legendre", "derivative", "rod")
STIFFENING = ("none", "foreshortening")


def _finite(where, name, v, positive=False, nonneg=False):
    if not (isinstance(v, (int, float)) and math.isfinite(v)):
        raise InvalidParameter(name, v, "must be a finite number", where)
    if positive and not v > 0:
        raise InvalidParameter(name, v, "must be positive", where)
    if nonneg and not v >= 0:
        raise InvalidParameter(name, v, "must be non-negative", where)


@dataclass(frozen=True)
class RigidBody3D:
    """A rigid body.

    Parameters
    ----------
    name : str
    mass : float                 [kg]
    com : 3 floats               centroid in body axes, from the body origin O_i [m]
    second_moments : 3 floats    ∫ρ ρρᵀ dm about the centroid in principal body axes,
                                 (∫x², ∫y², ∫z²) [kg·m²]; the inertia about x is ∫y² + ∫z²
    """

    name: str
    mass: float
    com: tuple = (0.0, 0.0, 0.0)
    second_moments: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        w = f"RigidBody3D({self.name!r})"
        _finite(w, "mass", self.mass, positive=True)
        if len(self.com) != 3 or len(self.second_moments) != 3:
            raise InvalidParameter("com/second_moments", (self.com, self.second_moments), "need 3 values each", w)
        for i, s in enumerate(self.second_moments):
            _finite(w, f"second_moments[{i}]", s, nonneg=True)
        for i, c in enumerate(self.com):
            _finite(w, f"com[{i}]", c)

    @property
    def inertia(self) -> np.ndarray:
        """Centroidal inertia tensor diag(∫y²+∫z², ∫x²+∫z², ∫x²+∫y²) [kg·m²]."""
        a, b, c = self.second_moments
        return np.diag([b + c, a + c, a + b])


@dataclass(frozen=True)
class FlexibleBody3D:
    """A uniform slender bar: torsion about x, bending about y and z, shear in y and z
    (paper 3, Eqs. 2, 4, 21–26).

    Parameters
    ----------
    name : str
    length : float               ℓ_i [m]
    mass_per_length : float      ρ_i A_i [kg/m]
    EI_y, EI_z : float           bending stiffnesses about y and z [N·m²] (Eq. 23)
    GJ : float                   torsional rigidity k_x G I_x [N·m²] (Eq. 22)
    kGA_y, kGA_z : float         shear stiffnesses k_y G A, k_z G A [N] (Eq. 24; Eq. 26 pairs
                                 k_y with u_y' − ψ_z and k_z with u_z' + ψ_y)
    rho_Iy, rho_Iz : float       cross-section inertia densities ∫ρζ²dA, ∫ρη²dA [kg·m]; the
                                 torsional one is their sum, Ĵ_xx = ρ(I_y + I_z) (Eq. 19b)
    theory : "euler-bernoulli" | "timoshenko"
        Euler–Bernoulli: ψ_z = u_y', ψ_y = −u_z' (Eq. 21 with β = 0), no shear energy.
        Timoshenko: ψ_y, ψ_z are independent fields, shear energy of Eq. 26, rotatory inertia.
    modes_y, modes_z : int       functions for u_y and u_z (0: that bending plane is rigid)
    modes_torsion : int          functions for ψ_x (0: torsion off)
    modes_psi_y, modes_psi_z : int or None
                                 Timoshenko: functions for ψ_y, ψ_z (default modes_z, modes_y)
    rotatory_inertia : bool or None
                                 Euler–Bernoulli only: include the cross-sections' rotatory
                                 inertia (Rayleigh beam). Default: False for Euler–Bernoulli,
                                 always True for Timoshenko.
    family, normalized           u_y, u_z shape functions: a beam family of
                                 :mod:`flexrobot.robot.shapes`, or ``"rod"``:
                                 sin((2k − 1)πx/2ℓ), which leave u'(0) free, as the root shear
                                 of a Timoshenko bar needs (beam functions force u'(0) = 0 and
                                 converge slowly for a stocky bar)
    psi_basis : "auto" | "legendre" | "derivative" | "rod"
                                 Timoshenko ψ_y, ψ_z functions: integrated Legendre
                                 polynomials, the derivatives of the u functions, or rod
                                 functions sin((2k − 1)πx/2ℓ). "auto": "legendre" with the
                                 "legendre" family, else "derivative". ψ must be able to equal
                                 u' (the Euler–Bernoulli limit), or the bar locks in shear:
                                 do not pair "rod" with beam functions.
    stiffening : "none" | "foreshortening"
                                 "none" (default): the paper's kinematics, linear in the elastic
                                 coordinates (no geometric stiffening). "foreshortening": the
                                 centre line also shortens axially by
                                 u_x(x) = −½∫₀ˣ (u_y′² + u_z′²) dξ (inextensible bar; Kane, Ryan
                                 & Banerjee 1987), which gives the motion-induced (centrifugal)
                                 stiffening; see :mod:`flexrobot.robot3d.model`. Kept out of
                                 ``repr`` so that the paper-model chains keep their signatures;
                                 the model signature names it when it is on.
    """

    name: str
    length: float
    mass_per_length: float
    EI_y: float
    EI_z: float
    GJ: float = 0.0
    kGA_y: float = 0.0
    kGA_z: float = 0.0
    rho_Iy: float = 0.0
    rho_Iz: float = 0.0
    theory: str = "euler-bernoulli"
    modes_y: int = 3
    modes_z: int = 3
    modes_torsion: int = 0
    modes_psi_y: int | None = None
    modes_psi_z: int | None = None
    rotatory_inertia: bool | None = None
    family: str = "clamped-free"
    normalized: bool = False
    psi_basis: str = "auto"
    stiffening: str = field(default="none", repr=False)

    def __post_init__(self):
        w = f"FlexibleBody3D({self.name!r})"
        if self.stiffening not in STIFFENING:
            raise InvalidParameter("stiffening", self.stiffening, f"choose from {STIFFENING}", w)
        if self.psi_basis not in PSI_BASES:
            raise InvalidParameter("psi_basis", self.psi_basis, f"choose from {PSI_BASES}", w)
        _finite(w, "length", self.length, positive=True)
        _finite(w, "mass_per_length", self.mass_per_length, positive=True)
        for n in ("EI_y", "EI_z", "GJ", "kGA_y", "kGA_z", "rho_Iy", "rho_Iz"):
            _finite(w, n, getattr(self, n), nonneg=True)
        if self.theory not in THEORIES:
            raise InvalidParameter("theory", self.theory, f"choose from {THEORIES}", w)
        if self.family not in FAMILIES + ("legendre",):
            raise InvalidParameter("family", self.family, f"choose from {FAMILIES}", w)
        for n in ("modes_y", "modes_z", "modes_torsion", "modes_psi_y", "modes_psi_z"):
            v = getattr(self, n)
            if v is None and n.startswith("modes_psi"):
                continue
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise InvalidParameter(n, v, "must be an integer >= 0", w)
        if self.modes_torsion and not (self.GJ > 0 and self.rho_Iy + self.rho_Iz > 0):
            raise InvalidParameter("GJ", self.GJ, "torsion needs GJ > 0 and rho_Iy + rho_Iz > 0", w)
        if self.timoshenko:
            for n, need in (("kGA_y", self.modes_y or self.n_psi_z), ("kGA_z", self.modes_z or self.n_psi_y),
                            ("rho_Iz", self.n_psi_z), ("rho_Iy", self.n_psi_y)):
                if need and not getattr(self, n) > 0:
                    raise InvalidParameter(n, getattr(self, n), "a Timoshenko bar needs it > 0", w)
        if self.rotatory_inertia is False and self.timoshenko:
            raise InvalidParameter("rotatory_inertia", False, "a Timoshenko bar always has rotatory inertia", w)

    @property
    def timoshenko(self) -> bool:
        return self.theory == "timoshenko"

    @property
    def n_psi_y(self) -> int:
        if not self.timoshenko:
            return 0
        return self.modes_z if self.modes_psi_y is None else self.modes_psi_y

    @property
    def n_psi_z(self) -> int:
        if not self.timoshenko:
            return 0
        return self.modes_y if self.modes_psi_z is None else self.modes_psi_z

    @property
    def section_rotation(self) -> bool:
        """Whether the cross-sections' rotation carries inertia (rotatory inertia)."""
        return self.timoshenko or bool(self.rotatory_inertia)

    @property
    def n_elastic(self) -> int:
        return self.modes_y + self.modes_z + self.modes_torsion + self.n_psi_y + self.n_psi_z


@dataclass(frozen=True)
class Hinge3D:
    """A hinge between body i − 1 and body i.

    Parameters
    ----------
    axes : str                 the Euler-type rotations, e.g. "z", "zy", "zyx" (intrinsic)
    velocities : "rates" | "quasi"
        "rates": the generalized velocities are θ̇_i (any number of rotations).
        "quasi": the quasi-velocities ω_i of paper 3 (Eq. 40), body-i axes, with θ̇_i = D_i⁻¹ω_i
        (3 rotations only; for 1 or 2 rotations D_i is 3×k and θ̇_i are the independent rates).
    offset : 3 floats          hinge position in the predecessor's body axes (rigid predecessor
                               only; on a flexible predecessor the hinge is at its tip) [m]
    """

    axes: str = "z"
    velocities: str = "rates"
    offset: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        w = f"Hinge3D({self.axes!r})"
        if not (1 <= len(self.axes) <= 3 and all(c in "xyz" for c in self.axes)):
            raise InvalidParameter("axes", self.axes, "1 to 3 rotations among 'x', 'y', 'z'", w)
        if any(a == b for a, b in zip(self.axes, self.axes[1:])):
            raise InvalidParameter("axes", self.axes, "consecutive rotations about the same axis", w)
        if self.velocities not in HINGE_VELOCITIES:
            raise InvalidParameter("velocities", self.velocities, f"choose from {HINGE_VELOCITIES}", w)
        if self.velocities == "quasi" and len(self.axes) != 3:
            raise InvalidParameter("velocities", "quasi", "quasi-velocities need 3 rotations", w)

    @property
    def dof(self) -> int:
        return len(self.axes)


@dataclass(frozen=True)
class Chain3D:
    """A chain: ``bodies[0]`` is the rigid free-floating base, ``hinges[k]`` joins
    ``bodies[k]`` and ``bodies[k + 1]``.

    Parameters
    ----------
    name : str                   preset or user name (part of the signature)
    bodies, hinges : tuples
    attitude : "euler" | "quaternion"
        Base orientation coordinates: Euler-type angles (``euler_axes``, θ̇_1 = D_1⁻¹ω_1,
        Eq. 76b) or a unit quaternion (never singular).
    euler_axes : str             base Euler sequence (default "zyx": yaw, pitch, roll)
    base_force_frame : "body" | "inertial"
        Frame of the base force input (paper 1's thrusters are body-fixed, paper 2's inertial).
    torquers : tuple of (body index, x)
        Point torquers on flexible bodies (paper 1's M5…M8), 3 components in body axes each.
    piezos : tuple of (body index, x)
        Piezoelectric pairs on flexible bodies (paper 2, A.8), moments about y and z each.
    ee_point : 3 floats          end-effector point in the last body's axes [m]
    singular_tol : float         |det D| below which the Euler option reports a singularity
    """

    name: str
    bodies: tuple
    hinges: tuple
    attitude: str = "euler"
    euler_axes: str = "zyx"
    base_force_frame: str = "inertial"
    torquers: tuple = ()
    piezos: tuple = ()
    ee_point: tuple = (0.0, 0.0, 0.0)
    singular_tol: float = 1e-6
    meta: dict = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self):
        w = f"Chain3D({self.name!r})"
        if not self.bodies or not isinstance(self.bodies[0], RigidBody3D):
            raise InvalidParameter("bodies[0]", self.bodies[:1], "the first body must be a RigidBody3D", w)
        if len(self.hinges) != len(self.bodies) - 1:
            raise InvalidParameter("hinges", len(self.hinges), f"need {len(self.bodies) - 1} (one per joint)", w)
        if self.attitude not in ATTITUDES:
            raise InvalidParameter("attitude", self.attitude, f"choose from {ATTITUDES}", w)
        if self.base_force_frame not in FORCE_FRAMES:
            raise InvalidParameter("base_force_frame", self.base_force_frame, f"choose from {FORCE_FRAMES}", w)
        if len(self.euler_axes) != 3 or any(c not in "xyz" for c in self.euler_axes) \
                or any(a == b for a, b in zip(self.euler_axes, self.euler_axes[1:])):
            raise InvalidParameter("euler_axes", self.euler_axes, "three rotations, no two consecutive alike", w)
        for kind in ("torquers", "piezos"):
            for j, (b, x) in enumerate(getattr(self, kind)):
                if not (0 <= b < len(self.bodies)) or not isinstance(self.bodies[b], FlexibleBody3D):
                    raise InvalidParameter(f"{kind}[{j}]", (b, x), "must name a flexible body", w)
                if not 0 <= x <= self.bodies[b].length:
                    raise InvalidParameter(f"{kind}[{j}]", (b, x), "position must lie on the body", w)
