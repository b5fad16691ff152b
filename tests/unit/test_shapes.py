"""Shape functions: roots against paper 1 Table 1, boundary conditions, families."""

import numpy as np
import pytest

from flexrobot.errors import InvalidParameter
from flexrobot.robot.shapes import beam_root, family_members, make_basis, modal_integrals

# paper 1, Table 1 (clamped-free) and SEED-ERRATA.md (clamped-clamped), four decimals
TABLE1_CF = [(1.8751, 0.7341), (4.6941, 1.0185), (7.8548, 0.9992), (10.9955, 1.0000), (14.1372, 1.0000)]
ERRATA_CC = [(4.7300, 0.9825), (7.8532, 1.0008), (10.9956, 0.99997)]


@pytest.mark.parametrize("k", range(1, 6))
def test_clamped_free_roots_match_table1(k):
    lam, sig = beam_root("CF", k)
    lt, st = TABLE1_CF[k - 1]
    assert abs(lam - lt) <= 0.6e-4
    assert abs(sig - st) <= 0.6e-4
    # machine precision: the characteristic equation holds to round-off
    assert abs(np.cos(lam) * np.cosh(lam) + 1.0) < 1e-12 * np.cosh(lam)


@pytest.mark.parametrize("k", range(1, 4))
def test_clamped_clamped_roots(k):
    lam, sig = beam_root("CC", k)
    lt, st = ERRATA_CC[k - 1]
    assert abs(lam - lt) <= 0.6e-4
    assert abs(sig - st) <= 0.6e-4 if k < 3 else abs(sig - st) < 1e-5
    assert abs(np.cos(lam) * np.cosh(lam) - 1.0) < 1e-12 * np.cosh(lam)


def test_boundary_conditions_and_normalization():
    L = 5.0
    b = make_basis("clamped-free", 8, L, normalized=True)
    assert np.allclose(b.eval(0.0), 0, atol=1e-12) and np.allclose(b.eval(0.0, 1), 0, atol=1e-12)
    # free end: zero moment and shear, relative to the function's curvature scale
    scale = (b.lam / L) ** 2 / np.sqrt(L)
    assert np.all(np.abs(b.eval(L, 2)) < 1e-9 * scale)
    assert np.all(np.abs(b.eval(L, 3)) < 1e-9 * scale * b.lam / L)
    mi = modal_integrals(b, 1.0, 1.0)
    # clamped-free eigenfunctions normalized by 1/sqrt(L) are orthonormal and K is diagonal λ⁴/L⁴
    assert np.allclose(mi.Lam, np.eye(8), atol=1e-10)
    assert np.allclose(mi.K, np.diag((b.lam / L) ** 4), rtol=1e-9, atol=1e-9 * (b.lam[-1] / L) ** 4)
    cc = make_basis("quasi-comparison", 5, L, normalized=False)
    assert cc.names == ("CF1", "CF2", "CC1", "CC2", "CC3")
    for j, name in enumerate(cc.names):
        if name.startswith("CC"):
            assert abs(cc.eval(L)[j]) < 1e-9 and abs(cc.eval(L, 1)[j]) < 1e-9 * cc.lam[j] / L


def test_derivatives_consistent_with_finite_differences():
    b = make_basis("interleaved", 5, 10.0, normalized=False)
    x = np.linspace(0.5, 9.5, 7)
    d = 1e-5
    for k in range(3):
        fd = (b.eval(x + d, k) - b.eval(x - d, k)) / (2 * d)
        assert np.allclose(fd, b.eval(x, k + 1), rtol=1e-6, atol=1e-6 * np.abs(b.eval(x, k + 1)).max())


def test_families():
    assert family_members("interleaved", 5) == [("CF", 1), ("CC", 1), ("CF", 2), ("CC", 2), ("CF", 3)]
    assert family_members("eq13-literal", 5) == [("CF", 1), ("CC", 2), ("CF", 3), ("CC", 4), ("CF", 5)]
    assert family_members("quasi-comparison", 3) == [("CF", 1), ("CC", 1), ("CC", 2)]
    assert family_members("clamped-free", 0) == []
    with pytest.raises(InvalidParameter, match="family"):
        family_members("legendre", 3)


def test_singular_basis_is_refused_with_its_condition_number():
    # CF_{k+1} ≈ CC_k: ten interleaved unnormalized functions are numerically dependent
    b = make_basis("interleaved", 10, 10.0, normalized=False)
    with pytest.raises(InvalidParameter, match="numerically singular.*condition number"):
        modal_integrals(b, 1.0, 1e4)
    ok = modal_integrals(make_basis("interleaved", 5, 10.0, False), 1.0, 1e4)
    assert 1e3 < ok.condition < 1e8


@pytest.mark.parametrize("kind", ["CF", "CC"])
def test_the_beam_roots_are_brentqs_to_one_ulp(kind):
    """beam_root's safeguarded Newton iteration (no scipy.optimize import at run time) against
    scipy.optimize.brentq on the same frequency equation, for the first 80 roots."""
    import math

    from scipy.optimize import brentq

    sgn = 1.0 if kind == "CF" else -1.0
    for k in range(1, 81):
        guess = ((2 * k - 1) if kind == "CF" else (2 * k + 1)) * math.pi / 2
        ref = brentq(lambda lam: math.cos(lam) + sgn / math.cosh(lam), guess - math.pi / 4, guess + math.pi / 4,
                     xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
        lam, _ = beam_root(kind, k)
        assert abs(lam - ref) <= math.ulp(ref), (kind, k, lam, ref)


def test_building_a_model_does_not_import_scipy_optimize():
    import subprocess
    import sys

    code = ("import sys; from flexrobot.robot.factories import model_for_docking; model_for_docking(); "
            "print('scipy.optimize' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_the_gauss_legendre_rule_is_numpys_made_once_and_read_only():
    from flexrobot.robot.shapes import gauss_legendre

    x, w = gauss_legendre(96)
    xr, wr = np.polynomial.legendre.leggauss(96)
    assert np.array_equal(x, xr) and np.array_equal(w, wr)
    assert gauss_legendre(96)[0] is x                     # cached: every model shares it
    with pytest.raises(ValueError):
        x[0] = 0.0                                       # nobody may change the shared rule
