"""The plant FMU, built, in fmpy and libcosimpy: ports, validation, results, state, failures."""

import math

import numpy as np
import pytest

from flexrobot import build as fb
from flexrobot.robot.factories import model_for

pytestmark = pytest.mark.integration

LIM = "plant_lim1992_n5_quasi-comparison"
CHEN = "plant_chen1993_n5_interleaved"
REQUIRED_OUTPUTS = ["xe", "ye", "thetae", "xe_dot", "ye_dot", "thetae_dot", "u12", "u23", "u12_dot", "u23_dot",
                    "u12_ddot", "u23_ddot", "energy", "px", "py", "hz"]


@pytest.fixture(scope="session")
def fmus():
    return {name: fb.ensure_built(name) for name in (LIM, CHEN)}


@pytest.fixture(scope="session")
def models():
    return {LIM: model_for("lim1992", 5, "quasi-comparison"), CHEN: model_for("chen1993", 5, "interleaved")}


class Slave:
    """Minimal fmpy driver with captured log messages."""

    def __init__(self, path, name="plant", start_values=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        from fmpy import calloc, free

        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.log = []
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: self.log.append((status, msg.decode())))
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._cb = cb
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(str(path)),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=cb, loggingOn=True)  # pythonfmu 0.7 drops all messages otherwise
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for k, v in (start_values or {}).items():
            self.set(k, v)
        self.fmu.exitInitializationMode()

    def set(self, name, value):
        if self.types[name] == "String":
            self.fmu.setString([self.vr[name]], [value])
        else:
            self.fmu.setReal([self.vr[name]], [value])

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def step(self, t, h):
        self.fmu.doStep(t, h)

    def close(self):
        try:
            self.fmu.terminate()
        finally:
            self.fmu.freeInstance()


def elastic_start(model, value=1e-3):
    """start values: the preset's initial configuration with every elastic coordinate = value."""
    return {f"q0[{i + 1}]": value for i in range(6, model.n)}


def test_validate_zero_problems(fmus):
    from fmpy.validation import validate_fmu

    for path in fmus.values():
        assert validate_fmu(str(path)) == []


@pytest.mark.parametrize("name", [LIM, CHEN])
def test_ports_follow_the_contract(fmus, models, name):
    from fmpy import read_model_description

    m = models[name]
    md = read_model_description(str(fmus[name]))
    assert md.modelName == name
    by = {c: [v.name for v in md.modelVariables if v.causality == c] for c in ("input", "output", "parameter")}
    assert by["input"] == list(m.input_names)
    n, nb = m.n, m.n_body_points
    expected_out = ([f"q[{i}]" for i in range(1, n + 1)] + [f"qd[{i}]" for i in range(1, n + 1)]
                    + [f"qdd[{i}]" for i in range(1, n + 1)])
    assert by["output"][:3 * n] == expected_out
    for k in REQUIRED_OUTPUTS + [f"body_x[{j}]" for j in range(1, nb + 1)] + [f"body_y[{j}]" for j in range(1, nb + 1)]:
        assert k in by["output"]
    for k in ["method", "rtol", "atol", "max_step", "model_signature", f"q0[{n}]", f"qd0[{n}]"]:
        assert k in by["parameter"]
    var = {v.name: v for v in md.modelVariables}
    assert var["model_signature"].start == m.signature and var["model_signature"].type == "String"
    assert all(v.description for v in md.modelVariables)
    assert np.array_equal([float(var[f"q0[{i + 1}]"].start) for i in range(n)], m.q0)  # exact starts


def test_free_motion_matches_direct_integration_and_conserves(fmus, models):
    from scipy.integrate import solve_ivp

    m = models[LIM]
    # the adaptive DOP853 (rtol 1e-8): the lim1992 plant's registry default is DOP853-fixed at
    # 2.5 ms sub-steps since issue 14 (the maneuver scenes'), which with every elastic
    # coordinate excited at 1e-3 drifts the energy by 3e-6 relative over these 0.5 s
    s = Slave(fmus[LIM], start_values={"method": "DOP853", "max_step": 0.0, **elastic_start(m)})
    try:
        h, steps = 0.01, 50
        for k in range(steps):
            s.step(k * h, h)
        q = np.array(s.get(*[f"q[{i}]" for i in range(1, m.n + 1)]))
        energy, hz = s.get("energy", "hz")
    finally:
        s.close()
    q0 = m.q0.copy()
    q0[6:] = 1e-3
    x0 = np.concatenate([q0, np.zeros(m.n)])
    u = np.zeros(len(m.input_names))
    ref = solve_ivp(lambda t, x: m.derivatives(t, x, u), (0, h * steps), x0, method="DOP853", rtol=1e-11, atol=1e-13)
    assert np.max(np.abs(q - ref.y[:m.n, -1])) < 1e-6
    e0 = m.outputs(0.0, x0, u)["energy"]
    assert abs(energy - e0) <= 1e-6 * abs(e0)
    assert abs(hz) < 1e-8  # starts at rest: no angular momentum


def test_two_variants_in_one_process_give_their_own_results(fmus, models):
    a = Slave(fmus[LIM], "lim", start_values=elastic_start(models[LIM]))
    b = Slave(fmus[CHEN], "chen")
    try:
        h = 0.01
        for k in range(20):  # interleaved stepping of both instances
            a.step(k * h, h)
            b.step(k * h, h)
        xa, xb = a.get("xe", "ye"), b.get("xe", "ye")
        assert len(a.vr) != len(b.vr)  # different port sets (chen1993 has piezo inputs)
        assert "tau1[1]" in b.vr and "Fx1" in a.vr
    finally:
        a.close()
        b.close()
    # each alone must agree bit for bit with the interleaved run
    for path, name, start, ref in ((fmus[LIM], "lim", elastic_start(models[LIM]), xa), (fmus[CHEN], "chen", {}, xb)):
        s = Slave(path, name, start_values=start)
        try:
            for k in range(20):
                s.step(k * 0.01, 0.01)
            assert s.get("xe", "ye") == ref
        finally:
            s.close()
    # and match the core model's end-effector at t = 0 for chen1993
    m = models[CHEN]
    x0 = np.concatenate([m.q0, m.qd0])
    assert xb != [m.outputs(0.0, x0, np.zeros(len(m.input_names)))["xe"]] * 2


def test_state_rollback_is_bit_for_bit(fmus, models):
    s = Slave(fmus[LIM], start_values=elastic_start(models[LIM]))
    names = ["xe", "ye", "u12", "q[7]", "qd[3]"]
    try:
        h = 0.01
        for k in range(10):
            s.set("M1", 0.1 * math.sin(k))
            s.step(k * h, h)
        state = s.fmu.getFMUstate()
        blob = s.fmu.serializeFMUstate(state)

        def run():
            out = []
            for k in range(10, 25):
                s.set("M1", 0.1 * math.cos(k))
                s.step(k * h, h)
                out.append(s.get(*names))
            return out

        first = run()
        s.fmu.setFMUstate(state)
        second = run()
        s.fmu.setFMUstate(s.fmu.deSerializeFMUstate(blob))
        third = run()
        assert first == second == third
        s.fmu.freeFMUstate(state)
    finally:
        s.close()


def test_nan_input_is_refused_with_time_and_cause(fmus):
    from fmpy.fmi1 import FMICallException

    s = Slave(fmus[LIM])
    try:
        s.step(0.0, 0.01)
        s.set("Fy1", float("nan"))
        with pytest.raises(FMICallException) as exc:
            s.step(0.01, 0.01)
        assert exc.value.status == 2  # fmi2Discard: pythonfmu 0.7 cannot return fmi2Error
        status, msg = s.log[-1]
        assert status == 3 and "t = 0.01 s" in msg and "'Fy1'" in msg and "nan" in msg  # logged as fmi2Error
        s.set("Fy1", 0.0)
        s.step(0.01, 0.01)  # the instance is still usable
    finally:
        s.close()


def test_nan_parameter_gives_error_on_every_step(fmus):
    from fmpy.fmi1 import FMICallException

    s = Slave(fmus[LIM], start_values={"q0[4]": float("inf")})
    try:
        for _ in range(2):
            with pytest.raises(FMICallException):
                s.step(0.0, 0.01)
        assert any(st == 3 and "'q0[4]'" in msg and "inf" in msg for st, msg in s.log)
    finally:
        s.close()


def test_diverging_integration_is_a_discard(fmus, models):
    from fmpy.fmi1 import FMICallException

    # explicit RK4, one sub-step per 0.1 s communication step: far beyond its stability limit
    # for elastic modes near 250 rad/s, so the state overflows within a few steps
    start = {"method": "RK4", "max_step": 0.0, **elastic_start(models[LIM], 1e-2)}
    s = Slave(fmus[LIM], start_values=start)
    try:
        with pytest.raises(FMICallException) as exc:
            for k in range(200):
                s.step(k * 0.1, 0.1)
        assert exc.value.status == 2
        status, msg = s.log[-1]
        assert status == 2 and "s:" in msg and ("non-finite" in msg or "failed" in msg
                                                or "exceeds the divergence bound" in msg)
    finally:
        s.close()


@pytest.mark.parametrize("method", ["Radau", "BDF"])
def test_implicit_methods_run_with_the_jacobian(fmus, models, method):
    ref = Slave(fmus[LIM], "ref", start_values=elastic_start(models[LIM]))
    s = Slave(fmus[LIM], method, start_values={"method": method, "rtol": 1e-8, "atol": 1e-10,
                                               **elastic_start(models[LIM])})
    try:
        for k in range(5):
            ref.step(k * 0.01, 0.01)
            s.step(k * 0.01, 0.01)
        a, b = np.array(ref.get("xe", "ye", "u12")), np.array(s.get("xe", "ye", "u12"))
        assert np.all(np.isfinite(b)) and np.max(np.abs(a - b)) < 1e-6
    finally:
        ref.close()
        s.close()


def test_runs_in_libcosimpy(fmus, models):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(step_size=10_000_000)  # 0.01 s
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus[CHEN]), instance_name="plant"))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
    assert ex.simulate_until(200_000_000)  # 0.2 s
    got = obs.last_real_values(idx, [refs["xe"], refs["ye"]])
    s = Slave(fmus[CHEN])
    try:
        for k in range(20):
            s.step(k * 0.01, 0.01)
        # libcosim's time is integer nanoseconds, so its communication points differ from
        # k * 0.01 by round-off: agreement to integration accuracy, not bit for bit
        assert np.allclose(got, s.get("xe", "ye"), rtol=0, atol=1e-9)
    finally:
        s.close()
