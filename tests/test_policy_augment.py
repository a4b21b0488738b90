"""Augmentation: a transformed stroke on the transformed mask pushes the same material."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pushwiper.expert import ExpertPlanner
from pushwiper.frames import CaptureFrame
from pushwiper.maskops import rasterize_footprints, resize_mask
from pushwiper.policy.augment import RigidTransform, augment, is_valid, random_transform

FRAME = CaptureFrame.orthographic((480, 640))
F96 = FRAME.resized((96, 96))


def _scene(seed: int):
    rng = np.random.default_rng(seed)
    img = np.zeros((480, 640), np.uint8)
    for _ in range(3):
        c = (int(rng.integers(220, 420)), int(rng.integers(170, 310)))
        cv2.circle(img, c, int(rng.integers(15, 35)), 1, -1)
    m = img > 0
    stroke = ExpertPlanner(seed=seed).plan_mask(m, FRAME)
    return resize_mask(m, (96, 96)), np.array(stroke.actions)


def test_quarter_turn_and_mirror_act_exactly_on_actions():
    a = np.array([[0.1, 0.02, 0.3], [0.12, 0.03, 0.3]])
    r = RigidTransform(math.pi / 2).apply_actions(a)
    np.testing.assert_allclose(r[:, :2], np.column_stack((-a[:, 1], a[:, 0])), atol=1e-12)
    np.testing.assert_allclose(r[:, 2], a[:, 2] + math.pi / 2 - math.pi, atol=1e-12)  # folded
    m = RigidTransform(0.0, (0.0, 0.0), True).apply_actions(a)
    np.testing.assert_allclose(m[:, :2], np.column_stack((-a[:, 0], a[:, 1])), atol=1e-12)
    np.testing.assert_allclose(m[:, 2], -a[:, 2], atol=1e-12)  # axis (c, s) -> (-c, s) ~ -theta
    assert np.all((r[:, 2] >= -math.pi / 2) & (r[:, 2] < math.pi / 2))


@pytest.mark.parametrize("seed", range(6))
def test_transformed_stroke_pushes_the_same_material(seed):
    mask, actions = _scene(seed)
    rng = np.random.default_rng(100 + seed)
    found = 0
    for _ in range(40):
        t = random_transform(rng)
        if not is_valid(t, mask, actions, F96):
            continue
        found += 1
        fp = rasterize_footprints(actions, F96)
        fp_t = rasterize_footprints(t.apply_actions(actions), F96)
        warped_fp = t.apply_mask(fp, F96)
        iou = (warped_fp & fp_t).sum() / (warped_fp | fp_t).sum()
        assert iou > 0.85, f"footprints do not coincide (IoU {iou:.2f}) for {t}"
        mask_t = t.apply_mask(mask, F96)
        pushed, pushed_t = int((mask & fp).sum()), int((mask_t & fp_t).sum())
        assert abs(pushed - pushed_t) <= 0.15 * pushed + 8, (pushed, pushed_t, t)
        assert abs(int(mask_t.sum()) - int(mask.sum())) <= 0.1 * mask.sum() + 5
        if found >= 4:
            break
    assert found >= 1


@given(st.floats(-math.pi, math.pi), st.floats(-0.03, 0.03), st.floats(-0.03, 0.03), st.booleans())
def test_pixel_affine_agrees_with_the_metric_transform(angle, dx, dy, mirror):
    t = RigidTransform(angle, (dx, dy), mirror)
    uv = np.array([[3.0, 4.0], [50.0, 20.0], [90.0, 80.0]])
    A = t.pixel_affine(F96)
    via_pixels = uv @ A[:, :2].T + A[:, 2]
    via_metres = F96.metres_to_pixels(t.apply_points(F96.pixels_to_metres(uv)))
    np.testing.assert_allclose(via_pixels, via_metres, atol=1e-9)


def test_augment_keeps_originals_and_multiplies():
    scenes = [_scene(s) for s in range(4)]
    masks = np.stack([m for m, _ in scenes])
    acts = np.stack([a for _, a in scenes])
    m, a, src = augment(masks, acts, F96, 6, np.random.default_rng(0))
    assert m.shape[0] == a.shape[0] == src.shape[0] <= 24
    assert m.shape[0] >= 20  # small central stains almost always admit 5 valid transforms
    np.testing.assert_array_equal(m[:4], masks)
    np.testing.assert_array_equal(src[:4], np.arange(4))
    x0, x1, y0, y1 = F96.bounds_m
    assert a[:, :, 0].min() > x0 and a[:, :, 0].max() < x1
    assert a[:, :, 1].min() > y0 and a[:, :, 1].max() < y1
