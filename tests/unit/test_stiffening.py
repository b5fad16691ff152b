"""The foreshortening option of the planar plant (issue 15, item 1): its kinematics, M and h
against an independent point-mass model, and the paper's model left unchanged.

Conservation with the option on is in test_dynamics.py (test_free_floating_conservation_10s);
the comparison with the geometrically exact Exudyn reference in
tests/integration/test_exact_reference.py."""


import numpy as np
import pytest

from flexrobot.errors import InvalidParameter
from flexrobot.robot.model import ARM_STATIONS, RobotModel
from flexrobot.robot.presets import preset

from _stiffening_oracle import mass_points as _mass_points, shortening as _shortening, state as _state

PRESETS = ["lim1992", "chen1993"]


@pytest.mark.parametrize("name", PRESETS)
def test_end_effector_and_shortening_include_the_foreshortening(name):
    """Pose, shortening outputs and the drawing points against the independent kinematics;
    u12, u23 stay the transverse deflections of the paper's model."""
    model = RobotModel(preset(name, modes=3), stiffening="foreshortening")
    lin = RobotModel(preset(name, modes=3))
    q, qd = _state(model, 5)
    _, _, ee = _mass_points(model, q)
    pose = model.end_effector(q)
    assert np.allclose(pose[:2], ee, rtol=0, atol=1e-12)
    assert abs(pose[2] - q[5]) == 0.0
    a12, a23 = model.shortening(q)
    assert a12 == pytest.approx(_shortening(model.basisA, q[model.sA], model.params.arm1_length), rel=1e-10)
    assert a23 == pytest.approx(_shortening(model.basisB, q[model.sB], model.params.arm2_length), rel=1e-10)
    assert a12 < -1e-4 and a23 < -1e-4          # the state bends the arms enough to see it
    out = model.outputs(0.0, np.concatenate([q, qd]), np.zeros(len(model.input_names)))
    # the outputs come from the compiled kernel when it loads (its own summation order of ηᵀD(L)η)
    assert out["a12"] == pytest.approx(a12, rel=1e-14) and out["a23"] == pytest.approx(a23, rel=1e-14)
    assert out["u12"] == pytest.approx(lin.tip_deflections(q)[0], rel=1e-14)
    assert out["u23"] == pytest.approx(lin.tip_deflections(q)[1], rel=1e-14)
    assert "a12" in model.output_descriptions and "a12" not in lin.output_descriptions
    # rates: J_E q̇ against a central difference of the pose
    d = 1e-6
    fd = (model.end_effector(q + d * qd) - model.end_effector(q - d * qd)) / (2 * d)
    assert np.allclose(model.end_effector(q, qd)[1], fd, rtol=0, atol=1e-7)
    ad = model.shortening(q, qd)[2:]
    fda = (np.array(model.shortening(q + d * qd)) - np.array(model.shortening(q - d * qd))) / (2 * d)
    assert np.allclose(ad, fda, rtol=0, atol=1e-9)
    # the drawn tip of arm 1 is joint 2
    bx, by = model.body_points(q)
    O = model._origins(q)[0]
    k = 5 + ARM_STATIONS - 1
    assert np.allclose((bx[k], by[k]), O[2], rtol=0, atol=1e-12)


def test_undeformed_state_equals_the_paper_model_and_signature_marks_the_option():
    """At η = 0 the shortening and its gradients vanish: M, h, outputs equal the paper's."""
    p = preset("chen1993")
    st, lin = RobotModel(p, stiffening="foreshortening"), RobotModel(p)
    q = lin.q0.copy()
    q[6:] = 0.0
    qd = np.random.default_rng(0).standard_normal(lin.n)
    qd[6:] = 0.0
    M1, h1 = st.mass_and_h(q, qd)
    M0, h0 = lin.mass_and_h(q, qd)
    assert np.allclose(M1, M0, rtol=0, atol=1e-12 * np.abs(M0).max())
    assert np.allclose(h1, h0, rtol=0, atol=1e-12 * np.abs(h0).max())
    assert st.signature == lin.signature + " | fidelity: stiffening=foreshortening"
    with pytest.raises(InvalidParameter, match="stiffening"):
        RobotModel(p, stiffening="spin")


def test_zero_modes_with_the_option_is_the_rigid_chain():
    p = preset("chen1993", modes=0)
    st, lin = RobotModel(p, stiffening="foreshortening"), RobotModel(p)
    q, qd = lin.q0 + 0.1, np.linspace(-1, 1, lin.n)
    assert np.allclose(st.mass_and_h(q, qd)[1], lin.mass_and_h(q, qd)[1], rtol=1e-13, atol=1e-12)


def test_velocity_jacobian_of_h_with_the_option():
    """∂h/∂q̇_e (the vibration controller's C_e) by the fallback against h's own differences."""
    model = RobotModel(preset("chen1993", modes=3), stiffening="foreshortening")
    q, qd = _state(model, 7)
    D = model.h_qd_jacobian_elastic(q, qd)
    e = np.zeros(model.n)
    e[7] = 1e-3
    fd = (model.h(q, qd + e) - model.h(q, qd - e)) / 2e-3
    assert np.allclose(D[:, 1], fd, rtol=1e-9, atol=1e-9 * np.abs(fd).max())
