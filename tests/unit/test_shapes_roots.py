"""The beam roots without ``scipy.optimize`` (issue 14 item 3, start-up imports).

:func:`flexrobot.robot.shapes._brentq` ports scipy's Brent routine line by line so that the
clamped-free and clamped-clamped roots, and hence every model signature, stay bit for bit
what ``scipy.optimize.brentq`` gave; importing the shapes must no longer import
``scipy.optimize`` (about 0.2 s of CPU in each FMU host process).
"""

import math
import random
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import brentq

from flexrobot.robot.shapes import _brentq, beam_root

EPS4 = 4 * np.finfo(float).eps


@pytest.mark.parametrize("kind", ["CF", "CC"])
def test_beam_roots_are_scipys_bit_for_bit(kind):
    sgn = 1.0 if kind == "CF" else -1.0
    for k in range(1, 41):
        guess = (2 * k - 1 if kind == "CF" else 2 * k + 1) * math.pi / 2
        f = lambda lam: math.cos(lam) + sgn / math.cosh(lam)  # noqa: E731
        ref = brentq(f, guess - math.pi / 4, guess + math.pi / 4, xtol=1e-15, rtol=EPS4, maxiter=200)
        assert beam_root(kind, k)[0] == ref, (kind, k)


def test_port_matches_scipy_on_random_brackets_and_tolerances():
    rng = random.Random(14)
    for _ in range(500):
        c, p = rng.uniform(-3, 3), rng.choice([1, 3, 5])
        lo, hi = c - rng.uniform(0.1, 5), c + rng.uniform(0.1, 5)
        f = lambda x: (x - c) ** p * (1 + 0.1 * math.sin(3 * x))  # noqa: E731
        xt, rt = rng.choice([1e-15, 1e-12, 1e-6]), rng.choice([EPS4, 1e-10, 1e-8])
        assert _brentq(f, lo, hi, xt, rt, 500) == brentq(f, lo, hi, xtol=xt, rtol=rt, maxiter=500)


def test_bad_bracket_and_no_convergence_are_clear_errors():
    with pytest.raises(ValueError, match="different signs"):
        _brentq(lambda x: x * x + 1.0, -1.0, 1.0, 1e-12, EPS4)
    with pytest.raises(RuntimeError, match="did not converge in 2 iterations"):
        _brentq(lambda x: x ** 3 - 0.3, -1.0, 2.0, 1e-15, EPS4, maxiter=2)


def test_importing_the_shapes_does_not_import_scipy_optimize():
    code = "import sys, flexrobot.robot.shapes; print('scipy.optimize' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
