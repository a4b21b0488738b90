"""Scripted expert: geometry of its pushes, J in the proxy (the mask-space push model:
test_maskops.py)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from pushwiper.errors import InvalidInputError, NoPushFound, NothingToClean
from pushwiper.expert import ExpertConfig, ExpertPlanner
from pushwiper.frames import CaptureFrame
from pushwiper.maskops import rasterize_footprints
from pushwiper.objective import aggregation_cost
from pushwiper.stroke import SPONGE

FRAME = CaptureFrame.orthographic((480, 640))


def two_blobs(offset: int = 0) -> np.ndarray:
    img = np.zeros((480, 640), np.uint8)
    cv2.circle(img, (200 + offset, 220), 45, 1, -1)
    cv2.circle(img, (430 + offset, 280), 30, 1, -1)
    return img > 0


@pytest.mark.parametrize("seed", range(5))
def test_pushes_are_broadside_inside_and_start_outside_the_stain(seed):
    m = two_blobs(offset=10 * seed)
    s = ExpertPlanner(seed=seed).plan_mask(m, FRAME)
    a = s.actions
    assert a.shape == (16, 3) and np.all(np.isfinite(a))
    d = a[-1, :2] - a[0, :2]
    # broadside: sponge long axis perpendicular to the direction of travel
    axis = np.array([math.cos(a[0, 2]), math.sin(a[0, 2])])
    assert abs(axis @ d) / np.linalg.norm(d) < 1e-6
    assert np.allclose(a[:, 2], a[0, 2]) and -math.pi / 2 <= a[0, 2] < math.pi / 2
    # every sponge corner inside the work area
    x0, x1, y0, y1 = FRAME.bounds_m
    for x, y, t in a:
        c = np.array(
            [
                [
                    x
                    + sx * SPONGE.length_m / 2 * math.cos(t)
                    - sy * SPONGE.width_m / 2 * math.sin(t),
                    y
                    + sx * SPONGE.length_m / 2 * math.sin(t)
                    + sy * SPONGE.width_m / 2 * math.cos(t),
                ]
                for sx in (-1, 1)
                for sy in (-1, 1)
            ]
        )
        assert (
            c[:, 0].min() >= x0
            and c[:, 0].max() <= x1
            and c[:, 1].min() >= y0
            and c[:, 1].max() <= y1
        )
    # the first face lies (almost) entirely outside the stain: the push starts at its edge
    first = rasterize_footprints(a[:1], FRAME, swept=False)
    assert (first & m).sum() <= 0.05 * first.sum()
    # ...and the push ends at a gathering point: on or next to the remaining stain
    g = np.asarray(s.meta["gathering_point_m"])
    lead = a[-1, :2] + d / np.linalg.norm(d) * SPONGE.width_m / 2
    assert np.linalg.norm(lead - g) < 0.02


def test_multimodal_across_seeds_and_deterministic_for_a_seed():
    m = two_blobs()
    plans = {
        tuple(np.round(ExpertPlanner(seed=s).plan_mask(m, FRAME).actions[0], 4)) for s in range(12)
    }
    assert len(plans) >= 2
    a1 = ExpertPlanner(seed=3).plan_mask(m, FRAME).actions
    a2 = ExpertPlanner(seed=3).plan_mask(m, FRAME).actions
    np.testing.assert_array_equal(a1, a2)


def test_candidates_lower_predicted_J():
    m = two_blobs()
    j0 = aggregation_cost(m, frame=FRAME)
    pf = FRAME.resized(ExpertConfig().planning_shape)
    cands = ExpertPlanner().candidates(m, FRAME)
    assert cands and min(c.meta["predicted_J"] for c in cands) < j0 - 0.05
    assert pf.image_shape == (120, 160)


def test_errors():
    with pytest.raises(NothingToClean) as err:
        ExpertPlanner().plan_mask(np.zeros((480, 640), bool), FRAME)
    assert not isinstance(err.value, NoPushFound)
    with pytest.raises(InvalidInputError, match="does not match"):
        ExpertPlanner().plan_mask(two_blobs(), CaptureFrame.orthographic((96, 96)))
    with pytest.raises(InvalidInputError, match="far_fraction"):
        ExpertConfig(far_fraction=2.0)


def seeded_layout(seed: int) -> np.ndarray:
    """Two or three blobs at seeded places (480 x 640)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((480, 640), np.uint8)
    for _ in range(2 + seed % 2):
        c = (int(rng.integers(150, 490)), int(rng.integers(120, 360)))
        cv2.circle(img, c, int(rng.integers(20, 45)), 1, -1)
    return img > 0


@pytest.mark.parametrize("material", ["ketchup", "peanut_butter"])
def test_one_proxy_push_lowers_J(material):
    """J = D + lambda K after one push in the proxy, K counting regions >= 200 px
    (1.2 cm^2: film specks left behind are not stain regions to gather)."""
    pytest.importorskip("pymunk")
    from pushwiper.sim import StainEnv

    lower = 0
    for seed in range(4):
        env = StainEnv()
        obs, _ = env.reset(seed=seed, options={"layout": seeded_layout(seed), "material": material})
        j0 = aggregation_cost(obs["mask"], frame=env.frame, min_area=200)
        obs, *_ = env.step(ExpertPlanner(seed=seed).plan(env.observation()))
        lower += aggregation_cost(obs["mask"], frame=env.frame, min_area=200) < j0
    assert lower >= 3


def test_a_stain_packed_into_a_corner_is_no_push_not_nothing_to_clean():
    """A 60 x 60 px stain in the image's corner (3,600 px, 108 on the stop map): no
    candidate has room to start behind it.  The run said "nothing_to_clean" with all of it
    left (CS 0); it now says "no_push", and post-processing follows."""
    from pushwiper.registry import make_executor
    from pushwiper.runner import clean

    m = np.zeros((480, 640), bool)
    m[:60, :60] = True
    with pytest.raises(NoPushFound, match="no valid push"):
        ExpertPlanner().plan_mask(m, FRAME)
    res = clean(make_executor("sim", layout=m), ExpertPlanner(seed=0), max_strokes=5)
    assert res.stop_reason == "no_push" and res.n_strokes == 0
    assert res.post_pixels is not None and res.post_pixels < res.stain_pixels[0]
