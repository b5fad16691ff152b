"""``flexrobot pack`` carries the whole scene: a parameter set is bound into the packed SSD,
in the components' own (first) ParameterBindings, which is what libcosim reads."""

from __future__ import annotations

import zipfile

import pytest
from lxml import etree

from flexrobot.cli import main
from flexrobot.runner import run_scene

pytestmark = pytest.mark.integration
SSD = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"
SSV = "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}"


@pytest.fixture(scope="module")
def packed(tmp_path_factory):
    out = tmp_path_factory.mktemp("pack") / "maneuver-alpha1.ssp"
    assert main(["pack", "maneuver-alpha1", "-o", str(out)]) == 0
    return out


def first_binding(ssp, comp: str) -> dict[str, str]:
    with zipfile.ZipFile(ssp) as zf:
        root = etree.fromstring(zf.read("SystemStructure.ssd"))
    (el,) = [c for c in root.iter(f"{SSD}Component") if c.get("name") == comp]
    b = el.find(f"{SSD}ParameterBindings/{SSD}ParameterBinding")
    if b is None:
        return {}
    return {p.get("name"): p[0].get("value") for p in b.iter(f"{SSV}Parameter")}


def test_pack_binds_the_parameter_set_into_the_controllers_first_binding(packed, tmp_path):
    plain = tmp_path / "maneuver.ssp"
    assert main(["pack", "maneuver", "-o", str(plain)]) == 0
    base = first_binding(plain, "controller")                # what the scene's SSD binds itself
    assert "alpha" not in base
    assert first_binding(packed, "controller") == {**base, "alpha": "1.0"}   # merged, not replaced
    with zipfile.ZipFile(plain) as a, zipfile.ZipFile(packed) as b:
        assert a.read("SystemStructure.ssd") != b.read("SystemStructure.ssd")


def test_pack_refuses_an_unknown_parameter_set(tmp_path, capsys):
    out = tmp_path / "x.ssp"
    assert main(["pack", "maneuver", "--parameter-set", "alpha7", "-o", str(out)]) == 2
    assert "alpha7" in capsys.readouterr().err
    assert not out.exists()


def test_our_runner_runs_the_packed_set(packed):
    from flexrobot.runner.outcome import RUN_FAILURES

    with pytest.raises(RUN_FAILURES) as info:
        run_scene(packed, stop=0.5)
    # the portable scene's semantics (delay-compensated LQR): alpha = 1 diverges at 0.22 s
    # (0.24 s under the paper's zero-delay override)
    assert "plant" in str(info.value) and "0.22" in str(info.value)


def libcosim_run(ssp, stop: float = 0.5):
    """Run an archive in libcosim (its fixed-step algorithm: every slave steps on the previous
    step's values, like our Jacobi); return (controller.alpha after the first step, the end
    of the last successful step)."""
    from libcosimpy import _internal
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp))
    assert ex.num_slaves() == 3, _internal.get_last_error_message()
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)

    def dec(s):
        return s.decode() if isinstance(s, bytes) else s

    idx = {dec(i.name): i.index for i in ex.slave_infos()}
    ctrl = idx["controller"]
    vr = {dec(v.name): v.reference for v in ex.slave_variables(ctrl)}["alpha"]
    assert ex.step(), _internal.get_last_error_message()     # initialization + the first step
    alpha = obs.last_real_values(ctrl, [vr])[0]
    k = 1
    while k < round(stop / 0.01) and ex.step():
        k += 1
    return alpha, round(k * 0.01, 9)


def test_libcosim_reads_alpha_1_and_the_outcome_follows(packed, tmp_path):
    from flexrobot.runner.outcome import RUN_FAILURES

    alpha, t_last = libcosim_run(packed)
    plain = tmp_path / "maneuver.ssp"
    assert main(["pack", "maneuver", "-o", str(plain)]) == 0
    alpha_plain, t_last_plain = libcosim_run(plain)
    fails = {}
    with pytest.raises(RUN_FAILURES) as info:
        run_scene(packed, algorithm="jacobi", stop=0.5)
    fails["alpha1"] = info.value.t
    fails["maneuver"] = float(run_scene(plain, algorithm="jacobi", stop=0.5).time[-1])  # runs through
    print(f"\nlibcosim read-back: controller.alpha = {alpha!r} (plain pack: {alpha_plain!r})")
    print(f"libcosim last good step ends at {t_last} s (plain pack: {t_last_plain} s); "
          f"our runner under Jacobi fails at {fails['alpha1']} s ({fails['maneuver']} s)")
    assert alpha == 1.0 and alpha_plain == pytest.approx(0.1)
    # libcosim steps like our Jacobi master: the same failure time on the alpha1 archive, and
    # the plain archive runs through in both (the bound alpha = 1 is what makes it diverge)
    assert t_last == pytest.approx(fails["alpha1"], abs=1e-9)
    assert t_last_plain == pytest.approx(fails["maneuver"], abs=1e-9)
    assert t_last < t_last_plain
