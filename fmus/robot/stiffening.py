"""Foreshortening (second-order axial shortening) of the planar arms: geometric stiffening.

The paper's arms (paper 1, Eqs. 6–9; paper 2, Eqs. 4–12) move a material point of arm k at
x to r(x) = [x, u(x)] in the arm's floating (root-tangent) frame, u = Φᵀη. That is linear in
η and misses the motion-induced ("geometric", centrifugal) stiffening of a rotating beam.
With ``stiffening="foreshortening"`` the arm is inextensible to second order: its centre
line keeps its length, so every point is drawn back along the root tangent by

    a(x) = −½ ∫₀ˣ (∂u/∂ξ)² dξ = −½ ηᵀ D(x) η,        D(x) = ∫₀ˣ Φ′(ξ) Φ′(ξ)ᵀ dξ,

and r(x) = [x + a(x), u(x)]. This is the kinematics of Kane, Ryan & Banerjee (1987),
"Dynamics of a cantilever beam attached to a moving base", J. Guidance 10(2), 139–151
(their "stretch" variable with the inextensible limit), written in modal form as in
Banerjee & Dickens (1990), "Dynamics of an arbitrary flexible body in large rotation and
translation", J. Guidance 13(2), 221–227: the strain energy stays the linear bending energy
½ηᵀKη (paper 1, Eq. 16; paper 2, Eq. 15), and the geometric stiffness comes out of the
inertia terms, through the quadratic kinematics. Nothing else changes: the frames, the
joint angles (the tip slope atan(u′/(1 + a′)) = u′ + O(u′³)) and the actuator forces.

Exact quadrature (extension of the Gram factorization of :mod:`flexrobot.robot.model`)
----------------------------------------------------------------------------------------
The body-frame velocity of a point, w(x) = R(θ)ᵀv_O + θ̇ S r(x) + ṙ_e(x), ṙ_e = [ȧ, u̇],
and the velocity-product acceleration

    α(x) = R(θ)ᵀ a_O^vp + [−θ̇²(x + a) − 2θ̇u̇ − η̇ᵀD(x)η̇,  −θ̇²u + 2θ̇ȧ]

stay *linear in a fixed set of functions of x*, once the P = n(n+1)/2 functions
D_p(x) = D_ij(x), i ≤ j, are added to f = (1, x, Φ₁ … Φₙ): with the pair weights
w_p = 1 (i = j) or 2 (i < j),

    a(x) = Σ_p D_p(x) c_p,   c_p = −½ w_p η_i η_j,
    ȧ(x) = Σ_p D_p(x) ċ_p,   ċ_p = −½ w_p (η̇_i η_j + η_i η̇_j),
    η̇ᵀD(x)η̇ = Σ_p D_p(x) e_p,   e_p = w_p η̇_i η̇_j.

So the Jacobian of a point is J(x) = Σ_a f_a(x) B_a(q) with the paper's B_a and, for f = D_p,

    B_p = [∂ċ_p/∂η̇ ; c_p e_θᵀ]       (x row: −½ w_p (η_j e_iᵀ + η_i e_jᵀ) in the η columns),

and the velocity-product coefficient α_p = [−θ̇² c_p − e_p, 2θ̇ ċ_p]. With the extended Gram
matrix G = ∫ρ f fᵀ dx = L Lᵀ, M = CᵀC and h = Cᵀγ stay *exact* (no quadrature error in M or h
beyond the round-off of G itself, which is formed once by nested Gauss–Legendre quadrature:
D(x) at every outer node by an inner rule on [0, x], both of :data:`N_QUAD_OUTER` and
:data:`N_QUAD_INNER` points, relative error < 1e-14 for the 5-function bases). In the
virtual-point form each point c carries a symmetric n × n matrix Y_c = Σ_p L_pc E_p (the
pairs' share of the factor), and its terms are a_c = −½ηᵀY_cη, ȧ_c = −ηᵀY_cη̇,
x-row Jacobian −(Y_cη)ᵀ, γ_c += [−θ̇² a_c − η̇ᵀY_cη̇, 2θ̇ ȧ_c] (:meth:`Foreshortening.virtual_terms`).

The functions D_p are nearly dependent on the others: the extended Gram matrix of a
5-function arm (22 × 22) has ~9 eigenvalues below 1e-14 of its largest. Those directions
are dropped from the factor (:data:`GRAM_RTOL`; their share of M is below 1e-14 of M), which
leaves 13 virtual points per arm instead of the paper's 7.

The next body's origin moves with the tip: o_k = [L + a(L), u(L)] in arm k's axes, so the
positions of joints 2 and 3 and the end-effector pose include the shortening.
"""

from __future__ import annotations

import numpy as np

from .shapes import Basis, gauss_legendre

#: Gauss–Legendre points of the outer (along the arm) and inner (∫₀ˣ) rules for D(x)
N_QUAD_OUTER = 96
N_QUAD_INNER = 64

STIFFENING = ("none", "foreshortening")

#: eigenvalues of the extended Gram matrix below GRAM_RTOL × the largest are dropped
GRAM_RTOL = 1e-14


def shortening_matrix(basis: Basis, x) -> np.ndarray:
    """D(x) = ∫₀ˣ Φ′ Φ′ᵀ dξ at the positions ``x`` (any shape) [1/m for normalized bases].

    Parameters
    ----------
    basis : Basis
        The arm's shape functions.
    x : array_like
        Positions along the arm [m], 0 ≤ x ≤ L.

    Returns
    -------
    ndarray, shape x.shape + (n, n)
    """
    x = np.asarray(x, float)
    xg, wg = gauss_legendre(N_QUAD_INNER)
    s = 0.5 * (xg + 1.0)                                   # nodes on [0, 1]
    xi = x[..., None] * s                                  # (…, Q)
    d1 = basis.eval(xi, 1)                                 # (…, Q, n)
    w = 0.5 * wg * x[..., None]                            # (…, Q)
    return np.einsum("...q,...qi,...qj->...ij", w, d1, d1)


class Foreshortening:
    """Constants of the foreshortening terms of one arm (basis, mass per length ρ).

    Attributes
    ----------
    n : int
        Number of shape functions.
    iu, ju : ndarray (P,)
        The pairs i ≤ j; ``wp`` their weights (1 or 2).
    gram : ndarray (2 + n + P, 2 + n + P)
        ∫ρ f fᵀ dx over f = (1, x, Φ, D_p) [kg times the functions' units].
    DL : ndarray (n, n)
        D(L), so that the tip shortening is a(L) = −½ ηᵀ D(L) η.
    """

    def __init__(self, basis: Basis, rho: float, gram_linear: np.ndarray):
        n = basis.n
        self.n = n
        self.iu, self.ju = np.triu_indices(n)
        self.wp = np.where(self.iu == self.ju, 1.0, 2.0)
        self.P = len(self.iu)
        L = basis.L
        xg, wg = gauss_legendre(N_QUAD_OUTER)
        x = 0.5 * L * (xg + 1.0)
        w = 0.5 * L * wg * rho
        phi = basis.eval(x)                                   # (Q, n)
        Dp = shortening_matrix(basis, x)[:, self.iu, self.ju]  # (Q, P)
        f = np.concatenate([np.ones((len(x), 1)), x[:, None], phi, Dp], axis=1)
        G = (f.T * w) @ f
        # the paper's block exactly as the linear model has it (bit-identical M at η = 0)
        G[:n + 2, :n + 2] = gram_linear
        self.gram = G
        self.DL = shortening_matrix(basis, L)

    def set_factor(self, LD: np.ndarray) -> None:
        """Take the D_p rows ``LD`` (P × nb) of the arm's Gram factor L (G = L Lᵀ) and form
        the symmetric matrix of every virtual point c, Y_c = Σ_p L_pc (E_ij + E_ji)/(1 + δ_ij):
        its share of the shortening is −½ηᵀY_cη (the virtual-point form of
        a(x) = −½ηᵀD(x)η)."""
        n, nb = self.n, LD.shape[1]
        Y = np.zeros((nb, n, n))
        Y[:, self.iu, self.ju] = LD.T
        Y[:, self.ju, self.iu] = LD.T
        self.Y = Y

    def virtual_terms(self, eta, theta_dot=None, etad=None):
        """The f = D_p terms of the arm's virtual points (the x rows and y rows of B_p, and of
        the velocity-product accelerations α_p, summed with the factor L):

        * ``Jx`` (nb × n): x-row entries in the arm's elastic columns, ∂ȧ_c/∂η̇ = −Y_c η;
        * ``Jy`` (nb,): y-row entries in the arm's θ column, a_c = −½ ηᵀY_cη;
        * with ``theta_dot`` and ``etad``: ``gx`` = −θ̇² a_c − η̇ᵀY_cη̇ and
          ``gy`` = 2θ̇ ȧ_c, ȧ_c = −ηᵀY_cη̇ (nb,).
        """
        Yeta = self.Y @ eta                                    # (nb, n)
        Jx = -Yeta
        a = -0.5 * (Yeta @ eta)
        if etad is None:
            return Jx, a
        ad = -(Yeta @ etad)
        gx = -theta_dot * theta_dot * a - (self.Y @ etad) @ etad
        gy = 2.0 * theta_dot * ad
        return Jx, a, gx, gy

    def coefficients(self, eta):
        """c_p of the expansion a(x) = Σ_p D_p(x) c_p, c_p = −½ w_p η_i η_j."""
        return -0.5 * self.wp * eta[self.iu] * eta[self.ju]

    def tip(self, eta, etad=None):
        """Tip shortening a(L) = −½ηᵀD(L)η [m], its gradient −D(L)η and, with ``etad``, its
        rate ȧ(L) = −ηᵀD(L)η̇ and the velocity-product part −η̇ᵀD(L)η̇ of ä(L)."""
        Deta = self.DL @ eta
        aL = -0.5 * float(eta @ Deta)
        if etad is None:
            return aL, -Deta
        return aL, -Deta, -float(Deta @ etad), -float(etad @ self.DL @ etad)
