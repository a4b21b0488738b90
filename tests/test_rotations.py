"""pushwiper.rotations against scipy (the independent truth), quaternions (x, y, z, w).

Random rotations from rotation vectors: any angle, near the identity (angle < 1e-6) and
near a half turn (pi - angle < 1e-6, where w ~ 0 and Shepperd leaves the w branch),
single and batched.  Agreement is <= 1e-12, signs included: w >= 0 where the code
enforces it (below |w| = 1e-12 both signs are that convention, so the sign is free there).
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from pushwiper import aspi, rotations
from pushwiper.frames import pose_to_vector, transform_from
from pushwiper.trajectory import PoseTrajectory

TOL = 1e-12
unit = st.floats(-1.0, 1.0)
tiny = st.floats(0.0, 1e-6)


@st.composite
def rotvecs(draw) -> np.ndarray:
    axis = np.array([draw(unit), draw(unit), draw(unit)])
    assume(np.linalg.norm(axis) > 0.1)
    kind = draw(st.sampled_from(["any", "identity", "half_turn"]))
    angle = {
        "any": draw(st.floats(0.0, math.pi)),
        "identity": draw(tiny),
        "half_turn": math.pi - draw(tiny),
    }[kind]
    return axis / np.linalg.norm(axis) * angle


batches = st.lists(rotvecs(), min_size=1, max_size=8).map(Rotation.from_rotvec)


def _w_nonneg(q: np.ndarray) -> np.ndarray:
    q = np.array(q, dtype=float, ndmin=2)
    q[q[:, 3] < 0] *= -1.0
    return q


def _assert_same_quat_w_nonneg(q: np.ndarray, q_ref: np.ndarray) -> None:
    q, q_ref = np.atleast_2d(q), np.atleast_2d(q_ref)
    free = np.abs(q_ref[:, 3]) < TOL  # half turn: -q has w >= 0 as well
    err = np.abs(q - q_ref).max(axis=1)
    err_flip = np.abs(q + q_ref).max(axis=1)
    assert np.all(np.where(free, np.minimum(err, err_flip), err) <= TOL), (q, q_ref)
    assert np.all(q[:, 3] >= -TOL)


@given(batches)
def test_matrix_to_quat_matches_scipy(rot: Rotation) -> None:
    q = rotations.matrix_to_quat(rot.as_matrix())
    _assert_same_quat_w_nonneg(q, _w_nonneg(rot.as_quat()))


@given(rotvecs())
def test_quat_of_axes_matches_scipy_and_the_batched_form(rv: np.ndarray) -> None:
    R = Rotation.from_rotvec(rv).as_matrix()
    q = np.array(rotations.quat_of_axes(R[:, 0], R[:, 1], R[:, 2]))
    _assert_same_quat_w_nonneg(q, _w_nonneg(Rotation.from_matrix(R).as_quat()))
    _assert_same_quat_w_nonneg(q, rotations.matrix_to_quat(R[None]))


@given(batches)
def test_quat_to_matrix_and_x_axis_match_scipy(rot: Rotation) -> None:
    q = rot.as_quat()
    R_ref = rot.as_matrix()
    assert np.abs(rotations.quat_to_matrix(q) - R_ref).max() <= TOL
    assert np.abs(rotations.quat_x_axis(q) - R_ref[:, :, 0]).max() <= TOL
    assert np.abs(rotations.quat_to_matrix(-q) - R_ref).max() <= TOL  # q and -q: one rotation


@given(batches, st.lists(rotvecs(), min_size=8, max_size=8))
def test_align_z_is_the_smallest_rotation_onto_the_target(rot: Rotation, targets: list) -> None:
    n = len(rot)
    z_target = Rotation.from_rotvec(np.array(targets[:n])).as_matrix()[:, :, 2]
    z_now = rot.as_matrix()[:, :, 2]
    cos = np.einsum("ij,ij->i", z_now, z_target)
    assume(np.all(cos > -1.0 + 1e-6))
    out = Rotation.from_quat(rotations.align_z(rot.as_quat(), z_target))
    assert np.abs(out.as_matrix()[:, :, 2] - z_target).max() <= 1e-9
    # the correction out * rot^-1 turns about z_now x z_target by the angle between them
    rv = (out * rot.inv()).as_rotvec()
    axis = np.cross(z_now, z_target)
    angle = np.arctan2(np.linalg.norm(axis, axis=1), cos)
    assert np.abs(np.linalg.norm(rv, axis=1) - angle).max() <= 1e-9
    assert np.abs(np.cross(rv, axis)).max() <= 1e-9


@st.composite
def keyframes(draw) -> tuple[np.ndarray, Rotation]:
    """2-6 key times and rotations; consecutive keys never a half turn apart (there the
    shortest arc has no unique direction), sometimes nearly equal (slerp's linear branch)."""
    k = draw(st.integers(2, 6))
    gaps = [draw(st.floats(1e-3, 2.0)) for _ in range(k - 1)]
    t_key = np.concatenate(([draw(st.floats(-5.0, 5.0))], np.zeros(k - 1)))
    t_key[1:] = t_key[0] + np.cumsum(gaps)
    rot = [Rotation.from_rotvec(draw(rotvecs()))]
    for _ in range(k - 1):
        step = draw(rotvecs()) * draw(st.sampled_from([1.0, 1e-4, 1e-10]))
        rot.append(Rotation.from_rotvec(step) * rot[-1])
    rot = Rotation.concatenate(rot)
    q = rot.as_quat()
    assume(np.all(np.abs(np.einsum("ij,ij->i", q[1:], q[:-1])) > 1e-6))
    return t_key, rot


@given(keyframes(), st.lists(st.floats(0.0, 1.0), min_size=1, max_size=20))
def test_slerp_matches_scipy(keys, fractions) -> None:
    t_key, rot = keys
    span = t_key[-1] - t_key[0]
    t = t_key[0] - 0.1 * span + 1.2 * span * np.array(fractions)  # some outside: clamped
    ref = Slerp(t_key, rot)(np.clip(t, t_key[0], t_key[-1]))
    q = rotations.slerp(t_key, rot.as_quat(), t)
    # any key signs: the same rotations
    assert np.abs(Rotation.from_quat(q).as_matrix() - ref.as_matrix()).max() <= TOL
    # sign-continuous keys (as a PoseTrajectory holds them): the same quaternions
    q_key = PoseTrajectory(t_key, np.zeros((len(t_key), 3)), rot.as_quat()).quaternions
    q = rotations.slerp(t_key, q_key, t)
    ref = Slerp(t_key, Rotation.from_quat(q_key))(np.clip(t, t_key[0], t_key[-1])).as_quat()
    assert np.abs(q - ref).max() <= TOL


@given(keyframes(), st.floats(-0.2, 1.2))
def test_trajectory_sample_matches_scipy_slerp(keys, fraction: float) -> None:
    t_key, rot = keys
    tr = PoseTrajectory(t_key, np.zeros((len(t_key), 3)), rot.as_quat())
    t = t_key[0] + fraction * (t_key[-1] - t_key[0])
    ts = np.array([t, t_key[0], t_key[-1], *t_key])
    ref = Slerp(tr.times, tr.rotations())(np.clip(ts, t_key[0], t_key[-1])).as_quat()
    _, q = tr.sample(ts)
    assert np.abs(q - ref).max() <= TOL
    _, q1 = tr.sample(float(t))  # scalar time: one quaternion, the same
    assert q1.shape == (4,) and np.abs(q1 - ref[0]).max() <= TOL


@given(rotvecs(), st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3))
def test_pose_to_vector_matches_scipy_with_w_nonneg(rv: np.ndarray, p: list) -> None:
    R = Rotation.from_rotvec(rv).as_matrix()
    v = pose_to_vector(transform_from(np.array(p), R))
    assert v.shape == (7,)
    assert np.array_equal(v[:3], np.array(p))
    _assert_same_quat_w_nonneg(v[3:], _w_nonneg(Rotation.from_matrix(R).as_quat()))


def test_aspi_re_exports_the_module_functions() -> None:
    for name in rotations.__all__:
        assert getattr(aspi, name) is getattr(rotations, name)
