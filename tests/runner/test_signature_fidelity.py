"""The runner's model-signature check compares identities, not the declared fidelity part.

A ``model_signature`` may end with `` | fidelity: <text>`` (``FIDELITY_MARK``). Connected
components must agree on the text before it (a truly different robot is still refused); a
differing fidelity part (e.g. a plant with geometric stiffening behind controllers designed on
the paper's model) is accepted. Mock FMUs and plain data only: no robotics in the runner.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from flexrobot.errors import SignatureMismatch
from flexrobot.runner.sspwriter import Comp
from flexrobot.runner.structure import (FIDELITY_MARK, Connection, FmuInfo, VariableInfo, check_signatures,
                                        signature_identity)

R = "Real"
ROBOT = "robot/1 preset=a modes=5,5 params=0123"


def _info(sig):
    var = {"model_signature": VariableInfo("model_signature", 0, "String", "parameter", "fixed", sig)}
    return FmuInfo(Path("x.fmu"), "{guid}", "X", var)


@pytest.mark.parametrize("a, b, refused", [
    (ROBOT, ROBOT, False),
    (ROBOT, ROBOT + FIDELITY_MARK + "stiffening=foreshortening", False),       # fidelity only
    (ROBOT + FIDELITY_MARK + "x", ROBOT + FIDELITY_MARK + "y", False),
    (ROBOT, ROBOT.replace("modes=5,5", "modes=3,3"), True),                     # another robot
    (ROBOT, ROBOT.replace("modes=5,5", "modes=3,3") + FIDELITY_MARK + "stiffening=foreshortening", True),
    (ROBOT, ROBOT + " stiffening=foreshortening", True),                        # undeclared suffix
])
def test_identity_compared_fidelity_not(a, b, refused):
    fmus = {"ctl": _info(a), "plant": _info(b)}
    cons = [Connection("plant", "y", "ctl", "u")]
    if refused:
        with pytest.raises(SignatureMismatch, match="model_signature"):
            check_signatures("scene.ssd", fmus, {"ctl": {}, "plant": {}}, cons)
    else:
        check_signatures("scene.ssd", fmus, {"ctl": {}, "plant": {}}, cons)


def test_identity_is_the_text_before_the_mark():
    assert signature_identity(ROBOT) == ROBOT
    assert signature_identity(ROBOT + FIDELITY_MARK + "a | fidelity: b") == ROBOT


def test_the_robot_model_declares_the_runners_mark():
    """The core writes the format the runner reads (they share no import: layering)."""
    from flexrobot.robot import model

    assert model.FIDELITY_MARK == FIDELITY_MARK
    assert model.signature_identity(ROBOT + FIDELITY_MARK + "q") == signature_identity(ROBOT + FIDELITY_MARK + "q")


def test_run_accepts_a_fidelity_difference_and_refuses_another_robot(scene, capsys):
    from flexrobot.cli import main

    def make(name, sig_b):
        return scene(name, base_step=0.1, stop=0.3,
                     components=[Comp("src", "resources/source.fmu", outputs={"y": R}),
                                 Comp("a", "resources/signed.fmu", inputs={"u": R}, outputs={"y": R}),
                                 Comp("b", "resources/signed.fmu", inputs={"u": R}, outputs={"y": R},
                                      params={"model_signature": sig_b})],
                     connections=[("src", "y", "a", "u"), ("a", "y", "b", "u")])

    assert main(["run", str(make("fid", "sig-A" + FIDELITY_MARK + "stiffening=foreshortening")), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["run", str(make("other", "sig-B" + FIDELITY_MARK + "stiffening=foreshortening")), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "model_signature" in err and "'sig-A'" in err and "sig-B" in err
