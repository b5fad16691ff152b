"""Execution.close() follows the FMI 2.0 state machine after a failed call (section 2.1.3).

After ``fmi2Error`` an instance may only be freed (or reset): no ``fmi2Terminate``. After
``fmi2Fatal`` no function of any instance of that FMU may be called, not even
``fmi2FreeInstance`` -- pythonfmu 0.7 has already released the instance's Python objects when
it returns ``fmi2Fatal``, and freeing it releases them a second time (a heap corruption that
aborted a CI run with ``free(): corrupted unsorted chunks``).
"""

from types import SimpleNamespace

import pytest

from flexrobot.runner.execution import Execution, Instance


def _instance(name, fmu, calls, worst):
    comp = SimpleNamespace(name=name, fmu=SimpleNamespace(path=fmu))
    slave = SimpleNamespace(freeInstance=lambda: calls.append((name, "fmi2FreeInstance")))
    fn = {"fmi2Terminate": lambda handle: calls.append((name, "fmi2Terminate"))}
    inst = Instance(comp, slave, fn, handle=object(), initialized=True)
    inst.worst = worst
    return inst


def _close(worst_by_name, fmu_by_name):
    calls = []
    ex = Execution.__new__(Execution)
    ex.instances = {n: _instance(n, fmu_by_name[n], calls, w) for n, w in worst_by_name.items()}
    ex._unzipdirs, ex._callbacks = {}, []
    ex.close()
    assert ex.instances == {}
    return calls


def test_after_success_every_instance_is_terminated_then_freed():
    calls = _close({"a": 0, "b": 1}, {"a": "a.fmu", "b": "b.fmu"})
    assert calls == [("b", "fmi2Terminate"), ("b", "fmi2FreeInstance"),
                     ("a", "fmi2Terminate"), ("a", "fmi2FreeInstance")]


@pytest.mark.parametrize("code", [2, 1])  # a discarded step or a warning still allows terminate
def test_a_discard_keeps_terminate(code):
    assert ("a", "fmi2Terminate") in _close({"a": code}, {"a": "a.fmu"})


def test_after_fmi2_error_the_instance_is_freed_without_terminate():
    calls = _close({"a": 3, "b": 0}, {"a": "a.fmu", "b": "b.fmu"})
    assert calls == [("b", "fmi2Terminate"), ("b", "fmi2FreeInstance"), ("a", "fmi2FreeInstance")]


def test_after_fmi2_fatal_no_instance_of_that_fmu_is_called():
    # "bad" and "twin" are two instances of one FMU; "other" is another FMU
    calls = _close({"bad": 4, "twin": 0, "other": 0},
                   {"bad": "raising.fmu", "twin": "raising.fmu", "other": "source.fmu"})
    assert calls == [("other", "fmi2Terminate"), ("other", "fmi2FreeInstance")]


def test_the_step_loop_records_the_status_it_refuses():
    inst = _instance("a", "a.fmu", [], 0)
    with pytest.raises(Exception, match="fmi2Fatal from fmi2DoStep"):
        inst.check(4, "fmi2DoStep", 0.5)
    assert inst.worst == 4
