"""Interoperability: a packed scene runs in libcosim and in our runner (Jacobi) alike."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexrobot.runner import pack_scene, run_scene
from flexrobot.runner.sspwriter import Comp, write_scene

pytestmark = pytest.mark.integration
MOCKS = Path(__file__).resolve().parents[1] / "runner" / "mocks"
R = "Real"


@pytest.fixture(scope="module")
def packed(tmp_path_factory):
    from pythonfmu.builder import FmuBuilder

    tmp = tmp_path_factory.mktemp("interop")
    fmus = {}
    for key in ("source", "gain", "integrator", "counter"):
        fmus[f"resources/{key}.fmu"] = FmuBuilder.build_FMU(MOCKS / f"flexrobot_mock_{key}.py", dest=tmp)
    folder = tmp / "interop"
    write_scene(folder, "interop", fmus=fmus, base_step=0.01, stop=0.5, generated_by=__name__, components=[
        Comp("src", "resources/source.fmu", outputs={"y": R}, params={"offset": 0.5, "slope": 2.0}),
        Comp("gain", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R}, params={"k": -1.5}),
        Comp("integ", "resources/integrator.fmu", inputs={"u": R}, outputs={"x": R}, params={"x0": 1.0}),
        Comp("fb", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R}, params={"k": -4.0}),
        Comp("sum", "resources/integrator.fmu", inputs={"u": R}, outputs={"x": R}),
        Comp("slow", "resources/counter.fmu", inputs={"u": R}, outputs={"held_u": R}, step_size_hint=0.03),
    ], connections=[
        ("src", "y", "gain", "u"),
        ("gain", "y", "integ", "u", (2.0, 0.25)),     # LinearTransformation
        ("integ", "x", "fb", "u"),
        ("fb", "y", "sum", "u"),
        ("integ", "x", "slow", "u"),
    ])
    return pack_scene(folder, tmp / "interop.ssp")


def run_libcosim(ssp: Path, names: list[str], n: int) -> np.ndarray:
    from libcosimpy import _internal
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp))
    assert ex.num_slaves() == 6, _internal.get_last_error_message()
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)

    def dec(s):
        return s.decode() if isinstance(s, bytes) else s

    idx = {dec(i.name): i.index for i in ex.slave_infos()}
    refs = {}
    for name in names:
        comp, var = name.split(".", 1)
        refs[name] = (idx[comp], {dec(v.name): v.reference for v in ex.slave_variables(idx[comp])}[var])
    rows = []
    for _ in range(n):
        assert ex.step(), _internal.get_last_error_message()
        rows.append([obs.last_real_values(i, [vr])[0] for i, vr in refs.values()])
    return np.array(rows)


def test_packed_scene_agrees_with_libcosim(packed):
    ours = run_scene(packed, algorithm="jacobi")
    names = ["src.y", "gain.y", "integ.x", "fb.y", "sum.x", "slow.held_u"]
    assert set(names) <= set(ours.series)
    theirs = run_libcosim(packed, names, ours.steps)
    mine = np.column_stack([ours[n][1:] for n in names])
    np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-12)
    assert np.ptp(mine[:, 2]) > 0.1  # the comparison is not trivially between constants
    # Gauss-Seidel differs from libcosim (it has no delay)
    gs = run_scene(packed, algorithm="gauss-seidel")
    assert np.max(np.abs(gs["integ.x"][1:] - theirs[:, 2])) > 1e-4
