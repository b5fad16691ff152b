"""scipy's DOP853 tableau, read without importing scipy.integrate, is the one scipy.integrate.DOP853
uses, bit for bit; the planar plant's module closure does not import scipy.integrate."""

from __future__ import annotations

import subprocess
import sys

import numpy as np


def test_the_tableau_is_scipys_own():
    from scipy.integrate import DOP853

    from flexrobot.numerics.tableau import dop853

    n, A, B, C = dop853()
    assert n == DOP853.n_stages == 12
    assert np.array_equal(A, DOP853.A) and np.array_equal(B, DOP853.B) and np.array_equal(C, DOP853.C)
    assert not A.flags.writeable


def test_the_plant_fmu_and_the_docking_laws_import_no_scipy_integrate():
    code = ("import sys; import flexrobot.plant.plant_fmu, flexrobot.controllers.docking.controller_fmu; "
            "import flexrobot.numerics.integrator as I; I.Stepper; "
            "print('scipy.integrate' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False", out
