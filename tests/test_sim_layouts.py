"""Stain layouts: the paper's simple / complex rule holds by construction; user masks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pushwiper._io import write_png
from pushwiper.errors import InvalidInputError, InvalidTypeError, UnknownNameError
from pushwiper.sim.layouts import (
    SIMPLE_MAX_FRACTION,
    classify,
    load_mask_png,
    make_layout,
    resolve_layout,
)


def n_regions(mask: np.ndarray) -> int:
    """8-connected components by brute-force flood fill (independent of OpenCV)."""
    from scipy import ndimage

    _, n = ndimage.label(mask, structure=np.ones((3, 3)))
    return int(n)


@given(st.integers(0, 10_000))
def test_simple_layouts_are_one_region_under_20_percent(seed):
    m = make_layout("simple", seed=seed)
    assert m.dtype == np.bool_ and m.shape == (480, 640)
    assert n_regions(m) == 1
    assert 0.01 <= m.mean() < SIMPLE_MAX_FRACTION
    assert classify(m) == "simple"


@given(st.integers(0, 10_000))
def test_complex_layouts_have_two_regions_or_cover_20_percent(seed):
    m = make_layout("complex", seed=seed)
    assert n_regions(m) >= 2 or m.mean() >= SIMPLE_MAX_FRACTION
    assert classify(m) == "complex"


@pytest.mark.parametrize("seed", range(5))
def test_solid_layout_is_five_separate_disks(seed):
    m = make_layout("solid", seed=seed)
    assert n_regions(m) == 5
    area = m.sum() / 5
    assert area == pytest.approx(np.pi * 15**2, rel=0.1)


def test_same_seed_same_layout_and_different_seeds_differ():
    a = make_layout("complex", seed=4)
    assert np.array_equal(a, make_layout("complex", seed=4))
    assert not np.array_equal(a, make_layout("complex", seed=5))


def test_png_round_trip_and_resize(tmp_path):
    m = make_layout("simple", seed=1)
    p = write_png(tmp_path / "mask.png", m)
    assert np.array_equal(load_mask_png(p), m)
    small = load_mask_png(p, shape=(240, 320))
    assert small.shape == (240, 320) and small.any()
    rng = np.random.default_rng(0)
    assert np.array_equal(resolve_layout(str(p), rng, (480, 640)), m)


@pytest.mark.parametrize(
    "dtype, on", [(np.uint8, 1), (np.uint8, 255), (np.uint16, 1000), (np.uint16, 65535)]
)
def test_two_level_png_masks_of_any_scale_read_alike(tmp_path, dtype, on):
    """A mask saved as 0/1 (what numpy users write) read as no stain at all before: the
    loader compared 8-bit grey levels with 127.  A two-level image is stain where it is
    not 0, in its own bit depth."""
    import cv2

    m = make_layout("simple", seed=1)
    cv2.imwrite(str(tmp_path / "m.png"), (m * on).astype(dtype))
    assert np.array_equal(load_mask_png(tmp_path / "m.png"), m)
    rgba = np.zeros((*m.shape, 4), np.uint8)
    rgba[m, :3] = 255
    rgba[..., 3] = 255
    cv2.imwrite(str(tmp_path / "rgba.png"), rgba)
    assert np.array_equal(load_mask_png(tmp_path / "rgba.png"), m)


def test_a_many_level_png_is_stain_above_half_its_bit_depth(tmp_path):
    """Noise, a grey background and a faint label stay clean; an anti-aliased edge is
    stain where more than half lit (a review found the brightest-value rule reading a
    clean noisy photo as half stain)."""
    import cv2

    img = np.zeros((40, 60), np.uint8)
    img[:, :30] = 3  # compression noise
    img[10:20, 10:20] = 255
    img[10:20, 20:25] = 200  # a lit edge: stain
    img[10:20, 25:28] = 100  # a dim edge: not
    cv2.imwrite(str(tmp_path / "aa.png"), img)
    got = load_mask_png(tmp_path / "aa.png", shape=img.shape)
    assert np.array_equal(got, img > 127) and got.sum() == 150
    for flat, n in ((np.full((40, 60), 50, np.uint8), 0), (np.full((40, 60), 255, np.uint8), 2400)):
        cv2.imwrite(str(tmp_path / "flat.png"), flat)  # no 0 in it: not a two-level mask
        assert load_mask_png(tmp_path / "flat.png", shape=flat.shape).sum() == n
    labels = np.zeros((40, 60), np.uint8)
    labels[5:10, 5:10], labels[20:30, 20:30] = 1, 2  # a label map, not a mask
    cv2.imwrite(str(tmp_path / "labels.png"), labels)
    assert not load_mask_png(tmp_path / "labels.png", shape=labels.shape).any()


def test_bad_layouts_are_refused():
    rng = np.random.default_rng(0)
    with pytest.raises(UnknownNameError, match="simple, complex, solid"):
        make_layout("spiral", seed=0)
    with pytest.raises(UnknownNameError):
        resolve_layout("spiral", rng, (480, 640))
    with pytest.raises(InvalidInputError, match="shape"):
        resolve_layout(np.ones((10, 10), bool), rng, (480, 640))
    with pytest.raises(InvalidInputError, match="no stain"):
        resolve_layout(np.zeros((480, 640), bool), rng, (480, 640))
    with pytest.raises(InvalidTypeError):
        resolve_layout(3.0, rng, (480, 640))
    with pytest.raises(InvalidInputError, match="does not exist"):
        resolve_layout("/nonexistent/mask.png", rng, (480, 640))


@pytest.mark.parametrize("kind", ["simple", "complex", "solid"])
def test_generated_layouts_keep_one_sponge_width_of_clean_border(kind):
    from pushwiper.sim.layouts import default_border_px

    by, bx = default_border_px((480, 640))
    # one sponge width (0.07 m) of the 0.50 x 0.40 m work area
    assert (by, bx) == (84, 90)
    for seed in range(12):
        m = make_layout(kind, seed=seed)
        assert m.any()
        assert not (m[:by].any() or m[-by:].any() or m[:, :bx].any() or m[:, -bx:].any())


def test_env_layouts_follow_the_configured_border_and_user_masks_are_kept():
    from pushwiper.sim import SimConfig, StainEnv

    env = StainEnv(SimConfig(layout_border_m=0.1))
    obs, _ = env.reset(seed=3, options={"layout": "complex"})
    rows, cols = np.nonzero(obs["mask"])
    assert rows.min() >= 120 and rows.max() < 480 - 120  # 0.1 m / (0.4 m / 480 px)
    assert cols.min() >= 128 and cols.max() < 640 - 128
    edge = np.zeros((480, 640), bool)
    edge[:30, :40] = True  # a user mask touching the border still works
    obs, _ = StainEnv().reset(seed=0, options={"layout": edge})
    assert np.array_equal(obs["mask"], edge)
    with pytest.raises(InvalidInputError):
        SimConfig(layout_border_m=0.2)


@pytest.mark.parametrize("seed", range(8))
def test_solid_layout_starts_apart_as_the_detector_counts(seed):
    """The five disks stay five regions after the detector's closing: a solid episode
    never starts gathered."""
    from pushwiper.stop_rule import gathered

    m = make_layout("solid", seed=seed)
    assert not gathered(m, 4, min_area=40)
