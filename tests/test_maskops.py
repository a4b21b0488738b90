"""Mask geometry (pushwiper.maskops): the one resampling rule against exact area
fractions, its properties, the footprints and the mask-space push model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.frames import CaptureFrame
from pushwiper.maskops import (
    RESIZE_THRESHOLD,
    predict_push,
    rasterize_footprints,
    resize_mask,
    start_overlap,
)
from pushwiper.stroke import SPONGE, sponge_corners


def exact_fractions(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Stain fraction of every target cell, from the overlap of pixel and cell intervals
    (float64; the truth INTER_AREA approximates in float32)."""

    def weights(n_src: int, n_dst: int) -> np.ndarray:  # (n_dst, n_src) overlap / cell size
        edges = np.arange(n_dst + 1) * n_src / n_dst
        lo, hi = edges[:-1, None], edges[1:, None]
        px = np.arange(n_src)[None, :]
        return np.clip(np.minimum(hi, px + 1) - np.maximum(lo, px), 0, None) / (n_src / n_dst)

    wr, wc = weights(mask.shape[0], shape[0]), weights(mask.shape[1], shape[1])
    return wr @ mask.astype(np.float64) @ wc.T


def test_the_rule_on_a_column_striped_mask_half_stain_cells_are_clean():
    """Every other column stained, 480 x 640 -> 96 x 96: one target column in three
    covers exactly half stain (3,072 of 9,216 cells); the rule (fraction > 0.5) keeps
    none of them, and every other cell follows its exact fraction."""
    m = np.zeros((480, 640), bool)
    m[:, ::2] = True
    frac = exact_fractions(m, (96, 96))
    half = np.isclose(frac, 0.5, rtol=0, atol=1e-12)
    assert int(half.sum()) == 3072
    out = resize_mask(m, (96, 96))
    assert not out[half].any()
    np.testing.assert_array_equal(out[~half], frac[~half] > 0.5)
    assert RESIZE_THRESHOLD == 0.5


def test_the_stop_rule_the_proxy_and_the_dataset_share_the_rule():
    from pushwiper.sim import StainEnv, downsample_mask
    from pushwiper.stop_rule import stop_pixels

    m = np.zeros((480, 640), bool)
    m[:, ::2] = True
    assert downsample_mask is resize_mask
    assert stop_pixels(m) == int(resize_mask(m, (96, 96)).sum())
    env = StainEnv()
    env.reset(seed=0, options={"layout": "simple"})
    full = env.mask()
    np.testing.assert_array_equal(env.mask((96, 96)), resize_mask(full, (96, 96)))


@settings(max_examples=80, deadline=None)
@given(
    st.integers(1, 60),
    st.integers(1, 60),
    st.integers(1, 60),
    st.integers(1, 60),
    st.integers(0, 2**32 - 1),
)
def test_any_scaling_follows_the_exact_fraction_rule(h, w, th, tw, seed):
    """Shrinking, growing, or one axis each way (where cv2.INTER_AREA alone samples the
    growing axis instead of averaging): every cell not within float32 rounding of the
    threshold is stain iff more than half of its area is."""
    rng = np.random.default_rng(seed)
    m = rng.random((h, w)) < rng.uniform(0.1, 0.9)
    frac = exact_fractions(m, (th, tw))
    out = resize_mask(m, (th, tw))
    clear = np.abs(frac - 0.5) > 1e-5
    np.testing.assert_array_equal(out[clear], frac[clear] > 0.5)


def test_a_mask_long_on_one_axis_and_short_on_the_other_keeps_its_stain():
    """1000 x 7 -> 96 x 96 (rows shrink, columns grow): a stain in every other row block
    must count as the area rule says, not as the rows OpenCV happens to sample."""
    m = np.zeros((1000, 7), bool)
    m[np.arange(1000) % 10 < 6] = True  # 60 % of each ~10.4-row cell
    frac = exact_fractions(m, (96, 96))
    np.testing.assert_array_equal(resize_mask(m, (96, 96)), frac > 0.5)


small_masks = st.tuples(st.integers(1, 5), st.integers(1, 5), st.integers(1, 6), st.integers(1, 6))


@settings(max_examples=60, deadline=None)
@given(small_masks, st.data())
def test_block_downsampling_equals_the_exact_fraction_rule(dims, data):
    """Integer blocks: a cell is stain iff more than ``threshold`` of its pixels are."""
    bh, bw, h, w = dims
    m = data.draw(arrays(np.bool_, (h * bh, w * bw)))
    threshold = data.draw(st.sampled_from([0.0, 0.25, 0.5, 0.75]) | st.floats(0.0, 1.0))
    frac = m.reshape(h, bh, w, bw).mean(axis=(1, 3))
    out = resize_mask(m, (h, w), threshold=threshold)
    clear = np.abs(frac - threshold) > 1e-6  # float32 ties are compared below
    np.testing.assert_array_equal(out[clear], frac[clear] > threshold)
    if threshold in (0.0, 0.25, 0.5, 0.75):  # exact in float32: a tie is clean
        np.testing.assert_array_equal(out, frac > threshold)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 40),
    st.integers(1, 40),
    st.integers(1, 40),
    st.integers(1, 40),
    st.floats(0.0, 1.0),
    st.floats(0.0, 1.0),
    st.integers(0, 2**32 - 1),
)
@example(1, 1, 1, 2, 0.0, 0.9999999999999999, 0)  # the threshold rounded to float32 (1.0)
@example(27, 1, 10, 1, 0.0, 1.0 - 2e-6, 0)  # float32 shares of all-stain just below 1
def test_resize_properties(h, w, th, tw, t1, t2, seed):
    """All-stain stays all-stain (threshold < 1, to the float32 shares' 1e-6), clean stays
    clean, same shape is the identity (a copy), and a higher threshold keeps a subset of
    the cells."""
    shape = (th, tw)
    full = np.ones((h, w), bool)
    if max(t1, t2) < 1.0 - 1e-6:  # a 27 -> 10 share of all-stain sums to 0.99999994
        assert resize_mask(full, shape, threshold=max(t1, t2)).all()
    assert not resize_mask(np.zeros((h, w), bool), shape, threshold=min(t1, t2)).any()
    m = np.random.default_rng(seed).random((h, w)) < 0.4
    same = resize_mask(m, (h, w), threshold=t1)
    np.testing.assert_array_equal(same, m)
    assert same is not m
    lo, hi = sorted((t1, t2))
    a, b = resize_mask(m, shape, threshold=lo), resize_mask(m, shape, threshold=hi)
    assert not (b & ~a).any()
    # uint8 0/255 is the same mask
    np.testing.assert_array_equal(resize_mask(m.astype(np.uint8) * 255, shape, threshold=lo), a)


def test_resize_refuses_bad_input_naming_the_argument():
    m = np.zeros((8, 8), bool)
    with pytest.raises(InvalidTypeError, match="mask"):
        resize_mask(m.astype(float), (4, 4))
    with pytest.raises(InvalidInputError, match="mask of dtype uint8"):
        resize_mask(np.full((8, 8), 3, np.uint8), (4, 4))
    with pytest.raises(InvalidInputError, match="shape"):
        resize_mask(m, (0, 4))
    with pytest.raises(InvalidInputError, match="shape"):
        resize_mask(m, 4)
    with pytest.raises(InvalidInputError, match="threshold"):
        resize_mask(m, (4, 4), threshold=1.5)


def test_footprint_of_one_face_is_the_sponge_rectangle():
    """One face at 1 mm pixels: its pixel area is the sponge's 0.11 x 0.07 m to within
    the boundary pixels, and every covered pixel centre lies inside the face."""
    f = CaptureFrame.orthographic((400, 500), (0.5, 0.4))  # 1 mm pixels
    yaw = 0.3
    fp = rasterize_footprints(np.array([[0.01, -0.02, yaw]]), f, swept=False)
    area_px = SPONGE.length_m * SPONGE.width_m / f.pixel_area_m2
    perimeter_px = 2 * (SPONGE.length_m + SPONGE.width_m) / f.sx
    assert abs(int(fp.sum()) - area_px) <= perimeter_px
    pts = f.mask_points_m(fp) - np.array([0.01, -0.02])
    u = pts @ np.array([math.cos(yaw), math.sin(yaw)])
    v = pts @ np.array([-math.sin(yaw), math.cos(yaw)])
    assert np.all(np.abs(u) <= SPONGE.length_m / 2 + f.sx)
    assert np.all(np.abs(v) <= SPONGE.width_m / 2 + f.sx)
    corners = sponge_corners(0.01, -0.02, yaw)
    assert np.allclose(corners.mean(axis=0), [0.01, -0.02])


def test_start_overlap_is_the_stained_fraction_of_the_first_face():
    f = CaptureFrame.orthographic((96, 96))
    a = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]])
    first = rasterize_footprints(a[:1], f, swept=False)
    assert start_overlap(np.zeros((96, 96), bool), a, f) == 0.0
    assert start_overlap(first, a, f) == 1.0
    half = first.copy()
    half[:, :48] = False
    assert start_overlap(half, a, f) == pytest.approx(half.sum() / first.sum())


def test_predict_push_conserves_area_and_empties_the_swept_band():
    f = CaptureFrame.orthographic((96, 96))
    m = np.zeros((96, 96), bool)
    m[35:55, 15:35] = True
    # push along +x through the square, sponge long axis along y (yaw = -pi/2)
    a = np.column_stack((np.linspace(-0.2, 0.05, 16), np.zeros(16), np.full(16, -math.pi / 2)))
    out = predict_push(m, a, f)
    swept = rasterize_footprints(a, f)
    front = (a[-1, 0] + SPONGE.width_m / 2) / f.sx + f.cx  # column of the final leading edge
    assert abs(int(out.sum()) - int(m.sum())) <= 0.15 * m.sum()
    cols = np.nonzero(out.any(axis=0))[0]
    assert cols.min() >= front - 1.5  # all laid in front of the final face
    assert np.nonzero((out & swept).any(axis=0))[0].min() >= front - 1.5  # band emptied


def test_geometry_refuses_bad_input_naming_the_argument():
    f = CaptureFrame.orthographic((96, 96))
    m = np.zeros((96, 96), bool)
    a = np.zeros((16, 3))
    with pytest.raises(InvalidInputError, match="actions"):
        rasterize_footprints(np.zeros((16, 2)), f)
    with pytest.raises(InvalidInputError, match="actions"):
        predict_push(m, a[:1], f)
    with pytest.raises(InvalidInputError, match="actions must be finite"):
        predict_push(m, np.full((16, 3), np.nan), f)
    with pytest.raises(InvalidTypeError, match="frame"):
        rasterize_footprints(a, "frame")
    with pytest.raises(InvalidTypeError, match="sponge"):
        predict_push(m, a, f, sponge=(0.1, 0.07))
    with pytest.raises(InvalidInputError, match="does not match"):
        start_overlap(np.zeros((48, 48), bool), a, f)
    with pytest.raises(InvalidTypeError, match="mask"):
        predict_push(m.astype(np.int64), a, f)


# -- close_gaps: the detector's closing ---------------------------------------------------


def test_close_gaps_bridges_a_narrow_gap_and_keeps_a_wide_one():
    """Two squares 2 px apart become one region after the detector's 7-px closing; 12 px
    apart they stay two; a kernel of 0 or 1 returns the mask unchanged (a copy)."""
    from pushwiper.maskops import close_gaps
    from pushwiper.objective import components

    for gap, want in ((2, 1), (4, 1), (12, 2)):
        m = np.zeros((40, 60), bool)
        m[10:30, 5:20] = True
        m[10:30, 20 + gap : 35 + gap] = True
        assert components(m) == 2
        out = close_gaps(m, 7)
        assert components(out) == want, gap
        assert out[m].all()  # a closing only adds pixels (it is extensive)
        np.testing.assert_array_equal(close_gaps(out, 7), out)  # and idempotent
    for k in (0, 1):
        same = close_gaps(m, k)
        np.testing.assert_array_equal(same, m)
        assert same is not m
    with pytest.raises(InvalidInputError, match="kernel_px"):
        close_gaps(m, -1)
    with pytest.raises(InvalidTypeError, match="kernel_px"):
        close_gaps(m, 7.0)
    with pytest.raises(InvalidTypeError):
        close_gaps(m.astype(np.int64), 7)


@settings(max_examples=60, deadline=None)
@given(arrays(np.bool_, st.tuples(st.integers(1, 24), st.integers(1, 24))), st.integers(0, 9))
def test_close_gaps_is_extensive_idempotent_and_never_splits_a_region(m, k):
    """Properties of a morphological closing: it only adds pixels, a second closing
    changes nothing, and it can join regions but never make more of them; for odd
    kernels it is OpenCV's MORPH_CLOSE (even ones: OpenCV's ellipse is not symmetric and
    MORPH_CLOSE can drop pixels: it erases the mask [[0, 1]] with a 2-px kernel)."""
    import cv2

    from pushwiper.maskops import close_gaps
    from pushwiper.objective import components

    out = close_gaps(m, k)
    assert out.shape == m.shape and out.dtype == np.bool_
    assert out[m].all()
    if k % 2 == 1 and k > 1:  # odd kernels: OpenCV's own closing, as detect_stain had it
        se = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        ref = cv2.morphologyEx(m.view(np.uint8), cv2.MORPH_CLOSE, se).view(np.bool_)
        np.testing.assert_array_equal(out, ref)
    np.testing.assert_array_equal(close_gaps(out, k), out)
    if m.any():
        assert components(out) <= components(m)


@settings(max_examples=60, deadline=None)
@given(arrays(np.bool_, st.tuples(st.integers(1, 24), st.integers(1, 24))), st.integers(0, 9))
def test_open_specks_is_anti_extensive_idempotent_and_opencvs_for_odd_kernels(m, k):
    """Properties of a morphological opening: it only removes pixels and a second
    opening changes nothing; for odd kernels it is OpenCV's MORPH_OPEN (which, with an
    even kernel, adds pixels: OpenCV's even ellipses are not symmetric)."""
    import cv2

    from pushwiper.maskops import open_specks

    out = open_specks(m, k)
    assert out.shape == m.shape and out.dtype == np.bool_
    assert not (out & ~m).any()
    np.testing.assert_array_equal(open_specks(out, k), out)
    if k % 2 == 1 and k > 1:
        se = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        ref = cv2.morphologyEx(m.view(np.uint8), cv2.MORPH_OPEN, se).view(np.bool_)
        np.testing.assert_array_equal(out, ref)


def test_open_specks_removes_a_speck_and_keeps_a_blob():
    from pushwiper.maskops import open_specks

    m = np.zeros((30, 30), bool)
    m[5:20, 5:20] = True  # a 15 x 15 blob
    m[25, 25] = True  # a one-pixel speck
    out = open_specks(m, 3)
    assert not out[25, 25] and out[6:19, 6:19].all()
    with pytest.raises(InvalidInputError, match="kernel_px"):
        open_specks(m, -2)
