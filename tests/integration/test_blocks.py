"""Built actuator and sampler FMUs in an SSP scene driven by a mock ramp source."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.integration

MOCKS = Path(__file__).parents[1] / "runner" / "mocks"
R = "Real"


@pytest.fixture(scope="module")
def source_fmu(tmp_path_factory):
    from pythonfmu.builder import FmuBuilder

    return Path(FmuBuilder.build_FMU(MOCKS / "flexrobot_mock_source.py", dest=tmp_path_factory.mktemp("src")))


def scene(tmp_path, source_fmu, *, slope, offset, act_params, smp_params, h, stop):
    from flexrobot.build import ensure_built
    from flexrobot.runner.sspwriter import Comp, write_scene

    fmus = {"resources/source.fmu": source_fmu,
            "resources/actuator_lim1992.fmu": ensure_built("actuator_lim1992"),
            "resources/sampler_lim1992.fmu": ensure_built("sampler_lim1992")}
    act_in = {f"u[{i}]": R for i in range(1, 11)}
    smp_in = {f"u[{i}]": R for i in range(1, 33)}
    comps = [Comp("src", "resources/source.fmu", outputs={"y": R}, params={"offset": offset, "slope": slope}),
             Comp("act", "resources/actuator_lim1992.fmu", inputs=act_in, outputs={"y[1]": R, "y[2]": R},
                  params=act_params),
             Comp("smp", "resources/sampler_lim1992.fmu", inputs=smp_in, outputs={"y[1]": R}, params=smp_params)]
    conns = [("src", "y", "act", f"u[{i}]") for i in range(1, 11)]
    conns += [("src", "y", "smp", f"u[{i}]") for i in range(1, 33)]
    folder = tmp_path / "blocks"
    write_scene(folder, "blocks", fmus=fmus, components=comps, connections=conns, base_step=h, stop=stop)
    return folder


def test_actuator_lag_and_sampler_in_a_scene(tmp_path, source_fmu):
    from flexrobot.runner import run_scene

    tau, h, T, d = 0.02, 0.001, 0.005, 2
    folder = scene(tmp_path, source_fmu, slope=0.0, offset=1.0, act_params={"tau": tau},
                   smp_params={"period_s": T, "delay": d}, h=h, stop=0.1)
    r = run_scene(folder, record=["act.y[[]1]", "smp.y[[]1]", "src.y"])
    # step from 0 to 1 at t = 0 (the source's initial output): exact lag response at every tick
    np.testing.assert_allclose(r["act.y[1]"], 1.0 - np.exp(-r.time / tau), rtol=0, atol=1e-13)
    # a step above tau/10 is refused with a clear message
    from flexrobot.errors import StepFailed
    with pytest.raises(StepFailed, match="tau/10"):
        run_scene(folder, step=0.005)


def test_sampler_zoh_delay_in_a_scene(tmp_path, source_fmu):
    from flexrobot.blocks.sampler import delayed_zoh
    from flexrobot.runner import run_scene

    h, T, d = 0.001, 0.005, 2
    folder = scene(tmp_path, source_fmu, slope=2.0, offset=0.5, act_params={"tau": 0.0},
                   smp_params={"period_s": T, "delay": d}, h=h, stop=0.05)
    r = run_scene(folder, record=["smp.y[[]1]", "src.y", "act.y[[]1]"])
    # Gauss-Seidel order src -> act -> smp: the sampler reads src.y(t_k) = 0.5 + 2 t_k; row k holds
    # what was published over [t_k, t_k+1)
    t = r.time[:-1]
    u = 0.5 + 2.0 * t
    np.testing.assert_allclose(r["smp.y[1]"][1:], delayed_zoh(t, t, u, T, d), rtol=0, atol=1e-14)
    # pass-through actuator (tau = 0): y = u exactly
    np.testing.assert_allclose(r["act.y[1]"][1:], u, rtol=0, atol=1e-14)
