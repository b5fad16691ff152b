"""Paper 2 vibration control (Eqs. 55-69, A.7-A.8, B.10-B.16): core laws without FMI.

Long-horizon physics checks split from tests/unit/test_vibration.py (no FMU; seconds of CPU each): test_predicted_warm_start_halves_newton_and_keeps_the_exact_solution.
"""

import numpy as np
import pytest

from flexrobot.studies.docking import loop as D
from flexrobot.controllers.docking import vibration as V


def test_predicted_warm_start_halves_newton_and_keeps_the_exact_solution():
    """Along docking-case2 through the onset of the sgn(z)δ chattering (0.403 s), the
    predicted guess P_{k-1} + P_{k-2} - P_{k-3} needs far fewer Newton steps than P_{k-1}, and
    both stay at the exact DARE's solution (audited every 10 samples)."""
    runs = {}
    for ws in ("predict", "previous"):
        r = D.simulate(case=2, stop=0.6, vibration_params=V.VibrationParams(warm_start=ws, audit_every=10))
        assert r.failure is None
        st = r.riccati_stats
        assert st["exact"] == 1 and st["fallbacks"] == 0 and st["audits"] == 61
        assert st["audit_max_rel_err_P"] < 1e-7 and st["audit_max_rel_err_gain"] < 1e-7
        runs[ws] = (st["newton_iterations"] / st["newton"], r)
    assert runs["predict"][0] < 0.7 * runs["previous"][0]
    assert np.abs(runs["predict"][1].series["e"] - runs["previous"][1].series["e"]).max() < 1e-9
    with pytest.raises(ValueError, match="warm_start"):
        V.VibrationParams(warm_start="guess")


