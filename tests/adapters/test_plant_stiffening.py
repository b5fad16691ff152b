"""The plant FMU's ``stiffening`` option (issue 15), instantiated directly (no FMU build).

* the parameter switches the core model (numpy kernel, outputs a12/a23, the joint and
  end-effector outputs include the shortening), with the identity part of the signature
  unchanged and the declared fidelity part naming the option;
* a plant built with ``stiffening = foreshortening`` as its default (the registry's
  ``..._stiffened`` entries) starts stiffened and can be switched back;
* a bad value is a clear error naming the parameter.
"""

import numpy as np
import pytest

from flexrobot.fmi import instantiate
from flexrobot.plant.plant_fmu import PlantFmu
from flexrobot.robot.factories import model_for
from flexrobot.robot.model import FIDELITY_MARK, signature_identity

CHEN = {"preset": "chen1993", "modes": 3, "family": "interleaved"}


@pytest.fixture(scope="module")
def constants():
    return {"none": PlantFmu.resolve_constants(CHEN),
            "foreshortening": PlantFmu.resolve_constants({**CHEN, "stiffening": "foreshortening"})}


def vr(s, name):
    return next(v.value_reference for v in s.vars.values() if v.name == name)


def started(c, stiffening=None, q0=None):
    s = instantiate(PlantFmu, c, instance_name="plant")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    if stiffening is not None:
        s.set_string([vr(s, "stiffening")], [stiffening])
    if q0 is not None:
        s.set_real([vr(s, f"q0[{i + 1}]") for i in range(len(q0))], [float(v) for v in q0])
    s.exit_initialization_mode()
    assert s.failure is None, s.failure
    return s


def bent(model):
    q = model.q0.copy()
    q[6:] = 0.0
    q[model.sA.start] = 0.3                 # arm 1 bent by ~0.3 m at its tip (first function)
    q[model.sB.start] = -0.2
    return q


def test_default_and_stiffened_builds_differ_in_fidelity_only(constants):
    lin, st = constants["none"]["model"], constants["foreshortening"]["model"]
    assert st["signature"] == lin["signature"] + FIDELITY_MARK + "stiffening=foreshortening"
    assert signature_identity(st["signature"]) == lin["signature"] == lin["identity"] == st["identity"]
    # the compiled kernel implements the foreshortening terms: both builds take the same path
    assert constants["none"]["kernel"] in ("compiled", "numpy")
    assert constants["foreshortening"]["kernel"] == constants["none"]["kernel"]
    s = instantiate(PlantFmu, constants["foreshortening"], instance_name="plant")
    assert s.stiffening == "foreshortening" and s.model_signature == st["signature"]


@pytest.mark.parametrize("build, param, want", [
    ("none", None, "none"), ("none", "foreshortening", "foreshortening"),
    ("foreshortening", None, "foreshortening"), ("foreshortening", "none", "none")])
def test_parameter_selects_the_model_and_outputs_follow_it(constants, build, param, want):
    ref = model_for(CHEN["preset"], CHEN["modes"], CHEN["family"], kernel="numpy", stiffening=want)
    q = bent(ref)
    s = started(constants[build], param, q0=q)
    assert s.model.stiffening == want
    # the stiffened model runs on the compiled kernel like the paper's whenever it loads
    from flexrobot import kernel
    assert s.model.kernel == ("compiled" if kernel.status()["compiled"] else "numpy")
    a12, a23 = ref.shortening(q)
    assert (s.a12, s.a23) == pytest.approx((a12, a23), rel=1e-12, abs=0.0)
    if want == "none":
        assert s.a12 == 0.0 and s.a23 == 0.0
    else:
        assert a12 < -1e-3 and a23 < -1e-4                 # visible: ~mm at 0.3 m of bending
    pose = ref.end_effector(q)
    assert (s.xe, s.ye) == pytest.approx((pose[0], pose[1]), rel=0, abs=1e-9)
    u12, u23 = ref.tip_deflections(q)
    assert (s.u12, s.u23) == pytest.approx((u12, u23), rel=0, abs=1e-12)   # transverse in both models


def test_stiffened_end_effector_moves_with_the_shortening(constants):
    """Same state, both options: the end-effector outputs differ by about the shortening."""
    m = model_for(CHEN["preset"], CHEN["modes"], CHEN["family"], kernel="numpy")
    q = bent(m)
    lin, st = started(constants["none"], q0=q), started(constants["none"], "foreshortening", q0=q)
    gap = np.hypot(st.xe - lin.xe, st.ye - lin.ye)
    short = abs(st.a12) + abs(st.a23)
    assert 0.2 * short < gap < 2.0 * short, (gap, short)
    assert st.do_step(0.0, 0.01) and lin.do_step(0.0, 0.01)
    assert np.isfinite(st.energy) and st.energy > 0


def test_bad_stiffening_value_names_the_parameter(constants):
    s = instantiate(PlantFmu, constants["none"], instance_name="plant")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.set_string([vr(s, "stiffening")], ["spin"])
    s.exit_initialization_mode()
    assert s.failure and "stiffening" in s.failure and "spin" in s.failure
    assert s.do_step(0.0, 0.01) is False
