"""``flexrobot bench plant3d --kernel`` and ``--budget``: their structure and the budget's
attribution of a stack (no timings are asserted)."""

import sys

import pytest

from flexrobot.kernel import chain3d
from flexrobot.studies import plant3d_bench as pb


class OutOfPlaneVibration:                    # the name the budget looks for, as in the law
    def step(self):
        return pb._category(sys._getframe())


class LiapunovTracker3D:
    def step(self):
        return pb._category(sys._getframe())

    def calls_the_law(self):
        return OutOfPlaneVibration().step()    # the innermost named frame counts


class Outer:
    def step(self):
        return LiapunovTracker3D().calls_the_law()


def test_budget_attributes_the_innermost_law():
    assert OutOfPlaneVibration().step() == "out-of-plane law"
    assert LiapunovTracker3D().step() == "tracker3d"
    assert Outer().step() == "out-of-plane law"
    assert pb._category(sys._getframe()) == "start-up, build check and teardown"


def test_kernel_bench_rows():
    if not chain3d.status()["compiled"]:
        pytest.skip("compiled 3-D kernel unavailable")
    res = pb.kernel_bench(repeat=1)
    whats = {(r["model"], r["what"]) for r in res["rows"]}
    assert ("docking-3d plant", "rhs") in whats and ("tracker3d rigid model", "ee_kinematics") in whats
    assert len(res["rows"]) == 8
    for r in res["rows"]:
        assert r["numpy_cpu_us"] > 0 and r["compiled_cpu_us"] > 0
    assert len(res["load_average"]) == 2 and res["kernel"]["compiled"]
