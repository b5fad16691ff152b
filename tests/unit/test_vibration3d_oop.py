"""The out-of-plane law's Riccati tolerance (``newton_tol``, the FMU's ``oop_riccati_tol``):
the default 1e-10 takes fewer Newton steps than the earlier 1e-12 and keeps P within 1e-8 of
the exact DARE (issue 14, item 4's condition), the commands within 1e-6 of the stricter solve."""

import numpy as np
import pytest

from flexrobot.controllers.docking.vibration import dare_exact
from flexrobot.controllers.docking3d.vibration import OutOfPlaneVibration
from flexrobot.errors import InvalidParameter
from flexrobot.robot3d.factories import docking3d_models


def _run(m, r, x0, tol, n=25, numpy=False):
    law = OutOfPlaneVibration(m, r.nq, r.nv, 1e-3) if tol is None else \
        OutOfPlaneVibration(m, r.nq, r.nv, 1e-3, newton_tol=tol)
    if numpy:
        law._law = None                       # the numpy path of every compiled piece
    rng = np.random.default_rng(7)
    v = 0.05 * rng.standard_normal(m.nv)
    q = x0[:m.nq].copy()
    q[law.iz_q] = 1e-3 * rng.standard_normal(len(law.iz))
    ur = 0.1 * rng.standard_normal(r.nv)
    taus = []
    for k in range(n):
        qk = q.copy()
        for s in m.hq:                        # the arm turns: the design model changes each sample
            qk[s.start] += 0.02 * k
        taus.append(law.step(k * 1e-3, qk, v, ur)["tau"])
    return law, np.array(taus)


def test_default_and_a_looser_newton_tolerance():
    m, x0, r = docking3d_models()
    a, ta = _run(m, r, x0, 1e-12)
    b, tb = _run(m, r, x0, None)
    assert b.newton_tol == 1e-10
    assert a.stats["newton"] == b.stats["newton"] == 24 and a.stats["exact"] == b.stats["exact"] == 1
    assert b.stats["newton_iterations"] < a.stats["newton_iterations"]
    assert np.max(np.abs(ta - tb)) <= 1e-6 * np.max(np.abs(ta))
    # P of the last sample against the exact DARE of that sample's model (rebuilt the law's way)
    law = OutOfPlaneVibration(m, r.nq, r.nv, 1e-3)
    from flexrobot.controllers.docking.vibration import discretize_zoh, lqr_model
    from flexrobot.controllers.docking3d.tracker import rigidify
    rng = np.random.default_rng(7)
    v = 0.05 * rng.standard_normal(m.nv)
    q = x0[:m.nq].copy()
    q[law.iz_q] = 1e-3 * rng.standard_normal(len(law.iz))
    for s in m.hq:
        q[s.start] += 0.02 * 24
    qr, vr = rigidify(m, r.nq, r.nv, q, v)
    x = np.zeros(m.nq)
    x[:r.nq] = qr
    w = np.zeros(m.nv)
    w[:r.nv] = vr
    M, h = m.mass_and_h(x, w)
    iz, nr, nz = law.iz, r.nv, len(law.iz)
    part = {"Mr": M[:nr, :nr], "Mre": M[np.ix_(iz, np.arange(nr))].T, "Me": M[np.ix_(iz, iz)],
            "Ce": np.zeros((nz, nz)), "Ke": law.Kz, "Cre": np.zeros((nr, nz)), "Kre": np.zeros((nr, nz))}
    Ad, Bd = discretize_zoh(*lqr_model(part, "eq69"), 1e-3)
    Pex = dare_exact(Ad, Bd, law.Q, law.R)
    for P in (a.P, b.P):
        assert np.max(np.abs(P - Pex)) <= 1e-8 * np.max(np.abs(Pex))


@pytest.mark.parametrize("bad", [0.0, -1e-10, float("nan"), float("inf")])
def test_bad_newton_tolerance_is_refused(bad):
    m, _, r = docking3d_models()
    with pytest.raises(InvalidParameter, match="oop_riccati_tol"):
        OutOfPlaneVibration(m, r.nq, r.nv, 1e-3, newton_tol=bad)


def test_the_compiled_design_of_the_out_of_plane_law_is_the_numpy_one():
    # Eq. 69's model and its ZOH through fr_zoh_generator_blocks and fr_zoh_from_generator against
    # lqr_model, zoh_generator and scipy's expm, on the law's own partition (n_r rigid
    # velocities of the 3-D chain, not 6), and the law's torques on both paths
    from flexrobot import kernel as K
    from flexrobot.controllers.docking import vibration as V

    if K.law_kernel() is None:
        pytest.skip("no compiled law kernel")
    m, x0, r = docking3d_models()
    a, ta = _run(m, r, x0, None, n=8)
    assert a._law is not None
    law, tb = _run(m, r, x0, None, n=8, numpy=True)
    assert np.max(np.abs(ta - tb)) <= 1e-8 * np.max(np.abs(tb))
    L = K.law_kernel()
    M, _ = m.mass_and_h(x0[:m.nq], np.zeros(m.nv))
    iz, nr, nz = law.iz, r.nv, len(law.iz)
    part = {"Mr": M[:nr, :nr], "Mre": M[np.ix_(iz, np.arange(nr))].T, "Me": M[np.ix_(iz, iz)],
            "Ce": np.zeros((nz, nz)), "Ke": law.Kz, "Cre": np.zeros((nr, nz)), "Kre": np.zeros((nr, nz))}
    Ms, Cs, Ks = V.lqr_model(part, "eq69")
    ref = V.zoh_generator(Ms, Cs, Ks, 1e-3)
    got = L.zoh_generator_blocks(part, "eq69", 1e-3)
    tol = 10 * np.finfo(float).eps * np.linalg.cond(Ms)
    assert np.max(np.abs(got - ref)) <= tol * np.max(np.abs(ref))
    for c, e in zip(L.zoh_from_generator(got, overwrite=True), V.zoh_from_generator(ref)):
        assert np.max(np.abs(c - e)) <= tol * np.max(np.abs(e))
