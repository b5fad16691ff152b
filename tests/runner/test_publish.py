"""``flexrobot:Decimation publish="start"|"end"``: when a decimated discrete component publishes.

Mock scene on an exact grid: ramp source (every base step, y = t_k) -> gain (k = 1, decimated
by D: a discrete controller sampling the ramp) -> counter (records the input it read at each
of its steps). The counter's input at tick j shows exactly which sample of the gain reached it.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexrobot.errors import InvalidSystemStructure
from flexrobot.runner import run_scene
from flexrobot.runner.sspwriter import Comp

R = "Real"
H = 0.1
D = 4


def _scene(scene, publish=None, counter_decimation=None, name="pub", stop=2.4):
    folder = scene(
        name, base_step=H, stop=stop,
        components=[Comp("src", "resources/source.fmu", outputs={"y": R}, params={"offset": 0.0, "slope": 1.0}),
                    Comp("ctrl", "resources/gain.fmu", inputs={"u": R}, outputs={"y": R}, params={"k": 1.0},
                         decimation=D),
                    Comp("sink", "resources/counter.fmu", inputs={"u": R}, outputs={"n": "Integer"},
                         decimation=counter_decimation)],
        connections=[("src", "y", "ctrl", "u"), ("ctrl", "y", "sink", "u")],
        order=["src", "ctrl", "sink"])
    if publish is not None:  # the writer has no publish= yet: add it to the controller's annotation
        ssd = folder / "SystemStructure.ssd"
        text = ssd.read_text()
        old = f'<flexrobot:Decimation factor="{D}"/>'
        assert text.count(old) == 1
        ssd.write_text(text.replace(old, f'<flexrobot:Decimation factor="{D}" publish="{publish}"/>'))
    return folder


def _reads(r):
    """{tick j of a sink step: the input it read} from the counter's published outputs."""
    out = {}
    for t, u in zip(r["sink.last_t"], r["sink.held_u"]):
        if t >= 0:
            out[int(round(t / H))] = float(u)
    return out


def _sample(i, jacobi):
    """The controller's output computed at tick i: the ramp it read, t_i (GS: the source steps
    first) or t_{i-1} (Jacobi: one base step per connection); 0 before its first sample."""
    if i < 0:
        return 0.0
    return max(i - 1, 0) * H if jacobi else i * H


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_publish_start_removes_the_decimation_delay(scene, algorithm):
    jac = algorithm == "jacobi"
    start = _reads(run_scene(_scene(scene, "start"), algorithm=algorithm, record=["sink.*"]))
    end = _reads(run_scene(_scene(scene, "end", name="pub_end"), algorithm=algorithm, record=["sink.*"]))
    ticks = sorted(start)
    assert ticks == list(range(24)) == sorted(end)
    for j in ticks:
        if not jac:
            # "start": at t_j the sink sees the sample taken at the last sampling instant <= t_j,
            # a zero-order hold with no delay; "end": the one before, one period D late
            assert start[j] == pytest.approx(_sample((j // D) * D, jac), abs=1e-12), j
            assert end[j] == pytest.approx(_sample((j // D) * D - D, jac), abs=1e-12), j
        else:
            # Jacobi keeps its one base step per connection: "start" = the sample taken at the
            # last sampling instant <= t_{j-1}; "end" still waits for the step's end
            assert start[j] == pytest.approx(_sample(((j - 1) // D) * D if j else -1, jac), abs=1e-12), j
            assert end[j] == pytest.approx(_sample((j // D) * D - D, jac), abs=1e-12), j
    # the delay removed: D base steps (GS), D - 1 (Jacobi)
    shift = D if not jac else D - 1
    for j in ticks[2 * D:]:
        assert end[j] == pytest.approx(start[j - shift], abs=1e-12), j
    assert any(end[j] != pytest.approx(start[j], abs=1e-12) for j in ticks[2 * D:])


def test_default_is_end(scene):
    default = run_scene(_scene(scene, None, name="pub_default"), record=["sink.*", "ctrl.y"])
    end = run_scene(_scene(scene, "end", name="pub_end2"), record=["sink.*", "ctrl.y"])
    np.testing.assert_array_equal(default["sink.held_u"], end["sink.held_u"])
    np.testing.assert_array_equal(default["ctrl.y"], end["ctrl.y"])
    assert default.structure.component("ctrl").publish == "end"
    start = run_scene(_scene(scene, "start", name="pub_start2"), record=["ctrl.y"])
    assert start.structure.component("ctrl").publish == "start"
    # the recorded output: rows k+1..k+D hold the sample of tick k ("start"), rows k+D.. ("end")
    t = start.time
    rows = np.arange(1, len(t))
    np.testing.assert_allclose(start["ctrl.y"][1:], ((rows - 1) // D) * D * H, atol=1e-12)
    np.testing.assert_allclose(end["ctrl.y"][D:], ((np.arange(D, len(t)) - D) // D) * D * H, atol=1e-12)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_publish_start_to_a_decimated_consumer(scene, algorithm):
    """ctrl (factor 4) -> sink (factor 3): with "start" the sink reads the ctrl's latest sample;
    with "end" only what libcosim's lcm(4, 3) = 12 rule transfers."""
    jac = algorithm == "jacobi"
    start = _reads(run_scene(_scene(scene, "start", counter_decimation=3, name="pub_d3s"), algorithm=algorithm,
                             record=["sink.*"]))
    end = _reads(run_scene(_scene(scene, "end", counter_decimation=3, name="pub_d3e"), algorithm=algorithm,
                           record=["sink.*"]))
    assert sorted(start) == sorted(end) == list(range(0, 24, 3))

    for j in sorted(start):
        if not jac:
            # GS transfers when a component publishes: "start" at the ctrl's step, "end" D - 1 later
            assert start[j] == pytest.approx(_sample((j // D) * D, jac), abs=1e-12), j
            assert end[j] == pytest.approx(_sample((j // D) * D - D, jac), abs=1e-12), j
        else:
            # Jacobi "start": transfers at the end of macro step j - 1 ((k + 1) % 3 == 0)
            assert start[j] == pytest.approx(_sample(((j - 1) // D) * D if j else -1, jac), abs=1e-12), j
            # Jacobi "end": only at the ends of macro steps 11, 23 (lcm 12), carrying the ctrl's
            # step from tick 8, 20
            assert end[j] == pytest.approx(_sample((j // 12) * 12 - D if j >= 12 else -1, jac), abs=1e-12), j


def test_publish_value_is_validated(scene):
    folder = _scene(scene, "middle", name="pub_bad")
    with pytest.raises(InvalidSystemStructure) as ei:
        run_scene(folder)
    msg = str(ei.value)
    assert "SystemStructure.ssd" in msg and "'ctrl'" in msg and "publish='middle'" in msg
    assert "'end'" in msg and "'start'" in msg
