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
from scipy.optimize import linear_sum_assignment

from flexrobot.studies.modes import modes_report
from flexrobot.cli import main

TABLE2 = np.array([-0.840 + 0.543j, -0.778 + 0.629j, -0.700 + 0.714j, -0.690 + 0.724j, 0.586 + 0.810j,
                   0.629 + 0.778j, 0.902 + 0.431j, 0.921 + 0.390j, 0.991 + 0.135j, 0.994 + 0.107j])
T = 0.01


def table2_comparison():
    """Rows (table ω, model ω seen by the sampler, relative difference), optimally matched."""
    r = modes_report("lim1992", "final", T, family="quasi-comparison")
    z = np.array([complex(a, b) for a, b in r["poles"]])
    elastic = z[np.abs(np.angle(z)) > 1e-6]
    w_model = np.unique(np.round(np.abs(np.angle(elastic)) / T, 9))
    w_table = np.abs(np.angle(TABLE2)) / T
    D = np.abs(w_model[:, None] - w_table[None, :]) / w_table[None, :]
    i, j = linear_sum_assignment(D)
    return sorted(zip(w_table[j], w_model[i], D[i, j])), z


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
