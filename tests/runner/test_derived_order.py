"""The Gauss-Seidel order derived from ModelStructure dependencies; algebraic loops named."""

from __future__ import annotations

from types import MappingProxyType

import pytest

from flexrobot.errors import AlgebraicLoop
from flexrobot.runner.structure import Connection, FmuInfo, VariableInfo, derived_order


def _fmu(deps):
    """A mock FMU with input u and output y; ``deps`` is y's dependencies (None: undeclared)."""
    v = {"u": VariableInfo("u", 1, "Real", "input", "continuous"),
         "y": VariableInfo("y", 2, "Real", "output", "continuous", None, deps)}
    return FmuInfo(None, "g", "m", MappingProxyType(v))


def test_feedthrough_pair_in_a_loop_is_reported_by_name():
    fmus = {"a": _fmu(("u",)), "b": _fmu(("u",)), "c": _fmu(())}
    cons = [Connection("a", "y", "b", "u"), Connection("b", "y", "a", "u"), Connection("c", "y", "a", "u")]
    with pytest.raises(AlgebraicLoop) as info:
        derived_order(["c", "a", "b"], cons, fmus, "scene.ssd")
    assert set(info.value.components) == {"a", "b"}
    assert "a -> b -> a" in str(info.value) or "b -> a -> b" in str(info.value)


def test_feedthrough_orders_source_before_sink_and_dostep_outputs_break_loops():
    fmus = {"plant": _fmu(()), "ctrl": _fmu(("u",)), "filt": _fmu(("u",))}
    cons = [Connection("plant", "y", "filt", "u"), Connection("filt", "y", "ctrl", "u"),
            Connection("ctrl", "y", "plant", "u")]      # the loop is cut by plant's dependencies=""
    # edges filt -> ctrl -> plant only (plant -> filt is consumed in the next macro step)
    assert derived_order(["ctrl", "plant", "filt"], cons, fmus) == ("filt", "ctrl", "plant")


def test_undeclared_dependencies_keep_the_ssd_order():
    fmus = {"a": _fmu(None), "b": _fmu(None)}
    cons = [Connection("a", "y", "b", "u"), Connection("b", "y", "a", "u")]
    assert derived_order(["b", "a"], cons, fmus) == ("b", "a")


@pytest.mark.parametrize("scene", ["maneuver", "docking-case1", "docking-case2"])
def test_shipped_portable_scenes_derive_an_order_without_loop(scene):
    from flexrobot.runner import load_scene, open_scene

    with open_scene(scene) as ref:
        st = load_scene(ref)
    assert st.order_origin is None
    assert not any(st.feedthrough(c) for c in st.connections)   # every output: dependencies=""
