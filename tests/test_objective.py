"""pushwiper.objective against brute force (all pixel pairs, scipy.ndimage.label)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy import ndimage

from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.frames import CaptureFrame
from pushwiper.objective import (
    DEFAULT_LAMBDA_M,
    Diameter,
    aggregation_cost,
    component_areas,
    components,
    default_lambda,
    diameter,
    hull_points,
)


def brute_diameter(mask: np.ndarray, sx: float = 1.0, sy: float = 1.0) -> float:
    rows, cols = np.nonzero(mask)
    if rows.size < 2:
        return 0.0
    p = np.column_stack((cols * sx, rows * sy))
    d = p[:, None, :] - p[None, :, :]
    return float(np.sqrt((d**2).sum(-1).max()))


def brute_components(mask: np.ndarray, min_area: int = 1, connectivity: int = 8) -> int:
    structure = np.ones((3, 3)) if connectivity == 8 else None
    labels, n = ndimage.label(mask, structure=structure)
    areas = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    return int(np.count_nonzero(areas >= min_area))


masks = st.integers(1, 24).flatmap(
    lambda h: st.integers(1, 24).flatmap(lambda w: arrays(np.bool_, (h, w), elements=st.booleans()))
)
sparse_masks = st.tuples(st.integers(1, 30), st.integers(1, 30), st.integers(0, 2**31)).map(
    lambda t: np.random.default_rng(t[2]).random((t[0], t[1])) < 0.15
)


@given(masks)
def test_diameter_matches_brute_force(mask: np.ndarray) -> None:
    assert diameter(mask).pixels == pytest.approx(brute_diameter(mask), rel=1e-12, abs=1e-12)


@given(sparse_masks)
def test_diameter_sparse_matches_brute_force(mask: np.ndarray) -> None:
    d = diameter(mask)
    assert d.pixels == pytest.approx(brute_diameter(mask), rel=1e-12, abs=1e-12)
    if mask.any():
        (u0, v0), (u1, v1) = d.endpoints_uv
        assert mask[int(v0), int(u0)] and mask[int(v1), int(u1)]
        assert math.hypot(u1 - u0, v1 - v0) == pytest.approx(d.pixels)


@given(sparse_masks, st.floats(1e-4, 1e-2), st.floats(1e-4, 1e-2))
def test_diameter_metres_anisotropic_matches_brute_force(
    mask: np.ndarray, sx: float, sy: float
) -> None:
    frame = CaptureFrame(mask.shape, sx, sy, 3.3, -2.0)
    d = diameter(mask, frame)
    assert d.metres == pytest.approx(brute_diameter(mask, sx, sy), rel=1e-9, abs=1e-15)


def test_diameter_anisotropic_pair_differs_from_pixel_pair() -> None:
    # pixel pair is the horizontal one (10 px) but with sy = 3 sx the vertical one (8 px) wins
    mask = np.zeros((9, 11), bool)
    mask[4, 0] = mask[4, 10] = True
    mask[0, 5] = mask[8, 5] = True
    frame = CaptureFrame(mask.shape, 0.001, 0.003, 0.0, 0.0)
    d = diameter(mask, frame)
    assert d.pixels == pytest.approx(10.0)
    assert d.metres == pytest.approx(0.024)


@given(masks)
def test_components_matches_scipy_label(mask: np.ndarray) -> None:
    assert components(mask) == brute_components(mask)
    assert components(mask, connectivity=4) == brute_components(mask, connectivity=4)


@given(sparse_masks, st.integers(1, 6))
def test_components_min_area_matches_scipy(mask: np.ndarray, min_area: int) -> None:
    assert components(mask, min_area=min_area) == brute_components(mask, min_area)
    areas = component_areas(mask)
    assert areas.sum() == mask.sum()
    assert np.count_nonzero(areas >= min_area) == components(mask, min_area=min_area)


def test_diagonal_pixels_connect_only_with_8_connectivity() -> None:
    mask = np.eye(5, dtype=bool)
    assert components(mask) == 1
    assert components(mask, connectivity=4) == 5


def test_empty_mask_gives_zero() -> None:
    empty = np.zeros((10, 12), bool)
    frame = CaptureFrame.orthographic((10, 12), (0.1, 0.1))
    assert diameter(empty) == Diameter(0.0, None, None)
    assert diameter(empty, frame).metres == 0.0
    assert components(empty) == 0
    assert aggregation_cost(empty) == 0.0
    assert aggregation_cost(empty, frame=frame) == 0.0
    assert hull_points(empty).shape == (0, 2)


def test_single_pixel_and_known_rectangle() -> None:
    mask = np.zeros((50, 60), bool)
    mask[7, 9] = True
    assert diameter(mask).pixels == 0.0
    mask[:] = False
    mask[10:20, 5:45] = True  # centres span 39 x 9 px
    assert diameter(mask).pixels == pytest.approx(math.hypot(39, 9))
    frame = CaptureFrame.orthographic((50, 60), (0.6, 0.5))  # 0.01 m per px both ways
    assert diameter(mask, frame).metres == pytest.approx(0.01 * math.hypot(39, 9))


@given(sparse_masks, st.floats(0.0, 50.0))
def test_aggregation_cost_is_d_plus_lambda_k(mask: np.ndarray, lam: float) -> None:
    expected = brute_diameter(mask) + lam * brute_components(mask)
    assert aggregation_cost(mask, lam=lam) == pytest.approx(expected, abs=1e-9)


def test_aggregation_cost_units_and_default_lambda() -> None:
    frame = CaptureFrame.orthographic()  # 480 x 640 px over 0.50 x 0.40 m
    mask = np.zeros(frame.image_shape, bool)
    cv2.circle(mask.view(np.uint8), (100, 100), 20, 1, -1)
    cv2.circle(mask.view(np.uint8), (500, 300), 20, 1, -1)
    d = diameter(mask, frame)
    assert aggregation_cost(mask, frame=frame) == pytest.approx(d.metres + 2 * DEFAULT_LAMBDA_M)
    # without a frame lambda is the same 5 cm expressed in default-proxy pixels
    assert default_lambda(mask.shape, None) == pytest.approx(64.0)
    assert aggregation_cost(mask) == pytest.approx(d.pixels + 2 * 64.0)


def test_merging_two_piles_lowers_cost() -> None:
    frame = CaptureFrame.orthographic()
    apart = np.zeros(frame.image_shape, bool)
    cv2.circle(apart.view(np.uint8), (300, 240), 15, 1, -1)
    cv2.circle(apart.view(np.uint8), (340, 240), 15, 1, -1)  # 40 px = 3.1 cm apart
    merged = np.zeros_like(apart)
    cv2.ellipse(merged.view(np.uint8), (320, 240), (30, 18), 0, 0, 360, 1, -1)
    assert aggregation_cost(merged, frame=frame) < aggregation_cost(apart, frame=frame)


@pytest.mark.parametrize(
    ("fn", "kwargs"),
    [
        (diameter, {}),
        (components, {}),
        (aggregation_cost, {}),
        (component_areas, {}),
        (hull_points, {}),
    ],
)
def test_bad_mask_rejected(fn, kwargs) -> None:
    with pytest.raises(InvalidTypeError, match="mask"):
        fn([[True]], **kwargs)
    with pytest.raises(InvalidInputError, match="mask"):
        fn(np.zeros((3, 3, 1), bool), **kwargs)
    with pytest.raises(InvalidInputError, match="mask"):
        fn(np.zeros((0, 3), bool), **kwargs)
    with pytest.raises(InvalidTypeError, match="mask"):
        fn(np.zeros((3, 3), np.float64), **kwargs)
    with pytest.raises(InvalidInputError, match="mask"):
        fn(np.full((3, 3), 7, np.uint8), **kwargs)


def test_bad_options_rejected() -> None:
    mask = np.ones((4, 4), bool)
    with pytest.raises(InvalidInputError, match="min_area"):
        components(mask, min_area=0)
    with pytest.raises(InvalidTypeError, match="min_area"):
        components(mask, min_area=2.5)
    with pytest.raises(InvalidInputError, match="connectivity"):
        components(mask, connectivity=6)
    with pytest.raises(InvalidInputError, match="lam"):
        aggregation_cost(mask, lam=-1.0)
    with pytest.raises(InvalidInputError, match="lam"):
        aggregation_cost(mask, lam=float("nan"))
    with pytest.raises(InvalidTypeError, match="frame"):
        diameter(mask, frame="orthographic")
    with pytest.raises(InvalidInputError, match="frame"):
        diameter(mask, CaptureFrame.orthographic((5, 4), (0.1, 0.1)))


def test_uint8_masks_accepted() -> None:
    mask = np.zeros((6, 6), np.uint8)
    mask[1, 1] = mask[4, 5] = 255
    assert diameter(mask).pixels == pytest.approx(math.hypot(4, 3))
    assert components(mask) == 2
