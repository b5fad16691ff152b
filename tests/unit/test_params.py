"""Parameter validation and presets."""

import math

import pytest

from flexrobot.errors import InvalidParameter
from flexrobot.robot.presets import preset


@pytest.mark.parametrize("field,value", [("arm1_mass", 0.0), ("arm2_length", -5.0), ("arm1_EI", -1.0),
                                         ("ee_mass", 0.0), ("base_mass", math.nan)])
def test_bad_parameter_names_field_and_value(field, value):
    with pytest.raises(InvalidParameter) as e:
        preset("lim1992", **{field: value})
    assert field in str(e.value) and repr(value) in str(e.value)


def test_negative_mode_count():
    with pytest.raises(InvalidParameter, match="modes1.*-1"):
        preset("lim1992", modes1=-1)


def test_unknown_preset_and_field():
    with pytest.raises(InvalidParameter, match="preset"):
        preset("lim1993")
    with pytest.raises(InvalidParameter, match="not a RobotParams field"):
        preset("chen1993", arm3_length=1.0)


def test_presets_values():
    p = preset("lim1992")
    assert (p.modes1, p.family, p.normalized, p.n) == (5, "quasi-comparison", True, 16)
    assert p.base_J == 20.0 and p.arm1_length == 5.0 and p.ee_J == 3.0
    c = preset("chen1993")
    assert (c.family, c.normalized, c.eta0) == ("interleaved", False, 0.01)
    assert c.q_rigid0[1] == -15.0 and abs(c.q_rigid0[4] - 0.4775 * math.pi) < 1e-15
    assert len(preset("chen1993", modes=3).piezo_positions2) == 3
    # the frozen dataclass cannot be mutated
    with pytest.raises(Exception):
        p.arm1_mass = 2.0
