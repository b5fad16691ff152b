"""Paper 1's open-loop maneuver: trajectory, inverse kinematics, inverse dynamics (§6, §8).

The end-effector pose X_E = [x, y, θ] moves from X_i to X_f over t_f on a straight line in
translation and a rotation, both with one-cycle sinusoidal acceleration (paper 1 §8):

    s(t) = t/t_f − sin(2πt/t_f)/(2π),   ṡ = (1 − cos(2πt/t_f))/t_f,   s̈ = 2π sin(2πt/t_f)/t_f²,

X_E(t) = X_i + s(t)(X_f − X_i), held at X_f for t > t_f. The platform motion q_S = [X, Y, θ1]
is prescribed (fixed by default, §6), which removes the redundancy. Positions come from the
closed-form two-link inverse kinematics; rates and accelerations from Eq. 45,

    q̇_M = J_M⁻¹ (Ẋ_E − J_S q̇_S),    q̈_M = J_M⁻¹ (Ẍ_E − J̇ q̇ − J_S q̈_S),

with J = [J_S J_M] the 3 × 6 Jacobian of Eq. 41 (Eq. 43's J_X read as J_S). The zero-order
forces come from the six rigid equations of Eq. 31, M_rr q̈0 + h_r(q0, q̇0) = E_r F0, solved for
the platform thrusters and torquer and the hinge torques (lim1992: Fx1, Fy1, M1…M4; M5…M8 = 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexrobot.errors import InvalidParameter, SingularConfiguration
from flexrobot.params import param
from flexrobot.robot.presets import LIM1992_ELBOW, LIM1992_POSE_FINAL, LIM1992_POSE_INITIAL, rigid_ik

#: Default limit on the condition number of J_M along a planned path: a larger one is refused
#: as a (near-)singular configuration. For lim1992 it is reached with the arms within about
#: 1.2° of aligned (the elbow angle is 1.6° at 72.7, 5.1° at 23; paper 1's path stays below
#: 6.3). Near the limit the zero-order torques of a path *crossing* it grow like cond(J_M): on
#: the hard-case path of ``tests/unit/test_hardcases.py`` (wrist touching full reach minus
#: 1 µm at t_f/2) 54 N m at cond 23, 172 N m at 73, 545 N m at 230 and 5.4e3 N m at 2.3e3,
#: against 31 N m on paper 1's path.
MAX_JM_CONDITION = 100.0


def sinusoidal_profile(t: float, tf: float):
    """(s, ṡ, s̈) of the one-cycle sinusoidal-acceleration profile, s: 0 → 1 over [0, t_f]."""
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= tf:
        return 1.0, 0.0, 0.0
    w = 2.0 * math.pi / tf
    return t / tf - math.sin(w * t) / (2.0 * math.pi), (1.0 - math.cos(w * t)) / tf, w * math.sin(w * t) / tf


@dataclass(frozen=True)
class Maneuver:
    """A planned maneuver: poses (x [m], y [m], θ [rad]), duration t_f [s], prescribed platform
    pose (X, Y, θ1) held fixed, the elbow branch of the inverse kinematics, and the largest
    condition number of J_M accepted on the path (:data:`MAX_JM_CONDITION`)."""

    pose_initial: tuple = param(LIM1992_POSE_INITIAL, ("m", "m", "rad"),
                                ("initial end-effector x [m] (paper 1 §8)", "initial end-effector y [m]",
                                 "initial end-effector angle [rad]"), names=("xe_i", "ye_i", "thetae_i"))
    pose_final: tuple = param(LIM1992_POSE_FINAL, ("m", "m", "rad"),
                              ("final end-effector x [m]", "final end-effector y [m]", "final end-effector angle [rad]"),
                              names=("xe_f", "ye_f", "thetae_f"))
    tf: float = param(2.5, "s", "maneuver time t_f [s]")
    platform: tuple = param((0.0, 0.0, 0.0), ("m", "m", "rad"),
                            ("prescribed platform X [m] (fixed)", "prescribed platform Y [m] (fixed)",
                             "prescribed platform angle [rad] (fixed)"),
                            names=("platform_x", "platform_y", "platform_theta"))
    elbow: int = param(LIM1992_ELBOW, None, "inverse-kinematics branch: +1 first arm above the hinge-wrist line, "
                       "-1 below")
    max_jm_condition: float = param(MAX_JM_CONDITION, "1", "largest condition number of J_M accepted on the path; "
                                    "above it the step fails with the time (near-singular configuration, arms "
                                    "nearly aligned)")

    def __post_init__(self):
        if not (self.tf > 0 and math.isfinite(self.tf)):
            raise InvalidParameter("tf", self.tf, "maneuver time must be positive and finite")
        if not (self.max_jm_condition > 1 and math.isfinite(self.max_jm_condition)):
            raise InvalidParameter("max_jm_condition", self.max_jm_condition, "must be finite and > 1")
        for name in ("pose_initial", "pose_final", "platform"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise InvalidParameter(name, v, "needs three finite numbers")

    def pose(self, t: float):
        """End-effector pose, rate and acceleration at t (each a 3-vector)."""
        s, sd, sdd = sinusoidal_profile(t, self.tf)
        d = np.subtract(self.pose_final, self.pose_initial)
        return np.add(self.pose_initial, s * d), sd * d, sdd * d


def nominal_state(model, man: Maneuver, t: float):
    """Zero-order configuration q0(t), q̇0(t), q̈0(t) (N-vectors, zero elastic part)."""
    N = model.n
    X, Xd, Xdd = man.pose(t)
    try:
        qr = rigid_ik(model.params, X, base=man.platform, elbow=man.elbow)
    except InvalidParameter as exc:
        raise InvalidParameter("end-effector pose", tuple(round(float(v), 6) for v in X),
                               f"unreachable at t = {t:.6g} s ({exc.reason})") from None
    q = np.zeros(N)
    q[:6] = qr
    J = model.ee_jacobian(q)
    JS, JM = J[:, :3], J[:, 3:6]
    cond = np.linalg.cond(JM)
    if not cond < man.max_jm_condition:
        elbow = math.degrees(abs(math.remainder(qr[4] - qr[3], 2 * math.pi)))
        raise SingularConfiguration(
            f"J_M is (nearly) singular on the planned path: condition number {cond:.3g} >= "
            f"max_jm_condition = {man.max_jm_condition:.3g} (arms nearly aligned, {elbow:.3g} deg apart; "
            f"end-effector pose ({X[0]:.6g} m, {X[1]:.6g} m, {X[2]:.6g} rad)): the maneuver would need "
            f"unbounded joint rates and torques; plan a path that keeps the elbow bent", t)
    qd = np.zeros(N)
    qd[3:6] = np.linalg.solve(JM, Xd)               # Eq. 45 with the platform fixed (q̇_S = 0)
    Jdqd = model.ee_acceleration_vp(q, qd)
    qdd = np.zeros(N)
    qdd[3:6] = np.linalg.solve(JM, Xdd - Jdqd)
    return q, qd, qdd


def zero_order_forces(model, q0, qd0, qdd0):
    """F0 from the six rigid equations of Eq. 31 (inverse dynamics) and the residual
    r = M q̈0 + h + K q0 − E F0 that the zero-order control leaves unprovided (it is −Q_d of
    Eq. 38; nonzero only in the elastic rows)."""
    M, h = model.mass_and_h(np.asarray(q0, float), np.asarray(qd0, float))
    E = model.input_matrix(q0)
    need = M @ qdd0 + h + model.K @ q0
    F0 = np.zeros(E.shape[1])
    F0[:6] = np.linalg.solve(E[:6, :6], need[:6])
    return F0, need - E @ F0
