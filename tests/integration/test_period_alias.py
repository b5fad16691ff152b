"""An old scene that binds the renamed period parameter ``T`` still runs at the bound period,
in our runner and in libcosim (issue 11 item 3): the built FMU declares ``T`` beside
``period_s``; setting ``T`` sets ``period_s`` and logs a deprecation warning.

The scene: the docking target alone, ``T = 0.002`` s bound in the SSD, base step 0.002 s. With
the default period (0.001 s) the FMU refuses a 0.002 s step, so a run that goes through and a
``period_s`` read back as 0.002 both show that the old binding took effect.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexrobot.build import ensure_built
from flexrobot.runner import pack_scene, run_scene
from flexrobot.runner.api import load_scene, open_scene
from flexrobot.runner.execution import Execution
from flexrobot.runner.sspwriter import Comp, write_scene

pytestmark = pytest.mark.integration
PERIOD = 0.002
STEPS = 5


@pytest.fixture(scope="module")
def old_scene(tmp_path_factory):
    fmu = ensure_built("target_eq71")
    folder = tmp_path_factory.mktemp("period") / "old-T"
    write_scene(folder, "old-T", fmus={"resources/target_eq71.fmu": fmu}, base_step=PERIOD, stop=STEPS * PERIOD,
                components=[Comp("target", "resources/target_eq71.fmu", outputs={"t_sample": "Real"},
                                 params={"T": PERIOD})], connections=[])
    return folder


def _vr(structure, comp, var):
    c = next(c for c in structure.components if c.name == comp)
    return c.fmu.variables[var].vr


def test_old_binding_takes_effect_in_our_runner(old_scene):
    with open_scene(old_scene) as ref:
        structure = load_scene(ref)
    comp = structure.components[0]
    assert comp.parameters == {"T": PERIOD}
    with Execution(structure) as ex:
        ex.initialize()
        inst = ex.instances["target"]
        got = inst.slave.getReal([_vr(structure, "target", "period_s"), _vr(structure, "target", "T")])
        warnings = [m for s, _, m in inst.log if s == 1]
    assert got == [PERIOD, PERIOD]
    assert any("'T' is deprecated" in m and "period_s" in m for m in warnings), list(inst.log)
    res = run_scene(old_scene)
    # a time source: do_step(t_k, T) publishes the sample of t_k + T, so the row at t_k shows t_k
    np.testing.assert_allclose(res["target.t_sample"], np.arange(STEPS + 1) * PERIOD, rtol=0, atol=1e-15)
    # the same scene without the binding runs at the default period and is refused
    with open_scene(old_scene) as ref:
        s2 = load_scene(ref, params={"target.T": 0.001})
    with pytest.raises(Exception, match="period|does not match"):
        from flexrobot.runner.api import run_structure
        run_structure(s2)


def test_old_binding_takes_effect_in_libcosim(old_scene, tmp_path):
    from libcosimpy import _internal
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    ssp = pack_scene(old_scene, tmp_path / "old-T.ssp")
    ex = CosimExecution.from_ssp_file(str(ssp))
    assert ex.num_slaves() == 1, _internal.get_last_error_message()
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)

    def dec(s):
        return s.decode() if isinstance(s, bytes) else s

    idx = {dec(i.name): i.index for i in ex.slave_infos()}["target"]
    vrs = {dec(v.name): v.reference for v in ex.slave_variables(idx)}
    samples = []
    for _ in range(STEPS):
        assert ex.step(), _internal.get_last_error_message()
        samples.append(obs.last_real_values(idx, [vrs["t_sample"]])[0])
    assert obs.last_real_values(idx, [vrs["period_s"], vrs["T"]]) == [PERIOD, PERIOD]
    # after the step from t_k the target publishes y_t(t_k + T) (a time source, every master alike)
    np.testing.assert_allclose(samples, (np.arange(STEPS) + 1) * PERIOD, rtol=0, atol=1e-15)
