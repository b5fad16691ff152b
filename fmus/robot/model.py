"""Full nonlinear equations of motion of the planar flexible space robot.

    M(q) q̈ + h(q, q̇) + K q = Q = E(q) F              (paper 1, Eq. 28 with Eq. 24;
                                                       paper 2, Eq. 21 with Eq. 19)

Formulation
-----------
The velocity of every point of body k, resolved in the body's own axes, is linear in q̇
(paper 1, Eq. 10): w_k(x) = J_k(x) q̇. For the flexible arms (paper 1, Eqs. 6–7; paper 2,
Eqs. 4–5), with r(x) = [x, u(x)]ᵀ, u = Φᵀη,

    w(x) = R(θ)ᵀ v_O + θ̇ S r(x) + [0, Φ(x)ᵀ η̇]ᵀ,        S = [[0, −1], [1, 0]],

and J_k(x) = Σ_a f_a(x) B_a is affine in the functions f = (1, x, Φ₁ … Φₙ), with
B_1 = R(θ)ᵀ J_O (J_O the inertial Jacobian of the body's origin, built recursively along the
chain), B_x = [0, 1]ᵀ e_θᵀ and B_φj = [−η_j, 0]ᵀ e_θᵀ + [0, 1]ᵀ e_ηjᵀ. For a rigid body
f = (1, x, y). The quadrature form of DESIGN.md §5,

    M = Σ_k ∫ J_kᵀ J_k dm,      h = Σ_k ∫ J_kᵀ (J̇_k q̇) dm,

is then evaluated *exactly*: with the Gram matrix G_k = ∫ f fᵀ dm = L_k L_kᵀ (the modal
integrals m, S, I, Φ̄, ∫ρxΦ, Λ of :mod:`flexrobot.robot.shapes`), each body becomes
n_k + 2 (arm) or 3 (rigid) "virtual points" c with body-frame Jacobian
C_c = Σ_a (L_k)_ac B_a, so that M = Σ_c C_cᵀ C_c = CᵀC and h = Cᵀγ, where γ_c holds the
matching combination of the velocity-product accelerations

    α(x) = R(θ)ᵀ a_O^vp − θ̇² r(x) + 2 θ̇ S ṙ(x)

(the part of the acceleration that does not multiply q̈). This equals the Lagrange form of
paper 1, Eq. 28 (tested numerically), avoids typing Appendix A (whose misprints are listed in
SEED-ERRATA.md), and costs one (2P × N) matrix product.

Generalized forces (paper 1, Eqs. 19–25 with the Eq. 23 typo corrected; paper 2, Eq. 18 and
A.7–A.8) are assembled by :meth:`RobotModel.input_matrix`.

``RobotModel(params, stiffening="foreshortening")`` adds the second-order axial shortening of
the arms, a(x) = −½∫₀ˣ(u′)²dξ, to the kinematics of every arm point and of the next joints
(geometric stiffening; Kane, Ryan & Banerjee 1987): the f basis gains the functions
D_ij(x) = ∫₀ˣ φ_i′φ_j′ dξ and M = CᵀC, h = Cᵀγ stay exact (:mod:`flexrobot.robot.stiffening`).
"""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
from scipy.linalg import lapack

from flexrobot import __version__
from flexrobot import kernel as _kernel
from flexrobot.errors import InvalidParameter, SingularConfiguration
from flexrobot.robot.params import RobotParams
from flexrobot.robot.shapes import ELASTIC_UNIT_NORMALIZED, make_basis, modal_integrals
from flexrobot.robot.stiffening import GRAM_RTOL, STIFFENING, Foreshortening, shortening_matrix

N_RIGID = 6
#: the declared fidelity part of a model signature, ``<identity> | fidelity: <text>`` (the
#: runner's format, :data:`flexrobot.runner.structure.FIDELITY_MARK`): connected components
#: must agree on the identity (preset, basis, mode counts, parameters, core version), not on
#: how faithfully the same robot is modelled (``stiffening``)
FIDELITY_MARK = " | fidelity: "
#: stations drawn along each arm (``body_x``/``body_y`` outputs)
ARM_STATIONS = 11


def _gram_factor(G: np.ndarray, rtol: float | None = None) -> np.ndarray:
    """L with G = L Lᵀ for a positive semi-definite Gram matrix (eigen-factorization, robust
    to near-dependence). With ``rtol``, the directions with eigenvalues below rtol × the
    largest are left out (fewer columns, G reproduced to that relative accuracy)."""
    w, V = np.linalg.eigh(0.5 * (G + G.T))
    w = np.clip(w, 0.0, None)
    if rtol is not None:
        keep = w > rtol * w.max()
        w, V = w[keep], V[:, keep]
    return V * np.sqrt(w)


def fidelity_suffix(stiffening: str) -> str:
    """The fidelity part a model signature ends with: ``""`` for the paper's model, else
    :data:`FIDELITY_MARK` + ``stiffening=<option>``.

    Parameters
    ----------
    stiffening : {"none", "foreshortening"}
        The geometric-stiffening option (:mod:`flexrobot.robot.stiffening`).

    Returns
    -------
    str
    """
    return "" if stiffening == "none" else f"{FIDELITY_MARK}stiffening={stiffening}"


def signature_identity(signature: str) -> str:
    """The identity part of a model signature (the text before :data:`FIDELITY_MARK`), the
    part a controller built for the robot must match.

    Parameters
    ----------
    signature : str
        A model signature (:attr:`RobotModel.signature`).

    Returns
    -------
    str
    """
    return signature.split(FIDELITY_MARK, 1)[0]


class RobotModel:
    """The robot's dynamics, kinematics and diagnostics for frozen :class:`RobotParams`.

    All methods are pure functions of their arguments (the instance only holds constants
    precomputed from the parameters). ``x = [q, q̇]`` is the state, ``u = F`` the actuator
    vector in the order of :attr:`input_names`.

    ``kernel``: ``"compiled"``, ``"numpy"`` or None (the compiled kernel when it loads, see
    :mod:`flexrobot.kernel`). The compiled kernel serves :meth:`mass_matrix`,
    :meth:`mass_and_h`, :meth:`qdd`, :meth:`derivatives`, :meth:`outputs` and
    :attr:`whole_step`; the numpy methods below stay the reference. :attr:`kernel` says which
    is in use. The kernel implements the stiffened model too (the foreshortening terms of
    :mod:`flexrobot.robot.stiffening`, and the ``a12``, ``a23`` outputs).

    ``stiffening="foreshortening"`` adds the second-order axial shortening of the arms to the
    kinematics (geometric stiffening, :mod:`flexrobot.robot.stiffening`); the default
    ``"none"`` is the paper's model, unchanged.
    """

    def __init__(self, params: RobotParams, kernel: str | None = None, stiffening: str = "none"):
        p = params
        self.params = p
        if stiffening not in STIFFENING:
            raise InvalidParameter("stiffening", stiffening, f"choose from {STIFFENING}", "RobotModel")
        self.stiffening = stiffening
        nA, nB = p.modes1, p.modes2
        self.nA, self.nB = nA, nB
        self.n = N = N_RIGID + nA + nB
        self.sA = slice(N_RIGID, N_RIGID + nA)
        self.sB = slice(N_RIGID + nA, N)
        self.basisA = make_basis(p.family, nA, p.arm1_length, p.normalized)
        self.basisB = make_basis(p.family, nB, p.arm2_length, p.normalized)
        self.modA = modal_integrals(self.basisA, p.arm1_mass / p.arm1_length, p.arm1_EI, "arm1")
        self.modB = modal_integrals(self.basisB, p.arm2_mass / p.arm2_length, p.arm2_EI, "arm2")

        # --- names (paper's symbols) ------------------------------------------------------
        if p.actuators == "lim1992":
            self.coord_names = (["X", "Y", "theta1", "theta2", "theta3", "theta4"]
                                + [f"eta2[{j + 1}]" for j in range(nA)] + [f"eta3[{j + 1}]" for j in range(nB)])
        else:
            self.coord_names = (["x0", "y0", "theta0", "theta1", "theta2", "theta3"]
                                + [f"xi1[{j + 1}]" for j in range(nA)] + [f"xi2[{j + 1}]" for j in range(nB)])
        #: FMI unit of every coordinate: m and rad for the rigid ones; an elastic coordinate has the
        #: unit that makes u = Φᵀη a deflection in m (paper 1, Eq. 9; paper 2, Eq. 12): m for the
        #: dimensionless functions of paper 2 (c = 1), m^(3/2) ("m3/2") for paper 1's normalized
        #: functions φ = L^(-1/2) g(x/L) [m^(-1/2)] (see :data:`flexrobot.robot.shapes.ELASTIC_UNIT_NORMALIZED`)
        self.coord_units = (("m", "m") + ("rad",) * (N_RIGID - 2)
                            + (ELASTIC_UNIT_NORMALIZED if p.normalized else "m",) * (nA + nB))

        # --- rigid bodies: Gram of f = (1, x, y) about the body origin --------------------
        def rigid_gram(m, cx, cy, Jxx, Jyy):
            return np.array([[m, m * cx, m * cy],
                             [m * cx, Jxx + m * cx * cx, m * cx * cy],
                             [m * cy, m * cx * cy, Jyy + m * cy * cy]])
        # the end-effector's centroidal polar inertia is carried by its y-extent (any split of
        # the polar inertia between Jxx and Jyy gives the same planar dynamics)
        G0 = rigid_gram(p.base_mass, p.base_cx, p.base_cy, p.base_Jxx, p.base_Jyy)
        G3 = rigid_gram(p.ee_mass, p.ee_cx, 0.0, 0.5 * p.ee_J, 0.5 * p.ee_J)
        self._grams = [G0, self.modA.gram, self.modB.gram, G3]
        self._fs = None
        if stiffening == "foreshortening":
            # f = (1, x, Φ, D_p): the extended Gram matrices of the arms (stiffening.py)
            self._fs = [None, Foreshortening(self.basisA, p.arm1_mass / p.arm1_length, self.modA.gram),
                        Foreshortening(self.basisB, p.arm2_mass / p.arm2_length, self.modB.gram), None]
            self._grams[1] = self._fs[1].gram
            self._grams[2] = self._fs[2].gram
        self._L = [_gram_factor(G, GRAM_RTOL if (self._fs is not None and k in (1, 2)) else None)
                   for k, G in enumerate(self._grams)]
        if self._fs is not None:
            self._fs[1].set_factor(self._L[1][2 + nA:, :])
            self._fs[2].set_factor(self._L[2][2 + nB:, :])
        nbs = [L.shape[1] for L in self._L]            # virtual points per body
        self._rows = []
        start = 0
        for nb in nbs:
            self._rows.append(slice(start, start + nb))
            start += nb
        self._nv = start                            # number of virtual points
        # constant part of C: Σ_a L_ac B_a over the q-independent B_a
        Cc = np.zeros((self._nv, 2, N))
        etas = [None, self.sA, self.sB, None]
        for k in range(4):
            L = self._L[k]
            rows = self._rows[k]
            ith = 2 + k
            Cc[rows, 1, ith] += L[1, :]             # B_x = [0, 1]ᵀ e_θᵀ
            if k in (0, 3):
                Cc[rows, 0, ith] -= L[2, :]         # B_y = [−1, 0]ᵀ e_θᵀ
            else:
                sl = etas[k]
                Cc[rows, 1, sl] += L[2:2 + (nA if k == 1 else nB), :].T   # [0, 1]ᵀ e_ηjᵀ part of B_φj
        self._Cconst = Cc
        self._L0 = [L[0, :] for L in self._L]
        self._L1 = [L[1, :] for L in self._L]
        self._L2r = [self._L[0][2, :], None, None, self._L[3][2, :]]
        self._LphiT = [None, self._L[1][2:2 + nA, :].T, self._L[2][2:2 + nB, :].T, None]   # (nb, n)
        self._precompute_vectorized()

        # --- stiffness (paper 1, Eqs. 16–18; paper 2, Eqs. 15–17) -------------------------
        K = np.zeros((N, N))
        K[self.sA, self.sA] = self.modA.K
        K[self.sB, self.sB] = self.modB.K
        self._K = K

        # --- actuators -----------------------------------------------------------------
        self._build_inputs()

        # --- default initial state -----------------------------------------------------
        q0 = np.zeros(N)
        q0[:N_RIGID] = p.q_rigid0
        q0[N_RIGID:] = p.eta0
        self.q0 = q0
        self.qd0 = np.zeros(N)

        self.n_body_points = 5 + 2 * ARM_STATIONS + 2
        self._xA = np.linspace(0.0, p.arm1_length, ARM_STATIONS)
        self._xB = np.linspace(0.0, p.arm2_length, ARM_STATIONS)
        self._phiA_st = self.basisA.eval(self._xA)
        self._phiB_st = self.basisB.eval(self._xB)
        if self._fs is not None:
            self._DA_st = shortening_matrix(self.basisA, self._xA)
            self._DB_st = shortening_matrix(self.basisB, self._xB)
        self.signature = self._signature()
        self.output_descriptions = self._output_descriptions()
        # the kernel implements the paper's model and the foreshortening terms (planar.c)
        self._kernel = _kernel.select(self, kernel)
        self.kernel = "numpy" if self._kernel is None else "compiled"
        #: fixed-step integration in one compiled call (see Stepper), or None
        self.whole_step = None if self._kernel is None else self._kernel.whole_step

    # ------------------------------------------------------------------------------------
    # actuators
    # ------------------------------------------------------------------------------------
    def _build_inputs(self):
        p, N = self.params, self.n
        mA, mB = self.modA, self.modB
        sA, sB = self.sA, self.sB
        if p.actuators == "lim1992":
            # F = [Fx1, Fy1, M1, …, M8] (paper 1, Eq. 24); Eq. 23 with Θ2 = M2 − M3 + M5 + M6
            names = ["Fx1", "Fy1"] + [f"M{i}" for i in range(1, 9)]
            desc = [
                "Fx1: platform thruster along the platform body axis x1, acting at O1 [N] (paper 1, Eq. 19)",
                "Fy1: platform thruster along the platform body axis y1, acting at O1 [N] (paper 1, Eq. 19)",
                "M1: platform torquer (external) [N m] (paper 1, Eq. 19)",
                "M2: hinge torque at O2 between platform and arm 2, on psi2 = theta2 - theta1 [N m]",
                "M3: hinge torque at O3 between arms 2 and 3, on psi3 (Eq. 20) [N m]",
                "M4: hinge torque at O4 between arm 3 and the end-effector, on psi4 (Eq. 20) [N m]",
                f"M5: torquer on arm 2 at x2 = {p.torquer_positions[0]:.6g} m (L2/3) [N m]",
                f"M6: torquer on arm 2 at x2 = {p.torquer_positions[1]:.6g} m (2L2/3) [N m]",
                f"M7: torquer on arm 3 at x3 = {p.torquer_positions[2]:.6g} m (L3/3) [N m]",
                f"M8: torquer on arm 3 at x3 = {p.torquer_positions[3]:.6g} m (2L3/3) [N m]",
            ]
            E = np.zeros((N, 10))
            # columns 0, 1 (Fx1, Fy1) depend on θ1: filled in input_matrix
            E[2, 2] = 1.0                       # Θ1 = M1 − M2
            E[2, 3] = -1.0
            E[3, 3] = 1.0                       # Θ2 = M2 − M3 + M5 + M6
            E[3, 4] = -1.0
            E[3, 6] = E[3, 7] = 1.0
            E[4, 4] = 1.0                       # Θ3 = M3 − M4 + M7 + M8
            E[4, 5] = -1.0
            E[4, 8] = E[4, 9] = 1.0
            E[5, 5] = 1.0                       # Θ4 = M4
            xs = p.torquer_positions
            E[sA, 4] = -mA.dphi_L               # N2 = −M3 φ2'(L2) + M5 φ2'(x5) + M6 φ2'(x6)
            E[sA, 6] = self.basisA.eval(xs[0], 1)
            E[sA, 7] = self.basisA.eval(xs[1], 1)
            E[sB, 5] = -mB.dphi_L               # N3 = −M4 φ3'(L3) + M7 φ3'(x7) + M8 φ3'(x8)
            E[sB, 8] = self.basisB.eval(xs[2], 1)
            E[sB, 9] = self.basisB.eval(xs[3], 1)
            self._body_forces = True
        else:
            # F = [Fx, Fy, M0, M1, M2, M3, τ1ᵀ, τ2ᵀ] (paper 2, Eq. 18, A.7–A.8)
            nA, nB = self.nA, self.nB
            names = (["Fx", "Fy", "M0", "M1", "M2", "M3"] + [f"tau1[{j + 1}]" for j in range(nA)]
                     + [f"tau2[{j + 1}]" for j in range(nB)])
            desc = [
                "Fx: base thrust along the inertial x axis, at the base centre [N] (paper 2, Eq. 18)",
                "Fy: base thrust along the inertial y axis, at the base centre [N] (paper 2, Eq. 18)",
                "M0: external torque on the base [N m]",
                "M1: joint torque between base and arm 1, on theta1 - theta0 [N m]",
                "M2: joint torque between arms 1 and 2, on theta2 - theta1 - Phi1'(L1) xi1 [N m]",
                "M3: joint torque between arm 2 and the end-effector, on theta3 - theta2 - Phi2'(L2) xi2 [N m]",
            ] + [f"tau1[{j + 1}]: piezoelectric moment on arm 1 at x = {x:.6g} m [N m] (paper 2, Eq. 18)"
                 for j, x in enumerate(p.piezo_positions1)] \
              + [f"tau2[{j + 1}]: piezoelectric moment on arm 2 at x = {x:.6g} m [N m] (paper 2, Eq. 18)"
                 for j, x in enumerate(p.piezo_positions2)]
            E = np.zeros((N, 6 + nA + nB))
            E[0, 0] = E[1, 1] = 1.0
            E[2, 2], E[2, 3] = 1.0, -1.0        # Θ0 = M0 − M1
            E[3, 3], E[3, 4] = 1.0, -1.0        # Θ1 = M1 − M2
            E[4, 4], E[4, 5] = 1.0, -1.0        # Θ2 = M2 − M3
            E[5, 5] = 1.0                       # Θ3 = M3
            E[sA, 4] = -mA.dphi_L               # −Φ1'(L1) M2
            E[sB, 5] = -mB.dphi_L               # −Φ2'(L2) M3
            self.G1 = self.basisA.eval(np.array(p.piezo_positions1), 2).T.reshape(nA, nA)   # A.8
            self.G2 = self.basisB.eval(np.array(p.piezo_positions2), 2).T.reshape(nB, nB)
            E[sA, 6:6 + nA] = self.G1
            E[sB, 6 + nA:] = self.G2
            self._body_forces = False
        self.input_names = names
        self.input_descriptions = desc
        #: FMI unit of every input: the thrusts (``F...``) in N, every torque, torquer and
        #: piezoelectric moment in N.m
        self.input_units = tuple("N" if nm.startswith("F") else "N.m" for nm in names)
        self._E = E

    def input_matrix(self, q) -> np.ndarray:
        """E(q) with Q = E F (paper 1, Eqs. 24–25; paper 2, Eq. 19 with A.7)."""
        if not self._body_forces:
            return self._E
        E = self._E.copy()
        c, s = math.cos(q[2]), math.sin(q[2])
        E[0, 0], E[1, 0] = c, s                 # F_X = Fx1 cos θ1 − Fy1 sin θ1 (Eq. 23)
        E[0, 1], E[1, 1] = -s, c                # F_Y = Fx1 sin θ1 + Fy1 cos θ1
        return E

    def generalized_force(self, q, F) -> np.ndarray:
        """Q = E(q) F."""
        return self.input_matrix(q) @ F

    # ------------------------------------------------------------------------------------
    # kinematics of the body origins
    # ------------------------------------------------------------------------------------
    def _precompute_vectorized(self):
        """Index maps that let :meth:`_virtual` assemble C and γ with a fixed, small number of
        whole-array operations (no per-body Python loop)."""
        N, nA, nB = self.n, self.nA, self.nB
        nv = self._nv
        rowbody = np.empty(nv, dtype=np.intp)
        for k, rows in enumerate(self._rows):
            rowbody[rows] = k
        self._rowbody = rowbody
        self._rowtheta = 2 + rowbody
        self._L0big = np.concatenate(self._L0)
        self._L1big = np.concatenate(self._L1)
        L2 = np.zeros(nv)
        L2[self._rows[0]] = self._L2r[0]
        L2[self._rows[3]] = self._L2r[3]
        self._L2big = L2
        # (nv, nA + nB): Σ_j L_{2+j,c} (·)_j over the modes of the row's own arm
        LT = np.zeros((nv, nA + nB))
        LT[self._rows[1], :nA] = self._LphiT[1]
        LT[self._rows[2], nA:] = self._LphiT[2]
        self._LphiTbig = LT
        self._modebody = np.array([1] * nA + [2] * nB, dtype=np.intp)
        # mask[k, j] = 1 if column j moves the origin of body k (X, Y and the bodies before k)
        mask = np.zeros((4, N))
        mask[:, :2] = 1.0
        for k in range(1, 4):
            mask[k, 2:2 + k] = 1.0
        mask[2:, self.sA] = 1.0
        mask[3, self.sB] = 1.0
        self._mask = mask
        tipsel = np.zeros((2, nA + nB))
        tipsel[0, :nA] = self.modA.phi_L
        tipsel[1, nA:] = self.modB.phi_L
        self._tipsel = tipsel                       # [u12, u23] = tipsel @ η
        self._phiLA = self.modA.phi_L.copy()
        self._phiLB = self.modB.phi_L.copy()
        p = self.params
        self._ox = (p.hinge_x, p.arm1_length, p.arm2_length)
        self._hy = p.hinge_y
        Jf0 = np.zeros((2, N))
        Jf0[0, 0] = Jf0[1, 1] = 1.0
        self._Jf0 = Jf0
        self._rsign = np.array(((1.0, 1.0), (-1.0, 1.0)))
        rb = rowbody
        L0mask = np.zeros((nv, 2, N))
        L0mask[:] = (self._L0big[:, None] * mask[rb])[:, None, :]
        self._L0mask = L0mask.reshape(2 * nv, N)
        self._Cconst2 = self._Cconst.reshape(2 * nv, N)
        ne = nA + nB
        # the [−η_j, 0]ᵀ e_θᵀ part of B_φj sits in the x row of each virtual point, θ column
        self._thetarow = 2 * np.arange(nv)
        # γ = Γ z with z = [α0x(4), α0y(4), θ̇²(4), θ̇_k η̇_j (ne), θ̇_k² η_j (ne)]
        Gm = np.zeros((nv, 2, 12 + 2 * ne))
        ar = np.arange(nv)
        Gm[ar, 0, rb] = self._L0big
        Gm[ar, 0, 8 + rb] = -self._L1big
        Gm[:, 0, 12:12 + ne] = -2.0 * LT
        Gm[ar, 1, 4 + rb] = self._L0big
        Gm[ar, 1, 8 + rb] = -self._L2big
        Gm[:, 1, 12 + ne:] = -LT
        self._gammamap = Gm.reshape(2 * nv, 12 + 2 * ne)

    def _origins(self, q, qd=None, positions: bool = True):
        """Inertial positions O_k (4 × 2), Jacobians J_Ok (4 × 2 × N) and, with ``qd``,
        velocity-product accelerations a_Ok^vp (4 × 2) of the four body origins (base,
        first-arm root, second-arm root, end-effector hinge); plus cos/sin of the body angles.

        Column j of J_Ok is the inertial velocity of O_k per unit q̇_j: e_X, e_Y, then
        R(θ_i) S o_i for each body i < k with o_i the offset of the next origin in body i's
        axes (hinge (d1, h1) or (0, L0), arm tip [L, u(L)]), and R(θ_i) e_y Φ_i(L)ᵀ for the
        elastic coordinates of arms before k (paper 1, Eqs. 6–8). The velocity-product
        acceleration adds R(θ_i)(−θ̇_i² o_i + 2 θ̇_i S ȯ_i), ȯ_i = [0, u̇_i(L)], along the chain.
        """
        cos, sin = math.cos, math.sin
        th = q[2:6].tolist()
        c = [cos(t) for t in th]
        s = [sin(t) for t in th]
        uA, uB = (self._tipsel @ q[6:]).tolist()                      # u12, u23
        ox = self._ox
        fs = self._fs
        if fs is not None:
            # the tips are drawn back by the shortening: o_k = [L_k + a_k(L), u_k(L)]
            tA = fs[1].tip(q[self.sA], None if qd is None else qd[self.sA])
            tB = fs[2].tip(q[self.sB], None if qd is None else qd[self.sB])
            ox = (ox[0], ox[1] + tA[0], ox[2] + tB[0])
        oy = (self._hy, uA, uB)
        dx = [c[k] * ox[k] - s[k] * oy[k] for k in range(3)]          # R(θ_k) o_k
        dy = [s[k] * ox[k] + c[k] * oy[k] for k in range(3)]
        O = None
        if positions:
            X, Y = float(q[0]), float(q[1])
            O = np.array(((X, Y), (X + dx[0], Y + dy[0]), (X + dx[0] + dx[1], Y + dy[0] + dy[1]),
                          (X + dx[0] + dx[1] + dx[2], Y + dy[0] + dy[1] + dy[2])))
        Jf = self._Jf0.copy()
        Jf[:, 2:5] = ((-dy[0], -dy[1], -dy[2]), dx)                    # R S o = [−(R o)_y, (R o)_x]
        # R(θ_A) e_y Φ_A(L)ᵀ and R(θ_B) e_y Φ_B(L)ᵀ in the elastic columns
        Jf[:, 6:] = np.array(((-s[1], -s[2]), (c[1], c[2]))) @ self._tipsel
        if fs is not None:
            # R(θ_k) e_x ∂a_k(L)/∂η_k = R(θ_k) e_x (−D_k(L) η_k)ᵀ
            Jf[0, self.sA] += c[1] * tA[1]
            Jf[1, self.sA] += s[1] * tA[1]
            Jf[0, self.sB] += c[2] * tB[1]
            Jf[1, self.sB] += s[2] * tB[1]
        # the origin of body k moves only with X, Y and the coordinates of bodies before k
        J = Jf[None] * self._mask[:, None, :] if positions else Jf
        if qd is None:
            return O, J, c, s, None
        w = qd[2:6].tolist()
        udA, udB = (self._tipsel @ qd[6:]).tolist()
        ody = (0.0, udA, udB)
        odx = avp = (0.0, 0.0, 0.0)
        if fs is not None:
            odx = (0.0, tA[2], tB[2])           # ȧ_k(L)
            avp = (0.0, tA[3], tB[3])           # −η̇ᵀD(L)η̇, the velocity-product part of ä_k(L)
        ax = ay = 0.0
        a = [(0.0, 0.0)]
        for k in range(3):
            wk = w[k]
            # b = −θ̇² o + 2θ̇ S ȯ + [ä^vp, 0], S ȯ = [−ȯ_y, ȯ_x]
            bx = -wk * wk * ox[k] - 2.0 * wk * ody[k] + avp[k]
            by = -wk * wk * oy[k] + 2.0 * wk * odx[k]
            ax += c[k] * bx - s[k] * by
            ay += s[k] * bx + c[k] * by
            a.append((ax, ay))
        return O, J, c, s, a

    # ------------------------------------------------------------------------------------
    # mass matrix and velocity-dependent forces
    # ------------------------------------------------------------------------------------
    def _virtual(self, q, qd=None):
        """Virtual points of the exact quadrature as one array ``B`` of shape (2P, N + 1):
        rows (c, i) for virtual point c and body-frame component i; the first N columns are
        the Jacobians C_c and the last column is γ_c (zero without ``qd``). M = CᵀC, h = Cᵀγ.

        The hot path of the right-hand side: a fixed, small number of whole-array operations.
        """
        N = self.n
        _, J, c, s, a = self._origins(q, qd, positions=False)
        # P_k = R(θ_k)ᵀ J_Ok for the four bodies, then L0_c P_k for every virtual point c
        Rt = np.array((c, s, s, c)).T.reshape(4, 2, 2) * self._rsign
        B = np.empty((2 * self._nv, N + 1))
        C = B[:, :N]
        np.multiply((Rt @ J)[self._rowbody].reshape(-1, N), self._L0mask, out=C)
        C += self._Cconst2
        # [−η_j, 0]ᵀ e_θᵀ part of B_φj, in each arm row's own θ column
        C[self._thetarow, self._rowtheta] -= self._LphiTbig @ q[6:]
        if qd is None:
            B[:, N] = 0.0
            if self._fs is not None:
                self._add_foreshortening(B, q, None)
            return B
        w0, w1, w2, w3 = qd[2:6].tolist()
        # z = [R(θ_k)ᵀ a_Ok^vp (x, y), θ̇_k², θ̇_k η̇_j, θ̇_k² η_j]: γ = Γ z, Γ precomputed
        (a1x, a1y), (a2x, a2y), (a3x, a3y) = a[1], a[2], a[3]
        c1, c2, c3 = c[1], c[2], c[3]
        s1, s2, s3 = s[1], s[2], s[3]
        head = (0.0, c1 * a1x + s1 * a1y, c2 * a2x + s2 * a2y, c3 * a3x + s3 * a3y,
                0.0, c1 * a1y - s1 * a1x, c2 * a2y - s2 * a2x, c3 * a3y - s3 * a3x,
                w0 * w0, w1 * w1, w2 * w2, w3 * w3)
        nA, nE = self.nA, self.nA + self.nB
        sc = np.empty(2 * nE)                  # θ̇_A, θ̇_B on η̇; θ̇_A², θ̇_B² on η
        sc[:nA] = w1
        sc[nA:nE] = w2
        sc[nE:nE + nA] = w1 * w1
        sc[nE + nA:] = w2 * w2
        z = np.concatenate((head, np.concatenate((qd[6:], q[6:])) * sc))
        B[:, N] = self._gammamap @ z
        if self._fs is not None:
            self._add_foreshortening(B, q, qd)
        return B

    def _add_foreshortening(self, B, q, qd):
        """The f = D_p terms of the virtual points (:mod:`flexrobot.robot.stiffening`): in
        each arm's rows, the x row gains −(Y_cη)ᵀ in the elastic columns and the y row
        a_c = −½ηᵀY_cη in the θ column; with ``qd``, γ_c gains [−θ̇² a_c − η̇ᵀY_cη̇, 2θ̇ȧ_c]."""
        N = self.n
        for k, sl in ((1, self.sA), (2, self.sB)):
            fs = self._fs[k]
            if fs.P == 0:
                continue
            rows = self._rows[k]
            xr = slice(2 * rows.start, 2 * rows.stop, 2)
            yr = slice(2 * rows.start + 1, 2 * rows.stop, 2)
            if qd is None:
                Jx, a = fs.virtual_terms(q[sl])
            else:
                Jx, a, gx, gy = fs.virtual_terms(q[sl], qd[2 + k], qd[sl])
                B[xr, N] += gx
                B[yr, N] += gy
            B[xr, sl] += Jx
            B[yr, 2 + k] += a

    def _virtual_batch(self, Q, QD):
        """:meth:`_virtual` for a batch of states: ``Q``, ``QD`` of shape (b, N) -> the
        Jacobians C (b, 2P, N) and γ (b, 2P) of the virtual points. The same equations as
        ``_origins`` + ``_virtual``, with the batch on the leading axis, for callers that need
        many configurations at once (the finite-difference partitions of the vibration
        controller, paper 2 Eqs. 22–24)."""
        N, nA, nv = self.n, self.nA, self._nv
        Q = np.asarray(Q, float)
        QD = np.asarray(QD, float)
        b = Q.shape[0]
        if self._fs is not None:
            Bs = np.array([self._virtual(Q[i], QD[i]) for i in range(b)]).reshape(b, 2 * nv, N + 1)
            return Bs[:, :, :N], Bs[:, :, N]
        th = Q[:, 2:6]
        c, s = np.cos(th), np.sin(th)
        tip = Q[:, 6:] @ self._tipsel.T                                # (b, 2): u12, u23
        ox = np.asarray(self._ox)
        oy = np.empty((b, 3))
        oy[:, 0] = self._hy
        oy[:, 1:] = tip
        dx = c[:, :3] * ox - s[:, :3] * oy                             # R(θ_k) o_k
        dy = s[:, :3] * ox + c[:, :3] * oy
        Jf = np.empty((b, 2, N))
        Jf[:] = self._Jf0
        Jf[:, 0, 2:5] = -dy
        Jf[:, 1, 2:5] = dx
        Rel = np.empty((b, 2, 2))                                      # [R(θ_A) e_y, R(θ_B) e_y]
        Rel[:, 0] = -s[:, 1:3]
        Rel[:, 1] = c[:, 1:3]
        Jf[:, :, 6:] = Rel @ self._tipsel
        J = Jf[:, None] * self._mask[None, :, None, :]                 # (b, 4, 2, N)
        Rt = np.stack([c, s, s, c], axis=-1).reshape(b, 4, 2, 2) * self._rsign
        C = (Rt @ J)[:, self._rowbody].reshape(b, 2 * nv, N)
        C *= self._L0mask
        C += self._Cconst2
        # [−η_j, 0]ᵀ e_θᵀ part of B_φj: only the x row of each virtual point, in its θ column
        C[:, self._thetarow, self._rowtheta] -= Q[:, 6:] @ self._LphiTbig.T
        # velocity-product accelerations of the origins, summed along the chain
        w = QD[:, 2:6]
        tipd = QD[:, 6:] @ self._tipsel.T
        w3 = w[:, :3]
        bx = -w3 * w3 * ox
        bx[:, 1:] -= 2.0 * w3[:, 1:] * tipd                            # ȯ_k = [0, u̇_k(L)]
        by = -w3 * w3 * oy
        ax = np.cumsum(c[:, :3] * bx - s[:, :3] * by, axis=1)          # a_O(k+1), k = 0..2
        ay = np.cumsum(s[:, :3] * bx + c[:, :3] * by, axis=1)
        ne = N - 6
        z = np.zeros((b, 12 + 2 * ne))
        ck, sk = c[:, 1:4], s[:, 1:4]
        z[:, 1:4] = ck * ax + sk * ay
        z[:, 5:8] = ck * ay - sk * ax
        z[:, 8:12] = w * w
        thA, thB = w[:, 1:2], w[:, 2:3]
        z[:, 12:12 + nA] = QD[:, 6:6 + nA] * thA
        z[:, 12 + nA:12 + ne] = QD[:, 6 + nA:] * thB
        z[:, 12 + ne:12 + ne + nA] = Q[:, 6:6 + nA] * (thA * thA)
        z[:, 12 + ne + nA:] = Q[:, 6 + nA:] * (thB * thB)
        return C, z @ self._gammamap.T

    def h_qd_jacobian_elastic(self, q, qd, C=None) -> np.ndarray:
        """∂h/∂q̇_e (N × n_e), exact: h = Cᵀγ with C independent of q̇ and γ = Γ z, where z is
        linear in q̇_e through the tip rates u̇(L) = Φ(L)ᵀη̇ (in the velocity-product
        accelerations of the origins) and through θ̇_k η̇_j. ``C`` (2P × N), the virtual-point
        Jacobians at q, may be passed when the caller has them."""
        N, nA, ne = self.n, self.nA, self.n - 6
        q = np.asarray(q, float)
        qd = np.asarray(qd, float)
        if self._fs is not None:
            # h is quadratic in q̇: central differences are exact up to round-off
            D = np.empty((N, ne))
            for j in range(ne):
                d = np.zeros(N)
                d[6 + j] = max(1.0, abs(qd[6 + j]))
                D[:, j] = (self.h(q, qd + d) - self.h(q, qd - d)) / (2.0 * d[6 + j])
            return D
        if C is None:
            C = self._virtual(q)[:, :N]
        th = q[2:6]
        c, s = np.cos(th), np.sin(th)
        w = qd[2:6]
        dbx = np.zeros((3, ne))                         # ∂bx_k/∂η̇, bx_k = −θ̇_k² o_x,k − 2θ̇_k u̇_k(L)
        dbx[1] = -2.0 * w[1] * self._tipsel[0]
        dbx[2] = -2.0 * w[2] * self._tipsel[1]
        dax = np.cumsum(c[:3, None] * dbx, axis=0)      # ∂a_O(k+1)/∂η̇, inertial x and y
        day = np.cumsum(s[:3, None] * dbx, axis=0)
        ck, sk = c[1:4, None], s[1:4, None]
        Dz = np.zeros((12 + 2 * ne, ne))
        Dz[1:4] = ck * dax + sk * day
        Dz[5:8] = ck * day - sk * dax
        Dz[12 + np.arange(ne), np.arange(ne)] = np.concatenate([np.full(nA, w[1]), np.full(ne - nA, w[2])])
        return C.T @ (self._gammamap @ Dz)

    def mass_and_h_batch(self, Q, QD):
        """M and h for a batch of states (b, N): returns M (b, N, N) and h (b, N)."""
        C, g = self._virtual_batch(Q, QD)
        Ct = np.swapaxes(C, 1, 2)
        return Ct @ C, (Ct @ g[:, :, None])[:, :, 0]

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) = Σ∫JᵀJ dm (paper 1, Eq. 13; paper 2, Eq. 14 / A.1)."""
        if self._kernel is not None:
            return self._kernel.mass_matrix(q)
        N = self.n
        C = self._virtual(np.asarray(q, float))[:, :N]
        return C.T @ C

    def h(self, q, qd) -> np.ndarray:
        """h(q, q̇) = (Ṁ − ½ q̇ᵀ ∂M/∂q) q̇ (paper 1, Eq. 28) = C(q, q̇) q̇ (paper 2, Eq. 21)."""
        return self.mass_and_h(np.asarray(q, float), np.asarray(qd, float))[1]

    def mass_and_h(self, q, qd):
        """M(q) and h(q, q̇) from one assembly."""
        if self._kernel is not None:
            return self._kernel.mass_and_h(q, qd)
        N = self.n
        Bf = self._virtual(q, qd)
        Mh = Bf[:, :N].T @ Bf
        return Mh[:, :N], Mh[:, N]

    @property
    def K(self) -> np.ndarray:
        """Stiffness matrix block-diag(0, K_A, K_B) (paper 1, Eq. 17)."""
        return self._K

    def qdd(self, q, qd, F, t: float | None = None, Qext=None) -> np.ndarray:
        """q̈ = M⁻¹ (E F + Q_ext − h − K q); Q_ext is an optional generalized force (N-vector)."""
        if self._kernel is not None:
            return self._kernel.qdd(q, qd, F, t, Qext)
        q = np.asarray(q, float)
        qd = np.asarray(qd, float)
        M, h = self.mass_and_h(q, qd)
        return self._solve_qdd(q, M, h, F, t, Qext)

    def _solve_qdd(self, q, M, h, F, t, Qext):
        rhs = self._E @ F - h - self._K @ q
        if self._body_forces:
            # lim1992: Fx1, Fy1 act along the platform's body axes (paper 1, Eq. 23)
            c, s = math.cos(q[2]), math.sin(q[2])
            f1, f2 = float(F[0]), float(F[1])
            rhs[0] += c * f1 - s * f2
            rhs[1] += s * f1 + c * f2
        if Qext is not None:
            rhs = rhs + Qext
        _, x, info = lapack.dposv(M, rhs)
        if info != 0:
            raise SingularConfiguration(
                f"mass matrix not positive definite (LAPACK dposv info={info}); "
                f"condition number {np.linalg.cond(M):.3g}", t)
        return x

    def derivatives(self, t, x, u) -> np.ndarray:
        """ẋ = [q̇, q̈] for x = [q, q̇], u = F."""
        if self._kernel is not None:
            return self._kernel.derivatives(t, x, u)
        N = self.n
        q, qd = x[:N], x[N:]
        return np.concatenate((qd, self.qdd(q, qd, u, t)))

    def jacobian(self, t, x, u, eps: float = 1e-6, Qext=None, central: bool = True) -> np.ndarray:
        """∂ẋ/∂x, for implicit integrators and linearization.

        Columns of X and Y are exactly zero (they appear nowhere in the equations). The other
        columns are finite differences with a relative step: central (default; exact for the
        q̇ columns, since h is quadratic in q̇, up to round-off) or forward (half the cost,
        error O(eps), used by offline designs that linearize at many points). On the compiled
        kernel the same steps run in one call (:meth:`flexrobot.kernel.PlanarKernel.jacobian`).
        """
        x = np.asarray(x, float)
        if self._kernel is not None:
            return self._kernel.jacobian(t, x, u, eps, Qext, central)
        return self._jacobian_fd(self.qdd, t, x, u, eps, Qext, central)

    def _jacobian_fd(self, qdd, t, x, u, eps, Qext, central):
        """The finite-difference loop of :meth:`jacobian` over a q̈ function."""
        N = self.n
        Jm = np.zeros((2 * N, 2 * N))
        Jm[:N, N:] = np.eye(N)
        f0 = None if central else qdd(x[:N], x[N:], u, t, Qext)
        for j in range(2, 2 * N):
            d = eps * max(1.0, abs(x[j]))
            xp = x.copy()
            xp[j] += d
            fp = qdd(xp[:N], xp[N:], u, t, Qext)
            if central:
                xm = x.copy()
                xm[j] -= d
                Jm[N:, j] = (fp - qdd(xm[:N], xm[N:], u, t, Qext)) / (2 * d)
            else:
                Jm[N:, j] = (fp - f0) / d
        return Jm

    # ------------------------------------------------------------------------------------
    # kinematics
    # ------------------------------------------------------------------------------------
    def tip_deflections(self, q, qd=None, qdd=None):
        """(u12, u23) and, if given, their rates: u12 = Φ_A(L_A)ᵀ η_A, u23 = Φ_B(L_B)ᵀ η_B
        (paper 2, Eq. 11)."""
        out = [self.modA.phi_L @ q[self.sA], self.modB.phi_L @ q[self.sB]]
        for v in (qd, qdd):
            if v is not None:
                out += [self.modA.phi_L @ v[self.sA], self.modB.phi_L @ v[self.sB]]
        return tuple(float(z) for z in out)

    def shortening(self, q, qd=None):
        """(a12, a23): the axial shortening of the arms' tips along their root tangents,
        a = −½∫₀ᴸ (u′)² dξ = −½ηᵀD(L)η [m] (zero without stiffening), and, with ``qd``,
        their rates."""
        if self._fs is None:
            return (0.0, 0.0) if qd is None else (0.0, 0.0, 0.0, 0.0)
        q = np.asarray(q, float)
        if qd is None:
            return tuple(self._fs[k].tip(q[sl])[0] for k, sl in ((1, self.sA), (2, self.sB)))
        tA = self._fs[1].tip(q[self.sA], np.asarray(qd, float)[self.sA])
        tB = self._fs[2].tip(q[self.sB], np.asarray(qd, float)[self.sB])
        return tA[0], tB[0], tA[2], tB[2]

    def end_effector(self, q, qd=None):
        """Pose (xe, ye, θe) of the end-effector point, including the elastic tip
        displacements (paper 2, Eq. 34; the same construction for paper 1's robot) and, with
        ``qd``, its rate J_E q̇."""
        O, J, c, s, _ = self._origins(np.asarray(q, float))
        Le = self.params.ee_length
        pose = np.array([O[3, 0] + c[3] * Le, O[3, 1] + s[3] * Le, q[5]])
        if qd is None:
            return pose
        return pose, self.ee_jacobian(q, _cache=(J, c, s)) @ qd

    def ee_jacobian(self, q, _cache=None) -> np.ndarray:
        """3 × N Jacobian of (xe, ye, θe) with respect to q."""
        if _cache is None:
            _, J, c, s, _ = self._origins(np.asarray(q, float))
        else:
            J, c, s = _cache
        Le = self.params.ee_length
        JE = np.zeros((3, self.n))
        JE[:2] = J[3]
        JE[0, 5] += -s[3] * Le
        JE[1, 5] += c[3] * Le
        JE[2, 5] = 1.0
        return JE

    def ee_acceleration_vp(self, q, qd) -> np.ndarray:
        """J̇ q̇ of the end-effector pose: its acceleration at q̈ = 0 (3-vector)."""
        _, _, c, s, a = self._origins(np.asarray(q, float), np.asarray(qd, float), positions=False)
        w = float(qd[5])
        Le = self.params.ee_length
        return np.array([a[3][0] - w * w * Le * c[3], a[3][1] - w * w * Le * s[3], 0.0])

    def jacobians_rigid_tip(self, q):
        """J_r (3 × 6) and J_u (3 × 2) of paper 2, Eqs. 35–36: the end-effector pose as a
        function of q̄ = [q_r, u12, u23] (tip deflections as coordinates)."""
        p = self.params
        th = q[2:6]
        c, s = np.cos(th), np.sin(th)
        u12, u23 = self.tip_deflections(q)
        # O_A = R + R(θ0) h; the tip of arm k: + R(θ_k) [L_k, u_k]
        Jr = np.zeros((3, 6))
        Jr[0, 0] = Jr[1, 1] = 1.0
        hx, hy = p.hinge_x, p.hinge_y
        Jr[0, 2] = -s[0] * hx - c[0] * hy
        Jr[1, 2] = c[0] * hx - s[0] * hy
        Jr[0, 3] = -p.arm1_length * s[1] - u12 * c[1]
        Jr[1, 3] = p.arm1_length * c[1] - u12 * s[1]
        Jr[0, 4] = -p.arm2_length * s[2] - u23 * c[2]
        Jr[1, 4] = p.arm2_length * c[2] - u23 * s[2]
        Jr[0, 5] = -p.ee_length * s[3]
        Jr[1, 5] = p.ee_length * c[3]
        Jr[2, 5] = 1.0
        Ju = np.array([[-s[1], -s[2]], [c[1], c[2]], [0.0, 0.0]])
        return Jr, Ju

    def body_points(self, q):
        """Inertial (x, y) of points along every body, for drawing: the base rectangle (5
        points, closed), ARM_STATIONS points along each deformed arm, and the end-effector
        segment from the last hinge to the end-effector point."""
        q = np.asarray(q, float)
        O, _, c, s, _ = self._origins(q)
        return self._body_points(q, O, c, s)

    def _body_points(self, q, O, c, s):
        p = self.params
        w2, h2 = 0.5 * p.base_width, 0.5 * p.base_height
        rect = np.array([[-w2, -h2], [w2, -h2], [w2, h2], [-w2, h2], [-w2, -h2]]) + (p.base_cx, p.base_cy)
        pts = [O[0] + rect @ np.array([[c[0], s[0]], [-s[0], c[0]]])]
        for k, (xs, phi, sl) in ((1, (self._xA, self._phiA_st, self.sA)), (2, (self._xB, self._phiB_st, self.sB))):
            u = phi @ q[sl]
            if self._fs is not None:
                Dst = self._DA_st if k == 1 else self._DB_st
                xs = xs - 0.5 * np.einsum("i,sij,j->s", q[sl], Dst, q[sl])
            pts.append(O[k] + np.stack([c[k] * xs - s[k] * u, s[k] * xs + c[k] * u], axis=1))
        Le = p.ee_length
        pts.append(np.array([O[3], O[3] + (c[3] * Le, s[3] * Le)]))
        P = np.concatenate(pts)
        return P[:, 0].copy(), P[:, 1].copy()

    # ------------------------------------------------------------------------------------
    # diagnostics
    # ------------------------------------------------------------------------------------
    def energy(self, q, qd) -> float:
        """Kinetic plus strain energy, ½ q̇ᵀMq̇ + ½ qᵀKq [J]."""
        M = self.mass_matrix(q)
        return float(0.5 * qd @ M @ qd + 0.5 * q @ self._K @ q)

    def momentum(self, q, qd):
        """Linear momentum (px, py) [kg m/s] and angular momentum hz about the inertial
        origin [kg m²/s], from the virtual points of the exact quadrature."""
        q = np.asarray(q, float)
        qd = np.asarray(qd, float)
        O, _, c, s, _ = self._origins(q)
        return self._momentum(q, qd, O, c, s, self._virtual(q)[:, :self.n])

    def _momentum(self, q, qd, O, c, s, C):
        C = C.reshape(self._nv, 2, self.n)
        wv = C @ qd                                          # (P, 2) body-frame velocities
        px = py = hz = 0.0
        etas = (None, q[self.sA], q[self.sB], None)
        for k in range(4):
            L = self._L[k]
            rows = self._rows[k]
            wk = wv[rows]
            # position basis ρ_a: ρ_1 = 0, ρ_x = [1, 0], ρ_y = [0, 1] (rigid) or ρ_φj = [0, η_j]
            rho = np.zeros((L.shape[0], 2))
            rho[1, 0] = 1.0
            if etas[k] is None:
                rho[2, 1] = 1.0
            else:
                n = len(etas[k])
                rho[2:2 + n, 1] = etas[k]
                if self._fs is not None:
                    rho[2 + n:, 0] = self._fs[k].coefficients(etas[k])     # ρ_p = [c_p, 0]
            rv = L.T @ rho                                   # virtual-point positions
            pb = self._L0[k] @ wk                            # ∫ w dm in body axes
            pin = np.array([c[k] * pb[0] - s[k] * pb[1], s[k] * pb[0] + c[k] * pb[1]])
            px += pin[0]
            py += pin[1]
            hz += O[k, 0] * pin[1] - O[k, 1] * pin[0] + float(np.sum(rv[:, 0] * wk[:, 1] - rv[:, 1] * wk[:, 0]))
        return px, py, hz

    # ------------------------------------------------------------------------------------
    # FMU-facing outputs
    # ------------------------------------------------------------------------------------
    def outputs(self, t, x, u, diagnostics: bool = True) -> dict:
        """Every plant output for state x and held input u (ordered dict of floats/arrays).

        ``diagnostics=False`` leaves out the drawing points and the momentum (``body_x``,
        ``body_y``, ``px``, ``py``, ``hz``), about 40 % of the cost, for callers that compute
        them only when asked (:meth:`body_points`, :meth:`momentum`)."""
        if self._kernel is not None:
            return self._kernel.outputs(t, x, u, diagnostics)
        N = self.n
        x = np.asarray(x, float)
        q, qd = x[:N], x[N:]
        # one assembly of the origins and one of the virtual points serve every output
        O, J, c, s, _ = self._origins(q)
        B = self._virtual(q, qd)
        C = B[:, :N]
        Mh = C.T @ B
        M = Mh[:, :N]
        qdd = self._solve_qdd(q, M, Mh[:, N], np.asarray(u, float), t, None)
        Le = self.params.ee_length
        pose = (O[3, 0] + c[3] * Le, O[3, 1] + s[3] * Le, q[5])
        rate = self.ee_jacobian(q, _cache=(J, c, s)) @ qd
        u12, u23, u12d, u23d, u12dd, u23dd = self.tip_deflections(q, qd, qdd)
        if diagnostics:
            bx, by = self._body_points(q, O, c, s)
            px, py, hz = self._momentum(q, qd, O, c, s, C)
        else:
            bx = by = px = py = hz = None
        out = {
            "q": q.copy(), "qd": qd.copy(), "qdd": qdd,
            "xe": float(pose[0]), "ye": float(pose[1]), "thetae": float(pose[2]),
            "xe_dot": float(rate[0]), "ye_dot": float(rate[1]), "thetae_dot": float(rate[2]),
            "u12": u12, "u23": u23, "u12_dot": u12d, "u23_dot": u23d, "u12_ddot": u12dd, "u23_ddot": u23dd,
            "body_x": bx, "body_y": by,
            "energy": float(0.5 * qd @ M @ qd + 0.5 * q @ self._K @ q), "px": px, "py": py, "hz": hz,
        }
        if self._fs is not None:
            out["a12"], out["a23"] = self.shortening(q)
        return out

    def _output_descriptions(self) -> dict:
        names = ", ".join(self.coord_names)
        return {
            "q": f"generalized coordinates [{names}] (m, rad, elastic coordinates in the basis' units)",
            "qd": "generalized velocities, d/dt of q",
            "qdd": "generalized accelerations, d2/dt2 of q, at the held input",
            "xe": "end-effector point x, inertial, incl. elastic tip displacements [m] (paper 2, Eq. 34)",
            "ye": "end-effector point y, inertial [m]",
            "thetae": "end-effector orientation, absolute [rad]",
            "xe_dot": "end-effector velocity x, inertial [m/s]",
            "ye_dot": "end-effector velocity y, inertial [m/s]",
            "thetae_dot": "end-effector angular rate [rad/s]",
            "u12": "elastic tip displacement of arm 1 (A), along its body y axis [m] (paper 2, Eq. 11)",
            "u23": "elastic tip displacement of arm 2 (B), along its body y axis [m]",
            "u12_dot": "rate of u12 [m/s]", "u23_dot": "rate of u23 [m/s]",
            "u12_ddot": "acceleration of u12 [m/s2]", "u23_ddot": "acceleration of u23 [m/s2]",
            "body_x": "inertial x of drawing points: base rectangle (5), arm A stations, arm B stations, end-effector (2) [m]",
            "body_y": "inertial y of the drawing points [m]",
            "energy": "kinetic plus strain energy [J]",
            "px": "linear momentum, inertial x [kg m/s]",
            "py": "linear momentum, inertial y [kg m/s]",
            "hz": "angular momentum about the inertial origin [kg m2/s]",
            **({"a12": "axial shortening of arm 1 (A) at its tip, along its root tangent, -1/2 int (u')^2 [m]",
                "a23": "axial shortening of arm 2 (B) at its tip, along its root tangent [m]"}
               if self._fs is not None else {}),
        }

    def _signature(self) -> str:
        p = self.params
        d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in p.__dict__.items()}
        d["core_version"] = __version__
        d["basis"] = [list(self.basisA.names), list(self.basisB.names)]
        blob = json.dumps(d, sort_keys=True, default=float)
        digest = hashlib.sha256(blob.encode()).hexdigest()[:12]
        return (f"flexrobot/{__version__} preset={p.preset} family={p.family} normalized={p.normalized} "
                f"modes={p.modes1},{p.modes2} actuators={p.actuators} params={digest}"
                + fidelity_suffix(self.stiffening))

