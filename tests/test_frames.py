"""pushwiper.frames: CaptureFrame pixel <-> metre maps and the rigid-pose helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.frames import (
    DEFAULT_IMAGE_SHAPE,
    DEFAULT_WORK_AREA_M,
    POLICY_IMAGE_SHAPE,
    CaptureFrame,
    as_transform,
    default_capture_pose,
    pose_to_vector,
    transform_from,
    transform_to_ur_pose,
    ur_pose_to_transform,
    vector_to_pose,
)

scales = st.floats(1e-5, 1e-1)
centres = st.floats(-1000.0, 1000.0)
shapes = st.tuples(st.integers(1, 2000), st.integers(1, 2000))
frames = st.builds(CaptureFrame, shapes, scales, scales, centres, centres)
pixel_sets = arrays(
    np.float64, st.tuples(st.integers(1, 20), st.just(2)), elements=st.floats(-5e3, 5e3)
)
rotations = st.integers(0, 2**32 - 1).map(lambda s: Rotation.random(random_state=s))


# ---------------------------------------------------------------------------------------
# CaptureFrame
# ---------------------------------------------------------------------------------------
@given(frames, pixel_sets)
def test_round_trip_pixels_metres_pixels(frame: CaptureFrame, uv: np.ndarray) -> None:
    back = frame.metres_to_pixels(frame.pixels_to_metres(uv))
    np.testing.assert_allclose(back, uv, rtol=0, atol=1e-9 * (1 + np.abs(uv).max()))


@given(frames, st.integers(0, 2**32 - 1))
def test_round_trip_integer_pixels_is_exact(frame: CaptureFrame, seed: int) -> None:
    h, w = frame.image_shape
    rng = np.random.default_rng(seed)
    uv = np.column_stack((rng.integers(0, w, 50), rng.integers(0, h, 50))).astype(float)
    assert np.array_equal(np.rint(frame.metres_to_pixels(frame.pixels_to_metres(uv))), uv)


@given(frames, arrays(np.float64, (7, 2), elements=st.floats(-10.0, 10.0)))
def test_round_trip_metres_pixels_metres(frame: CaptureFrame, xy: np.ndarray) -> None:
    back = frame.pixels_to_metres(frame.metres_to_pixels(xy))
    np.testing.assert_allclose(back, xy, rtol=1e-9, atol=1e-12)


def test_orthographic_default_matches_the_documented_proxy() -> None:
    f = CaptureFrame.orthographic()
    assert f.image_shape == DEFAULT_IMAGE_SHAPE == (480, 640)
    assert f.sx == pytest.approx(0.50 / 640) and f.sy == pytest.approx(0.40 / 480)
    x0, x1, y0, y1 = f.bounds_m
    assert (x0, x1, y0, y1) == pytest.approx((-0.25, 0.25, -0.20, 0.20))
    # image centre (between the middle pixels) is the capture origin
    np.testing.assert_allclose(f.pixels_to_metres(np.array([[319.5, 239.5]])), [[0.0, 0.0]])
    # x grows with columns, y with rows
    a, b = f.pixels_to_metres(np.array([[0.0, 0.0], [639.0, 479.0]]))
    assert a[0] < 0 < b[0] and a[1] < 0 < b[1]
    assert f.pixel_area_m2 == pytest.approx(0.5 * 0.4 / (480 * 640))


def test_pinhole_scale_is_distance_over_focal_length() -> None:
    f = CaptureFrame.pinhole(
        (480, 640), fx=600.0, fy=580.0, cx=321.0, cy=242.0, working_distance_m=0.45
    )
    assert f.sx == pytest.approx(0.45 / 600) and f.sy == pytest.approx(0.45 / 580)
    np.testing.assert_allclose(f.pixels_to_metres(np.array([[321.0, 242.0]])), [[0, 0]], atol=1e-15)
    # similar triangles: a point 100 px right of the principal point is 100 * d / fx away
    assert f.pixels_to_metres(np.array([[421.0, 242.0]]))[0, 0] == pytest.approx(0.075)


@given(
    st.tuples(st.integers(8, 800), st.integers(8, 800)),
    st.tuples(st.integers(4, 800), st.integers(4, 800)),
    st.tuples(st.floats(0.05, 2.0), st.floats(0.05, 2.0)),
)
def test_resized_keeps_field_of_view(shape, new_shape, area) -> None:
    f = CaptureFrame.orthographic(shape, area)
    g = f.resized(new_shape)
    assert g.image_shape == new_shape
    assert g.bounds_m == pytest.approx(f.bounds_m, rel=1e-9, abs=1e-12)
    assert g.pixel_area_m2 * new_shape[0] * new_shape[1] == pytest.approx(
        f.pixel_area_m2 * shape[0] * shape[1]
    )
    # a metric point maps to the same fraction of the image in both frames
    xy = np.array([[0.1 * area[0], -0.3 * area[1]]])
    uv_f, uv_g = f.metres_to_pixels(xy)[0], g.metres_to_pixels(xy)[0]
    np.testing.assert_allclose(
        (uv_g + 0.5) / new_shape[::-1], (uv_f + 0.5) / shape[::-1], rtol=1e-9, atol=1e-12
    )


def test_resized_to_policy_view_and_back_of_an_off_centre_frame() -> None:
    f = CaptureFrame((480, 640), 0.001, 0.002, 100.0, 50.0)
    g = f.resized(POLICY_IMAGE_SHAPE)
    assert g.bounds_m == pytest.approx(f.bounds_m)
    h = g.resized(f.image_shape)
    assert (h.sx, h.sy, h.cx, h.cy) == pytest.approx((f.sx, f.sy, f.cx, f.cy))


def test_contains_and_margin() -> None:
    f = CaptureFrame.orthographic((480, 640), DEFAULT_WORK_AREA_M)
    pts = np.array([[0.0, 0.0], [0.249, 0.0], [0.251, 0.0], [0.0, -0.199], [0.0, -0.21]])
    assert f.contains(pts).tolist() == [True, True, False, True, False]
    assert f.contains(pts, margin_m=0.01).tolist() == [True, False, False, False, False]


def test_mask_points_m_are_pixel_centres() -> None:
    f = CaptureFrame((3, 4), 0.5, 0.25, 1.0, 1.0)
    mask = np.zeros((3, 4), bool)
    mask[0, 3] = mask[2, 0] = True
    np.testing.assert_allclose(f.mask_points_m(mask), [[1.0, -0.25], [-0.5, 0.25]])
    with pytest.raises(InvalidInputError, match="shape"):
        f.mask_points_m(np.zeros((4, 3), bool))
    # a uint8 0/255 mask is the same mask; a probability map is refused, not thresholded
    np.testing.assert_allclose(
        f.mask_points_m(mask.astype(np.uint8) * 255), [[1.0, -0.25], [-0.5, 0.25]]
    )
    with pytest.raises(InvalidTypeError, match="dtype bool"):
        f.mask_points_m(np.full((3, 4), 0.1))
    with pytest.raises(InvalidInputError, match="0/1 or 0/255"):
        f.mask_points_m(np.full((3, 4), 7, np.uint8))


def test_dict_round_trip_exact() -> None:
    f = CaptureFrame((123, 457), 0.0013, 0.0021, 60.3, -4.5)
    assert CaptureFrame.from_dict(f.to_dict()) == f


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (((0, 10), 0.1, 0.1, 0, 0), "image_shape"),
        (((10,), 0.1, 0.1, 0, 0), "image_shape"),
        (((10.5, 10), 0.1, 0.1, 0, 0), "image_shape"),
        (((10, 10), 0.0, 0.1, 0, 0), "sx"),
        (((10, 10), 0.1, -0.1, 0, 0), "sy"),
        (((10, 10), 0.1, float("nan"), 0, 0), "sy"),
        (((10, 10), 0.1, 0.1, float("nan"), 0), "cx"),
        (((10, 10), 0.1, 0.1, 0, float("inf")), "cy"),
    ],
)
def test_capture_frame_validation(args, match) -> None:
    with pytest.raises((InvalidInputError, InvalidTypeError), match=match):
        CaptureFrame(*args)


def test_constructor_and_mapping_validation() -> None:
    with pytest.raises(InvalidInputError, match=r"work_area_m\[0\]"):
        CaptureFrame.orthographic((10, 10), (0.0, 1.0))
    with pytest.raises(InvalidInputError, match="working_distance_m"):
        CaptureFrame.pinhole((10, 10), 100.0, 100.0, 5.0, 5.0, -1.0)
    with pytest.raises(InvalidInputError, match="fx"):
        CaptureFrame.pinhole((10, 10), 0.0, 100.0, 5.0, 5.0, 1.0)
    f = CaptureFrame.orthographic()
    with pytest.raises(InvalidInputError, match=r"uv must have shape \(N, 2\)"):
        f.pixels_to_metres(np.zeros((3, 3)))
    with pytest.raises(InvalidInputError, match="uv must be finite"):
        f.pixels_to_metres(np.array([[np.nan, 0.0]]))
    with pytest.raises(InvalidInputError, match="xy"):
        f.metres_to_pixels(np.zeros(2))
    with pytest.raises(InvalidTypeError, match="xy"):
        f.contains(np.array([["a", "b"]]))
    with pytest.raises(InvalidTypeError, match=r"uv.*bool"):
        f.pixels_to_metres(np.zeros((2, 2), bool))


# ---------------------------------------------------------------------------------------
# rigid poses
# ---------------------------------------------------------------------------------------
@given(rotations, arrays(np.float64, 3, elements=st.floats(-2.0, 2.0)))
def test_pose_vector_round_trip(rot: Rotation, p: np.ndarray) -> None:
    T = transform_from(p, rot.as_matrix())
    v = pose_to_vector(T)
    assert v.shape == (7,) and v[6] >= 0  # scalar-last, w >= 0
    assert np.linalg.norm(v[3:]) == pytest.approx(1.0)
    np.testing.assert_allclose(vector_to_pose(v), T, atol=1e-12)


@given(rotations, arrays(np.float64, 3, elements=st.floats(-2.0, 2.0)))
def test_ur_pose_round_trip_matches_scipy(rot: Rotation, p: np.ndarray) -> None:
    T = transform_from(p, rot.as_matrix())
    pose = transform_to_ur_pose(T)
    np.testing.assert_allclose(pose[:3], p)
    np.testing.assert_allclose(
        Rotation.from_rotvec(pose[3:]).as_matrix(), rot.as_matrix(), atol=1e-12
    )
    assert np.linalg.norm(pose[3:]) <= math.pi + 1e-12
    np.testing.assert_allclose(ur_pose_to_transform(pose), T, atol=1e-12)


def test_default_capture_pose_looks_down() -> None:
    T = default_capture_pose(0.45)
    as_transform(T)  # a proper rigid transform
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1])  # capture z: towards the table
    np.testing.assert_allclose(T[:3, 0], [1, 0, 0])  # capture x = base x
    np.testing.assert_allclose(T[:3, 1], [0, -1, 0])  # capture y = base -y
    assert T[2, 3] == pytest.approx(0.45)
    # a point at depth 0.45 along the viewing ray lies on the table plane z = 0
    assert (T @ np.array([0.1, 0.05, 0.45, 1.0]))[2] == pytest.approx(0.0)
    with pytest.raises(InvalidInputError, match="height_m"):
        default_capture_pose(0.0)


def test_as_transform_validation() -> None:
    with pytest.raises(InvalidInputError, match=r"T must have shape \(4, 4\)"):
        as_transform(np.eye(3))
    bad = np.eye(4)
    bad[3, 0] = 1.0
    with pytest.raises(InvalidInputError, match="last row"):
        as_transform(bad)
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(InvalidInputError, match="rotation"):
        as_transform(bad)
    mirror = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(InvalidInputError, match="rotation"):
        as_transform(mirror)
    nan = np.eye(4)
    nan[0, 3] = np.nan
    with pytest.raises(InvalidInputError, match="finite"):
        as_transform(nan, "T_base_cap")
    with pytest.raises(InvalidInputError, match="T_base_cap"):
        as_transform(np.eye(3), "T_base_cap")
    with pytest.raises(InvalidInputError, match="v"):
        vector_to_pose(np.zeros(6))
    with pytest.raises(InvalidInputError, match="pose"):
        ur_pose_to_transform(np.zeros(7))
