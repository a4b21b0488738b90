"""Rotations with scalar-last quaternions ``(x, y, z, w)``, the order scipy uses.

Hand-written numpy (Shepperd's matrix -> quaternion, slerp, axis extraction, z
alignment), equal to ``scipy.spatial.transform`` to rounding (``tests/test_rotations.py``
checks <= 1e-12, signs included).  At stroke size slerp is 3-4x faster than scipy's
``Slerp``; matrix -> quaternion is about even at tens of rows, faster beyond.

Users: ASPI (all of them; its outputs depend on this exact arithmetic),
``PoseTrajectory.sample`` (:func:`slerp`) and ``frames.pose_to_vector``
(:func:`quat_of_axes`).  Left with scipy: rotation vectors, quaternion products,
quaternion -> matrix outside ASPI (scipy is faster there) and
``PoseTrajectory.from_matrices`` (its quaternions keep scipy's sign, not w >= 0).

Inputs are trusted (unit quaternions, rotation matrices, matching shapes): the public
callers validate at their boundary.  Every quaternion here, in and out, is ``(x, y, z, w)``.
"""

from __future__ import annotations

import math

import numpy as np

from pushwiper.errors import InvalidInputError


def _clip(a: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``np.clip`` without its wrapper overhead (hot path of ASPI)."""
    return np.minimum(np.maximum(a, lo), hi)


def _rownorm(a: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row of an (N, k) array."""
    return np.sqrt(np.einsum("ij,ij->i", a, a))


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> (N, 4) unit quaternions (x, y, z, w), w >= 0.

    Shepperd's method: each row uses the largest of the four squared components.
    """
    m00, m11, m22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack((1 + 2 * m00 - tr, 1 + 2 * m11 - tr, 1 + 2 * m22 - tr, 1 + tr), axis=1)
    k = np.argmax(cand, axis=1)
    r = np.sqrt(np.maximum(np.take_along_axis(cand, k[:, None], axis=1)[:, 0], 1e-300))
    f = 0.5 / r  # r = 2 |q_k|
    dx = (R[:, 2, 1] - R[:, 1, 2]) * f
    dy = (R[:, 0, 2] - R[:, 2, 0]) * f
    dz = (R[:, 1, 0] - R[:, 0, 1]) * f
    sxy = (R[:, 0, 1] + R[:, 1, 0]) * f
    sxz = (R[:, 0, 2] + R[:, 2, 0]) * f
    syz = (R[:, 1, 2] + R[:, 2, 1]) * f
    h = 0.5 * r
    allq = np.stack(
        (
            np.column_stack((h, sxy, sxz, dx)),
            np.column_stack((sxy, h, syz, dy)),
            np.column_stack((sxz, syz, h, dz)),
            np.column_stack((dx, dy, dz, h)),
        )
    )  # (4, N, 4)
    q = allq[k, np.arange(R.shape[0])]
    q /= _rownorm(q)[:, None]
    q[q[:, 3] < 0] *= -1.0
    return q


def quat_of_axes(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[float, ...]:
    """(3,) axes -> unit quaternion (x, y, z, w), w >= 0, of the rotation whose columns
    are ``x``, ``y``, ``z`` (scalar Shepperd, the same branches as :func:`matrix_to_quat`;
    the fast path for one matrix)."""
    m00, m10, m20 = x.tolist()
    m01, m11, m21 = y.tolist()
    m02, m12, m22 = z.tolist()
    tr = m00 + m11 + m22
    cand = [1 + 2 * m00 - tr, 1 + 2 * m11 - tr, 1 + 2 * m22 - tr, 1 + tr]
    k = cand.index(max(cand))
    r = math.sqrt(max(cand[k], 1e-300))
    f = 0.5 / r
    dx, dy, dz = (m21 - m12) * f, (m02 - m20) * f, (m10 - m01) * f
    sxy, sxz, syz = (m01 + m10) * f, (m02 + m20) * f, (m12 + m21) * f
    h = 0.5 * r
    q = ((h, sxy, sxz, dx), (sxy, h, syz, dy), (sxz, syz, h, dz), (dx, dy, dz, h))[k]
    nq = math.sqrt(sum(c * c for c in q))
    sign = -1.0 if q[3] < 0 else 1.0
    return tuple(sign * c / nq for c in q)


def quat_x_axis(q: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (x, y, z, w) -> (N, 3) first column of their rotation matrices."""
    x, y, z, w = q.T
    return np.column_stack((1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (x, y, z, w) -> (N, 3, 3) rotation matrices."""
    x, y, z, w = q.T
    return np.stack(
        (
            np.column_stack((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w))),
            np.column_stack((2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w))),
            np.column_stack((2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y))),
        ),
        axis=1,
    )


def align_z(q: np.ndarray, z_target: np.ndarray) -> np.ndarray:
    """Rotate each (N, 4) quaternion (x, y, z, w) by the smallest rotation that takes its
    z axis onto the unit ``z_target`` (N, 3); the x axis moves as little as possible.

    ASPI's interpolated samples: Slerp gives the yaw, the surface gives tool z.  Raises
    InvalidInputError where a z axis is opposite to its target (no unique rotation).
    """
    x, y, z, w = q.T
    zs = np.column_stack((2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)))
    zt = z_target
    c = np.column_stack(
        (
            zs[:, 1] * zt[:, 2] - zs[:, 2] * zt[:, 1],
            zs[:, 2] * zt[:, 0] - zs[:, 0] * zt[:, 2],
            zs[:, 0] * zt[:, 1] - zs[:, 1] * zt[:, 0],
        )
    )
    w_c = 1.0 + np.einsum("ij,ij->i", zs, zt)
    if np.any(w_c < 1e-9):
        i = int(np.nonzero(w_c < 1e-9)[0][0])
        raise InvalidInputError(
            f"sample {i}: the z axis is opposite to z_target (no unique smallest rotation)"
        )
    qc = np.column_stack((c, w_c))
    qc /= _rownorm(qc)[:, None]
    ax, ay, az, aw = qc.T
    out = np.column_stack(
        (
            aw * x + ax * w + ay * z - az * y,
            aw * y - ax * z + ay * w + az * x,
            aw * z + ax * y - ay * x + az * w,
            aw * w - ax * x - ay * y - az * z,
        )
    )
    return out / _rownorm(out)[:, None]


def slerp(t_key: np.ndarray, q_key: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(K, 4) key quaternions (x, y, z, w) at (K,) increasing times ``t_key`` -> (N, 4)
    quaternions (x, y, z, w) at the (N,) times ``t``: spherical linear interpolation.

    Keys are made sign-continuous first (shortest arc), starting from ``q_key[0]``'s sign;
    ``t`` is clamped to the span.  The same as scipy's ``Slerp`` (its sign included when
    the keys are already sign-continuous).
    """
    if not np.isfinite(t).all():
        raise InvalidInputError("t must hold finite times [s] (a NaN or inf cannot be clamped)")
    q = q_key.copy()
    for i in range(1, q.shape[0]):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    t = _clip(t, t_key[0], t_key[-1])
    i = _clip(np.searchsorted(t_key, t, side="right") - 1, 0, t_key.size - 2)
    h = (t - t_key[i]) / (t_key[i + 1] - t_key[i])
    q0, q1 = q[i], q[i + 1]
    c = _clip(np.einsum("ij,ij->i", q0, q1), -1.0, 1.0)
    om = np.arccos(c)
    so = np.sin(om)
    small = so < 1e-9
    w0 = np.where(small, 1.0 - h, np.sin((1.0 - h) * om) / np.where(small, 1.0, so))
    w1 = np.where(small, h, np.sin(h * om) / np.where(small, 1.0, so))
    out = w0[:, None] * q0 + w1[:, None] * q1
    return out / _rownorm(out)[:, None]


__all__ = [
    "align_z",
    "matrix_to_quat",
    "quat_of_axes",
    "quat_to_matrix",
    "quat_x_axis",
    "slerp",
]
