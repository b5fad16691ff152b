"""Shape functions of the flexible arms (Rayleigh–Ritz admissible functions).

Both papers expand the elastic displacement of arm i as u_i(x, t) = Φ_i(x)ᵀ η_i(t)
(paper 1, Eq. 9; paper 2, Eq. 12) with functions of the form (paper 1 §8; paper 2, Eq. 13)

    φ_k(ξ) = c [cosh λ_k ξ − cos λ_k ξ − σ_k (sinh λ_k ξ − sin λ_k ξ)],   ξ = x / L,

where c = 1/√L when the basis is *normalized* (paper 1 §8) and c = 1 otherwise (paper 2,
Eq. 13). (λ_k, σ_k) are the roots and coefficients of the clamped-free (CF) beam,
cos λ cosh λ = −1, σ = (cosh λ + cos λ)/(sinh λ + sin λ), or of the clamped-clamped (CC)
beam, cos λ cosh λ = 1, σ = (cosh λ − cos λ)/(sinh λ − sin λ).

The roots are computed to machine precision (Table 1 of paper 1 gives four digits, which is
not enough for λ ≥ 11 because σ multiplies sinh λ ≈ 3·10⁴; SEED-ERRATA.md). Evaluation uses
the exponentially stable form

    cosh z − σ sinh z = ½(1 − σ) eᶻ + ½(1 + σ) e⁻ᶻ,

with 1 − σ computed without cancellation.

Families (selectable by name)
-----------------------------
``clamped-free``
    CF1, CF2, …, CFn (paper 1, Table 1).
``quasi-comparison``
    Paper 1's text: "two clamped-free and three clamped-clamped" for n = 5, i.e. CF1, CF2,
    CC1, CC2, CC3. For other n: the first n_cf = max(1, round(2n/5)) CF functions followed by
    the first n − n_cf CC functions (n = 1: CF1; 2: CF1 CC1; 3: CF1 CC1 CC2;
    4: CF1 CF2 CC1 CC2; 10: CF1…CF4 CC1…CC6).
``interleaved``
    Paper 2, Eq. 13, read as alternation of the families: k odd → CF_{(k+1)/2},
    k even → CC_{k/2}: CF1, CC1, CF2, CC2, CF3, …
``eq13-literal``
    Paper 2, Eq. 13 read literally (λ_k is the k-th root of its family): CF1, CC2, CF3, CC4,
    CF5, … Offered to document the seed's ambiguity (SEED-ERRATA.md); CC2 and CF3 are then
    nearly identical (7.8532 against 7.8548).

Because CF_{k+1} ≈ CC_k in the beam's interior, mixed bases grow ill-conditioned with n. The
condition number of the modal mass matrix ∫ρΦΦᵀdx is reported by :func:`make_basis`, which
refuses a numerically singular basis (condition number above :data:`MAX_CONDITION`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from flexrobot.errors import InvalidParameter

FAMILIES = ("clamped-free", "quasi-comparison", "interleaved", "eq13-literal")

#: a basis whose modal mass matrix has a larger condition number is refused as singular
MAX_CONDITION = 1e12

#: FMI unit of an elastic coordinate of a *normalized* basis (paper 1 §8): with
#: φ_k(x) = L^(-1/2) g_k(x/L), g_k dimensionless, φ_k is in m^(-1/2), so η_k in the deflection
#: u = Σ φ_k η_k [m] is in m^(3/2). An unnormalized basis (c = 1, paper 2 Eq. 13) is
#: dimensionless and its coordinates are in m. FMI 2.0 ``BaseUnit`` exponents are integers:
#: this unit is declared without a BaseUnit.
ELASTIC_UNIT_NORMALIZED = "m3/2"

#: Gauss–Legendre points used for the modal integrals (exact to ~1e-15 for n ≤ 12 per family)
N_QUAD = 96


def _stable_one_minus_sigma(lam: float, kind: str) -> float:
    """1 − σ without cancellation (σ → 1 exponentially fast with λ)."""
    em = math.exp(-lam)
    if kind == "CF":  # 1 − σ = (sinh + sin − cosh − cos)/(sinh + sin) = (−e^{−λ} + sin − cos)/(sinh + sin)
        return (-em + math.sin(lam) - math.cos(lam)) / (math.sinh(lam) + math.sin(lam))
    # CC: 1 − σ = (sinh − sin − cosh + cos)/(sinh − sin) = (−e^{−λ} − sin + cos)/(sinh − sin)
    return (-em - math.sin(lam) + math.cos(lam)) / (math.sinh(lam) - math.sin(lam))


def beam_root(kind: str, k: int) -> tuple[float, float]:
    """k-th root λ_k (k ≥ 1) and coefficient σ_k of the clamped-free (``"CF"``) or
    clamped-clamped (``"CC"``) Euler–Bernoulli beam, to machine precision.

    CF: cos λ cosh λ = −1, written cos λ + sech λ = 0 (roots near (2k − 1)π/2).
    CC: cos λ cosh λ = +1, written cos λ − sech λ = 0 (roots near (2k + 1)π/2).
    """
    if k < 1:
        raise InvalidParameter("k", k, "root index must be >= 1")
    if kind == "CF":
        guess, sgn = (2 * k - 1) * math.pi / 2, 1.0
    elif kind == "CC":
        guess, sgn = (2 * k + 1) * math.pi / 2, -1.0
    else:
        raise InvalidParameter("kind", kind, "must be 'CF' or 'CC'")
    lam = _frequency_root(sgn, guess - math.pi / 4, guess + math.pi / 4)
    sigma = 1.0 - _stable_one_minus_sigma(lam, kind)
    return lam, sigma


def _frequency_root(sgn: float, lo: float, hi: float) -> float:
    """The root of f(λ) = cos λ + sgn sech λ in [lo, hi], where f changes sign once.

    Newton's iteration from the bracket's middle (f' = −sin λ − sgn sech λ tanh λ; |f'| ≈ 1
    at the root), kept inside the shrinking bracket by a bisection step whenever a Newton step
    would leave it, until a step no longer lowers |f| (quadratic convergence: 4 to 7 steps).
    Written out here rather than calling ``scipy.optimize.brentq``: importing scipy.optimize
    costs 0.14 s of CPU in every process that builds a model (every FMU host); the roots are
    within 1 ulp of brentq's and of the double that minimizes |f| (``tests/unit/test_shapes.py``).
    """
    f = lambda lam: math.cos(lam) + sgn / math.cosh(lam)  # noqa: E731
    flo = f(lo)
    if flo * f(hi) > 0.0:
        raise ArithmeticError(f"beam frequency equation: no sign change in [{lo}, {hi}]")
    lam = 0.5 * (lo + hi)
    for _ in range(100):
        fl = f(lam)
        if fl == 0.0:
            return lam
        if (fl < 0.0) == (flo < 0.0):
            lo, flo = lam, fl
        else:
            hi = lam
        d = -math.sin(lam) - sgn * math.tanh(lam) / math.cosh(lam)
        new = lam - fl / d if d != 0.0 else lo - 1.0
        if not lo < new < hi:
            new = 0.5 * (lo + hi)
        if new == lam or (abs(new - lam) <= 2.0 * math.ulp(lam) and abs(f(new)) >= abs(fl)):
            return lam if abs(fl) <= abs(f(new)) else new     # converged: the smaller |f|
        lam = new
    raise ArithmeticError(f"beam frequency equation: no convergence in [{lo}, {hi}]")


def family_members(family: str, n: int) -> list[tuple[str, int]]:
    """The (kind, index) list of the n functions of a family, e.g. ``[("CF", 1), ("CC", 1)]``."""
    if family not in FAMILIES:
        raise InvalidParameter("family", family, f"unknown shape-function family; choose from {FAMILIES}")
    if n < 0:
        raise InvalidParameter("modes", n, "number of shape functions must be >= 0")
    if family == "clamped-free":
        return [("CF", k) for k in range(1, n + 1)]
    if family == "quasi-comparison":
        n_cf = max(1, round(2 * n / 5)) if n else 0
        return [("CF", k) for k in range(1, n_cf + 1)] + [("CC", k) for k in range(1, n - n_cf + 1)]
    if family == "interleaved":
        return [("CF", (k + 1) // 2) if k % 2 else ("CC", k // 2) for k in range(1, n + 1)]
    # eq13-literal: λ_k is the k-th root of its own family
    return [("CF", k) if k % 2 else ("CC", k) for k in range(1, n + 1)]


@dataclass(frozen=True)
class Basis:
    """A set of n shape functions on a beam of length ``L`` (SI units).

    Attributes
    ----------
    names : tuple of str        e.g. ("CF1", "CF2", "CC1", ...)
    lam, sigma : ndarray (n,)   roots and coefficients
    one_minus_sigma : ndarray   1 − σ, computed without cancellation
    L : float                   beam length [m]
    scale : float               1/√L if normalized else 1
    """

    family: str
    names: tuple
    lam: np.ndarray
    sigma: np.ndarray
    one_minus_sigma: np.ndarray
    L: float
    normalized: bool
    scale: float = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "scale", 1.0 / math.sqrt(self.L) if self.normalized else 1.0)

    @property
    def n(self) -> int:
        return len(self.names)

    def eval(self, x, deriv: int = 0) -> np.ndarray:
        """d^deriv Φ/dx^deriv at positions ``x`` (any shape): returns shape x.shape + (n,)."""
        x = np.asarray(x, dtype=float)
        if self.n == 0:
            return np.zeros(x.shape + (0,))
        z = x[..., None] / self.L * self.lam  # λ ξ
        # ½(1−σ)e^{z} formed as ½[(1−σ)e^{λ}]·e^{z−λ}; (1−σ)e^{λ} is O(1), so nothing overflows
        ep = 0.5 * (self.one_minus_sigma * np.exp(self.lam)) * np.exp(z - self.lam)
        em = 0.5 * (1.0 + self.sigma) * np.exp(-z)
        c, s = np.cos(z), np.sin(z)
        sg = self.sigma
        if deriv == 0:
            v = ep + em - c + sg * s
        elif deriv == 1:
            v = ep - em + s + sg * c
        elif deriv == 2:
            v = ep + em + c - sg * s
        elif deriv == 3:
            v = ep - em - s - sg * c
        else:
            raise InvalidParameter("deriv", deriv, "derivative order must be 0..3")
        return v * (self.scale * (self.lam / self.L) ** deriv)


def make_basis(family: str, n: int, L: float, normalized: bool) -> Basis:
    """Build the n-function basis of ``family`` on a beam of length L."""
    if not (L > 0 and math.isfinite(L)):
        raise InvalidParameter("L", L, "beam length must be positive and finite")
    members = family_members(family, n)
    roots = [beam_root(kind, k) for kind, k in members]
    lam = np.array([r[0] for r in roots])
    sig = np.array([r[1] for r in roots])
    oms = np.array([_stable_one_minus_sigma(r[0], kind) for r, (kind, _) in zip(roots, members)])
    return Basis(family, tuple(f"{kind}{k}" for kind, k in members), lam, sig, oms, float(L), bool(normalized))


@dataclass(frozen=True)
class ModalIntegrals:
    """Integrals of a uniform beam (mass per length ρ, stiffness EI) over a basis.

    m = ∫ρ dx, S = ∫ρx dx, I = ∫ρx² dx, phibar = ∫ρΦ dx, phibar_x = ∫ρxΦ dx (paper 2, A.6:
    the x-weighted integral needed by m47 and m58), Lam = ∫ρΦΦᵀdx, K = ∫EI Φ''Φ''ᵀ dx
    (paper 1, Eq. 18; paper 2, Eq. 17), phi_L = Φ(L), dphi_L = Φ'(L), and ``gram`` the
    matrix ∫ρ f fᵀ dx of the functions f = (1, x, Φ₁ … Φₙ) that carry the kinetic energy.
    ``condition`` is the condition number of Lam.
    """

    m: float
    S: float
    I: float
    phibar: np.ndarray
    phibar_x: np.ndarray
    Lam: np.ndarray
    K: np.ndarray
    phi_L: np.ndarray
    dphi_L: np.ndarray
    gram: np.ndarray
    condition: float


@functools.lru_cache(maxsize=None)
def gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights of the n-point Gauss–Legendre rule on [−1, 1]: ``numpy``'s
    ``leggauss``, computed once per n and returned read-only (a 96-point rule costs about 2 ms:
    an eigenvalue problem and a polynomial refinement; a scene's models asked for it about a
    hundred times each run).

    Parameters
    ----------
    n : int
        Number of points.

    Returns
    -------
    x, w : numpy.ndarray (n,)
        Nodes and weights (not writeable).
    """
    x, w = np.polynomial.legendre.leggauss(n)
    x.flags.writeable = False
    w.flags.writeable = False
    return x, w


def modal_integrals(basis: Basis, rho: float, EI: float, where: str = "arm") -> ModalIntegrals:
    """Gauss–Legendre evaluation of the modal integrals of a uniform beam."""
    L = basis.L
    xg, wg = gauss_legendre(N_QUAD)
    x = 0.5 * L * (xg + 1.0)
    w = 0.5 * L * wg
    phi = basis.eval(x)            # (Q, n)
    d2 = basis.eval(x, 2)
    m = rho * L
    S = rho * L**2 / 2
    I = rho * L**3 / 3
    phibar = rho * (w @ phi)
    phibar_x = rho * ((w * x) @ phi)
    Lam = rho * (phi.T * w) @ phi
    K = EI * (d2.T * w) @ d2
    n = basis.n
    gram = np.empty((n + 2, n + 2))
    gram[0, 0], gram[0, 1], gram[1, 1] = m, S, I
    gram[1, 0] = S
    gram[0, 2:] = gram[2:, 0] = phibar
    gram[1, 2:] = gram[2:, 1] = phibar_x
    gram[2:, 2:] = Lam
    cond = float(np.linalg.cond(Lam)) if n else 1.0
    if not math.isfinite(cond) or cond > MAX_CONDITION:
        raise InvalidParameter(f"{where}.modes", n,
                               f"the {basis.family} basis {basis.names} is numerically singular: "
                               f"condition number of its modal mass matrix is {cond:.3g} > {MAX_CONDITION:.0e}")
    return ModalIntegrals(m, S, I, phibar, phibar_x, Lam, K, basis.eval(L), basis.eval(L, 1), gram, cond)
