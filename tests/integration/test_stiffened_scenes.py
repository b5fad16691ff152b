"""The paper's controllers on the geometrically stiffened plant (issue 15, item 5), through the
runner and the built FMUs: ``maneuver-stiffened`` and ``docking-case2-stiffened``.

* the runner accepts the paper-model controllers wired to the stiffened plant (the signatures
  differ only in their declared fidelity part) and still refuses a truly different robot;
* the plant really runs stiffened (its shortening outputs are recorded and nonzero, the
  end-effector differs from the nominal scene's by about the shortening);
* short horizons here; the full runs and their metrics beside the nominal scenes are in
  docs/stiffening.md (``flexrobot run maneuver-stiffened --json`` etc.).
"""

from __future__ import annotations

import numpy as np
import pytest

from flexrobot.errors import SignatureMismatch, StepFailed
from flexrobot.runner import run_scene

pytestmark = pytest.mark.integration


def _sig(result, comp):
    c = result.structure.component(comp)
    return c.parameters.get("model_signature", c.fmu.variables["model_signature"].start)


@pytest.fixture(scope="module")
def maneuver_pair():
    stop = 1.0
    return run_scene("maneuver", stop=stop), run_scene("maneuver-stiffened", stop=stop)


def test_maneuver_stiffened_runs_the_paper_controller_on_the_stiffened_plant(maneuver_pair):
    nominal, stiff = maneuver_pair
    from flexrobot.robot.model import FIDELITY_MARK, signature_identity

    plant, ctl = _sig(stiff, "plant"), _sig(stiff, "controller")
    assert plant == ctl + FIDELITY_MARK + "stiffening=foreshortening"
    assert signature_identity(plant) == ctl == _sig(nominal, "plant") == _sig(nominal, "controller")
    a = np.abs(np.asarray(stiff.series["plant.a12"]))
    assert a.max() > 1e-6 and stiff.metrics["shortening_peak_m"] == pytest.approx(
        max(a.max(), np.abs(stiff.series["plant.a23"]).max()))
    d = np.hypot(np.asarray(stiff.series["plant.xe"]) - nominal.series["plant.xe"],
                 np.asarray(stiff.series["plant.ye"]) - nominal.series["plant.ye"])
    # the difference is of the order of the shortening (a few mm in the first second), not of
    # the end-effector error itself (cm): same controller, same plan
    assert 0.1 * a.max() < d.max() < 20 * stiff.metrics["shortening_peak_m"] + 1e-3, (d.max(), a.max())
    assert stiff.metrics["ee_error_max_m"] < 2 * nominal.metrics["ee_error_max_m"] + 0.01


def test_another_robot_is_still_refused():
    """The fidelity split does not open the door to a different robot: the tiny-payload plant
    behind the nominal controllers is refused before any FMU is instantiated."""
    from flexrobot.build import ensure_built

    with pytest.raises(SignatureMismatch, match="model_signature"):
        run_scene("maneuver-stiffened", stop=0.01,
                  replace={"plant": ensure_built("plant_lim1992tiny_n5_quasi-comparison")})


#: Eq. 72's elastic start (0.01 on every elastic coordinate) set to zero: the undeformed start
UNDEFORMED = {f"plant.q0[{i}]": 0.0 for i in range(7, 17)}


def test_docking_case2_stiffened_diverges_from_the_deformed_start():
    """The finding of docs/stiffening.md: from Eq. 72's deformed start, the first commands
    (base thrust ~14 kN) load the bent arms axially far beyond their Euler load; the stiffened
    plant's axial-bending coupling, absent from the vibration controller's model, defeats its
    cancellation and the loop diverges within tens of ms (the nominal plant runs on)."""
    stop = 0.1
    nominal = run_scene("docking-case2", stop=stop)
    assert nominal.time[-1] == pytest.approx(stop)
    with pytest.raises(StepFailed) as ei:
        run_scene("docking-case2-stiffened", stop=stop)
    e = ei.value
    assert e.component == "controller" and 0.01 < e.t < stop and "fmi2Discard" in e.status
    assert "elastic" in e.log and "diverged" in e.log


def test_docking_case2_stiffened_from_the_undeformed_start():
    """From an undeformed start the same controllers keep the stiffened plant; its end-effector
    differs from Eq. 34's by the shortening the tracker cannot see (0 on the paper's plant)."""
    stop = 0.3
    nominal = run_scene("docking-case2", stop=stop, params=UNDEFORMED)
    stiff = run_scene("docking-case2-stiffened", stop=stop, params=UNDEFORMED)
    assert stiff.time[-1] == pytest.approx(stop)
    m0, m1 = nominal.metrics, stiff.metrics
    assert m0["ee_unseen_max_m"] == 0.0 and m0["ee_error_true_final_m"] == m0["ee_error_final_m"]
    assert "shortening_peak_m" not in m0 and m1["shortening_peak_m"] > 0.0
    assert 0.0 < m1["ee_unseen_max_m"] <= 2.0 * m1["shortening_peak_m"]
    # the tracking itself: the same to well within the tracker's own error
    assert m1["ee_error_final_m"] == pytest.approx(m0["ee_error_final_m"], rel=0.1, abs=1e-6)
