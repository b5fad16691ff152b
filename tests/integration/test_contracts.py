"""The controller contracts in docs/fmus.md are generated (flexrobot.studies.contracts)."""

from __future__ import annotations

from pathlib import Path

import pytest

from flexrobot.studies.contracts import BEGIN, END, contracts_markdown, scene_contracts, splice

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "fmus.md"


@pytest.fixture(scope="module")
def generated():
    return contracts_markdown()


def test_docs_carry_the_generated_contracts(generated):
    text = DOC.read_text(encoding="utf-8")
    assert text.count(BEGIN) == 1 and text.count(END) == 1
    fresh = splice(text, generated)
    assert fresh == text, ("docs/fmus.md's controller contracts are stale: regenerate with\n"
                           "  python -c \"import flexrobot.app as a; a.install(); from pathlib import Path; "
                           "from flexrobot.studies.contracts import *; p = Path('docs/fmus.md'); "
                           "p.write_text(splice(p.read_text(), contracts_markdown()))\"")


def test_maneuver_controller_contract_is_54_inputs_and_10_outputs():
    from flexrobot.runner.scenes import ssp_dir

    (c,) = scene_contracts(ssp_dir() / "maneuver" / "SystemStructure.ssd")
    assert c.component == "controller" and c.period == pytest.approx(0.01)
    assert [(r.name, r.wired) for r in c.inputs] == [("q", 16), ("qd", 16), ("F0", 10), ("q_nom", 6), ("qd_nom", 6)]
    assert c.n_inputs == 54 and c.n_outputs == 10
    assert [r.name for r in c.outputs] == ["Fx1", "Fy1"] + [f"M{i}" for i in range(1, 9)]
    assert {r.peer for r in c.inputs} == {"plant", "generator"} and {r.peer for r in c.outputs} == {"plant"}


def test_splice_needs_the_markers():
    with pytest.raises(ValueError, match="markers"):
        splice("no markers here", BEGIN + "\n" + END + "\n")
