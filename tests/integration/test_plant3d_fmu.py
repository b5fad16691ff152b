"""The 3-D plant FMU, built, in fmpy: validation, ports, results against the core model,
conservation, a hinge-torque response out of the plane."""

import numpy as np
import pytest

from flexrobot import build as fb
from flexrobot.robot3d.factories import model3d_for

pytestmark = pytest.mark.integration

NAME = "plant3d_chen1993_n3"
CONSTANTS = dict(preset="chen1993", modes=3, theory="euler-bernoulli", torsion=0, hinges="spatial",
                 attitude="quaternion")


@pytest.fixture(scope="module")
def fmu():
    return fb.ensure_built(NAME)


@pytest.fixture(scope="module")
def model():
    return model3d_for(CONSTANTS)


def _slave(path, starts=None):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="plant3d")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    for k, v in (starts or {}).items():
        s.setReal([vr[k]], [v])
    s.exitInitializationMode()
    return md, vr, s


def test_validates_and_declares_the_ports(fmu, model):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu)) == []
    m, x0 = model
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    ins = [v.name for v in md.modelVariables if v.causality == "input"]
    assert ins == list(m.input_names)
    outs = {v.name for v in md.modelVariables if v.causality == "output"}
    for k in ["xe", "ye", "ze", "energy", "ee_quat[4]", "ee_R[9]", "p[3]", "H[3]", f"q[{m.nq}]", f"v[{m.nv}]",
              "tip_uy[2]", "tip_uz[2]", "tip_twist[2]", f"body_z[{m.n_body_points}]"]:
        assert k in outs
    var = {v.name: v for v in md.modelVariables}
    assert np.array_equal([float(var[f"q0[{i + 1}]"].start) for i in range(m.nq)], x0[:m.nq])
    assert var["model_signature"].start == m.signature


def test_out_of_plane_torque_matches_core_and_conserves_angular_momentum(fmu, model):
    """A constant elevation torque at the shoulder (T2_y) lifts the arms out of the plane; the
    FMU's state after 0.3 s equals the core model integrated directly, and with only internal
    torques the angular momentum stays at its initial value."""
    from scipy.integrate import solve_ivp

    m, x0 = model
    md, vr, s = _slave(fmu)
    h, steps = 0.01, 30
    try:
        s.setReal([vr["T2_y"]], [5.0])
        for k in range(steps):
            s.doStep(k * h, h)
        q = np.array(s.getReal([vr[f"q[{i + 1}]"] for i in range(m.nq)]))
        ze, energy = s.getReal([vr["ze"], vr["energy"]])
        H = np.array(s.getReal([vr[f"H[{i}]"] for i in (1, 2, 3)]))
    finally:
        s.terminate()
        s.freeInstance()
    u = np.zeros(m.nu)
    u[m.input_names.index("T2_y")] = 5.0
    ref = solve_ivp(lambda t, x: m.derivatives(t, x, u), (0, h * steps), x0, method="DOP853", rtol=1e-11,
                    atol=1e-13)
    assert np.max(np.abs(q - ref.y[:m.nq, -1])) < 1e-6
    assert abs(ze) > 1e-4                          # it left the plane (ze ≈ 7e-4 m)
    _, H0 = m.momentum(x0[:m.nq], x0[m.nq:])
    assert np.linalg.norm(H - H0) < 1e-6 * max(1.0, np.linalg.norm(H0))
    assert energy > m.energy(x0[:m.nq], x0[m.nq:])  # the torque did work
