"""pushwiper.planar.PlanarPath: validation and projection of base-frame trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.frames import default_capture_pose, transform_from
from pushwiper.planar import PlanarPath
from pushwiper.stroke import Stroke
from pushwiper.trajectory import PoseTrajectory


def tool_poses_in_capture(xy: np.ndarray, yaw: np.ndarray, depth_m: float) -> np.ndarray:
    """(N, 4, 4) T_cap_tool: tool at (x, y, depth) in the capture frame, tool z = capture z
    (into the surface), tool x at ``yaw`` about capture z."""
    T = np.tile(np.eye(4), (len(yaw), 1, 1))
    c, s = np.cos(yaw), np.sin(yaw)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, :2, 3] = xy
    T[:, 2, 3] = depth_m
    return T


def test_from_pose_trajectory_known_case() -> None:
    T_base_cap = default_capture_pose(0.45)
    n = 9
    t = np.linspace(1.0, 2.0, n)  # starts at 1 s: the path starts at 0
    xy = np.column_stack((np.linspace(-0.1, 0.1, n), np.linspace(0.05, -0.05, n)))
    yaw = np.linspace(-0.4, 0.8, n)
    T_base_tool = T_base_cap @ tool_poses_in_capture(xy, yaw, 0.45)
    # with the default capture pose, capture (x, y) = base (x - 0.45, -y) on the table
    np.testing.assert_allclose(T_base_tool[:, 0, 3], xy[:, 0] + 0.45)
    np.testing.assert_allclose(T_base_tool[:, 1, 3], -xy[:, 1])
    np.testing.assert_allclose(T_base_tool[:, 2, 3], 0.0, atol=1e-15)
    traj = PoseTrajectory.from_matrices(t, T_base_tool)
    path = PlanarPath.from_pose_trajectory(traj, T_base_cap)
    np.testing.assert_allclose(path.times, t - 1.0)
    np.testing.assert_allclose(path.xy, xy, atol=1e-12)
    np.testing.assert_allclose(path.yaw, yaw, atol=1e-12)
    assert path.duration == pytest.approx(1.0) and len(path) == n


@given(
    st.integers(0, 2**32 - 1),
    st.floats(-math.pi, math.pi),
    st.floats(0.1, 1.0),
)
def test_from_pose_trajectory_any_capture_pose(seed: int, yaw0: float, depth: float) -> None:
    rng = np.random.default_rng(seed)
    T_base_cap = transform_from(
        rng.uniform(-0.5, 0.5, 3), Rotation.random(random_state=seed).as_matrix()
    )
    n = 6
    xy = rng.uniform(-0.2, 0.2, (n, 2))
    yaw = yaw0 + np.cumsum(rng.uniform(-0.5, 0.5, n))
    T_base_tool = T_base_cap @ tool_poses_in_capture(xy, yaw, depth)
    path = PlanarPath.from_pose_trajectory(
        PoseTrajectory.from_matrices(np.arange(n) * 0.01, T_base_tool), T_base_cap
    )
    np.testing.assert_allclose(path.xy, xy, atol=1e-9)
    # yaw is unwrapped: equal to the input up to one constant multiple of 2 pi
    k = (path.yaw - yaw) / (2 * math.pi)
    np.testing.assert_allclose(k, np.round(k[0]), atol=1e-9)


def test_yaw_is_unwrapped_through_pi() -> None:
    yaw = np.linspace(2.8, 3.6, 9)  # passes pi
    path = PlanarPath(np.arange(9.0), np.zeros((9, 2)), (yaw + math.pi) % (2 * math.pi) - math.pi)
    assert np.all(np.diff(path.yaw) > 0)
    np.testing.assert_allclose(np.diff(path.yaw), 0.1, atol=1e-12)


def test_arrays_are_read_only() -> None:
    path = PlanarPath(np.arange(3.0), np.zeros((3, 2)), np.zeros(3))
    for arr in (path.times, path.xy, path.yaw):
        assert not arr.flags.writeable


@pytest.mark.parametrize(
    ("args", "error", "match"),
    [
        ((np.zeros(0), np.zeros((0, 2)), np.zeros(0)), InvalidInputError, "times.*at least one"),
        ((np.array([0.0, 0.0]), np.zeros((2, 2)), np.zeros(2)), InvalidInputError, "increasing"),
        ((np.arange(3.0), np.zeros((3, 3)), np.zeros(3)), InvalidInputError, "xy"),
        ((np.arange(3.0), np.zeros((2, 2)), np.zeros(3)), InvalidInputError, "xy"),
        ((np.arange(3.0), np.zeros((3, 2)), np.zeros(2)), InvalidInputError, "yaw"),
        (
            (np.arange(3.0), np.full((3, 2), np.nan), np.zeros(3)),
            InvalidInputError,
            "xy must be finite",
        ),
        ((np.array([0, np.inf, 2]), np.zeros((3, 2)), np.zeros(3)), InvalidInputError, "times"),
        ((np.arange(3.0), np.zeros((3, 2), bool), np.zeros(3)), InvalidTypeError, "xy"),
    ],
)
def test_validation(args, error, match) -> None:
    with pytest.raises(error, match=match):
        PlanarPath(*args)


def test_from_pose_trajectory_rejects_bad_capture_pose() -> None:
    traj = PoseTrajectory([0.0], np.zeros((1, 3)), [[0, 0, 0, 1.0]])
    with pytest.raises(InvalidInputError, match="T_base_cap"):
        PlanarPath.from_pose_trajectory(traj, np.eye(3))
    with pytest.raises(InvalidInputError, match="T_base_cap must be finite"):
        PlanarPath.from_pose_trajectory(traj, np.full((4, 4), np.nan))


def test_from_stroke_follows_the_actions() -> None:
    a = np.column_stack((np.linspace(-0.1, 0.1, 16), np.zeros(16), np.zeros(16)))
    path = PlanarPath.from_stroke(Stroke(a))
    assert np.all(np.diff(path.times) > 0)
    # the pressed part of the path runs from the first to the last action
    on_line = np.abs(path.xy[:, 1]) < 1e-6
    assert path.xy[on_line, 0].min() == pytest.approx(-0.1, abs=1e-3)
    assert path.xy[on_line, 0].max() == pytest.approx(0.1, abs=1e-3)
    np.testing.assert_allclose(np.sin(path.yaw), 0.0, atol=1e-6)


def _strokes(count: int, seed: int = 0) -> list[Stroke]:
    """Random-walk strokes of 16 actions (some with repeated waypoints, sharp turns and
    yaw wrapping through +-pi), plus straight pushes: what planners emit and worse."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        xy = np.cumsum(rng.normal(0.0, 0.012, (16, 2)), axis=0) + rng.uniform(-0.1, 0.1, 2)
        yaw = np.cumsum(rng.normal(0.0, 0.2, 16)) + rng.uniform(-math.pi, math.pi)
        if k % 5 == 1:
            xy[4:7] = xy[4]  # repeated waypoints are merged
        if k % 5 == 2:
            xy = np.linspace(xy[0], xy[-1], 16)  # straight
        out.append(Stroke(np.column_stack((xy, yaw))))
    return out


def _round_trip(stroke: Stroke, config=None) -> PlanarPath:
    """The former PlanarPath.from_stroke: ASPI in 6-D on the default capture pose's
    plane, flattened back into the capture plane (the reference)."""
    from pushwiper import aspi

    T = default_capture_pose()
    return PlanarPath.from_pose_trajectory(aspi.interpolate(stroke, T, None, config), T)


def test_from_stroke_equals_the_6d_round_trip() -> None:
    """The proxy's path from ASPI's planar stage equals lifting to 6-D and flattening
    back, to 1e-9 m / 1e-9 rad, on 80 strokes and three configurations."""
    from pushwiper.aspi import ASPIConfig

    configs = [None, ASPIConfig(v_max_mps=0.2, a_max_mps2=1.0), ASPIConfig(rate_hz=500.0)]
    for i, stroke in enumerate(_strokes(80)):
        cfg = configs[i % 3]
        new, ref = PlanarPath.from_stroke(stroke, cfg), _round_trip(stroke, cfg)
        np.testing.assert_array_equal(new.times, ref.times)
        np.testing.assert_allclose(new.xy, ref.xy, rtol=0, atol=1e-9)
        np.testing.assert_allclose(new.yaw, ref.yaw, rtol=0, atol=1e-9)


def test_the_6d_trajectory_is_the_planar_stage_lifted_bit_for_bit() -> None:
    """On the plane facing the camera ASPI's positions are the planar stage's points
    lifted by the plane's chart (u along capture x, v along capture y), bit for bit:
    one interpolation feeds both the 6-D executors and the 2-D proxy."""
    from pushwiper import aspi
    from pushwiper.surfaces import default_surface

    T = default_capture_pose()
    plane = default_surface(T)
    E = np.stack((plane.u_axis, plane.v_axis))
    for stroke in _strokes(30, seed=1):
        t, xy, yaw = aspi.interpolate_planar(stroke)
        traj = aspi.interpolate(stroke, T)
        np.testing.assert_array_equal(traj.times, t)
        np.testing.assert_array_equal(traj.positions, plane.point + xy @ E)
        assert np.all(np.isfinite(yaw)) and np.all(np.abs(np.diff(yaw)) < math.pi)


def test_strokes_outside_the_planar_stage_take_the_6d_route() -> None:
    """Fewer than 4 distinct waypoints (degree 1 / 2 splines) and include_approach: no
    planar stage (None); from_stroke falls back to the round trip, equal to it."""
    from pushwiper import aspi

    two = Stroke(np.array([[0.0, 0.0, 0.1]] * 8 + [[0.1, 0.02, 0.1]] * 8))
    three = Stroke(np.array([[0.0, 0.0, 0.0]] * 5 + [[0.05, 0.0, 0.0]] * 5 + [[0.05, 0.05, 0]] * 6))
    cfg = aspi.ASPIConfig(include_approach=True)
    for stroke, c in ((two, None), (three, None), (_strokes(1)[0], cfg)):
        assert aspi.interpolate_planar(stroke, c) is None
        new, ref = PlanarPath.from_stroke(stroke, c), _round_trip(stroke, c)
        np.testing.assert_array_equal(new.xy, ref.xy)
        np.testing.assert_array_equal(new.yaw, ref.yaw)
    with pytest.raises(InvalidTypeError, match="config"):
        aspi.interpolate_planar(two, {"v_max_mps": 0.1})
    with pytest.raises(InvalidInputError, match="stroke"):
        aspi.interpolate_planar(np.zeros((4, 2)))


def test_the_sim_executor_presses_along_aspis_planar_stage():
    """A runner trajectory (ASPI on the plane facing the camera) carries the planar stage
    it was lifted from: the proxy reads it instead of projecting the 6-D poses back.  It
    is bit-identical to ``interpolate_planar`` at the default pose, equal to the
    projection to rounding at any capture pose, and absent where it does not apply."""
    from pushwiper import aspi
    from pushwiper.frames import capture_pose, default_capture_pose
    from pushwiper.surfaces import Plane

    rng = np.random.default_rng(5)
    for T in (default_capture_pose(), capture_pose(0.42, 0.03, 0.47, 0.3)):
        for _ in range(20):
            a = np.column_stack(
                (
                    np.cumsum(rng.uniform(0.005, 0.02, 16)) - 0.15,
                    rng.uniform(-0.1, 0.1) + np.cumsum(rng.normal(0, 0.004, 16)),
                    rng.uniform(-1, 1) + np.cumsum(rng.normal(0, 0.05, 16)),
                )
            )
            traj = aspi.interpolate(Stroke(a), T)
            t, xy, yaw = aspi.planar_source(traj, T)
            old = PlanarPath.from_pose_trajectory(traj, T)
            np.testing.assert_array_equal(t, old.times)
            np.testing.assert_allclose(xy, old.xy, atol=1e-12)
            np.testing.assert_allclose(yaw, old.yaw, atol=1e-12)
            if np.array_equal(T, default_capture_pose()):
                tp, xyp, yawp = aspi.interpolate_planar(Stroke(a))
                assert np.array_equal(tp, t) and np.array_equal(xyp, xy)
                assert np.array_equal(yawp, yaw)
    T = default_capture_pose()
    traj = aspi.interpolate(Stroke(a), T)
    assert aspi.planar_source(traj, capture_pose(0.42, 0.03, 0.47, 0.3)) is None  # other pose
    plane = Plane(point=(0.45, 0.0, 0.0), normal=(0.0, 0.0, 1.0))
    assert aspi.planar_source(aspi.interpolate(Stroke(a), T, plane), T) is None  # a surface
    cfg = aspi.ASPIConfig(include_approach=True)
    assert aspi.planar_source(aspi.interpolate(Stroke(a), T, None, cfg), T) is None
