"""Equations of motion of the 3-D flexible chain in quasi-coordinates (paper 3).

    q̇ = B(q) v                                   (paper 3, Eqs. 41b, 76a–d)
    M(q) v̇ + h(q, v) + K q_e = Q*(q) u            (paper 3, Eqs. 57, 76e–l, 78)

Coordinates and quasi-velocities
--------------------------------
q = [R_o1 (3, inertial), base attitude (3 Euler-type angles θ_1 or a 4-quaternion),
     hinge angles θ_i (1–3 per hinge), elastic coordinates q_e]
v = [V_o1 (3, base body axes), ω_1 (3, base body axes), hinge velocities, q̇_e]

The base uses paper 3's quasi-velocities (Eq. 38): Ṙ_o1 = C_1ᵀ V_o1 (Eq. 76a) and
θ̇_1 = D_1⁻¹ ω_1 (Eq. 76b) — that kinematic relation is integrated on its own
(:meth:`ChainModel.qdot`) and is the only place an Euler-angle singularity can occur; it is
reported there, with the time. A hinge has the rates θ̇_i as velocities, or (3 rotations,
``velocities="quasi"``) ω_i with θ̇_i = D_i⁻¹ ω_i. Elastic fields are discretized by
Rayleigh–Ritz per field (u_y, u_z, ψ_x, ψ_y, ψ_z; Timoshenko) or (u_y, u_z, ψ_x; Euler–
Bernoulli, ψ_z = u_y', ψ_y = −u_z').

Formulation (one style with :mod:`flexrobot.robot.model`)
----------------------------------------------------------
The position of a material point of body i, in its body axes, is written as
p = Σ_a f_a(x, η, ζ) b_a(q_e): the centre line r + u = [x, u_y, u_z] (Eq. 2), plus for the
cross-sections the section point s = [0, η, ζ] carried by the small rotation ψ, s + ψ × s
(Eqs. 4, 6: E = I − ψ̃). Its velocity, in body axes, is linear in v (Eq. 8):
w = Σ_a f_a B_a v. The Gram matrix G = ∫ f fᵀ dm = L Lᵀ (centre-line functions weighted by
ρA, section functions by ∫ρη²dA, ∫ρζ²dA; Gauss–Legendre along x) turns each body into
"virtual points" c with Jacobians C_c = Σ_a L_ac B_a and velocity-product accelerations γ_c,
and then, exactly,

    M = Σ_c C_cᵀ C_c,      h = Σ_c C_cᵀ γ_c                (DESIGN.md §5; Kane = Eq. 57)

The cross-sections' kinetic energy ½Ωᵀ Ĵ_c Ω (Eq. 17) is reproduced by the section points
to the paper's order, with Ĵ_xx = Ĵ_yy + Ĵ_zz (thin section). Because every velocity is the
exact time derivative of one position map, the equations conserve energy and linear and
angular momentum exactly (up to the integrator) in free flight. By default (the paper's
model) the kinematics are linear in q_e, without axial shortening, so there is no geometric
(centrifugal) stiffening: keep spin rates small against the first bending frequency.

Geometric stiffening (``FlexibleBody3D.stiffening = "foreshortening"``)
-----------------------------------------------------------------------
The centre line of an inextensible bar shortens axially to second order in the slopes,

    u_x(x) = −½ ∫₀ˣ (u_y′² + u_z′²) dξ = −½ q_eᵀ S(x) q_e,

(Kane, Ryan & Banerjee 1987, "Dynamics of a cantilever beam attached to a moving base",
J. Guidance 10(2); Banerjee & Dickens 1990, "Dynamics of an arbitrary flexible body in large
rotation and translation", J. Guidance 13(2); Sharf 1996, on geometric stiffening in multibody
formulations — cited for the formulation, their numbers are not used here). That term enters the
position map of the centre-line points (and the successor's hinge position at the tip), so the
virtual points get, per point c, ρ_c,x += ½ q_eᵀ H_c q_e (H_c from the Gram factor of the
functions S_jk), a configuration-dependent Jacobian Pe_c + e_x (H_c q_e)ᵀ and the velocity
product q̇_eᵀ H_c q̇_e. M and h follow from the same M = Σ CᵀC, h = Σ Cᵀγ, so the equations
stay the exact Lagrange equations of the kinetic energy of that position map: energy and
momentum stay conserved, and the centrifugal terms Ω × (Ω × ρ) acting on the shortened positions
give the geometric stiffness ∫N(x) w′² (Southwell's spin stiffening; ω² = ω₀² + κΩ² out of the
plane of rotation, ω₀² + (κ − 1)Ω² in it, κ = 1.193 for a cantilever's first mode). The strain
energy stays the bending/shear/torsion energy of Eq. 26 (inextensible centre line; the
curvature's higher-order terms, of fourth order in the energy, are left out, as in the
references). The tip cross-section's rotation (the successor's frame) stays ψ(ℓ). Cost: the
centre-line block gains n_y(n_y+1)/2 + n_z(n_z+1)/2 functions.

Prescribed motion (``ChainModel(..., prescribed={name: profile})``)
-------------------------------------------------------------------
A plant mode for hinge angles driven along θ(t) (with θ̇, θ̈ from ``profile(t)``; profiles in
:mod:`flexrobot.robot3d.prescribed`): a rheonomic constraint of the model. The prescribed
velocities are removed from the unknowns, M_ff v̇_f = rhs_f − M_fp θ̈ is solved for the others,
and the state's prescribed entries are overwritten by the profile at every evaluation
(:meth:`ChainModel.impose`), so they cannot drift. The drive's reaction (the generalized force
it adds to the inputs, e.g. the hub torque of a spin-up) is :meth:`ChainModel.reaction` and the
``"reaction"`` entry of :meth:`ChainModel.outputs`. With the base locked (its six velocities in
``locked``) and a prescribed root hinge this is a beam on a hub with a given rotation.

Orientation along the chain (Eqs. 7, 13): body i's axes are the predecessor's tip
cross-section axes, R_tip = R_z(ψ_z(ℓ)) R_y(ψ_y(ℓ)) R_x(ψ_x(ℓ)) — an exact rotation whose
linearization is the paper's Eᵀ = I + ψ̃ — followed by the hinge rotations.

Strain energy (Eq. 26) gives K; generalized forces (Eqs. 27, 78) are assembled by
:meth:`ChainModel.input_matrix` from the inputs in the order of :attr:`input_names`.
"""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
from scipy.linalg import lapack

from flexrobot import __version__
from flexrobot.kernel import chain3d as _chain3d
from flexrobot.errors import InvalidParameter, SingularConfiguration
from flexrobot.robot.shapes import ELASTIC_UNIT_NORMALIZED, gauss_legendre, make_basis
from flexrobot.robot3d.rotations import euler_D, euler_matrix, parse_sequence, quat_matrix, quat_rates, rot
from flexrobot.robot3d.spec import Chain3D, FlexibleBody3D, RigidBody3D

#: Gauss–Legendre points along each flexible body
N_QUAD = 96
#: drawing stations along each flexible body
STATIONS = 11

_E3 = np.eye(3)


def _gram_factor(G):
    w, V = np.linalg.eigh(0.5 * (G + G.T))
    w = np.clip(w, 0.0, None)
    L = V * np.sqrt(w)
    keep = np.sqrt(w) > 1e-14 * max(1.0, float(np.sqrt(w.max(initial=0.0))))
    return L[:, keep]


class _Torsion:
    """Clamped-free rod functions sin((2k − 1)πx/2ℓ): exact modes of a uniform rod."""

    def __init__(self, n, L):
        self.n, self.L = n, L
        self.k = (2 * np.arange(1, n + 1) - 1) * math.pi / (2 * L)

    def eval(self, x, deriv=0):
        z = np.asarray(x, float)[..., None] * self.k
        if deriv == 0:
            return np.sin(z)
        if deriv == 1:
            return self.k * np.cos(z)
        if deriv == 2:
            return -self.k**2 * np.sin(z)
        return -self.k**3 * np.cos(z)


class _IntLegendre:
    """Integrated Legendre functions f_k(x) = (2/ℓ)∫₀ˣ P_{k−1}(2s/ℓ − 1) ds, k = 1…n: f(0) = 0,
    f' spans the polynomials of degree < n (constants included, so u'(0) is free)."""

    def __init__(self, n, L):
        from numpy.polynomial import legendre as leg
        self.n, self.L = n, L
        self.polys = []
        for k in range(1, n + 1):
            P = leg.Legendre.basis(k - 1)
            F = P.integ(lbnd=-1)                    # in ξ; d/dx = (2/ℓ) d/dξ
            self.polys.append([F, P, P.deriv(1), P.deriv(2)])

    def eval(self, x, deriv=0):
        x = np.asarray(x, float)
        xi = 2.0 * x / self.L - 1.0
        out = np.empty(x.shape + (self.n,))
        scale = (2.0 / self.L) ** deriv
        for k, ps in enumerate(self.polys):
            out[..., k] = ps[deriv](xi) * scale
        return out


class _Derivative:
    """Derivatives Φ' of a beam basis, as functions for ψ (ψ = u' in the Euler–Bernoulli limit)."""

    def __init__(self, basis):
        self.basis = basis

    def eval(self, x, deriv=0):
        return self.basis.eval(x, deriv + 1)


def _field_units(b: FlexibleBody3D) -> dict:
    """FMI unit of the elastic coordinates of each field of a flexible body.

    A coordinate's unit is the one that makes field = Φᵀ q_e come out in the field's unit
    (u_y, u_z in m; ψ in rad): the beam functions of :mod:`flexrobot.robot.shapes` are
    dimensionless unless normalized (φ = L^(-1/2) g, in m^(-1/2): q_e in m^(3/2), "m3/2"); the
    integrated Legendre and the torsion functions are dimensionless (u in m, ψ in rad); the
    derivative functions Φ′ of a beam basis are in 1/m (or m^(-3/2)), so their ψ coordinates
    carry the u unit (they equal the u coordinates in the Euler–Bernoulli limit).
    """
    u = "m" if (b.family == "legendre" or not b.normalized) else ELASTIC_UNIT_NORMALIZED
    out = {"uy": u, "uz": u, "px": "rad", "py": "rad", "pz": "rad"}
    if b.timoshenko:
        pb = b.psi_basis
        if pb == "auto":
            pb = "legendre" if b.family == "legendre" else "derivative"
        if pb == "derivative":
            out["py"] = out["pz"] = u
    return out


class _FlexData:
    """Per-field functions of a flexible body, with the maps from its elastic coordinates to
    u_y, u_z, ψ_x, ψ_y, ψ_z (each a function-valued (…, n_e) row block)."""

    def __init__(self, b: FlexibleBody3D):
        self.body = b
        L = b.length
        if b.family == "legendre":
            self.by, self.bz = _IntLegendre(b.modes_y, L), _IntLegendre(b.modes_z, L)
        else:
            self.by = make_basis(b.family, b.modes_y, L, b.normalized)
            self.bz = make_basis(b.family, b.modes_z, L, b.normalized)
        self.bt = _Torsion(b.modes_torsion, L)
        self.Hx = None
        ny, nz, nt, npy, npz = b.modes_y, b.modes_z, b.modes_torsion, b.n_psi_y, b.n_psi_z
        o = np.cumsum([0, ny, nz, nt, npy, npz])
        self.sl = dict(uy=slice(o[0], o[1]), uz=slice(o[1], o[2]), px=slice(o[2], o[3]),
                       py=slice(o[3], o[4]), pz=slice(o[4], o[5]))
        self.n = int(o[5])
        if b.timoshenko:
            # ψ_z functions: derivatives of the u_y functions; ψ_y: minus those of u_z, so that
            # the ψ coordinates equal the u coordinates in the Euler–Bernoulli limit
            pb = b.psi_basis
            if pb == "auto":
                pb = "legendre" if b.family == "legendre" else "derivative"
            if pb == "legendre":
                self.bpz = _IntLegendre(npz, L)
                self.bpy = _IntLegendre(npy, L)
            elif pb == "derivative":
                self.bpz = _Derivative(make_basis(b.family, npz, L, b.normalized))
                self.bpy = _Derivative(make_basis(b.family, npy, L, b.normalized))
            else:
                self.bpz = _Torsion(npz, L)
                self.bpy = _Torsion(npy, L)

    def fields(self, x, deriv=0):
        """(u_y, u_z, ψ_x, ψ_y, ψ_z) maps: arrays of shape x.shape + (5, n) such that
        field = map @ q_e (d^deriv/dx^deriv)."""
        b = self.body
        x = np.asarray(x, float)
        F = np.zeros(x.shape + (5, self.n))
        sl = self.sl
        F[..., 0, sl["uy"]] = self.by.eval(x, deriv)
        F[..., 1, sl["uz"]] = self.bz.eval(x, deriv)
        if b.modes_torsion:
            F[..., 2, sl["px"]] = self.bt.eval(x, deriv)
        if b.timoshenko:
            F[..., 3, sl["py"]] = -self.bpy.eval(x, deriv)
            F[..., 4, sl["pz"]] = self.bpz.eval(x, deriv)
        else:
            F[..., 3, sl["uz"]] = -self.bz.eval(x, deriv + 1)
            F[..., 4, sl["uy"]] = self.by.eval(x, deriv + 1)
        return F

    def shortening(self, x) -> np.ndarray:
        """S(x) = ∫₀ˣ (Φ_yʹᵀΦ_yʹ + Φ_zʹᵀΦ_zʹ) dξ, shape x.shape + (n, n): the axial shortening of
        the centre line is u_x(x) = −½ q_eᵀ S(x) q_e (Gauss–Legendre on [0, x], N_QUAD points;
        exact for polynomial bases, to round-off for the beam functions)."""
        x = np.asarray(x, float)
        xg, wg = gauss_legendre(N_QUAD)
        xf = x.reshape(-1)
        xi = 0.5 * xf[:, None] * (xg + 1.0)                 # (m, Q)
        w = 0.5 * xf[:, None] * wg
        F1 = self.fields(xi, 1)                              # (m, Q, 5, n)
        S = np.einsum("mq,mqi,mqj->mij", w, F1[:, :, 0], F1[:, :, 0]) \
            + np.einsum("mq,mqi,mqj->mij", w, F1[:, :, 1], F1[:, :, 1])
        return S.reshape(x.shape + (self.n, self.n))

    def stiffness(self) -> np.ndarray:
        """K = ∫ (strain map)ᵀ (rigidity) (strain map) dx (paper 3, Eq. 26)."""
        b = self.body
        L = b.length
        xg, wg = gauss_legendre(N_QUAD)
        x = 0.5 * L * (xg + 1.0)
        w = 0.5 * L * wg
        F0 = self.fields(x, 0)
        F1 = self.fields(x, 1)
        strains = [(b.GJ, F1[:, 2]), (b.EI_y, F1[:, 3]), (b.EI_z, F1[:, 4])]
        if b.timoshenko:
            strains += [(b.kGA_y, F1[:, 0] - F0[:, 4]),      # u_y' − ψ_z
                        (b.kGA_z, F1[:, 1] + F0[:, 3])]      # u_z' + ψ_y
        K = np.zeros((self.n, self.n))
        for k, S in strains:
            if k:
                K += k * (S.T * w) @ S
        return 0.5 * (K + K.T)

    def virtual_points(self):
        """(L0, ρ0, Pe): virtual-point mass weights (P,), constant positions (P, 3) and
        position-per-coordinate maps (P, 3, n) of the exact quadrature.

        With ``stiffening="foreshortening"`` the centre-line block also carries the functions
        S_jk(x) (j ≤ k) of u_x = −½ q_eᵀ S(x) q_e, and ``self.Hx`` (P, n, n) is set: the axial
        (x) body-axes position of virtual point c is then ρ0_c,x + (Pe_c q_e)_x + ½ q_eᵀ Hx_c q_e.
        Without it ``self.Hx`` is None and the points are those of the linear model."""
        b = self.body
        L = b.length
        xg, wg = gauss_legendre(N_QUAD)
        x = 0.5 * L * (xg + 1.0)
        w = 0.5 * L * wg
        F = self.fields(x, 0)                  # (Q, 5, n)
        n = self.n
        blocks = []
        # centre line, weight ρA: functions 1, x, u_y rows, u_z rows
        funcs, b0, be = [np.ones_like(x), x], [np.zeros(3), _E3[0]], [np.zeros((3, n)), np.zeros((3, n))]
        for j in range(n):
            for comp, ax in ((0, 1), (1, 2)):
                col = F[:, comp, j]
                if np.any(col):
                    B = np.zeros((3, n))
                    B[ax, j] = 1.0
                    funcs.append(col), b0.append(np.zeros(3)), be.append(B)
        quad = []                              # quadratic maps of the shortening functions
        if b.stiffening == "foreshortening":
            nlin = len(funcs)
            S = self.shortening(x)             # (Q, n, n)
            for j in range(n):
                for k in range(j, n):
                    col = S[:, j, k]
                    if np.any(col):
                        H = np.zeros((n, n))
                        H[j, k] -= 1.0
                        H[k, j] -= 1.0
                        if j == k:
                            H *= 0.5
                        funcs.append(col), b0.append(np.zeros(3)), be.append(np.zeros((3, n)))
                        quad.append(H)
        blocks.append((b.mass_per_length, funcs, b0, be, True))
        if b.section_rotation or b.modes_torsion:
            rotz = b.section_rotation          # section points follow bending rotations?
            # η block (weight ∫ρη²): s = η e2, ψ × e2 = (−ψ_z, 0, ψ_x)
            # ζ block (weight ∫ρζ²): s = ζ e3, ψ × e3 = (ψ_y, −ψ_x, 0)
            for weight, sax, terms in ((b.rho_Iz, 1, ((4, 0, -1.0), (2, 2, 1.0))),
                                       (b.rho_Iy, 2, ((3, 0, 1.0), (2, 1, -1.0)))):
                if not weight > 0:
                    continue
                funcs, b0, be = [np.ones_like(x)], [_E3[sax]], [np.zeros((3, n))]
                for field, ax, sgn in terms:
                    if field in (3, 4) and not rotz:
                        continue
                    for j in range(n):
                        col = F[:, field, j]
                        if np.any(col):
                            B = np.zeros((3, n))
                            B[ax, j] = sgn
                            funcs.append(col), b0.append(np.zeros(3)), be.append(B)
                blocks.append((weight, funcs, b0, be, False))
        L0s, R0s, Pes, Hxs = [], [], [], []
        for weight, funcs, b0, be, has_one in blocks:
            Fm = np.array(funcs)                 # (nf, Q)
            G = weight * (Fm * w) @ Fm.T
            Lf = _gram_factor(G)                 # (nf, P)
            L0s.append(Lf[0] if has_one else np.zeros(Lf.shape[1]))
            R0s.append(Lf.T @ np.array(b0))
            Pes.append(np.einsum("ap,aij->pij", Lf, np.array(be)))
            if quad:
                Hxs.append(np.einsum("ap,ajk->pjk", Lf[nlin:], np.array(quad)) if has_one
                           else np.zeros((Lf.shape[1], n, n)))
        self.Hx = np.concatenate(Hxs) if quad else None
        return np.concatenate(L0s), np.concatenate(R0s), np.concatenate(Pes)


def _rigid_points(b: RigidBody3D):
    c = np.asarray(b.com, float)
    m = b.mass
    S = np.diag(b.second_moments) + m * np.outer(c, c)
    G = np.zeros((4, 4))
    G[0, 0] = m
    G[0, 1:] = G[1:, 0] = m * c
    G[1:, 1:] = S
    Lf = _gram_factor(G)
    b0 = np.vstack([np.zeros(3), _E3])
    return Lf[0].copy(), Lf.T @ b0, np.zeros((Lf.shape[1], 3, 0))


class ChainModel:
    """Dynamics, kinematics and diagnostics of a :class:`~.spec.Chain3D`.

    Parameters
    ----------
    chain : Chain3D
    locked : sequence of str or int, optional
        Velocities held at zero (a locked hinge: its angle stays constant; the reduced
        equations are exact and conserve energy and momentum). Names from
        :attr:`velocity_names` or indices.
    prescribed : mapping {velocity name or index: profile}, optional
        Hinge rates driven along a given motion (a rheonomic constraint; see "Prescribed
        motion" in the module docstring). ``profile(t)`` returns (θ [rad], θ̇ [rad/s],
        θ̈ [rad/s²]); e.g. :class:`flexrobot.robot3d.prescribed.SpinUp`. Only velocities of
        ``velocities="rates"`` hinges (q̇ = v there). The reaction (the generalized force the
        drive must add) is :meth:`reaction` and the ``"reaction"`` output.
    kernel : {None, "compiled", "numpy"}, optional
        The compiled kernel (:mod:`flexrobot.kernel.chain3d`) serves :meth:`mass_matrix`,
        :meth:`mass_and_h`, :meth:`vdot`, :meth:`qdot`, :meth:`derivatives`, :meth:`outputs`
        and :attr:`whole_step`; the numpy code below stays the reference. None: the
        environment decides (``FLEXROBOT_KERNEL``, ``FLEXROBOT_REQUIRE_KERNEL``), as for the
        planar model. :attr:`kernel` says which is in use. Foreshortening and prescribed motion
        run on numpy.
    """

    def __init__(self, chain: Chain3D, locked=(), prescribed=None, kernel: str | None = None):
        self.chain = ch = chain
        self.nb = len(ch.bodies)
        self.base_axes = parse_sequence(ch.euler_axes)
        na = 4 if ch.attitude == "quaternion" else 3
        self.na = na
        # --- index maps -----------------------------------------------------------------
        qn = ["X", "Y", "Z"] + ([f"quat[{i}]" for i in range(4)] if na == 4
                                 else [f"theta1_{c}" for c in ch.euler_axes])
        vn = ["Vx", "Vy", "Vz", "wx", "wy", "wz"]
        # FMI units beside the names (see :meth:`_field_units`)
        qu = ["m"] * 3 + (["1"] * 4 if na == 4 else ["rad"] * 3)
        vu = ["m/s"] * 3 + ["rad/s"] * 3
        self.hq, self.hv = [], []
        nq, nv = 3 + na, 6
        for k, hg in enumerate(ch.hinges):
            self.hq.append(slice(nq, nq + hg.dof))
            self.hv.append(slice(nv, nv + hg.dof))
            qn += [f"theta{k + 2}_{c}" for c in hg.axes]
            vn += ([f"w{k + 2}_{c}" for c in "xyz"] if hg.velocities == "quasi"
                   else [f"theta{k + 2}_{c}_dot" for c in hg.axes])
            qu += ["rad"] * hg.dof
            vu += ["rad/s"] * hg.dof
            nq += hg.dof
            nv += hg.dof
        self.flex = {}
        self.eq, self.ev = {}, {}
        for i, b in enumerate(ch.bodies):
            if isinstance(b, FlexibleBody3D):
                fd = _FlexData(b)
                self.flex[i] = fd
                self.eq[i] = slice(nq, nq + fd.n)
                self.ev[i] = slice(nv, nv + fd.n)
                names = []
                units = _field_units(b)
                for fld in ("uy", "uz", "px", "py", "pz"):
                    s = fd.sl[fld]
                    names += [f"{b.name}_{fld}[{j + 1}]" for j in range(s.stop - s.start)]
                    qu += [units[fld]] * (s.stop - s.start)
                    vu += [units[fld] + "/s"] * (s.stop - s.start)
                qn += names
                vn += [nm.replace("[", "_dot[") for nm in names]
                nq += fd.n
                nv += fd.n
        self.nq, self.nv = nq, nv
        self.nx = nq + nv
        self.coord_names, self.velocity_names = qn, vn
        #: FMI units of the coordinates and of the velocities (quaternion: 1; see :func:`_field_units`)
        self.coord_units, self.velocity_units = tuple(qu), tuple(vu)
        self.nq_el = nq - (3 + na + sum(h.dof for h in ch.hinges))
        # --- virtual points and stiffness -----------------------------------------------
        self._pts = []
        self._stiff = {}                               # body -> Hx (foreshortening)
        K = np.zeros((nv, nv))
        for i, b in enumerate(ch.bodies):
            if i in self.flex:
                L0, R0, Pe = self.flex[i].virtual_points()
                K[self.ev[i], self.ev[i]] = self.flex[i].stiffness()
                if self.flex[i].Hx is not None:
                    self._stiff[i] = self.flex[i].Hx
            else:
                L0, R0, Pe = _rigid_points(b)
            self._pts.append((L0, R0, Pe))
        self._prow, start = [], 0
        self._rigidS = {}
        for i, (L0, R0, Pe) in enumerate(self._pts):
            P = len(L0)
            self._prow.append(slice(3 * start, 3 * (start + P)))
            start += P
            if i not in self.flex:
                self._rigidS[i] = np.array([-_skew(r) for r in R0]).reshape(P, 3, 3)
        self._nvp3 = 3 * start
        self._Kv = K                                   # acts on the elastic part of v-indexing
        self._elastic_v = np.zeros(nv, bool)
        for s in self.ev.values():
            self._elastic_v[s] = True
        # tip data of flexible bodies: tip position map and tip rotation rows
        self._tip = {}
        for i, fd in self.flex.items():
            Ft = fd.fields(np.array(fd.body.length))   # (5, n)
            self._tip[i] = Ft
        # foreshortening: tip shortening a = ½ q_eᵀ H_tip q_e, H_tip = −S(ℓ)
        self._tipH = {i: -self.flex[i].shortening(np.array(self.flex[i].body.length)) for i in self._stiff}
        self._hinfo = []
        self._offsets = []
        for k, hg in enumerate(ch.hinges):
            tipsteps = None
            if k in self.flex:
                Ft = self._tip[k]
                tipsteps = [(ax, Ft[row]) for ax, row in ((2, 4), (1, 3), (0, 2)) if np.any(Ft[row])]
            self._hinfo.append((hg, parse_sequence(hg.axes), hg.velocities == "quasi", tipsteps))
            self._offsets.append(np.asarray(hg.offset, float))
        # --- locked velocities ----------------------------------------------------------
        idx = []
        for l in locked:
            if isinstance(l, str):
                if l not in vn:
                    raise InvalidParameter("locked", l, f"not a velocity name ({vn})")
                idx.append(vn.index(l))
            else:
                idx.append(int(l))
        self.locked = tuple(sorted(set(idx)))
        # --- prescribed hinge rates -----------------------------------------------------
        self.prescribed = {}
        for key, prof in dict(prescribed or {}).items():
            if isinstance(key, str):
                if key not in vn:
                    raise InvalidParameter("prescribed", key, f"not a velocity name ({vn})")
                j = vn.index(key)
            else:
                j = int(key)
            kh = next((k for k, sv in enumerate(self.hv) if sv.start <= j < sv.stop), None)
            if kh is None or ch.hinges[kh].velocities != "rates":
                raise InvalidParameter("prescribed", vn[j] if 0 <= j < nv else key,
                                       "only hinge rates of velocities='rates' hinges can be prescribed")
            if j in self.locked:
                raise InvalidParameter("prescribed", vn[j], "is also locked")
            if not callable(prof):
                raise InvalidParameter(f"prescribed[{vn[j]!r}]", prof, "must be callable: t -> (angle, rate, accel)")
            self.prescribed[j] = (self.hq[kh].start + (j - self.hv[kh].start), prof)
        self._pidx = np.array(sorted(self.prescribed), dtype=np.intp)
        self._free = np.array([j for j in range(nv) if j not in self.locked and j not in self.prescribed],
                              dtype=np.intp)
        self._build_inputs()
        self._station_fields = {}
        self.q0 = self.default_q()
        self.v0 = np.zeros(nv)
        self.signature = self._signature()
        self._kernel = _chain3d.select(self, kernel)
        #: the dynamics in use: "compiled" (chain3d.c) or "numpy"
        self.kernel = "numpy" if self._kernel is None else "compiled"
        #: whole fixed steps in one call (:class:`~flexrobot.numerics.integrator.Stepper`), or None
        self.whole_step = None if self._kernel is None else self._kernel.whole_step

    def reference(self) -> "ChainModel":
        """A shallow copy of this model that runs on the numpy reference (the same constants;
        for comparisons with the compiled kernel)."""
        import copy

        m = copy.copy(self)
        m._kernel, m.kernel, m.whole_step = None, "numpy", None
        return m

    # ------------------------------------------------------------------------------------
    # coordinates
    # ------------------------------------------------------------------------------------
    def default_q(self) -> np.ndarray:
        q = np.zeros(self.nq)
        if self.na == 4:
            q[3] = 1.0
        return q

    def elastic(self, q, i):
        """Elastic coordinates of body i (from q or from v: the elastic blocks align)."""
        return q[self.eq[i]]

    def base_rotation(self, q) -> np.ndarray:
        """R_1 = C_1ᵀ (base body -> inertial)."""
        a = q[3:3 + self.na]
        return quat_matrix(a) if self.na == 4 else euler_matrix(self.base_axes, a)

    def _kv(self, v):
        """Elastic velocities per flexible body from v."""
        return {i: v[s] for i, s in self.ev.items()}

    # ------------------------------------------------------------------------------------
    # kinematics along the chain (paper 3, Eqs. 3, 7, 10, 13)
    # ------------------------------------------------------------------------------------
    def frames(self, q, v=None):
        """Per body: dict with O (inertial origin), R (body -> inertial), JO, JW (3 × nv
        inertial velocity / angular velocity Jacobians) and, with v, W (angular velocity),
        aO, alpha (velocity-product accelerations, inertial).

        Recursion of paper 3, Eqs. 3, 7, 10, 13: O_i = O_{i−1} + R_{i−1} s_{i−1} (s the hinge
        offset or the deformed tip [ℓ, u_y(ℓ), u_z(ℓ)]); R_i = R_{i−1} R_tip(ψ(ℓ)) R_hinge(θ_i);
        each elementary rotation adds its rate times its (inertial) axis n to the angular
        velocity, and rate · (W_before × n) to the velocity-product angular acceleration."""
        nv = self.nv
        q = np.asarray(q, float)
        R = self.base_rotation(q)
        JO = np.zeros((3, nv))
        JW = np.zeros((3, nv))
        JO[:, 0:3] = R
        JW[:, 3:6] = R
        fr = dict(O=q[0:3].copy(), R=R, JO=JO, JW=JW)
        withv = v is not None
        if withv:
            V, w = v[0:3], v[3:6]
            fr["W"] = R @ w
            fr["aO"] = R @ _c3(w, V)
            fr["alpha"] = np.zeros(3)
        out = [fr]
        for k, (hg, hax, quasi, tipsteps) in enumerate(self._hinfo):
            P = out[k]
            Rp = P["R"]
            if tipsteps is not None:
                ev = self.ev[k]
                qe = q[self.eq[k]]
                Ft2 = self._tip[k][0:2]
                s = np.array((self.chain.bodies[k].length, *(Ft2 @ qe)))
                Ht = self._tipH.get(k)
                if Ht is not None:                       # foreshortened tip: s_x = ℓ + ½ qᵀ H q
                    Htq = Ht @ qe
                    s[0] += 0.5 * float(Htq @ qe)
            else:
                s = self._offsets[k]
                Ht = None
            Rs = Rp @ s
            JOc = P["JO"] - _skew_cols(Rs, P["JW"])
            if tipsteps is not None:
                JOc[:, ev] += Rp[:, 1:3] @ Ft2
                if Ht is not None:
                    JOc[:, ev] += np.outer(Rp[:, 0], Htq)
            JWc = P["JW"].copy()
            fr = dict(O=P["O"] + Rs, JO=JOc)
            if withv:
                Wp = P["W"]
                aO = P["aO"] + _c3(P["alpha"], Rs) + _c3(Wp, _c3(Wp, Rs))
                if tipsteps is not None:
                    if Ht is None:
                        aO = aO + 2.0 * _c3(Wp, Rp[:, 1:3] @ (Ft2 @ v[ev]))
                    else:
                        vk = v[ev]
                        aO = aO + 2.0 * _c3(Wp, Rp[:, 1:3] @ (Ft2 @ vk) + Rp[:, 0] * float(Htq @ vk)) \
                            + Rp[:, 0] * float(vk @ Ht @ vk)
                W = Wp.copy()
                alpha = P["alpha"].copy()
            Rc = Rp
            steps = []
            if tipsteps is not None:
                steps = [(ax, float(row @ qe), ev, row) for ax, row in tipsteps]
            th = q[self.hq[k]]
            if not quasi:
                hv0 = self.hv[k].start
                steps += [(ax, float(th[j]), hv0 + j, None) for j, ax in enumerate(hax)]
            for ax, ang, cols, coeffs in steps:
                n = Rc[:, ax]
                if coeffs is None:                       # a hinge rate: one column
                    JWc[:, cols] += n
                    rate = float(v[cols]) if withv else 0.0
                else:
                    JWc[:, cols] += n[:, None] * coeffs
                    rate = float(coeffs @ v[cols]) if withv else 0.0
                if rate:
                    alpha += rate * _c3(W, n)
                    W += rate * n
                Rc = Rc @ rot(ax, ang)
            if quasi:
                Rc = Rc @ euler_matrix(hax, th)
                JWc[:, self.hv[k]] += Rc
                if withv:
                    Wq = Rc @ v[self.hv[k]]
                    alpha += _c3(W, Wq)
                    W += Wq
            fr["R"] = Rc
            fr["JW"] = JWc
            if withv:
                fr.update(W=W, aO=aO, alpha=alpha)
            out.append(fr)
        return out

    # ------------------------------------------------------------------------------------
    # virtual points: M and h
    # ------------------------------------------------------------------------------------
    def _virtual(self, q, v=None, frames=None):
        """B = [C | γ] of all virtual points, shape (3P, nv + 1): C_c (3 × nv, body-axes
        velocity Jacobian) and γ_c (velocity-product acceleration, zero without v)."""
        q = np.asarray(q, float)
        if frames is None:
            frames = self.frames(q, v)
        nv = self.nv
        B = np.empty((self._nvp3, nv + 1))
        for i, fr in enumerate(frames):
            L0, R0, Pe = self._pts[i]
            rows = self._prow[i]
            P = len(L0)
            R = fr["R"]
            VJ = R.T @ fr["JO"]
            WJ = R.T @ fr["JW"]
            flex = i in self.flex
            Hx = self._stiff.get(i)
            if flex:
                qe = q[self.eq[i]]
                if Hx is not None:                   # foreshortening: ρ_x += ½ qᵀHq, ∂ρ_x/∂q += Hq
                    Hq = Hx @ qe
                    Pe = Pe.copy()
                    Pe[:, 0, :] += Hq
                    rho = R0 + self._pts[i][2] @ qe
                    rho[:, 0] += 0.5 * (Hq @ qe)
                else:
                    rho = R0 + Pe @ qe
                S = np.zeros((P, 9))
                S[:, _SKEW_IDX] = rho[:, _SKEW_SRC] * _SKEW_SGN       # −ρ̃ (Ω × ρ = −ρ̃ Ω)
                S = S.reshape(P, 3, 3)
            else:
                rho = R0
                S = self._rigidS[i]
            C = B[rows, :nv].reshape(P, 3, nv)
            np.matmul(S, WJ, out=C)
            C += L0[:, None, None] * VJ[None]
            if flex:
                C[:, :, self.ev[i]] += Pe
            if v is None:
                B[rows, nv] = 0.0
                continue
            Om = R.T @ fr["W"]
            ab = R.T @ fr["aO"]
            al = R.T @ fr["alpha"]
            Ot = _skew(Om)
            A = _skew(al) + Ot @ Ot
            g = L0[:, None] * ab[None] + rho @ A.T
            if flex:
                ve = v[self.ev[i]]
                g += (Pe @ ve) @ (2.0 * Ot.T)
                if Hx is not None:
                    g[:, 0] += (Hx @ ve) @ ve            # velocity product of ρ̈_x: q̇ᵀ H q̇
            B[rows, nv] = g.reshape(-1)
        return B

    def _rho(self, i, q):
        """Body-axes positions of body i's virtual points (P, 3)."""
        L0, R0, Pe = self._pts[i]
        if i not in self.flex:
            return R0
        qe = q[self.eq[i]]
        rho = R0 + Pe @ qe
        Hx = self._stiff.get(i)
        if Hx is not None:
            rho[:, 0] += 0.5 * ((Hx @ qe) @ qe)
        return rho

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) = Σ_c C_cᵀ C_c (nv × nv, in the quasi-velocities v)."""
        if self._kernel is not None:
            return self._kernel.mass_matrix(np.asarray(q, float))
        C = self._virtual(q)[:, :self.nv]
        return C.T @ C

    def mass_and_h(self, q, v, frames=None):
        """M(q) and h(q, v) = Σ_c C_cᵀ γ_c from one assembly (``frames``, if given, must be
        ``self.frames(q, v)``; the compiled kernel recomputes them)."""
        if self._kernel is not None:
            return self._kernel.mass_and_h(np.asarray(q, float), np.asarray(v, float))
        return self._mass_and_h_np(q, v, frames)

    def _mass_and_h_np(self, q, v, frames=None):
        B = self._virtual(q, v, frames)
        nv = self.nv
        Mh = B[:, :nv].T @ B
        return Mh[:, :nv], Mh[:, nv]

    def h(self, q, v) -> np.ndarray:
        return self.mass_and_h(q, v)[1]

    def stiffness_force(self, q) -> np.ndarray:
        """K q_e in v-indexing (zero in the rigid rows)."""
        f = np.zeros(self.nv)
        for i, s in self.ev.items():
            f[s] = self._Kv[s, s] @ q[self.eq[i]]
        return f

    @property
    def K(self) -> np.ndarray:
        """Stiffness in v-indexing (nv × nv; zero in the rigid rows/columns)."""
        return self._Kv

    # ------------------------------------------------------------------------------------
    # kinematic relations q̇ = B(q) v (paper 3, Eqs. 41b, 76a–d)
    # ------------------------------------------------------------------------------------
    def qdot(self, q, v, t=None) -> np.ndarray:
        """q̇ = B(q) v; raises :class:`SingularConfiguration` (with the time) where an
        Euler-type D matrix is singular."""
        if self._kernel is not None:
            qd = self._kernel.qdot(np.asarray(q, float), np.asarray(v, float))
            if qd is not None:
                return qd
        ch = self.chain
        qd = np.empty(self.nq)
        R = self.base_rotation(q)
        qd[0:3] = R @ v[0:3]
        a = q[3:3 + self.na]
        if self.na == 4:
            qd[3:7] = quat_rates(a, v[3:6])
        else:
            qd[3:6] = self._solve_D(self.base_axes, a, v[3:6], "base (body 1)", t)
        for k, hg in enumerate(ch.hinges):
            if hg.velocities == "quasi":
                qd[self.hq[k]] = self._solve_D(parse_sequence(hg.axes), q[self.hq[k]], v[self.hv[k]],
                                               f"hinge {k + 2}", t)
            else:
                qd[self.hq[k]] = v[self.hv[k]]
        for i in self.flex:
            qd[self.eq[i]] = v[self.ev[i]]
        return qd

    @staticmethod
    def euler_margin(axes, th) -> float:
        """det D(θ) signed so that it is positive inside the Euler chart (θ2 ∈ (−π/2, π/2) for
        a Tait–Bryan sequence such as "zyx", θ2 ∈ (0, π) for a proper one such as "zxz") and
        zero on its boundary, where D (Eq. 40) is singular. Usable as a solve_ivp event."""
        sign0 = np.sign(np.linalg.det(euler_D(axes, (0.0, 0.5, 0.0))))
        return float(np.linalg.det(euler_D(axes, th)) * sign0)

    def base_euler_margin(self, t, x) -> float:
        """:meth:`euler_margin` of the base angles in state x (an event function)."""
        if self.na != 3:
            return 1.0
        return self.euler_margin(self.base_axes, x[3:6])

    def _solve_D(self, axes, th, w, where, t):
        D = euler_D(axes, th)
        margin = self.euler_margin(axes, th)
        if margin < self.chain.singular_tol:
            seq = "".join("xyz"[a] for a in axes)
            raise SingularConfiguration(
                f"{where}: Euler-type angles ({seq}) = {np.array2string(np.asarray(th), precision=6)} rad "
                f"reached the singularity of D (theta_dot = D^-1 omega, paper 3 Eq. 76b): signed det D = "
                f"{margin:.3g} < singular_tol = {self.chain.singular_tol:g} (the second angle left the "
                f"chart); use attitude='quaternion'", t)
        return np.linalg.solve(D, w)

    # ------------------------------------------------------------------------------------
    # inputs (paper 3, Eqs. 27, 78)
    # ------------------------------------------------------------------------------------
    def _build_inputs(self):
        ch = self.chain
        names, desc = [], []
        fr = "base body axes" if ch.base_force_frame == "body" else "inertial axes"
        for c in "xyz":
            names.append(f"F{c}")
            desc.append(f"F{c}: force on the base at O_1, {fr} [N] (paper 3, Eq. 48)")
        for c in "xyz":
            names.append(f"M{c}")
            desc.append(f"M{c}: external moment on the base, base body axes [N m] (paper 3, Eq. 54)")
        for k, hg in enumerate(ch.hinges):
            for j, c in enumerate(hg.axes):
                if hg.velocities == "quasi":
                    names.append(f"T{k + 2}_{'xyz'[j]}")
                    desc.append(f"hinge {k + 2} torque about body-{k + 2} axis {'xyz'[j]} [N m] (paper 3, Eq. 56)")
                else:
                    names.append(f"T{k + 2}_{c}")
                    desc.append(f"hinge {k + 2} torque on rotation {j + 1} ({c}) between bodies {k + 1} and "
                                f"{k + 2} [N m] (paper 3, M_o{k + 2})")
        for j, (b, x) in enumerate(ch.torquers):
            for c in "xyz":
                names.append(f"torquer{j + 1}_{c}")
                desc.append(f"point torquer {j + 1} on {ch.bodies[b].name} at x = {x:.6g} m, about body axis {c} [N m]")
        for j, (b, x) in enumerate(ch.piezos):
            for c in "yz":
                names.append(f"piezo{j + 1}_{c}")
                desc.append(f"piezoelectric moment pair {j + 1} on {ch.bodies[b].name} at x = {x:.6g} m, bending "
                            f"about {c} [N m] (paper 2, A.8)")
        self.input_names, self.input_descriptions = names, desc
        #: FMI unit of every input: the base forces (``F...``) in N, every moment and torque in N.m
        self.input_units = tuple("N" if nm.startswith("F") else "N.m" for nm in names)
        self.nu = len(names)
        # constant parts
        self._piezo_maps = []
        for b, x in ch.piezos:
            F1 = self.flex[b].fields(np.array(x), 1)       # (5, n)
            self._piezo_maps.append((b, F1[3:5]))          # ψ_y', ψ_z' rows
        self._torquer_maps = []
        for b, x in ch.torquers:
            F0 = self.flex[b].fields(np.array(x), 0)
            self._torquer_maps.append((b, F0[2:5]))        # ψ_x, ψ_y, ψ_z rows

    def input_matrix(self, q, frames=None) -> np.ndarray:
        """Q* = E(q) u: generalized forces conjugate to v (nv × nu)."""
        ch = self.chain
        E = np.zeros((self.nv, self.nu))
        if ch.base_force_frame == "body":
            E[0:3, 0:3] = _E3
        else:
            E[0:3, 0:3] = self.base_rotation(q).T
        E[3:6, 3:6] = _E3
        col = 6
        for k, hg in enumerate(ch.hinges):
            E[self.hv[k], col:col + hg.dof] = np.eye(hg.dof)
            col += hg.dof
        if ch.torquers:
            if frames is None:
                frames = self.frames(q)
            for b, Psi in self._torquer_maps:
                fr = frames[b]
                E[:, col:col + 3] = (fr["R"].T @ fr["JW"]).T
                E[self.ev[b], col:col + 3] += Psi.T
                col += 3
        for b, dPsi in self._piezo_maps:
            E[self.ev[b], col:col + 2] = dPsi.T
            col += 2
        return E

    # ------------------------------------------------------------------------------------
    # state equations
    # ------------------------------------------------------------------------------------
    def vdot(self, q, v, u, t=None, frames=None) -> np.ndarray:
        """v̇ = M⁻¹ (Q* − h − K q_e) with locked velocities held (paper 3, Eqs. 76e–l)."""
        q = np.asarray(q, float)
        v = np.asarray(v, float)
        if self._kernel is not None:
            vd = self._kernel.vdot(q, v, np.asarray(u, float))
            if vd is not None:
                return vd
            frames = None                      # a failure: the reference raises it
        if frames is None:
            frames = self.frames(q, v)
        M, h = self._mass_and_h_np(q, v, frames)
        rhs = self.input_matrix(q, frames) @ np.asarray(u, float) - h - self.stiffness_force(q)
        return self._solve_vdot(M, rhs, t)

    def _solve_vdot(self, M, rhs, t=None):
        """M v̇ = rhs for the free velocities (locked ones held at zero, prescribed ones at
        their profile's acceleration, moved to the right-hand side)."""
        out = np.zeros(self.nv)
        if self.prescribed:
            acc = self._prescribed_values(t)[2]
            out[self._pidx] = acc
            rhs = rhs - M[:, self._pidx] @ acc
        fr = self._free
        if fr.size == 0:                       # everything locked or prescribed
            return out
        if len(fr) < self.nv:
            M = M[np.ix_(fr, fr)]
            rhs = rhs[fr]
        c, x, info = lapack.dposv(M, rhs)
        if info != 0:
            raise SingularConfiguration(f"mass matrix not positive definite (LAPACK dposv info={info})", t)
        out[fr] = x
        return out

    # ------------------------------------------------------------------------------------
    # prescribed motion (rheonomic hinge constraints)
    # ------------------------------------------------------------------------------------
    def _prescribed_values(self, t):
        if t is None:
            raise InvalidParameter("t", None, "a model with prescribed motion needs the time")
        vals = np.array([self.prescribed[j][1](t) for j in self._pidx], float).reshape(-1, 3)
        return vals[:, 0], vals[:, 1], vals[:, 2]

    def impose(self, t, x) -> np.ndarray:
        """State x with the prescribed angles and rates set to their profile's values at t
        (a copy; x itself when nothing is prescribed)."""
        if not self.prescribed:
            return np.asarray(x, float)
        x = np.array(x, float)
        ang, rate, _ = self._prescribed_values(t)
        qi = [self.prescribed[j][0] for j in self._pidx]
        x[qi] = ang
        x[self.nq + self._pidx] = rate
        return x

    def reaction(self, t, x, u) -> np.ndarray:
        """Generalized forces λ the prescribed-motion drive applies at the prescribed velocities,
        on top of the inputs (hinge torques [N m], order of the sorted prescribed indices):
        λ = (M v̇ + h + K q_e − Q* u) at those rows, with v̇ from :meth:`vdot`."""
        x = self.impose(t, x)
        q, v = x[:self.nq], x[self.nq:]
        frames = self.frames(q, v)
        M, h = self.mass_and_h(q, v, frames)
        rhs = self.input_matrix(q, frames) @ np.asarray(u, float) - h - self.stiffness_force(q)
        vd = self._solve_vdot(M, rhs, t)
        return (M @ vd - rhs)[self._pidx]

    def derivatives(self, t, x, u) -> np.ndarray:
        """ẋ = [q̇, v̇] for x = [q, v] (prescribed angles and rates taken from their profiles at
        t, so q̇ and v̇ there are the profile's rate and acceleration)."""
        x = np.asarray(x, float)
        if self.prescribed:
            x = self.impose(t, x)
        if self._kernel is not None and not self.prescribed:
            xd = self._kernel.derivatives(x, np.asarray(u, float))
            if xd is not None:
                return xd
        q, v = x[:self.nq], x[self.nq:]
        out = np.empty(self.nx)
        out[:self.nq] = self.qdot(q, v, t)
        out[self.nq:] = self.vdot(q, v, u, t)
        return out

    def x0(self):
        return np.concatenate([self.q0, self.v0])

    def jacobian(self, t, x, u) -> np.ndarray:
        """Approximate ∂ẋ/∂x for implicit integrators: the linear, stiff part
        [[0, B(q)], [−M⁻¹ K, 0]] (elastic stiffness through the mass matrix; velocity-product,
        geometric and input terms left out). Radau/BDF only use it in their Newton iteration,
        so accuracy is still set by their error control; it removes the nx finite-difference
        evaluations per Jacobian, which Timoshenko bars (shear modes ~1e5 rad/s) need often."""
        x = np.asarray(x, float)
        q = x[:self.nq]
        nq, nv = self.nq, self.nv
        J = np.zeros((self.nx, self.nx))
        for j in range(nv):                              # B(q): q̇ is linear in v
            e = np.zeros(nv)
            e[j] = 1.0
            J[:nq, nq + j] = self.qdot(q, e, t)
        M = self.mass_matrix(q)
        fr = self._free
        Kq = np.zeros((nv, nq))
        for i, s in self.ev.items():
            Kq[s, self.eq[i]] = self._Kv[s, s]
        A = np.zeros((nv, nq))
        A[fr] = -np.linalg.solve(M[np.ix_(fr, fr)], Kq[fr])
        J[nq:, :nq] = A
        return J

    # ------------------------------------------------------------------------------------
    # diagnostics
    # ------------------------------------------------------------------------------------
    def energy(self, q, v) -> float:
        """Kinetic plus strain energy ½vᵀMv + ½q_eᵀKq_e [J]."""
        M = self.mass_matrix(q)
        ke = 0.5 * float(v @ M @ v)
        pe = 0.0
        for i, s in self.ev.items():
            qe = q[self.eq[i]]
            pe += 0.5 * float(qe @ self._Kv[s, s] @ qe)
        return ke + pe

    def momentum(self, q, v):
        """Linear momentum p (3, inertial) [kg m/s] and angular momentum H about the inertial
        origin (3, inertial) [kg m²/s], from the virtual points (exact)."""
        q = np.asarray(q, float)
        v = np.asarray(v, float)
        frames = self.frames(q)
        return self._momentum(q, v, frames, self._virtual(q, None, frames)[:, :self.nv])

    def _momentum(self, q, v, frames, C):
        p = np.zeros(3)
        H = np.zeros(3)
        wv = (C @ v).reshape(-1, 3)
        start = 0
        for i, fr in enumerate(frames):
            L0, R0, Pe = self._pts[i]
            P = len(L0)
            wk = wv[start:start + P]
            start += P
            rho = self._rho(i, q)
            pb = fr["R"] @ (L0 @ wk)
            p += pb
            H += _cross(fr["O"], pb) + fr["R"] @ np.sum(_cross(rho, wk), axis=0)
        return p, H

    def end_effector(self, q, v=None):
        """End-effector point position (inertial), rotation matrix (last body -> inertial) and,
        with v, its linear and angular velocity (inertial)."""
        q = np.asarray(q, float)
        frames = self.frames(q)
        fr = frames[-1]
        pe = np.asarray(self.chain.ee_point, float)
        pos = fr["O"] + fr["R"] @ pe
        if v is None:
            return pos, fr["R"]
        J = self.ee_jacobian(q, frames)
        tw = J @ v
        return pos, fr["R"], tw[:3], tw[3:]

    def ee_kinematics(self, q, v):
        """End-effector point position p (3), rotation R (3 × 3), Jacobian J (6 × nv: linear
        then angular velocity, inertial) and velocity-product accelerations a (6: point,
        angular) at v̇ = 0, inertial: ṗ = J[:3] v, p̈ = J[:3] v̇ + a[:3] (and the same for the
        angular velocity). The last body must be rigid.

        Parameters
        ----------
        q : array_like (nq,)
            Coordinates.
        v : array_like (nv,)
            Quasi-velocities.

        Returns
        -------
        p, R, J, a : numpy.ndarray
            (3,) m, (3, 3), (6, nv), (6,) m/s² and rad/s².
        """
        q = np.asarray(q, float)
        v = np.asarray(v, float)
        if self._kernel is not None and (self.nb - 1) not in self.flex:
            return self._kernel.ee_kinematics(q, v)
        frames = self.frames(q, v)
        fr = frames[-1]
        R = fr["R"]
        r = R @ np.asarray(self.chain.ee_point, float)
        J = self.ee_jacobian(q, frames)
        W = fr["W"]
        a_p = fr["aO"] + np.cross(fr["alpha"], r) + np.cross(W, np.cross(W, r))
        return fr["O"] + r, R, J, np.concatenate([a_p, fr["alpha"]])

    def ee_jacobian(self, q, frames=None) -> np.ndarray:
        """6 × nv Jacobian of the end-effector point velocity and angular velocity (inertial)."""
        if frames is None:
            frames = self.frames(q)
        fr = frames[-1]
        r = fr["R"] @ np.asarray(self.chain.ee_point, float)
        J = np.empty((6, self.nv))
        J[:3] = fr["JO"] - _skew_cols(r, fr["JW"])
        J[3:] = fr["JW"]
        last = len(frames) - 1
        if last in self.flex:                           # end-effector at a flexible tip
            raise InvalidParameter("bodies[-1]", self.chain.bodies[-1].name, "the last body must be rigid")
        return J

    def shortening(self, q) -> np.ndarray:
        """Axial tip shortening a = u_x(ℓ) = −½ q_eᵀ S(ℓ) q_e of every flexible body [m]
        (≤ 0; zero for bodies without foreshortening)."""
        out = []
        for i in self._tip:
            Ht = self._tipH.get(i)
            if Ht is None:
                out.append(0.0)
            else:
                qe = q[self.eq[i]]
                out.append(0.5 * float(qe @ Ht @ qe))
        return np.array(out)

    def tip_deflections(self, q) -> np.ndarray:
        """(u_y(ℓ), u_z(ℓ), ψ_x(ℓ)) of every flexible body, in its body axes (rows)."""
        rows = []
        for i, Ft in self._tip.items():
            qe = q[self.eq[i]]
            rows.append([Ft[0] @ qe, Ft[1] @ qe, Ft[2] @ qe])
        return np.array(rows).reshape(-1, 3)

    def body_points(self, q, frames=None) -> np.ndarray:
        """Inertial points for drawing (n × 3): each body's origin; STATIONS points along each
        flexible centre line; for rigid bodies their origin and centroid; the end-effector point."""
        q = np.asarray(q, float)
        if frames is None:
            frames = self.frames(q)
        pts = []
        for i, fr in enumerate(frames):
            b = self.chain.bodies[i]
            if i in self.flex:
                xs = np.linspace(0.0, b.length, STATIONS)
                F = self._station_fields.get(i)
                if F is None:
                    F = self._station_fields[i] = self.flex[i].fields(xs)
                qe = q[self.eq[i]]
                loc = np.stack([xs, F[:, 0] @ qe, F[:, 1] @ qe], axis=1)
                if i in self._stiff:
                    Sst = self._station_fields.get(("S", i))
                    if Sst is None:
                        Sst = self._station_fields[("S", i)] = self.flex[i].shortening(xs)
                    loc[:, 0] -= 0.5 * ((Sst @ qe) @ qe)
                pts.append(fr["O"] + loc @ fr["R"].T)
            else:
                pts.append(np.array([fr["O"], fr["O"] + fr["R"] @ np.asarray(b.com, float)]))
        last = frames[-1]
        pts.append((last["O"] + last["R"] @ np.asarray(self.chain.ee_point, float))[None])
        return np.concatenate(pts)

    @property
    def n_body_points(self) -> int:
        return sum(STATIONS if i in self.flex else 2 for i in range(self.nb)) + 1

    def outputs(self, t, x, u) -> dict:
        """Every plant output for state x and held input u.

        One kinematic recursion and one virtual-point assembly serve all of them (v̇, the
        end-effector pose and twist, momentum, energy, drawing points): the same values as
        :meth:`vdot`, :meth:`end_effector`, :meth:`momentum`, :meth:`energy` and
        :meth:`body_points` called one by one, at about a third of their cost."""
        x = np.asarray(x, float)
        if self.prescribed:
            x = self.impose(t, x)
        if self._kernel is not None:
            out = self._kernel.outputs(x, np.asarray(u, float))
            if out is not None:
                return out
        q, v = x[:self.nq], x[self.nq:]
        frames = self.frames(q, v)
        B = self._virtual(q, v, frames)
        nv = self.nv
        Mh = B[:, :nv].T @ B
        M, h = Mh[:, :nv], Mh[:, nv]
        rhs = self.input_matrix(q, frames) @ np.asarray(u, float) - h - self.stiffness_force(q)
        vd = self._solve_vdot(M, rhs, t)
        fr = frames[-1]
        pe = np.asarray(self.chain.ee_point, float)
        pos = fr["O"] + fr["R"] @ pe
        tw = self.ee_jacobian(q, frames) @ v
        p, H = self._momentum(q, v, frames, B[:, :nv])
        pe_el = 0.0
        for i, sl in self.ev.items():
            qe = q[self.eq[i]]
            pe_el += 0.5 * float(qe @ self._Kv[sl, sl] @ qe)
        out = {"q": q.copy(), "v": v.copy(), "vdot": vd, "ee_pos": pos, "ee_R": fr["R"], "ee_vel": tw[:3],
               "ee_omega": tw[3:], "tip": self.tip_deflections(q), "body_points": self.body_points(q, frames),
               "energy": 0.5 * float(v @ M @ v) + pe_el, "p": p, "H": H}
        if self._stiff:
            out["shortening"] = self.shortening(q)
        if self.prescribed:
            out["reaction"] = (M @ vd - rhs)[self._pidx]
        return out

    def _signature(self) -> str:
        ch = self.chain
        d = {"chain": repr(ch), "core": __version__, "locked": self.locked}
        stiff = [ch.bodies[i].name for i in sorted(self._stiff)]
        if stiff:                              # only when on: the paper-model signatures stay as they were
            d["stiffening"] = stiff
        if self.prescribed:
            d["prescribed"] = [self.velocity_names[j] for j in self._pidx]
        blob = json.dumps(d, sort_keys=True)
        digest = hashlib.sha256(blob.encode()).hexdigest()[:12]
        sig = f"flexrobot3d/{__version__} chain={ch.name} attitude={ch.attitude} nq={self.nq} nv={self.nv} params={digest}"
        if stiff:
            sig += " stiffening=foreshortening"
        return sig


#: −ρ̃ entries (flattened 3×3 index, source component, sign): −ρ̃ = [[0, ρz, −ρy], [−ρz, 0, ρx], [ρy, −ρx, 0]]
_SKEW_IDX = np.array([1, 2, 3, 5, 6, 7])
_SKEW_SRC = np.array([2, 1, 2, 0, 1, 0])
_SKEW_SGN = np.array([1.0, -1.0, -1.0, 1.0, 1.0, -1.0])


def _skew(a):
    # Python floats: indexing numpy scalars one by one costs 3x more (same IEEE arithmetic)
    a0, a1, a2 = a.tolist() if isinstance(a, np.ndarray) else a
    return np.array(((0.0, -a2, a1), (a2, 0.0, -a0), (-a1, a0, 0.0)))


def _c3(a, b):
    """a × b for two 3-vectors (ndarrays), in Python floats (3x cheaper, bit-identical)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


def _cross(a, b):
    """a × b for 3-vectors, or row-wise for (…, 3) arrays (faster than np.cross)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(np.shape(a), np.shape(b)))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def _skew_cols(r, J):
    """r × J (column-wise cross product) for r (3,) and J (3, n)."""
    return _skew(r) @ J
