"""The shipped studies: expand functions and the stable flag (the generated variants: tests/integration/test_scenes_sync.py)."""

from __future__ import annotations

import numpy as np
import pytest

from flexrobot.studies import sweeps as ss


def test_base_step_divides_T_and_respects_the_bound():
    for T in (0.0025, 0.005, 0.01, 0.02, 0.05):
        h = ss.base_step_T(T)
        n = T / h
        assert h <= ss.MAX_BASE_STEP * (1 + 1e-12) and abs(n - round(n)) < 1e-9
        assert ss.base_step_T(T, T) == T
    assert ss.base_step_T(0.0025) == pytest.approx(0.0025 / 3)


def test_expand_maneuver_holds_rate_or_alpha():
    rate = ss.expand_maneuver({"study.T": "0.05", "study.alpha_ref": "0.1", "study.hold": "rate",
                               "actuator.tau": "0.02"})
    assert float(rate["controller.alpha"]) == pytest.approx(0.5)  # alpha/T = 10 /s kept
    assert rate["controller.period_s"] == rate["controller.@period"] == "0.05"
    assert float(rate["@step"]) == pytest.approx(0.001) and rate["generator.period_s"] == rate["@step"]
    assert not any(k.startswith("study.") for k in rate)
    sample = ss.expand_maneuver({"study.T": "0.05", "study.alpha_ref": "0.1", "study.hold": "sample"})
    assert float(sample["controller.alpha"]) == 0.1
    nodelay = ss.expand_maneuver({"study.T": "0.02", "study.alpha_ref": "1", "study.base": "T"})
    assert nodelay["@step"] == "0.02"
    with pytest.raises(Exception, match="study.hold"):
        ss.expand_maneuver({"study.T": "0.01", "study.alpha_ref": "1", "study.hold": "both"})


def test_expand_docking_law_names():
    d = ss.expand_docking({"study.T": "0.002", "study.law": "original"})
    assert d["tracker.law"] == "original" and d["tracker.@period"] == "0.002" and d["@step"] == "0.0005"
    with pytest.raises(Exception, match="study.law"):
        ss.expand_docking({"study.T": "0.002", "study.law": "new"})


def test_stable_flag():
    t = np.linspace(0, 4, 401)
    decaying = np.exp(-t) * (1 + np.sin(30 * t) ** 2)
    growing = np.exp(0.5 * t)
    assert ss.stable_flag(t, decaying)
    assert not ss.stable_flag(t, growing)
    assert not ss.stable_flag(t, np.where(t > 3, np.nan, decaying))


def test_studies_registered_with_valid_grids():
    from flexrobot.runner.sweep import parse_grid
    assert {"maneuver-rate", "maneuver-sample", "maneuver-nodelay", "docking"} <= set(ss.names())
    for name in ss.names():
        st = ss.get(name)
        g = parse_grid(list(st.grid))
        assert g.size >= 8


def test_expand_maneuver_base_step_from_tau():
    lag = ss.expand_maneuver({"study.T": "0.01", "study.alpha_ref": "0.1", "study.base": "tau", "actuator.tau": "0.005"})
    assert float(lag["@step"]) == pytest.approx(0.0005) and lag["generator.period_s"] == lag["@step"]
    assert lag["controller.@period"] == "0.01"
    none = ss.expand_maneuver({"study.T": "0.01", "study.alpha_ref": "0.1", "study.base": "tau", "actuator.tau": "0"})
    assert none["@step"] == "0.01"  # no actuator lag: the plain scene's step
    with pytest.raises(Exception, match="study.base"):
        ss.expand_maneuver({"study.T": "0.01", "study.alpha_ref": "0.1", "study.base": "coarse"})
    st = ss.get("maneuver-lag")
    assert st.scene == "maneuver-actuators-nodelay"
