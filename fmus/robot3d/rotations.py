"""Rotation kinematics of the 3-D chain: elementary rotations, Euler-type sequences and their
D matrices (paper 3, Eqs. 40 and A-17), quaternions.

Conventions
-----------
``R`` is the rotation matrix *body -> parent* (columns are the body axes in parent
components); the paper's matrix of direction cosines is its transpose, C = Rᵀ (paper 3,
Eq. 39: V_o1 = C_1 Ṙ_o1). An Euler-type sequence ``"zyx"`` is intrinsic:
R = R_z(θ1) R_y(θ2) R_x(θ3), and the body-axes angular velocity is ω = D(θ) θ̇ (Eq. 40) with

    D = [R_x(θ3)ᵀ R_y(θ2)ᵀ e_z,  R_x(θ3)ᵀ e_y,  e_x].

D is singular where the first and last axes align (θ2 = ±π/2 for a Tait–Bryan sequence such as
"zyx", θ2 = 0, π for a proper Euler sequence such as "zxz"); :func:`euler_rates` reports it.
"""

from __future__ import annotations

import math

import numpy as np

AXES = {"x": 0, "y": 1, "z": 2}
_E = np.eye(3)


def rot(axis: int, a: float) -> np.ndarray:
    """Elementary rotation by angle ``a`` about body axis ``axis`` (0, 1, 2)."""
    c, s = math.cos(a), math.sin(a)
    if axis == 0:
        return np.array(((1.0, 0.0, 0.0), (0.0, c, -s), (0.0, s, c)))
    if axis == 1:
        return np.array(((c, 0.0, s), (0.0, 1.0, 0.0), (-s, 0.0, c)))
    return np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))


def skew(a) -> np.ndarray:
    """ã with ã b = a × b (paper 3, Eq. 5)."""
    return np.array(((0.0, -a[2], a[1]), (a[2], 0.0, -a[0]), (-a[1], a[0], 0.0)))


def parse_sequence(seq: str) -> tuple:
    """``"zyx"`` -> (2, 1, 0)."""
    return tuple(AXES[c] for c in seq)


def euler_matrix(axes, th) -> np.ndarray:
    """R = R_a1(θ1) R_a2(θ2) … (body -> parent)."""
    R = np.eye(3)
    for ax, a in zip(axes, th):
        R = R @ rot(ax, a)
    return R


def euler_D(axes, th) -> np.ndarray:
    """D(θ) of ω = D θ̇ for an intrinsic sequence (paper 3, Eq. 40), ω in the final body axes.
    Shape (3, k) for k rotations."""
    k = len(axes)
    D = np.empty((3, k))
    Rback = np.eye(3)                               # rotation from frame after step j to the final frame, transposed
    for j in range(k - 1, -1, -1):
        D[:, j] = Rback @ _E[axes[j]]
        Rback = Rback @ rot(axes[j], th[j]).T
    return D


def quat_matrix(q) -> np.ndarray:
    """Rotation matrix (body -> inertial) of a quaternion [w, x, y, z] (normalized here)."""
    w, x, y, z = np.asarray(q, float) / math.sqrt(float(np.dot(q, q)))
    return np.array((
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    ))


def quat_rates(q, omega) -> np.ndarray:
    """q̇ = ½ q ⊗ [0, ω] (ω in body axes)."""
    w, x, y, z = q
    p, r, s = omega
    return 0.5 * np.array((-x * p - y * r - z * s, w * p + y * s - z * r, w * r + z * p - x * s,
                           w * s + x * r - y * p))


def matrix_to_quat(R) -> np.ndarray:
    """Quaternion [w, x, y, z] (w >= 0) of a rotation matrix."""
    R = np.asarray(R, float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array((0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s))
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.empty(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    return q if q[0] >= 0 else -q


def matrix_to_euler_zyx(R) -> np.ndarray:
    """(yaw, pitch, roll) of R = R_z R_y R_x."""
    R = np.asarray(R, float)
    return np.array((math.atan2(R[1, 0], R[0, 0]), math.asin(max(-1.0, min(1.0, -R[2, 0]))),
                     math.atan2(R[2, 1], R[2, 2])))
