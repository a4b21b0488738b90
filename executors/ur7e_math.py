"""Allocation-light UR pose <-> 4x4 conversions for the real-time loop (numpy only).

``pushwiper.frames.ur_pose_to_transform`` goes through scipy's ``Rotation`` and validates
its input, which costs ~0.1-1 ms per call: too slow for a 500 Hz loop in Python.  These
are the Rodrigues formulas, with the rotation-vector extraction made robust near an
angle of pi (a tool pointing straight down has a rotation vector of length ~pi, e.g.
``(pi, 0, 0)``).  Rotation vectors are returned with angle in [0, pi], like scipy; at
exactly pi both signs describe the same rotation.
"""

from __future__ import annotations

import math

import numpy as np


def rotvec_to_matrix(rv: np.ndarray) -> np.ndarray:
    """(3,) rotation vector [rad] -> (3, 3) rotation matrix."""
    x, y, z = float(rv[0]), float(rv[1]), float(rv[2])
    th2 = x * x + y * y + z * z
    if th2 < 1e-24:
        return np.array([[1.0, -z, y], [z, 1.0, -x], [-y, x, 1.0]])
    th = math.sqrt(th2)
    s, c = math.sin(th), math.cos(th)
    kx, ky, kz = x / th, y / th, z / th
    v = 1.0 - c
    return np.array(
        [
            [c + kx * kx * v, kx * ky * v - kz * s, kx * kz * v + ky * s],
            [ky * kx * v + kz * s, c + ky * ky * v, ky * kz * v - kx * s],
            [kz * kx * v - ky * s, kz * ky * v + kx * s, c + kz * kz * v],
        ]
    )


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix -> (3,) rotation vector [rad], angle in [0, pi]."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    wx, wy, wz = r21 - r12, r02 - r20, r10 - r01  # 2 sin(th) k
    s2 = math.sqrt(wx * wx + wy * wy + wz * wz)  # 2 sin(th)
    c2 = r00 + r11 + r22 - 1.0  # 2 cos(th)
    th = math.atan2(s2, c2)  # accurate over [0, pi], unlike acos near 0 and pi
    if th < 1e-7:
        return np.array([0.5 * wx, 0.5 * wy, 0.5 * wz])
    if th < math.pi - 1e-3:
        f = th / s2
        return np.array([f * wx, f * wy, f * wz])
    # near pi: (R + R^T) / 2 = cos I + (1 - cos) k k^T gives the axis up to its sign,
    # which the small but accurate skew part w = 2 sin(th) k fixes
    cos = c2 / 2.0
    d = 1.0 - cos
    b = (
        ((r00 - cos) / d, (r01 + r10) / (2 * d), (r02 + r20) / (2 * d)),
        ((r01 + r10) / (2 * d), (r11 - cos) / d, (r12 + r21) / (2 * d)),
        ((r02 + r20) / (2 * d), (r12 + r21) / (2 * d), (r22 - cos) / d),
    )
    i = max(range(3), key=lambda j: b[j][j])
    kx, ky, kz = b[i]
    n = math.sqrt(kx * kx + ky * ky + kz * kz)
    if kx * wx + ky * wy + kz * wz < 0.0:
        n = -n
    return np.array([th * kx / n, th * ky / n, th * kz / n])


def pose_to_matrix(pose: np.ndarray) -> np.ndarray:
    """UR pose (6,) ``(x, y, z, rx, ry, rz)`` -> 4x4 transform (no validation)."""
    T = np.eye(4)
    T[:3, :3] = rotvec_to_matrix(pose[3:])
    T[:3, 3] = pose[:3]
    return T


def matrix_to_pose(T: np.ndarray) -> np.ndarray:
    """4x4 transform -> UR pose (6,) (no validation)."""
    return np.concatenate((T[:3, 3], matrix_to_rotvec(T[:3, :3])))


__all__ = ["matrix_to_pose", "matrix_to_rotvec", "pose_to_matrix", "rotvec_to_matrix"]
