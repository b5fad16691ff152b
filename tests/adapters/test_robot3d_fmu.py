"""Plant3dFmu instantiated directly (no FMU): ports, default state, signature guard, a step."""

import numpy as np
import pytest

from flexrobot.fmi import instantiate
from flexrobot.plant.plant3d_fmu import Plant3dFmu
from flexrobot.robot3d.factories import model3d_for

C = dict(preset="lim1992", modes=2, theory="euler-bernoulli", torsion=0, hinges="planar", attitude="euler")


@pytest.fixture(scope="module")
def constants():
    return Plant3dFmu.resolve_constants(C)


def _make(constants, **params):
    s = instantiate(Plant3dFmu, constants, instance_name="plant3d")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    for k, v in params.items():
        setattr(s, k, v)
    s.exit_initialization_mode()
    return s


def test_default_state_is_the_planar_initial_configuration(constants):
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset

    s = _make(constants)
    pm = RobotModel(preset("lim1992", modes=2))
    pose = pm.end_effector(pm.q0)
    assert abs(s.xe - pose[0]) < 1e-12 and abs(s.ye - pose[1]) < 1e-12 and s.ze == 0.0
    assert np.allclose(s.ee_quat, [1.0, 0.0, 0.0, 0.0], atol=1e-12)   # θ4 = 0 at the initial pose
    assert s.energy == 0.0


def test_step_matches_the_core_model(constants):
    from scipy.integrate import solve_ivp

    s = _make(constants)
    s.Fx = 1.0
    s.T3_z = 0.5
    for k in range(10):
        assert s.do_step(0.01 * k, 0.01)
    m, x0 = model3d_for(C)
    u = np.zeros(m.nu)
    u[m.input_names.index("Fx")] = 1.0
    u[m.input_names.index("T3_z")] = 0.5
    ref = solve_ivp(lambda t, x: m.derivatives(t, x, u), (0, 0.1), x0, method="DOP853", rtol=1e-11, atol=1e-13)
    assert np.max(np.abs(s.q - ref.y[:m.nq, -1])) < 1e-7


def test_wrong_signature_is_refused(constants):
    s = instantiate(Plant3dFmu, constants, instance_name="plant3d")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.model_signature = "something else"
    s.exit_initialization_mode()
    assert not s.do_step(0.0, 0.01)
