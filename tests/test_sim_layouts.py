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
