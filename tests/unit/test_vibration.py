"""Paper 2 vibration control (Eqs. 55-69, A.7-A.8, B.10-B.16): core laws without FMI."""

import numpy as np
import pytest

from flexrobot.studies.docking import loop as D
from flexrobot.controllers.docking import vibration as V
from flexrobot.robot.linear import discretize
from flexrobot.robot.model import RobotModel
from flexrobot.robot.presets import preset


@pytest.fixture(scope="module")
def model():
    return RobotModel(preset("chen1993"))


QR = np.array([0.3, -14.0, 0.2, 0.5 * np.pi + 0.1, 0.4775 * np.pi - 0.2, 0.25 * np.pi])
QDR = np.array([0.4, -0.3, 0.2, -0.5, 0.7, 0.9])
ACC = np.array([1.0, -2.0, 0.5, 0.8, -1.2, 2.0])


@pytest.fixture(scope="module")
def part(model):
    return V.partition(model, QR, QDR, ACC)


def test_partition_is_the_first_order_expansion_of_the_plant(model, part):
    """Elastic rows of M q̈ + h + K q at small (q_e, q̇_e), q̈_e = 0, equal
    d_r + C_e q̇_e + K_e q_e to second order (the issue's definitions of d_r, C_e, K_e)."""
    rng = np.random.default_rng(0)
    de, dde = rng.standard_normal(10), rng.standard_normal(10)
    res = []
    for s in (1e-3, 5e-4):
        q = np.concatenate([QR, s * de])
        qd = np.concatenate([QDR, s * dde])
        acc = np.concatenate([ACC, np.zeros(10)])
        M, h = model.mass_and_h(q, qd)
        full = (M @ acc + h + model.K @ q)
        lin_e = part["dr"] + part["Ce"] @ (s * dde) + part["Ke"] @ (s * de)
        lin_r = part["Mr"] @ ACC + part["hr0"] + part["Cre"] @ (s * dde) + part["Kre"] @ (s * de)
        res.append(max(np.abs(full[6:] - lin_e).max(), np.abs(full[:6] - lin_r).max()))
    assert res[1] < 0.3 * res[0] and res[0] < 1e-3 * max(1.0, np.abs(part["dr"]).max())


def test_against_appendix_b_corrected(model, part):
    """M_e (B.10 with m3 Φ23 Φ23ᵀ), C_e (B.11 with Φ̄_t2) and d_r's mass part (B.16)."""
    A, B = model.modA, model.modB
    m3 = model.params.ee_mass
    m2 = model.params.arm2_mass
    c21, s21 = np.cos(QR[4] - QR[3]), np.sin(QR[4] - QR[3])
    phit2 = B.phibar + m3 * B.phi_L
    Me11 = A.Lam + (m2 + m3) * np.outer(A.phi_L, A.phi_L)
    Me22 = B.Lam + m3 * np.outer(B.phi_L, B.phi_L)
    Me12 = np.outer(A.phi_L, phit2) * c21
    np.testing.assert_allclose(part["Me"][:5, :5], Me11, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(part["Me"][5:, 5:], Me22, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(part["Me"][:5, 5:], Me12, rtol=1e-9, atol=1e-9)
    Ce12 = -2 * np.outer(A.phi_L, phit2) * s21 * QDR[4]
    Ce21 = 2 * np.outer(phit2, A.phi_L) * s21 * QDR[3]
    np.testing.assert_allclose(part["Ce"][:5, 5:], Ce12, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(part["Ce"][5:, :5], Ce21, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(part["Ce"][:5, :5], 0, atol=1e-6)
    np.testing.assert_allclose(part["Ce"][5:, 5:], 0, atol=1e-6)


def test_modified_model_eq68(part):
    Ms, Cs, Ks = V.lqr_model(part, "eq67")
    X = np.linalg.solve(part["Mr"], part["Mre"])
    np.testing.assert_allclose(Ms, part["Me"] - part["Mre"].T @ X, atol=1e-10)
    assert np.all(np.linalg.eigvalsh(Ms) > 0)
    M69, C69, K69 = V.lqr_model(part, "eq69")
    np.testing.assert_allclose(M69, Ms)
    np.testing.assert_array_equal(C69, part["Ce"])


def test_zoh_matches_the_augmented_exponential(part):
    M, C, K = V.lqr_model(part, "eq56")
    Ad, Bd = V.discretize_zoh(M, C, K, 1e-3)
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((10, 10)), np.eye(10)], [-Minv @ K, -Minv @ C]])
    B = np.vstack([np.zeros((10, 10)), Minv])
    A2, B2 = discretize(A, B, 1e-3)
    np.testing.assert_allclose(Ad, A2, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(Bd, B2, rtol=1e-9, atol=1e-12)


def test_partition_differences_are_exact(model, part):
    """M q̈ + h is quadratic in q_e and h quadratic in q̇ (C and γ are affine in q_e), so the
    central differences of :func:`partition` do not depend on the step beyond round-off."""
    other = V.partition(model, QR, QDR, ACC, fd_step=1e-1)
    for k in ("Ke", "Kre", "Ce", "Cre", "dr"):
        assert np.max(np.abs(other[k] - part[k])) <= 1e-10 * np.max(np.abs(part[k])), k


def test_stein_smith_solves_and_refuses_an_unstable_closed_loop():
    rng = np.random.default_rng(2)
    A = rng.standard_normal((8, 8))
    A *= 0.95 / np.max(np.abs(np.linalg.eigvals(A)))
    W = np.eye(8)
    X = V.stein_smith(A, W)
    np.testing.assert_allclose(A.T @ X @ A + W, X, rtol=1e-12, atol=1e-12 * np.abs(X).max())
    with pytest.raises(np.linalg.LinAlgError):
        V.stein_smith(A * (1.01 / 0.95), W)


def test_newton_kleinman_matches_the_exact_dare(part):
    """Warm-started Newton-Kleinman against scipy's solve_discrete_are (Eq. 62, Q, R of Eq. 76)."""
    Q, R = V.q_r_eq76(5, 5)
    M, C, K = V.lqr_model(part, "eq67")
    A0, B0 = V.discretize_zoh(M, C, K, 1e-3)
    P0 = V.dare_exact(A0, B0, Q, R)
    A1, B1 = V.discretize_zoh(M * 1.002, C, K * 0.999, 1e-3)   # the next sample's model
    P1 = V.dare_exact(A1, B1, Q, R)
    P, it, _ = V.dare_newton(A1, B1, Q, R, P0, tol=1e-6)
    assert it <= 4
    assert np.linalg.norm(P - P1) / np.linalg.norm(P1) < 1e-8
    assert V.dare_residual(P, A1, B1, Q, R) < 1e-10
    with pytest.raises(np.linalg.LinAlgError):
        V.dare_newton(A1, B1, Q, R, np.zeros_like(P0))         # not stabilizing (open loop)


def test_piezo_map_realizes_Qe_and_G_is_well_conditioned(model):
    """τ_i = G_i⁻¹(Q_e,i + Φ_i'(L_i) M_{i+1}) gives E_e F = Q_e for the plant's input matrix."""
    assert np.linalg.cond(model.G1) < 1e3 and np.linalg.cond(model.G2) < 1e3
    vc = V.VibrationController(model, V.VibrationParams(), 1e-3)
    q = np.concatenate([QR, 0.01 * np.ones(10)])
    qd = np.concatenate([QDR, np.zeros(10)])
    M2, M3 = 1234.0, -567.0
    out = vc.step(0.0, q, qd, np.zeros(16), ACC, M2, M3)
    F = np.zeros(16)
    F[4], F[5] = M2, M3
    F[6:] = out["tau"]
    Qe = (model.input_matrix(q) @ F)[6:]
    np.testing.assert_allclose(Qe, out["Qer"] + out["Qee"], rtol=1e-9, atol=1e-6)
    st = vc.get_state()
    a = vc.step(0.001, q, qd, np.zeros(16), ACC, M2, M3)["tau"]
    vc.set_state(st)
    np.testing.assert_array_equal(vc.step(0.001, q, qd, np.zeros(16), ACC, M2, M3)["tau"], a)


def test_naive_diverges_and_modified_stays_bounded():
    """Sec. 5-6 with the divergence test (non-finite state or elastic energy > 1e4 J):
    naive compensation (Eq. 55) diverges within 5 samples; the modified scheme (Eq. 64, 67)
    stays below 1 % of the bound over 0.15 s (its peak, 29 J, is reached in the first sample)."""
    naive = D.simulate(case=2, compensation="naive", stop=0.05)
    t_div = D.divergence_time(naive)
    assert t_div is not None and t_div <= 0.005
    mod = D.simulate(case=2, compensation="modified", stop=0.15)
    assert mod.failure is None and D.divergence_time(mod) is None
    assert np.max(mod.series["Ee"]) < 0.01 * D.E_DIV_J
