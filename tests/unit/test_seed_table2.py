"""Paper 1, Table 2: discrete-time open-loop poles at the final configuration, T = 0.01 s.

`flexrobot modes --preset lim1992 --at final --T 0.01 --family quasi-comparison`, compared
side by side with the table's 10 complex pole pairs, converted to frequencies. Modes above
π/T = 314 rad/s alias: a pole exp(iωT) is seen at |angle|/T, so the model's 372.7 and 395.3
rad/s appear at 255.6 and 233.1 rad/s. Tolerance 1 %: the table prints three digits of z;
the remaining difference comes from the values the seed leaves out (h1, the payload's
centroid), see README "Modelling choices".
"""

import json

import numpy as np

from flexrobot.cli import main

#: paper 1, Table 2 and its side-by-side comparison: one source, shared with the results page
#: that ``flexrobot report all --docs`` writes
from flexrobot.studies.docs import table2_comparison  # noqa: E402


def test_table2_all_ten_pairs_within_one_percent():
    rows, z = table2_comparison()
    assert len(rows) == 10
    for wt, wm, d in rows:
        assert d < 0.01, f"Table 2 pole at {wt:.2f} rad/s: model {wm:.2f} rad/s ({100 * d:.2f} %)"
    # 12 rigid-body poles at z = 1 and every pole on the unit circle (undamped)
    assert np.sum(np.abs(z - 1) < 1e-6) == 12
    assert np.allclose(np.abs(z), 1.0, atol=1e-9)


def test_modes_cli_json_keys(capsys):
    assert main(["modes", "--preset", "lim1992", "--at", "final", "--T", "0.01", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"preset", "family", "modes", "frequencies_rad_s", "poles"} <= set(out)
    assert out["modes"] == 5 and len(out["frequencies_rad_s"]) == 10 and len(out["poles"]) == 32
    assert out["frequencies_rad_s"] == sorted(out["frequencies_rad_s"])
    assert main(["modes", "--preset", "chen1993", "--at", "final"]) == 2
    assert "chen1993 defines only 'initial'" in capsys.readouterr().err
