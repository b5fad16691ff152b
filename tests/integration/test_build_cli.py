"""``flexrobot build --preset P --modes N --family F`` builds any plant variant."""

import pytest

from flexrobot import build as fb
from flexrobot.cli import main

pytestmark = pytest.mark.integration


def test_build_plant_variant_from_cli(tmp_path, capsys):
    rc = main(["build", "--preset", "lim1992", "--modes", "3", "--family", "clamped-free", "--out", str(tmp_path)])
    assert rc == 0
    fmu = tmp_path / "plant_lim1992_n3_clamped-free.fmu"
    assert fmu.is_file() and str(fmu) in capsys.readouterr().out
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    assert md.modelName == "plant_lim1992_n3_clamped-free"
    assert md.coSimulation.modelIdentifier == "FlexrobotPlantLim1992N3Cf"
    assert "q[12]" in {v.name for v in md.modelVariables}  # 6 rigid + 3 + 3 elastic
    assert not fb.REGISTRY["plant_lim1992_n3_clamped-free"].default


def test_cli_errors_are_clean(tmp_path, capsys):
    assert main(["build", "--modes", "3", "--out", str(tmp_path)]) == 2
    assert main(["build", "no_such_fmu", "--out", str(tmp_path)]) == 2
    assert main(["build", "--preset", "nope", "--modes", "3", "--family", "interleaved", "--out", str(tmp_path)]) == 2
    assert "error" in capsys.readouterr().err
