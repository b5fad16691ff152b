"""The master's communication points are the doubles nearest to the exact decimal times."""

from fractions import Fraction

import numpy as np
import pytest

from flexrobot.runner.timegrid import TimeGrid

CASES = [("0.0", "0.01"), ("0.0", "0.05"), ("0.0", "0.1"), ("0.5", "0.001"), ("-1.25", "0.003"),
         ("0.0", "0.3333333333333333"), ("10.0", "2.5e-05"), ("0.0", "0.00025")]


@pytest.mark.parametrize("start, step", CASES)
def test_every_tick_is_the_nearest_double_to_the_decimal_time(start, step):
    g = TimeGrid(float(start), float(step))
    s, h = Fraction(start), Fraction(step)
    ks = list(range(0, 2000)) + [10 ** 5 + 7, 4 * 10 ** 6 + 1]
    exact = [float(s + k * h) for k in ks]  # Fraction -> float is correctly rounded
    assert [g.time(k) for k in ks] == exact
    assert g.times(2000).tolist() == exact[:2000]
    assert [g.step(d) for d in (1, 2, 5, 10, 100)] == [float(d * h) for d in (1, 2, 5, 10, 100)]
    assert [g.tick(g.time(k)) for k in ks] == ks


def test_floating_point_multiples_are_not_the_grid():
    # the point of the class: k * h is off the nearest double at many ticks, e.g. 35 * 0.01
    g = TimeGrid(0.0, 0.01)
    off = [k for k in range(1000) if g.time(k) != k * 0.01]
    assert 35 in off and len(off) > 100
    assert g.time(35) == 0.35 and 35 * 0.01 == 0.35000000000000003


def test_libcosims_nanosecond_clock_gives_the_same_times():
    # libcosim keeps time in integer nanoseconds and divides once by 1e9
    g = TimeGrid(0.0, 0.01)
    ns = np.arange(400) * 10_000_000
    assert g.times(400).tolist() == (ns / 1e9).tolist()


def test_a_grid_too_fine_for_exact_doubles_still_rounds_correctly():
    g = TimeGrid(0.1, 1e-17)
    assert g.times(3).tolist() == [float(Fraction("0.1") + k * Fraction("1e-17")) for k in range(3)]


@pytest.mark.parametrize("start, step", [(0.0, 0.0), (0.0, -0.1), (float("nan"), 0.1), (0.0, float("inf"))])
def test_bad_grids_are_refused(start, step):
    with pytest.raises(ValueError, match="step"):
        TimeGrid(start, step)
