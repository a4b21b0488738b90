"""pushwiper.trajectory.PoseTrajectory: validation, sign continuity, UR poses, value ops."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.frames import transform_from
from pushwiper.trajectory import PoseTrajectory

seeds = st.integers(0, 2**32 - 1)


def random_traj(seed: int, n: int = 10, frame: str = "base") -> PoseTrajectory:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.005, 0.05, n))
    p = rng.uniform(-0.5, 0.5, (n, 3))
    q = Rotation.random(n, random_state=seed).as_quat()
    return PoseTrajectory(t, p, q, frame=frame)


def straight(n: int = 11) -> PoseTrajectory:
    t = np.linspace(0.0, 1.0, n)
    p = np.column_stack((0.2 * t, np.zeros(n), np.full(n, 0.1)))
    return PoseTrajectory(t, p, np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)))


# ---------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"times": np.zeros(0)}, InvalidInputError, "times.*at least one"),
        (
            {"times": np.array([0.0, 0.1, 0.1])},
            InvalidInputError,
            r"strictly increasing; times\[2\]",
        ),
        ({"times": np.array([0.0, 0.2, 0.1])}, InvalidInputError, "strictly increasing"),
        ({"times": np.array([0.0, np.nan, 0.2])}, InvalidInputError, "times must be finite"),
        ({"times": np.zeros((3, 1))}, InvalidInputError, "times must have shape"),
        ({"positions": np.zeros((3, 2))}, InvalidInputError, r"positions must have shape \(3, 3\)"),
        ({"positions": np.zeros((2, 3))}, InvalidInputError, "positions"),
        ({"positions": np.full((3, 3), np.inf)}, InvalidInputError, "positions must be finite"),
        ({"quaternions": np.zeros((3, 4))}, InvalidInputError, "unit norm"),
        ({"quaternions": np.tile([0, 0, 0, 2.0], (3, 1))}, InvalidInputError, "unit norm"),
        ({"quaternions": np.zeros((3, 3))}, InvalidInputError, "quaternions must have shape"),
        ({"velocities": np.zeros((3, 2))}, InvalidInputError, "velocities"),
        ({"velocities": np.full((3, 3), np.nan)}, InvalidInputError, "velocities must be finite"),
        ({"positions": np.zeros((3, 3), bool)}, InvalidTypeError, "positions"),
        ({"times": ["a", "b", "c"]}, InvalidTypeError, "times"),
    ],
)
def test_validation(kwargs, error, match) -> None:
    base = {
        "times": np.array([0.0, 0.1, 0.2]),
        "positions": np.zeros((3, 3)),
        "quaternions": np.tile([0.0, 0.0, 0.0, 1.0], (3, 1)),
    }
    with pytest.raises(error, match=match):
        PoseTrajectory(**{**base, **kwargs})


def test_arrays_are_read_only_copies() -> None:
    t = np.array([0.0, 1.0])
    p = np.zeros((2, 3))
    tr = PoseTrajectory(t, p, np.tile([0, 0, 0, 1.0], (2, 1)))
    p[0, 0] = 5.0
    assert tr.positions[0, 0] == 0.0
    for arr in (tr.times, tr.positions, tr.quaternions, tr.velocities):
        assert not arr.flags.writeable


# ---------------------------------------------------------------------------------------
# quaternions
# ---------------------------------------------------------------------------------------
@given(seeds)
def test_quaternion_sign_continuity_keeps_the_rotations(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 12
    # a smooth rotation path, then random sign flips on the samples
    key = Rotation.random(2, random_state=seed)
    smooth = Slerp([0.0, 1.0], key)(np.linspace(0, 1, n)).as_quat()
    signs = rng.choice([-1.0, 1.0], n)
    tr = PoseTrajectory(np.arange(n) * 0.1, np.zeros((n, 3)), smooth * signs[:, None])
    q = tr.quaternions
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) >= 0)
    assert np.allclose(q, smooth) or np.allclose(q, -smooth)  # one global sign at most
    np.testing.assert_allclose(
        tr.rotations().as_matrix(), Rotation.from_quat(smooth).as_matrix(), atol=1e-12
    )


def test_quaternions_are_normalised_within_tolerance() -> None:
    q = np.array([[0.0, 0.0, 0.0, 1.0 + 5e-7]])
    tr = PoseTrajectory([0.0], np.zeros((1, 3)), q)
    assert np.linalg.norm(tr.quaternions[0]) == pytest.approx(1.0, abs=1e-15)


@given(seeds)
def test_as_ur_poses_matches_scipy(seed: int) -> None:
    tr = random_traj(seed)
    ur = tr.as_ur_poses()
    assert ur.shape == (len(tr), 6)
    np.testing.assert_allclose(ur[:, :3], tr.positions)
    rotvec = Rotation.from_quat(tr.quaternions).as_rotvec()
    np.testing.assert_allclose(ur[:, 3:], rotvec, atol=1e-12)
    np.testing.assert_allclose(
        Rotation.from_rotvec(ur[:, 3:]).as_matrix(), tr.rotation_matrices(), atol=1e-12
    )


def test_as_matrices_and_tool_z() -> None:
    tr = random_traj(3)
    T = tr.as_matrices()
    assert T.shape == (len(tr), 4, 4)
    np.testing.assert_allclose(T[:, :3, 3], tr.positions)
    np.testing.assert_allclose(T[:, 3], np.tile([0, 0, 0, 1.0], (len(tr), 1)))
    np.testing.assert_allclose(tr.tool_z(), T[:, :3, 2])
    back = PoseTrajectory.from_matrices(tr.times, T)
    np.testing.assert_allclose(back.positions, tr.positions)
    np.testing.assert_allclose(back.rotation_matrices(), tr.rotation_matrices(), atol=1e-12)
    with pytest.raises(InvalidInputError, match="T must have shape"):
        PoseTrajectory.from_matrices(tr.times, T[:, :3])


# ---------------------------------------------------------------------------------------
# velocities and sampling
# ---------------------------------------------------------------------------------------
def test_default_velocity_is_finite_difference() -> None:
    tr = straight()
    np.testing.assert_allclose(tr.velocities, np.tile([0.2, 0.0, 0.0], (11, 1)), atol=1e-12)
    single = PoseTrajectory([0.0], np.ones((1, 3)), [[0, 0, 0, 1.0]])
    np.testing.assert_array_equal(single.velocities, np.zeros((1, 3)))
    assert single.duration == 0.0 and len(single) == 1


def test_sample_interpolates_and_clamps() -> None:
    tr = straight()
    p, q = tr.sample(0.55)
    np.testing.assert_allclose(p, [0.11, 0.0, 0.1])
    np.testing.assert_allclose(q, [0, 0, 0, 1.0])
    p, _ = tr.sample(np.array([-1.0, 2.0]))
    np.testing.assert_allclose(p, [[0.0, 0.0, 0.1], [0.2, 0.0, 0.1]])
    # slerp: halfway between identity and 90 deg about z is 45 deg about z
    rot = Rotation.from_euler("z", [[0.0], [90.0]], degrees=True).as_quat()
    tr2 = PoseTrajectory([0.0, 1.0], np.zeros((2, 3)), rot)
    _, q = tr2.sample(0.5)
    assert Rotation.from_quat(q).as_euler("xyz", degrees=True)[2] == pytest.approx(45.0)


# ---------------------------------------------------------------------------------------
# value operations
# ---------------------------------------------------------------------------------------
def test_shifted_and_duration() -> None:
    tr = straight()
    s = tr.shifted(2.5)
    np.testing.assert_allclose(s.times, tr.times + 2.5)
    assert s.duration == pytest.approx(tr.duration)
    np.testing.assert_array_equal(s.positions, tr.positions)


def test_then_concatenates_with_gap() -> None:
    a, b = straight(), random_traj(1, n=5)
    c = a.then(b, gap_s=0.3)
    assert len(c) == len(a) + len(b)
    assert np.all(np.diff(c.times) > 0)
    assert c.times[len(a)] - a.times[-1] == pytest.approx(0.3)
    np.testing.assert_allclose(c.times[len(a) :] - c.times[len(a)], b.times - b.times[0])
    np.testing.assert_array_equal(c.positions[len(a) :], b.positions)
    np.testing.assert_allclose(c.velocities[len(a) :], b.velocities)
    np.testing.assert_allclose(
        c.rotations()[len(a) :].as_matrix(), b.rotation_matrices(), atol=1e-12
    )
    # no gap: the next sample follows one sampling period later, never at the same time
    d = a.then(b)
    assert d.times[len(a)] - a.times[-1] == pytest.approx(0.1)
    # the originals are unchanged (value semantics)
    assert len(a) == 11 and len(b) == 5


def test_then_refuses_other_frame() -> None:
    with pytest.raises(InvalidInputError, match="frames 'base' and 'capture'"):
        straight().then(random_traj(2, frame="capture"))


@given(seeds)
def test_transformed_matches_matrix_product_and_inverts(seed: int) -> None:
    tr = random_traj(seed)
    R = Rotation.random(random_state=(seed + 1) % 2**32).as_matrix()
    T = transform_from(np.array([0.3, -0.2, 0.5]), R)
    out = tr.transformed(T, "world")
    assert out.frame == "world"
    np.testing.assert_allclose(out.as_matrices(), T @ tr.as_matrices(), atol=1e-12)
    np.testing.assert_allclose(out.velocities, tr.velocities @ R.T, atol=1e-12)
    back = out.transformed(np.linalg.inv(T), "base")
    np.testing.assert_allclose(back.positions, tr.positions, atol=1e-12)
    np.testing.assert_allclose(back.rotation_matrices(), tr.rotation_matrices(), atol=1e-12)
    with pytest.raises(InvalidInputError, match="T_new_old"):
        tr.transformed(np.eye(3), "world")


# ---------------------------------------------------------------------------------------
# regressions: rigid transforms, finite sample times, gap_s as documented
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "T",
    [
        np.diag([2.0, 2.0, 2.0, 1.0]),  # scaled: positions would be scaled silently
        np.diag([1.0, 1.0, -1.0, 1.0]),  # reflection (det -1)
        np.zeros((4, 4)),
        np.vstack((np.eye(4)[:3], [0.1, 0.0, 0.0, 1.0])),
    ],
    ids=["scale", "reflection", "zeros", "last_row"],
)
def test_transformed_refuses_non_rigid_transforms(T) -> None:
    with pytest.raises(InvalidInputError, match="T_new_old"):
        straight().transformed(T, "world")


@pytest.mark.parametrize("t", [np.nan, np.inf, -np.inf, [0.1, np.nan]])
def test_sample_refuses_non_finite_t(t) -> None:
    with pytest.raises(InvalidInputError, match="t must be finite"):
        straight().sample(t)


@given(st.floats(1e-6, 10.0))
def test_then_uses_a_positive_gap_as_given(gap_s: float) -> None:
    """Any gap > 0, shorter than the sample period or not, separates the two parts by itself."""
    a, b = straight(), straight()  # sample period 0.1 s
    c = a.then(b, gap_s=gap_s)
    assert c.times[len(a)] - a.times[-1] == pytest.approx(gap_s, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("gap_s", [-0.1, np.nan, np.inf])
def test_then_refuses_negative_or_non_finite_gaps(gap_s: float) -> None:
    with pytest.raises(InvalidInputError, match="gap_s"):
        straight().then(straight(), gap_s=gap_s)
