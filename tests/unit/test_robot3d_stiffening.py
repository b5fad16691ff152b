"""Geometric stiffening (stiffening="foreshortening") and prescribed motion in the 3-D chain
(flexrobot.robot3d): the default stays the paper's model bit for bit; Southwell's spin
stiffening of a spinning cantilever, with a tolerance derived from Temple's inequality; the
spin-up of Kane, Ryan & Banerjee (1987) stays bounded with the option and diverges without it;
free flight with the option on conserves energy and momentum; the prescribed-motion reaction."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import os
import subprocess

import numpy as np
import pytest
from scipy.optimize import brentq

from flexrobot.errors import InvalidParameter
from flexrobot.robot3d.model import ChainModel
from flexrobot.robot3d.prescribed import ConstantRate
from flexrobot.robot3d.presets import preset3d
from flexrobot.robot3d.spec import Chain3D, FlexibleBody3D, Hinge3D, RigidBody3D

BASE_LOCK = ["Vx", "Vy", "Vz", "wx", "wy", "wz"]
#: the spin-up case (Kane, Ryan & Banerjee 1987)
L, MU, EI = 10.0, 1.2, 14000.0


def _spinner(stiffening, profile, n=5, nz=None, L=L, mu=MU, EI=EI):
    """A cantilever on a hub of zero radius: base locked, a "z" hinge at the base origin
    driven along ``profile``, Euler–Bernoulli beam (no rotatory inertia), clamped-free functions."""
    beam = FlexibleBody3D("beam", L, mu, EI, EI, modes_y=n, modes_z=n if nz is None else nz, family="clamped-free",
                          stiffening=stiffening)
    ch = Chain3D("spinner", (RigidBody3D("hub", 1.0, second_moments=(1.0, 1.0, 1.0)), beam), (Hinge3D("z"),))
    return ChainModel(ch, locked=BASE_LOCK, prescribed={"theta2_z_dot": profile})


# ------------------------------------------------------------------------------------------
# the default is the paper's model, bit for bit
# ------------------------------------------------------------------------------------------
BASE_COMMIT = "7534022"   # the branch point (main after the house): robot3d/model.py before the option


def _old_model_module():
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    try:
        src = subprocess.run(["git", "-C", root, "show", f"{BASE_COMMIT}:fmus/robot3d/model.py"],
                             capture_output=True, text=True, check=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        pytest.skip(f"git history with {BASE_COMMIT} not available: cannot load the model before the option")
    spec = importlib.util.spec_from_loader("flexrobot.robot3d._model_before_stiffening", loader=None)
    mod = importlib.util.module_from_spec(spec)
    mod.__package__ = "flexrobot.robot3d"
    exec(compile(src, f"{BASE_COMMIT}:fmus/robot3d/model.py", "exec"), mod.__dict__)
    return mod


@pytest.mark.parametrize("kw", [dict(name="chen1993", hinges="spatial", theory="timoshenko", torsion=1),
                                dict(name="lim1992")])
def test_default_is_bit_identical_to_the_model_before_the_option(kw):
    old = _old_model_module()
    ch = preset3d(**kw)
    # the numpy reference (the compiled kernel, flexrobot.kernel.chain3d, is tested against it in
    # test_kernel3d.py to its own tolerances, not bit for bit)
    mn, mo = ChainModel(ch, kernel="numpy"), old.ChainModel(ch)
    rng = np.random.default_rng(1)
    x = mn.x0() + 0.01 * rng.standard_normal(mn.nx)
    u = rng.standard_normal(mn.nu)
    assert np.array_equal(mn.derivatives(0.3, x, u), mo.derivatives(0.3, x, u))
    on, oo = mn.outputs(0.3, x, u), mo.outputs(0.3, x, u)
    assert set(on) == set(oo)
    for k in oo:
        assert np.array_equal(on[k], oo[k]), k
    assert mn.signature == mo.signature
    # the option on: a different signature that says so, a shortening output
    bodies = tuple(dataclasses.replace(b, stiffening="foreshortening") if isinstance(b, FlexibleBody3D) else b
                   for b in ch.bodies)
    ms = ChainModel(dataclasses.replace(ch, bodies=bodies))
    assert ms.signature != mn.signature and ms.signature.endswith("stiffening=foreshortening")
    sh = ms.outputs(0.3, x, u)["shortening"]
    assert sh.shape == (2,) and np.all(sh < 0)


def test_bad_options_are_refused():
    with pytest.raises(InvalidParameter, match="stiffening"):
        FlexibleBody3D("b", 1.0, 1.0, 1.0, 1.0, stiffening="yes")
    m = _spinner("none", ConstantRate(1.0), n=1)
    ch = m.chain
    with pytest.raises(InvalidParameter, match="hinge rates"):
        ChainModel(ch, prescribed={"wz": ConstantRate(1.0)})
    with pytest.raises(InvalidParameter, match="also locked"):
        ChainModel(ch, locked=["theta2_z_dot"], prescribed={"theta2_z_dot": ConstantRate(1.0)})
    with pytest.raises(InvalidParameter, match="callable"):
        ChainModel(ch, prescribed={"theta2_z_dot": 3.0})
    with pytest.raises(InvalidParameter, match="time"):
        m.vdot(m.q0, m.v0, np.zeros(m.nu))


# ------------------------------------------------------------------------------------------
# Southwell: ω² = ω₀² + κΩ² out of the plane of rotation, ω₀² + (κ − 1)Ω² in it
# ------------------------------------------------------------------------------------------
KAPPA = 1.193                     # Southwell coefficient, first cantilever mode, zero hub radius


def _cantilever_mode(n_quad=200):
    """First clamped-free mode φ(x) on [0, 1] (written here from the characteristic equation
    cos β cosh β = −1), with φ', φ'' at Gauss points: (x, w, φ, φ', φ'', β₁, β₂)."""
    f = lambda b: math.cos(b) * math.cosh(b) + 1.0
    b1, b2 = brentq(f, 1.5, 2.5, xtol=1e-15), brentq(f, 4.0, 5.5, xtol=1e-15)
    sig = (math.cosh(b1) + math.cos(b1)) / (math.sinh(b1) + math.sin(b1))
    xg, wg = np.polynomial.legendre.leggauss(n_quad)
    x, w = 0.5 * (xg + 1.0), 0.5 * wg
    bx = b1 * x
    phi = np.cosh(bx) - np.cos(bx) - sig * (np.sinh(bx) - np.sin(bx))
    d1 = b1 * (np.sinh(bx) + np.sin(bx) - sig * (np.cosh(bx) - np.cos(bx)))
    d2 = b1**2 * (np.cosh(bx) + np.cos(bx) - sig * (np.sinh(bx) + np.sin(bx)))
    return x, w, phi, d1, d2, b1, b2


def _temple_bounds():
    """For the uniform cantilever with centrifugal force N(x) = ρAΩ²(L² − x²)/2 (dimensionless,
    L = 1, ω₀ = 1): the operator A = A₀ + Ω²G, G φ = −(1/ρA)(N φ')'/Ω². With the non-rotating
    mode φ₁ as trial function (it meets every boundary condition of the rotating problem,
    N(L) = 0), Rayleigh's quotient is ρ = 1 + κ₁Ω², κ₁ = ∫(1 − x²)/2 φ'² / ∫φ², and Temple's
    inequality bounds the exact first eigenvalue: ρ − Ω⁴ε²/(λ₂ − ρ) ≤ ω² ≤ ρ, with
    ε² = ∫(Gφ)²/∫φ² − κ₁² and λ₂ ≥ (β₂/β₁)⁴ (stiffening only raises λ₂). A Ritz basis that
    contains φ₁ lies in the same interval (ω² ≤ ω²_Ritz ≤ ρ). Returns (κ₁, ε², λ₂)."""
    x, w, phi, d1, d2, b1, b2 = _cantilever_mode()
    m = w @ phi**2
    kappa = (w @ (0.5 * (1.0 - x**2) * d1**2)) / m
    g = x * d1 - 0.5 * (1.0 - x**2) * d2              # G φ₁ for L = 1
    eps2 = (w @ g**2) / m - kappa**2
    return kappa, eps2, (b2 / b1) ** 4


def _spin_frequencies(stiffening, Omega, n=5):
    """Frequencies of the model linearized about the steady spin q_e = 0, θ = Ωt (the body-axes
    equations are autonomous): central differences of ẋ in the free elastic states. Returns
    (in-plane u_y, out-of-plane u_z) first frequencies [rad/s]."""
    m = _spinner(stiffening, ConstantRate(Omega), n=n)
    x = m.impose(0.0, m.x0())
    u = np.zeros(m.nu)
    out = []
    for fld in ("uy", "uz"):
        s = m.flex[1].sl[fld]
        iq = np.arange(m.eq[1].start + s.start, m.eq[1].start + s.stop)
        iv = m.nq + np.arange(m.ev[1].start + s.start, m.ev[1].start + s.stop)
        idx = np.r_[iq, iv]
        A = np.empty((len(idx), len(idx)))
        e = 1e-6
        for c, j in enumerate(idx):
            xp, xm = x.copy(), x.copy()
            xp[j] += e
            xm[j] -= e
            A[:, c] = (m.derivatives(0.0, xp, u)[idx] - m.derivatives(0.0, xm, u)[idx]) / (2 * e)
        # the other plane is decoupled at q_e = 0 (Coriolis acts along x, which is constrained)
        w = np.sort(np.abs(np.linalg.eigvals(A).imag))
        out.append(w[0])
    return out


def test_southwell_coefficient_from_the_exact_mode():
    kappa, eps2, lam2 = _temple_bounds()
    assert abs(kappa - KAPPA) < 5e-4                     # 1.19334 against the rounded 1.193
    assert 2.0 < eps2 < 3.0 and 39.0 < lam2 < 39.5


@pytest.mark.parametrize("ratio", [0.05, 0.1, 0.2])
def test_southwell_spin_stiffening(ratio):
    """Stiffened model: both planes within the derived tolerance of the Southwell lines
    ω² = ω₀² + κΩ² (out of plane), ω₀² + (κ − 1)Ω² (in plane), κ = 1.193. Tolerance on ω²/ω₀²:
    the rounding of κ (5e-4 Ω²) plus the Temple width Ω⁴ε²/(λ₂ − ρ) (which holds both the O(Ω⁴)
    term and the Ritz basis error, since the basis contains the exact φ₁), plus 1e-8 for the
    finite differences. Linear model: in plane ω₀² − Ω² and out of plane ω₀², to 1e-8."""
    w0 = 1.875104068711961**2 * math.sqrt(EI / (MU * L**4))
    kappa, eps2, lam2 = _temple_bounds()
    r2 = ratio**2
    rho = 1.0 + kappa * r2
    width = r2 * r2 * eps2 / (lam2 - rho)
    tol = 5e-4 * r2 + width + 1e-8
    w_in, w_out = _spin_frequencies("foreshortening", ratio * w0)
    s_out, s_in = (w_out / w0) ** 2, (w_in / w0) ** 2
    assert abs(s_out - (1.0 + KAPPA * r2)) <= tol
    assert abs(s_in - (1.0 + (KAPPA - 1.0) * r2)) <= tol
    # and the sharper statement: inside Temple's interval [ρ − width, ρ]
    assert rho - width - 1e-8 <= s_out <= rho + 1e-8
    assert rho - r2 - width - 1e-8 <= s_in <= rho - r2 + 1e-8
    lin_in, lin_out = _spin_frequencies("none", ratio * w0)
    assert abs((lin_in / w0) ** 2 - (1.0 - r2)) < 1e-8     # the linear model's softening, no stiffening
    assert abs((lin_out / w0) ** 2 - 1.0) < 1e-8


# ------------------------------------------------------------------------------------------
# spin-up (Kane, Ryan & Banerjee 1987): bounded with the option, unbounded without
# ------------------------------------------------------------------------------------------


# ------------------------------------------------------------------------------------------
# free flight with the option on
# ------------------------------------------------------------------------------------------
