"""Master semantics on mock components with an exact time grid."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from flexrobot.runner import run_scene
from flexrobot.runner.sspwriter import Comp

R = "Real"


def loop(scene, a=2.0, x0=1.0, h=0.05, stop=1.0, order=None):
    """integrator.x -> gain(k=-a) -> integrator.u : x' = -a x under ZOH."""
    return scene(
        "loop", base_step=h, stop=stop, order=order,
        components=[Comp("gain", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R}, params={"k": -a}),
                    Comp("integ", "resources/integrator.fmu", inputs={"u": R}, outputs={"x": R},
                         params={"x0": x0})],
        connections=[("integ", "x", "gain", "u"), ("gain", "y", "integ", "u")])


def test_gauss_seidel_loop_has_zero_delay(scene):
    a, x0, h = 2.0, 1.0, 0.05
    r = run_scene(loop(scene, a, x0, h), algorithm="gauss-seidel")
    k = np.arange(r.steps + 1)
    # gain reads x_k in the same macro step: explicit Euler, x_k = x0 (1 - a h)^k
    np.testing.assert_allclose(r["integ.x"], x0 * (1 - a * h) ** k, rtol=0, atol=1e-14)
    # the time column is the exact decimal grid, correctly rounded (not k * h in floating point)
    assert r.time.tolist() == [float(kk * Fraction(repr(h))) for kk in k.tolist()]
    assert any(t != kk * h for t, kk in zip(r.time.tolist(), k.tolist()))


def test_jacobi_loop_has_one_step_delay(scene):
    a, x0, h = 2.0, 1.0, 0.05
    r = run_scene(loop(scene, a, x0, h), algorithm="jacobi")
    # x_{k+1} = x_k - a h x_{k-1}, x_1 = x_0 (the gain's output after init is 0):
    # closed form with the roots of r^2 - r + a h = 0
    disc = np.sqrt(1 - 4 * a * h + 0j)
    r1, r2 = (1 + disc) / 2, (1 - disc) / 2
    B = (x0 - x0 * r1) / (r2 - r1)
    A = x0 - B
    k = np.arange(r.steps + 1)
    expected = (A * r1 ** k + B * r2 ** k).real
    np.testing.assert_allclose(r["integ.x"], expected, rtol=0, atol=1e-12)
    # and it differs from Gauss-Seidel
    gs = run_scene(loop(scene, a, x0, h), algorithm="gauss-seidel")
    assert np.max(np.abs(gs["integ.x"] - r["integ.x"])) > 1e-3


def test_order_against_the_loop(scene):
    """Integrator before gain: the integrator's first step sees the gain's initial output (0);
    afterwards the gain reads the fresh state, so x_k = x0 (1 - a h)^(k-1) for k >= 1."""
    a, x0, h = 2.0, 1.0, 0.05
    gs = run_scene(loop(scene, a, x0, h, order=["integ", "gain"]), algorithm="gauss-seidel")
    k = np.arange(gs.steps + 1)
    expected = np.where(k == 0, x0, x0 * (1 - a * h) ** np.maximum(k - 1, 0))
    np.testing.assert_allclose(gs["integ.x"], expected, rtol=0, atol=1e-14)
    # --order overrides the annotation
    gs2 = run_scene(loop(scene, a, x0, h, order=["integ", "gain"]), order=["gain"])
    np.testing.assert_allclose(gs2["integ.x"], x0 * (1 - a * h) ** k, atol=1e-14)


def chain(scene, h=0.1, slope=1.0):
    """ramp -> gain(k=3) -> integrator."""
    return scene(
        "chain", base_step=h, stop=1.0,
        components=[Comp("src", "resources/source.fmu", outputs={"y": R}, params={"offset": 0.0, "slope": slope}),
                    Comp("gain", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R}, params={"k": 3.0}),
                    Comp("integ", "resources/integrator.fmu", inputs={"u": R}, outputs={"x": R})],
        connections=[("src", "y", "gain", "u"), ("gain", "y", "integ", "u")])


def test_jacobi_is_gauss_seidel_delayed_by_one_step_per_connection(scene):
    folder = chain(scene)
    gs = run_scene(folder, algorithm="gauss-seidel")
    jac = run_scene(folder, algorithm="jacobi")
    # src is first in both: identical
    np.testing.assert_array_equal(gs["src.y"], jac["src.y"])
    # gain: one connection -> one step later (after the first, initial-value step)
    np.testing.assert_allclose(jac["gain.y"][2:], gs["gain.y"][1:-1], atol=1e-15)
    # GS: gain at step k sees y(t_k) = t_k -> 3 t_k; the integrator adds h * 3 t_k
    h = 0.1
    t = gs.time
    np.testing.assert_allclose(gs["gain.y"][1:], 3 * t[:-1], atol=1e-14)
    np.testing.assert_allclose(gs["integ.x"], 3 * h * h * np.arange(len(t)) * (np.arange(len(t)) - 1) / 2,
                               atol=1e-13)


def test_decimation_hits_the_right_ticks(scene):
    h = 0.1
    folder = scene(
        "dec", base_step=h, stop=1.2,
        components=[Comp("src", "resources/source.fmu", outputs={"y": R}, params={"offset": 0.0, "slope": 1.0}),
                    Comp("slow", "resources/counter.fmu", inputs={"u": R}, outputs={"n": "Integer"},
                         step_size_hint=0.3),
                    Comp("slower", "resources/counter.fmu", inputs={"u": R}, outputs={"n": "Integer"},
                         decimation=4)],
        connections=[("src", "y", "slow", "u"), ("src", "y", "slower", "u")])
    for alg in ("gauss-seidel", "jacobi"):
        r = run_scene(folder, algorithm=alg, record=["slow.*", "slower.*", "src.y"])
        ticks = {int(round(t / h)) for t in r["slow.last_t"] if t >= 0}
        assert ticks == {0, 3, 6, 9}, alg
        assert {int(round(t / h)) for t in r["slower.last_t"] if t >= 0} == {0, 4, 8}
        assert r.final["slow.n"] == 4 and r.final["slower.n"] == 3
        # a decimated component publishes when its step ends: rows k + d
        np.testing.assert_allclose(r["slow.last_h"][3:], 0.3, rtol=0, atol=1e-15)
        np.testing.assert_allclose(r["slower.last_h"][4:], 0.4, rtol=0, atol=1e-15)
        # step times are the decimal grid k*h correctly rounded (integer ticks, no accumulation)
        assert set(r["slow.last_t"][3:]) == {float(k * Fraction(repr(h))) for k in (0, 3, 6, 9)}
        # and each step ends exactly on the next point: h_k = t_{k+d} - t_k, libcosim's rule
        # (a constant 3 h = 0.3 s gives 0.6 + 0.3 = 0.8999999999999999)
        ends = {t + hh for t, hh in zip(r["slow.last_t"][3:].tolist(), r["slow.last_h"][3:].tolist())}
        assert ends == {float(k * Fraction(repr(h))) for k in (3, 6, 9, 12)}
        # zero-order hold: between its steps the counter's output does not change
        assert list(r["slow.n"][:10]) == [0, 0, 0, 1, 1, 1, 2, 2, 2, 3]
        assert list(r["slower.n"][:9]) == [0, 0, 0, 0, 1, 1, 1, 1, 2]
        # the input read at tick 6 (published at row 9) is the source's value at t_6 (GS)
        # or t_5 (Jacobi: one step of delay on the connection)
        held = r["slow.held_u"][9]
        assert held == pytest.approx(6 * h if alg == "gauss-seidel" else 5 * h, abs=1e-12)


def test_linear_transformation(scene):
    f, o = -2.5, 0.75
    folder = scene(
        "lt", base_step=0.1, stop=0.5,
        components=[Comp("src", "resources/source.fmu", outputs={"y": R}, params={"offset": 1.0, "slope": 2.0}),
                    Comp("gain", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R}, params={"k": 1.0})],
        connections=[("src", "y", "gain", "u", (f, o))])
    r = run_scene(folder)
    t = r.time
    np.testing.assert_allclose(r["gain.y"][1:], f * (1.0 + 2.0 * t[:-1]) + o, atol=1e-14)
    np.testing.assert_allclose(r["src.y"][1:], 1.0 + 2.0 * t[:-1], atol=1e-14)


def test_parameter_precedence(scene):
    from flexrobot.runner.sspwriter import ssv_xml

    def src_scene(params):
        return scene("prec", base_step=0.1, stop=0.2,
                     components=[Comp("src", "resources/source.fmu", outputs={"y": R}, params=params),
                                 Comp("gain", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R})],
                     connections=[("src", "y", "gain", "u")])

    # 1. FMU start value (offset = 1.0 in the mock)
    folder = src_scene({})
    assert run_scene(folder).final["src.y"] == 1.0
    # 2. SSD binding beats the start value
    folder = src_scene({"offset": 2.0, "slope": 10.0})
    r = run_scene(folder)
    assert r.final["src.y"] == pytest.approx(2.0 + 10.0 * 0.1)
    # 3. named parameter set beats the SSD (and leaves other bindings alone)
    (folder / "hi.ssv").write_text(ssv_xml("hi", {"src.offset": 3.0}))
    r = run_scene(folder, parameter_set="hi")
    assert r.final["src.y"] == pytest.approx(3.0 + 10.0 * 0.1)
    # 4. --set beats all
    r = run_scene(folder, parameter_set="hi", params={"src.offset": "4.0"})
    assert r.final["src.y"] == pytest.approx(4.0 + 10.0 * 0.1)
    assert r.structure.component("src").origins["offset"] == "--set"


def test_external_ssv_binding(scene):
    from flexrobot.runner.sspwriter import ssv_xml

    folder = scene("ext", base_step=0.1, stop=0.2,
                   components=[Comp("src", "resources/source.fmu", outputs={"y": R}, param_source="src.ssv"),
                               Comp("gain", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R})],
                   connections=[("src", "y", "gain", "u")])
    (folder / "src.ssv").write_text(ssv_xml("srcvals", {"offset": 7.0}))
    assert run_scene(folder).final["src.y"] == 7.0


def test_replace_swaps_the_fmu(scene, mock_fmus):
    folder = chain(scene)
    base = run_scene(folder)
    swapped = run_scene(folder, replace={"gain": mock_fmus["neg_gain"]})
    np.testing.assert_allclose(swapped["gain.y"], -base["gain.y"], atol=1e-15)
    assert swapped.final["integ.x"] == pytest.approx(-base.final["integ.x"])
    assert base.final["integ.x"] > 0


def test_several_instances_of_one_fmu(scene):
    folder = scene("multi", base_step=0.1, stop=0.3,
                   components=[Comp("src", "resources/source.fmu", outputs={"y": R}, params={"offset": 1.5}),
                               Comp("g1", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R}, params={"k": 2.0}),
                               Comp("g2", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R}, params={"k": -3.0})],
                   connections=[("src", "y", "g1", "u"), ("g1", "y", "g2", "u")])
    r = run_scene(folder)
    assert r.final["g1.y"] == 3.0 and r.final["g2.y"] == -9.0


def test_metrics_hook(scene, tmp_path, monkeypatch):
    mod = tmp_path / "flexrobot_test_metrics_mod.py"
    mod.write_text("def peak(result):\n"
                   "    return {'peak': float(abs(result.series['integ.x']).max()), 'n': len(result.time)}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    folder = scene("met", base_step=0.1, stop=1.0, order=["src", "integ"],
                   metrics={"module": "flexrobot_test_metrics_mod", "function": "peak", "record": "integ.*"},
                   components=[Comp("src", "resources/source.fmu", outputs={"y": R}, params={"offset": 1.0}),
                               Comp("integ", "resources/integrator.fmu", inputs={"u": R})],
                   connections=[("src", "y", "integ", "u")])
    r = run_scene(folder)
    assert r.metrics == {"peak": pytest.approx(1.0), "n": 11}
    assert "integ.x" in r.series and "integ.x0" in r.series
