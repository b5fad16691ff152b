"""The compiled 3-D chain kernel (flexrobot.kernel.chain3d) against the numpy reference model.

Tolerances are issue 14's: M and h within 1e-13 relative to their largest entry; v̇ by its
backward error ‖M v̇ + h + K q_e − Q* u‖ ≤ 1e-13 (‖M‖‖v̇‖ + ‖h‖ + ‖K q_e‖ + ‖Q* u‖) (M is
ill-conditioned: two correct summation orders give v̇ differing by ~1e-10 relative, so v̇ is not
compared entry by entry); trajectories within 1e-9 m over a hinge-torque case of the
docking-3d plant. Under FLEXROBOT_REQUIRE_KERNEL=1 a missing compiled kernel fails these tests
instead of skipping them.
"""

import dataclasses
import functools
import os
import warnings

import numpy as np
import pytest

from flexrobot import kernel
from flexrobot.errors import SingularConfiguration
from flexrobot.kernel import chain3d
from flexrobot.numerics.integrator import Stepper
from flexrobot.robot3d.factories import docking3d_models, model3d_for
from flexrobot.robot3d.model import ChainModel
from flexrobot.robot3d.spec import Hinge3D

REQUIRED = os.environ.get(kernel.ENV_REQUIRE, "").strip() not in ("", "0")


def _need_kernel():
    st = chain3d.status()
    if not st["compiled"]:
        if REQUIRED:
            pytest.fail(f"FLEXROBOT_REQUIRE_KERNEL=1 but the compiled 3-D kernel is unavailable: {st['reason']}")
        pytest.skip(f"compiled 3-D kernel unavailable: {st['reason']}")


@functools.lru_cache(maxsize=None)
def _docking():
    return docking3d_models()


@functools.lru_cache(maxsize=None)
def _variant(name):
    """Chains covering the kernel's branches: the docking-3d plant (quaternion base, inertial
    base force, rates hinges zy/zy/zyx, two flexible arms, piezo inputs) and its rigid tracker
    model; lim1992 with Euler base angles, body-axes base force and point torquers; a
    Timoshenko chain with torsion; quasi-velocity hinges; locked velocities."""
    if name == "docking":
        return _docking()[0]
    if name == "docking-rigid":
        return _docking()[2]
    if name == "lim1992-euler-torquers":
        return model3d_for(dict(preset="lim1992", modes=2, attitude="euler", hinges="spatial"), kernel="compiled")[0]
    if name == "chen1993-timoshenko-torsion":
        return model3d_for(dict(preset="chen1993", modes=3, theory="timoshenko", torsion=2, hinges="planar"),
                           kernel="compiled")[0]
    base = model3d_for(dict(preset="lim1992", modes=1, hinges="planar", attitude="euler"), kernel="compiled")[0]
    if name == "quasi-hinges":                 # torsion: the arms have inertia about their axis
        base = model3d_for(dict(preset="lim1992", modes=1, torsion=1, hinges="planar", attitude="euler"),
                           kernel="compiled")[0]
        hinges = tuple(Hinge3D("zyx", offset=h.offset, velocities="quasi") for h in base.chain.hinges)
        return ChainModel(dataclasses.replace(base.chain, hinges=hinges), kernel="compiled")
    if name == "locked":
        return ChainModel(base.chain, locked=("Vz", "wx", "wy"), kernel="compiled")
    raise KeyError(name)


VARIANTS = ["docking", "docking-rigid", "lim1992-euler-torquers", "chen1993-timoshenko-torsion", "quasi-hinges",
            "locked"]


def _pair(name):
    _need_kernel()
    comp = _variant(name)
    assert comp.kernel == "compiled" and isinstance(comp._kernel, chain3d.Chain3DKernel)
    ref = comp.reference()
    assert ref.kernel == "numpy" and ref._kernel is None
    return ref, comp


def _states(model, count=4, seed=0):
    """Random states: coordinates ±0.3 (rad, m) about the default ones, elastic coordinates
    of 1e-2, velocities of 1 per s, inputs of 10 (N, N m); a quaternion is renormalized."""
    rng = np.random.default_rng(seed)
    el = np.zeros(model.nq, bool)
    for s in model.eq.values():
        el[s] = True
    for _ in range(count):
        q = model.q0 + np.where(el, 1e-2, 0.3) * rng.standard_normal(model.nq)
        if model.na == 4:
            q[3:7] /= np.linalg.norm(q[3:7])
        v = rng.standard_normal(model.nv)
        v[list(model.locked)] = 0.0
        u = 10.0 * rng.standard_normal(model.nu)
        yield q, v, u


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(a)), 1e-300))


@pytest.mark.parametrize("name", VARIANTS)
def test_mass_matrix_and_h_match_numpy(name):
    ref, comp = _pair(name)
    for q, v, _ in _states(ref):
        M0, h0 = ref.mass_and_h(q, v)
        M1, h1 = comp.mass_and_h(q, v)
        assert _rel(M0, M1) <= 1e-13 and _rel(h0, h1) <= 1e-13, (name, _rel(M0, M1), _rel(h0, h1))
        assert _rel(ref.mass_matrix(q), comp.mass_matrix(q)) <= 1e-13
        assert np.array_equal(comp.mass_matrix(q), comp.mass_matrix(q).T)


@pytest.mark.parametrize("name", VARIANTS)
def test_vdot_backward_error(name):
    ref, comp = _pair(name)
    fr = ref._free
    for q, v, u in _states(ref, seed=1):
        vd = comp.vdot(q, v, u)
        M, h = ref.mass_and_h(q, v)
        Kq = ref.stiffness_force(q)
        Eu = ref.input_matrix(q) @ u
        r = (M @ vd + h + Kq - Eu)[fr]
        scale = (np.linalg.norm(M, 2) * np.linalg.norm(vd) + np.linalg.norm(h) + np.linalg.norm(Kq)
                 + np.linalg.norm(Eu))
        assert np.linalg.norm(r) <= 1e-13 * scale, (name, np.linalg.norm(r) / scale)
        assert np.all(vd[list(ref.locked)] == 0.0)
        # and it is the reference's v̇ up to the conditioning of M
        assert _rel(ref.vdot(q, v, u), vd) <= 1e-6


@pytest.mark.parametrize("name", VARIANTS)
def test_qdot_and_outputs_match_numpy(name):
    ref, comp = _pair(name)
    for q, v, u in _states(ref, count=3, seed=2):
        assert _rel(ref.qdot(q, v), comp.qdot(q, v)) <= 1e-13
        x = np.concatenate([q, v])
        o0, o1 = ref.outputs(0.0, x, u), comp.outputs(0.0, x, u)
        assert set(o0) == set(o1)
        for key in o0:
            if key == "vdot":
                continue                       # by its backward error above
            a = np.asarray(o0[key], float)
            assert np.asarray(o1[key]).shape == a.shape, key
            assert np.max(np.abs(a - np.asarray(o1[key], float))) <= 1e-12 * max(np.max(np.abs(a)), 1.0), \
                (name, key)
        if (ref.nb - 1) not in ref.flex:       # the trackers' end-effector kinematics
            for a, b in zip(ref.ee_kinematics(q, v), comp.ee_kinematics(q, v)):
                assert a.shape == b.shape and _rel(a, b) <= 1e-13, name
        xd0, xd1 = ref.derivatives(0.0, x, u), comp.derivatives(0.0, x, u)
        assert _rel(xd0[:ref.nq], xd1[:ref.nq]) <= 1e-13
        assert _rel(xd0[ref.nq:], xd1[ref.nq:]) <= 1e-6


def test_euler_singularity_raises_as_the_reference():
    ref, comp = _pair("lim1992-euler-torquers")
    q = ref.q0.copy()
    q[4] = np.pi / 2                           # zyx base: the second angle at the chart's boundary
    v = np.ones(ref.nv)
    with pytest.raises(SingularConfiguration) as e0:
        ref.qdot(q, v, 0.25)
    with pytest.raises(SingularConfiguration) as e1:
        comp.qdot(q, v, 0.25)
    assert str(e0.value) == str(e1.value)
    with pytest.raises(SingularConfiguration):
        comp.derivatives(0.25, np.concatenate([q, v]), np.zeros(ref.nu))


def test_whole_step_matches_the_python_loop():
    """DOP853-fixed and RK4 whole steps in C against the Stepper's Python loop over the same
    compiled right-hand side: the same arithmetic, to round-off."""
    ref, comp = _pair("docking")
    x0 = _docking()[1]
    u = np.zeros(comp.nu)
    u[comp.input_names.index("T2_z")] = 5.0
    for method in ("DOP853-fixed", "RK4"):
        a = Stepper(comp.derivatives, method=method, max_step=2.5e-4)
        b = Stepper(comp.derivatives, method=method, max_step=2.5e-4, whole_step=comp.whole_step)
        a.reset(0.0, x0)
        b.reset(0.0, x0)
        for _ in range(5):
            xa, xb = a.step(1e-3, u), b.step(1e-3, u)
        # RK4: the C loop does Stepper's operations in Stepper's order (measured: identical).
        # DOP853-fixed: the stage sums a_j·K run in another order than numpy's; the ~1e-16
        # differences of the stage states move v̇ by M's rounding noise (cond M ~ 2e8 here),
        # measured 3e-9 of the state's size after 20 sub-steps
        tol = 1e-14 if method == "RK4" else 1e-8
        assert np.max(np.abs(xa - xb)) <= tol * max(1.0, np.max(np.abs(xa))), method
        assert a.n_internal_steps == b.n_internal_steps == 4
        assert not np.array_equal(xa, x0)


def test_trajectory_matches_numpy():
    """A hinge-torque case of the docking-3d plant (T2_z = 20 sin(2πt) N m, T3_z = −10 N m,
    out-of-plane T4_y = 2 N m, a piezo pair), 0.2 s of DOP853-fixed at 1 ms: end effector within
    1e-9 m of the numpy reference."""
    ref, comp = _pair("docking")
    x0 = _docking()[1]
    names = comp.input_names
    steppers = []
    for m in (ref, comp):
        st = Stepper(m.derivatives, method="DOP853-fixed", max_step=1e-3, whole_step=m.whole_step)
        st.reset(0.0, x0)
        steppers.append(st)
    worst = 0.0
    for k in range(200):
        t = k * 1e-3
        u = np.zeros(comp.nu)
        u[names.index("T2_z")] = 20.0 * np.sin(2 * np.pi * t)
        u[names.index("T3_z")] = -10.0
        u[names.index("T4_y")] = 2.0
        u[names.index("piezo1_y")] = 1.0
        xs = [st.step(1e-3, u) for st in steppers]
        p = [m.end_effector(x[:m.nq])[0] for m, x in zip((ref, comp), xs)]
        worst = max(worst, float(np.max(np.abs(p[0] - p[1]))))
    moved = np.linalg.norm(ref.end_effector(xs[0][:ref.nq])[0] - ref.end_effector(x0[:ref.nq])[0])
    assert moved > 1e-3                        # the case moves the arm
    assert worst <= 1e-9, worst


def test_unsupported_chains_run_on_numpy():
    """Foreshortening and prescribed motion are not in the kernel: such chains use numpy,
    silently (as a stiffened planar model), even when the kernel is asked for."""
    from flexrobot.robot3d.prescribed import SpinUp

    base = _variant("quasi-hinges") if chain3d.status()["compiled"] else None
    if base is None:
        _need_kernel()
    ch = model3d_for(dict(preset="lim1992", modes=1, hinges="planar", attitude="euler"), kernel="numpy")[0].chain
    m = ChainModel(ch, prescribed={"theta2_z_dot": SpinUp(1.0, 1.0)}, kernel="compiled")
    assert m.kernel == "numpy" and m.whole_step is None
    assert chain3d._unsupported(m) is not None


def test_forced_fallback_works_and_warns(monkeypatch):
    monkeypatch.setenv(kernel.ENV_KERNEL, "numpy")
    monkeypatch.delenv(kernel.ENV_REQUIRE, raising=False)
    ch = _variant("locked").chain if chain3d.status()["compiled"] else \
        model3d_for(dict(preset="lim1992", modes=1, hinges="planar", attitude="euler"))[0].chain
    with pytest.warns(kernel.KernelFallbackWarning, match="FLEXROBOT_KERNEL=numpy"):
        m = ChainModel(ch)
    assert m.kernel == "numpy" and m._kernel is None and m.whole_step is None
    x = np.concatenate([m.q0, np.zeros(m.nv)])
    u = np.zeros(m.nu)
    u[6] = 1.0
    xd = m.derivatives(0.0, x, u)
    assert np.all(np.isfinite(xd)) and np.any(xd[m.nq:] != 0.0)
    monkeypatch.setenv(kernel.ENV_REQUIRE, "1")
    with pytest.raises(kernel.KernelUnavailable, match="contradicts"):
        ChainModel(ch)


def test_missing_library_falls_back_or_fails_when_required(monkeypatch):
    ch = model3d_for(dict(preset="lim1992", modes=1, hinges="planar", attitude="euler"), kernel="numpy")[0].chain
    monkeypatch.delenv(kernel.ENV_KERNEL, raising=False)
    monkeypatch.delenv(kernel.ENV_REQUIRE, raising=False)
    monkeypatch.setattr(chain3d, "_loaded", True)
    monkeypatch.setattr(chain3d, "_lib", None)
    monkeypatch.setattr(chain3d, "_lib_error", "simulated: _chain3d.so is missing")
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        with pytest.warns(kernel.KernelFallbackWarning, match="simulated"):
            m = ChainModel(ch)
    assert m.kernel == "numpy"
    with pytest.raises(kernel.KernelUnavailable, match="simulated"):
        ChainModel(ch, kernel="compiled")
    monkeypatch.setenv(kernel.ENV_REQUIRE, "1")
    with pytest.raises(kernel.KernelUnavailable, match="simulated"):
        ChainModel(ch)
    with pytest.raises(kernel.KernelUnavailable, match="cannot be bundled"):
        chain3d.bundle_files()


def test_stale_library_is_refused(monkeypatch, tmp_path):
    """A library built from another chain3d.c (its compiled-in SHA-256) is not loaded."""
    _need_kernel()
    import shutil

    shutil.copyfile(chain3d.library_path(), tmp_path / chain3d.LIBRARY_NAME)
    (tmp_path / chain3d.SOURCE_NAME).write_text("/* another source */\n")
    monkeypatch.setattr(chain3d, "_HERE", tmp_path)
    monkeypatch.setattr(chain3d, "_loaded", False)
    monkeypatch.setattr(chain3d, "_lib", None)
    monkeypatch.setattr(chain3d, "_lib_error", None)
    assert chain3d.load() is None
    assert "stale" in chain3d.status()["reason"]


def test_bundle_files_carry_the_3d_library():
    _need_kernel()
    if not kernel.status()["compiled"]:
        pytest.skip("planar kernel unavailable")
    files = kernel.bundle_files()
    assert files[chain3d.LIBRARY_NAME] == chain3d.library_path()
    assert files[chain3d.SOURCE_NAME].name == "chain3d.c"
    assert files[kernel.LIBRARY_NAME] == kernel.library_path()


@pytest.mark.skipif(not REQUIRED, reason="FLEXROBOT_REQUIRE_KERNEL is not set")
def test_required_kernel_is_in_use_in_process():
    """Under FLEXROBOT_REQUIRE_KERNEL=1 (CI): the compiled 3-D kernel is loaded, and the
    docking-3d plant built the default way, and its stepper, use it."""
    st = chain3d.status()
    assert st["compiled"], st["reason"]
    with warnings.catch_warnings():
        warnings.simplefilter("error", kernel.KernelFallbackWarning)
        m, x0, rigid = docking3d_models()
    assert m.kernel == "compiled" and rigid.kernel == "compiled"
    calls = []
    ws = m.whole_step
    st = Stepper(m.derivatives, method="DOP853-fixed", max_step=1e-3, whole_step=lambda *a: calls.append(a) or ws(*a))
    st.reset(0.0, x0)
    st.step(1e-3, np.zeros(m.nu))
    assert len(calls) == 1


def test_plant3d_adapter_says_and_checks_its_kernel():
    from flexrobot.fmi import instantiate
    from flexrobot.plant.plant3d_fmu import Plant3dFmu

    constants = Plant3dFmu.resolve_constants({"preset": "lim1992", "modes": 1, "hinges": "planar",
                                              "attitude": "euler"})
    assert constants["kernel"] == ("compiled" if chain3d.status()["compiled"] else "numpy")
    s = instantiate(Plant3dFmu, constants, instance_name="plant")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.kernel = "fortran"
    s.exit_initialization_mode()
    assert s.failure and "kernel" in s.failure and "fortran" in s.failure


def test_3d_controllers_on_the_kernel_match_numpy():
    """tracker3d and the out-of-plane law on the compiled chain against the same laws on the
    numpy reference, at out-of-plane states of the docking-3d plant over 20 samples (the law's
    Riccati warm start carried along): commands within 1e-9 relative."""
    from flexrobot.controllers.docking3d.tracker import LiapunovTracker3D, Tracker3DParams
    from flexrobot.controllers.docking3d.vibration import OutOfPlaneVibration

    _need_kernel()
    m, x0, r = _docking()
    mr, rr = m.reference(), r.reference()
    trk = [LiapunovTracker3D(Tracker3DParams(), a, b, 1e-3) for a, b in ((m, r), (mr, rr))]
    oop = [OutOfPlaneVibration(a, r.nq, r.nv, 1e-3) for a in (m, mr)]
    rng = np.random.default_rng(5)
    q, v = x0[:m.nq].copy(), 0.05 * rng.standard_normal(m.nv)
    q[oop[0].iz_q] = 1e-3 * rng.standard_normal(len(oop[0].iz))
    yt = np.array([10.0, 20.0, 0.3, 2.3, 0.05, 0.02])
    for k in range(20):
        t = k * 1e-3
        qk = q + t * np.concatenate([v[:3], np.zeros(m.nq - 3)])
        outs = [tr.step(t, qk, v, None, yt, np.zeros(6), np.zeros(6)) for tr in trk]
        for key in ("Q", "u_in", "ur"):
            assert _rel(outs[1][key], outs[0][key]) <= 1e-9, (k, key)
        taus = [o.step(t, qk, v, outs[1]["ur"])["tau"] for o in oop]
        assert np.any(taus[1] != 0.0)
        assert _rel(taus[1], taus[0]) <= 1e-9, k
