"""Numerical hard cases of the plant (issue 6): stiff arms and a long free-floating horizon.

The plant adapter is instantiated directly (no FMU build); ``do_step`` returning False is what
pythonfmu reports to a host as fmi2Discard.

Cheap versions run by default; the full-length ones (minutes) are marked ``slow`` and run
only with ``FLEXROBOT_SLOW=1 python3 -m pytest -m slow tests/adapters/test_hardcases.py``. The
near-singular path in the core laws: tests/unit/test_singular_path.py.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

import flexrobot.plant.plant_fmu as pf
from flexrobot.fmi import instantiate

SLOW = pytest.mark.skipif(not os.environ.get("FLEXROBOT_SLOW"),
                          reason="long run: set FLEXROBOT_SLOW=1 (and -m slow)")
T = 0.01
EI_LIM1992 = 122.28


def _stiff_model_for(preset_name, modes, family, **model_options):
    """lim1992 with EI x 100 on both arms (elastic frequencies x 10)."""
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset

    return RobotModel(preset(preset_name, modes=int(modes), family=family,
                             arm1_EI=100 * EI_LIM1992, arm2_EI=100 * EI_LIM1992), **model_options)


def plant(modes, method=None, stiff=False, monkeypatch=None):
    if stiff:
        monkeypatch.setattr(pf, "model_for", _stiff_model_for)
    s = instantiate(pf.PlantFmu, {"preset": "lim1992", "modes": modes, "family": "quasi-comparison"})
    n = s.constants["model"]["n"]
    q0 = np.array(s.constants["model"]["q0"])
    q0[6], q0[6 + modes] = 0.01, -0.01              # initial elastic deflection of both arms
    qd0 = np.zeros(n)
    qd0[[0, 2, 3, 4, 5]] = [0.01, 0.05, 0.1, -0.1, 0.2]  # free-floating, everything moving
    s.q0, s.qd0 = q0, qd0
    if method:
        s.method = method
    s.messages = []
    s.log = lambda msg, status=None, **kw: s.messages.append(msg)
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    assert s.failure is None, s.failure
    return s


def free_float(s, t_end):
    E0, P0 = s.energy, np.array([s.px, s.py, s.hz])
    drift = 0.0
    for k in range(int(round(t_end / T))):
        assert s.do_step(k * T, T), s.messages[-1:]
        drift = max(drift, abs(s.energy - E0) / abs(E0))
    P = np.array([s.px, s.py, s.hz])
    return drift, np.max(np.abs(P - P0)) / np.linalg.norm(P0)


# ------------------------------------------------------------------ stiff arms
def test_stiff_arms_default_integrator_is_stable_short(monkeypatch):
    s = plant(8, stiff=True, monkeypatch=monkeypatch)
    assert s.method == "DOP853"
    drift, mom = free_float(s, 0.02)
    assert drift < 1e-6 and mom < 1e-8


@pytest.mark.slow
@SLOW
def test_stiff_arms_default_integrator_10s(monkeypatch):
    s = plant(8, stiff=True, monkeypatch=monkeypatch)
    drift, mom = free_float(s, 10.0)
    assert drift < 1e-6, drift


def test_stiff_arms_fixed_step_rk4_goes_unstable_and_is_discarded(monkeypatch):
    s = plant(8, method="RK4", stiff=True, monkeypatch=monkeypatch)
    E0 = s.energy
    for k in range(1000):
        if not s.do_step(k * T, T):
            break
    else:
        pytest.fail("RK4 at T = 0.01 s with EI x 100 stayed stable for 10 s")
    t_fail = k * T
    msg = s.messages[-1]
    assert f"t = {t_fail:.9g} s" in msg and "discarded" in msg
    assert "non-finite" in msg or "exceeds the divergence bound" in msg
    assert t_fail < 1.0
    # transactional: after the discard the state is that of t_fail, still finite
    assert s.stepper.t == pytest.approx(t_fail) and np.all(np.isfinite(s.stepper.x))
    del E0


def test_stiff_arms_rk4_never_returns_garbage(monkeypatch):
    """The plant's energy bound (``energy_bound``, 1e6 J) discards the first step whose state has
    left any physical range, so no garbage step is ever published."""
    s = plant(8, method="RK4", stiff=True, monkeypatch=monkeypatch)
    E0 = s.energy
    for k in range(1000):
        if not s.do_step(k * T, T):
            return
        assert abs(s.energy - E0) <= 0.01 * abs(E0), f"accepted step to t = {(k + 1) * T:.2f} s: energy {s.energy:.3g} J"


# ------------------------------------------------------------------ long horizon
def test_free_floating_momentum_short():
    drift, mom = free_float(plant(5), 0.3)
    assert mom < 1e-8 and drift < 1e-8


@pytest.mark.slow
@SLOW
def test_free_floating_200s_momentum():
    drift, mom = free_float(plant(5), 200.0)
    assert mom < 1e-8, mom


# ------------------------------------------------------------------ near-singular path
def _near_singular_path(delta=1e-6):
    """The end-effector held at a point, rotating 1 rad about theta = pi (pointing back at the
    platform): the wrist sweeps a circle of radius L4 that touches full reach minus ``delta`` at
    t_f/2 = 1.25 s, where the arms are almost aligned, with the wrist still moving."""
    import math

    from flexrobot.controllers.maneuver.plan import Maneuver
    from flexrobot.robot.presets import preset

    p = preset("lim1992")
    xe = p.hinge_x + p.arm1_length + p.arm2_length - p.ee_length - delta
    return Maneuver(pose_initial=(xe, 0.0, math.pi - 0.5), pose_final=(xe, 0.0, math.pi + 0.5))


def _model():
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset
    return RobotModel(preset("lim1992"))


#: first sample of the path at which cond(J_M) >= 100 (86.4 at 1.21 s, 115 at 1.22 s)
T_SINGULAR = 1.22


def test_near_singular_path_generator_adapter_discards_with_time_and_cause():
    """The generator adapter (instantiated directly): do_step returns False -- fmi2Discard for a
    host -- at the first sample past the limit, with an error-level log naming time and cause."""
    import flexrobot.controllers.maneuver.adapters as mf
    from flexrobot.fmi import instantiate
    from pythonfmu.enums import Fmi2Status

    man = _near_singular_path()
    s = instantiate(mf.ManeuverGeneratorFmu, {"preset": "lim1992", "modes": 5, "family": "quasi-comparison"},
                    instance_name="generator")
    s.xe_i, s.ye_i, s.thetae_i = man.pose_initial
    s.xe_f, s.ye_f, s.thetae_f = man.pose_final
    logged = []
    s.log = lambda msg, status=None, **kw: logged.append((status, msg))
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    assert s.failure is None, s.failure
    peak = 0.0
    for k in range(251):
        if not s.do_step(k * T, T):
            break
        peak = max(peak, float(np.max(np.abs(s.F0))))
    else:
        pytest.fail("the generator crossed the near-singular configuration")
    # a pure time source: the step at t_k computes the value for t_k + T, so the step from
    # 1.21 s (the value for 1.22 s) is the one that fails
    assert (k + 1) * T == pytest.approx(T_SINGULAR)
    status, msg = logged[-1]
    assert status == Fmi2Status.error
    assert msg.startswith("generator: t = 1.21 s:") and "1.22" in msg and "J_M" in msg and "max_jm_condition" in msg, msg
    assert peak < 10.0 and np.all(np.isfinite(s.F0))
