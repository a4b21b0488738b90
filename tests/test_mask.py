"""pushwiper.mask: detector on rendered scenes of known truth, calibration, scores, layout."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import ndimage

from pushwiper.errors import InvalidInputError, InvalidTypeError, UnknownNameError
from pushwiper.mask import (
    ColorRule,
    DetectorConfig,
    calibrate_detector,
    classify_layout,
    cleaning_score,
    default_detector_config,
    detect_stain,
    rule_votes,
    solid_cleaning_score,
)
from pushwiper.mask_synth import (
    STAIN_COLOURS_BGR,
    TABLE_BGR,
    render_clean_table,
    render_scene,
)

BLUE_INK = {"blue_ink": (210, 150, 80)}  # a light stain colour no default rule covers


def recall_precision(mask: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    tp = np.count_nonzero(mask & truth)
    return tp / np.count_nonzero(truth), tp / max(np.count_nonzero(mask), 1)


@pytest.fixture(scope="module")
def scenes():
    """Three scenes with all three materials, each under its own light."""
    return [render_scene(seed=s, light_seed=s) for s in (0, 1, 2)]


# ---------------------------------------------------------------------------------------
# the renderer itself (the truth the detector is scored against)
# ---------------------------------------------------------------------------------------
def test_render_scene_truth_is_consistent(scenes) -> None:
    for sc in scenes:
        assert sc.image_bgr.dtype == np.uint8 and sc.image_bgr.shape == (480, 640, 3)
        assert np.array_equal(sc.truth, sc.materials >= 0)
        for i in range(len(sc.names)):
            assert np.count_nonzero(sc.materials == i) > 2000  # every material is visible
        table = sc.image_bgr[~cv2.dilate(sc.truth.view(np.uint8), np.ones((5, 5))).view(bool)]
        # light table under a gradient: bright, with a clear spread of brightness
        grey = table.mean(axis=1)
        assert grey.min() > 120 and np.percentile(grey, 99) > 200
        assert np.percentile(grey, 99) - np.percentile(grey, 1) > 30


def test_render_scene_has_specular_spots_inside_stains() -> None:
    sc = render_scene(seed=5, specular_spots=6)
    bright = sc.image_bgr.min(axis=2) > 200
    assert np.count_nonzero(bright & sc.truth) > 20


def test_render_scene_is_deterministic_and_light_is_shared() -> None:
    a, b = render_scene(seed=3), render_scene(seed=3)
    assert np.array_equal(a.image_bgr, b.image_bgr)
    clean = render_clean_table(light_seed=3)
    sc = render_scene(seed=9, light_seed=3)
    table = ~cv2.dilate(sc.truth.view(np.uint8), np.ones((5, 5))).view(bool)
    diff = np.abs(clean.astype(int) - sc.image_bgr.astype(int))[table]
    assert diff.mean() < 8  # only sensor noise differs (sigma 4 per image)


def test_render_scene_rejects_unknown_material() -> None:
    with pytest.raises(UnknownNameError, match="ketchup"):
        render_scene(materials=("mustard",))


# ---------------------------------------------------------------------------------------
# detection quality
# ---------------------------------------------------------------------------------------
def test_default_detector_recall_precision(scenes) -> None:
    for sc in scenes:
        mask = detect_stain(sc.image_bgr)
        assert mask.dtype == np.bool_ and mask.shape == sc.truth.shape
        recall, precision = recall_precision(mask, sc.truth)
        assert recall >= 0.95 and precision >= 0.95, (recall, precision)
        for i, name in enumerate(sc.names):  # every material, not only the total
            assert mask[sc.materials == i].mean() >= 0.95, name


@pytest.mark.parametrize("material", list(STAIN_COLOURS_BGR))
def test_default_detector_single_material(material: str) -> None:
    sc = render_scene(materials=(material,), seed=11, blobs_per_material=3, light_gradient=0.35)
    recall, precision = recall_precision(detect_stain(sc.image_bgr), sc.truth)
    assert recall >= 0.95 and precision >= 0.95, (recall, precision)


def test_default_detector_finds_nothing_on_clean_table() -> None:
    for s in range(3):
        assert np.count_nonzero(detect_stain(render_clean_table(light_seed=s))) == 0


def test_calibrated_detector_recall_precision_on_new_scenes() -> None:
    """Calibrated on one stained photo, scored on other stain layouts under the same light."""
    for light in (4, 7):
        cfg = calibrate_detector(
            render_clean_table(light_seed=light),
            render_scene(seed=light, light_seed=light).image_bgr,
        )
        assert cfg.combine == "or" and 1 <= len(cfg.rules) <= 3
        assert all(r.space == "lab" for r in cfg.rules)
        sc = render_scene(seed=100 + light, light_seed=light)
        recall, precision = recall_precision(detect_stain(sc.image_bgr, cfg), sc.truth)
        assert recall >= 0.95 and precision >= 0.95, (light, recall, precision)


def test_calibration_learns_a_colour_the_defaults_miss() -> None:
    kw = {"materials": ("blue_ink", "ketchup"), "colours": BLUE_INK, "light_seed": 9}
    cfg = calibrate_detector(render_clean_table(light_seed=9), render_scene(seed=3, **kw).image_bgr)
    sc = render_scene(seed=4, **kw)
    ink = sc.materials == 0
    assert detect_stain(sc.image_bgr)[ink].mean() < 0.5  # the defaults do not see it
    mask = detect_stain(sc.image_bgr, cfg)
    recall, precision = recall_precision(mask, sc.truth)
    assert recall >= 0.95 and precision >= 0.95, (recall, precision)
    assert mask[ink].mean() >= 0.95


def test_calibration_on_identical_images_finds_no_stain() -> None:
    clean = render_clean_table(light_seed=1)
    with pytest.raises(InvalidInputError, match="no stain"):
        calibrate_detector(clean, clean)


# ---------------------------------------------------------------------------------------
# rules, combination, morphology
# ---------------------------------------------------------------------------------------
def _hsv_image(hues: list[int]) -> np.ndarray:
    hsv = np.array([[[h, 200, 200] for h in hues]], np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR), hsv


def test_hue_wrap_for_red() -> None:
    hues = [0, 5, 10, 11, 90, 169, 170, 179]
    _, hsv = _hsv_image(hues)
    wrap = ColorRule("hsv", (170, 50, 50), (10, 255, 255))
    assert wrap.hue_wraps
    assert wrap.votes(hsv)[0].tolist() == [True, True, True, False, False, False, True, True]
    plain = ColorRule("hsv", (10, 50, 50), (170, 255, 255))
    assert not plain.hue_wraps
    assert plain.votes(hsv)[0].tolist() == [False, False, True, True, True, True, True, False]


def test_gray_and_lab_rules_match_numpy() -> None:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    lab = cv2.cvtColor(img, cv2.COLOR_BGR2LAB)
    g_rule = ColorRule("gray", (40,), (120,))
    assert np.array_equal(g_rule.votes(gray), (gray >= 40) & (gray <= 120))
    l_rule = ColorRule("lab", (50, 120, 0), (200, 140, 255))
    lo, hi = np.array(l_rule.lo), np.array(l_rule.hi)
    assert np.array_equal(l_rule.votes(lab), np.all((lab >= lo) & (lab <= hi), axis=2))


def test_vote_and_or_combination() -> None:
    # pixel 0: gray 30 (dark only), pixel 1: red (red + dark), pixel 2: white (none)
    img = np.array([[[30, 30, 30], [20, 20, 170], [240, 240, 240]]], np.uint8)
    img = np.repeat(np.repeat(img, 20, axis=0), 20, axis=1)  # 20 x 60, three 20 px patches
    rules = (
        ColorRule("hsv", (170, 100, 50), (10, 255, 255), "red"),
        ColorRule("gray", (0,), (110,), "dark"),
    )
    plain = {"blur_px": 0, "open_px": 0, "close_px": 0, "max_hole_px": 0, "min_area_px": 1}
    votes = rule_votes(img, DetectorConfig(rules, **plain))
    assert votes[10, [10, 30, 50]].tolist() == [1, 2, 0]
    or_mask = detect_stain(img, DetectorConfig(rules, combine="or", **plain))
    vote_mask = detect_stain(img, DetectorConfig(rules, combine="vote", min_votes=2, **plain))
    assert or_mask[10, [10, 30, 50]].tolist() == [True, True, False]
    assert vote_mask[10, [10, 30, 50]].tolist() == [False, True, False]


def _disk_image(radius: int = 30) -> tuple[np.ndarray, np.ndarray]:
    img = np.full((120, 160, 3), TABLE_BGR, np.uint8)
    truth = np.zeros((120, 160), np.uint8)
    cv2.circle(truth, (80, 60), radius, 1, -1)
    img[truth > 0] = STAIN_COLOURS_BGR["ketchup"]
    return img, truth.view(bool)


def test_specular_hole_is_filled_and_speckle_removed() -> None:
    img, truth = _disk_image()
    cv2.circle(img, (75, 55), 4, (250, 250, 250), -1)  # 9 px highlight inside the stain
    rng = np.random.default_rng(1)
    ys, xs = rng.integers(0, 120, 40), rng.integers(0, 20, 40)  # red speckle off the stain
    img[ys, xs] = STAIN_COLOURS_BGR["ketchup"]
    mask = detect_stain(img)
    assert np.array_equal(mask, truth) or (
        recall_precision(mask, truth)[0] == 1.0 and np.count_nonzero(mask & ~truth) < 10
    )
    assert not mask[:, :20].any()
    no_fill = dataclasses.replace(default_detector_config(), max_hole_px=0, close_px=0)
    assert not detect_stain(img, no_fill)[55, 75]  # the highlight is a hole without filling


def _brute_force_fill(mask: np.ndarray, max_hole_px: int) -> np.ndarray:
    """Flood-fill every 4-connected background region by hand; fill it when it does not
    touch the image border and holds at most ``max_hole_px`` pixels."""
    h, w = mask.shape
    out, seen = mask.copy(), mask.copy()
    for v0 in range(h):
        for u0 in range(w):
            if seen[v0, u0]:
                continue
            region, stack, seen[v0, u0] = [], [(v0, u0)], True
            while stack:
                v, u = stack.pop()
                region.append((v, u))
                for dv, du in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                    a, b = v + dv, u + du
                    if 0 <= a < h and 0 <= b < w and not seen[a, b]:
                        seen[a, b] = True
                        stack.append((a, b))
            rows, cols = zip(*region, strict=True)
            on_border = min(rows) == 0 or min(cols) == 0 or max(rows) == h - 1 or max(cols) == w - 1
            if not on_border and len(region) <= max_hole_px:
                out[rows, cols] = True
    return out


_PLAIN = {"blur_px": 0, "open_px": 0, "close_px": 0, "min_area_px": 1}


@pytest.mark.parametrize("k", [8, 12, 13])
def test_max_hole_px_counts_hole_pixels(k: int) -> None:
    img = np.full((200, 200, 3), 230, np.uint8)
    img[50:150, 50:150] = (40, 40, 200)  # ketchup red
    img[94 : 94 + k, 94 : 94 + k] = 230  # a k x k hole of k^2 pixels
    cfg = dataclasses.replace(default_detector_config(), max_hole_px=150, **_PLAIN)
    hole = ~detect_stain(img, cfg)[50:150, 50:150]
    assert int(hole.sum()) == (0 if k * k <= 150 else k * k)
    exact = dataclasses.replace(cfg, max_hole_px=k * k)
    assert detect_stain(img, exact)[50:150, 50:150].all()  # "up to this many pixels"
    short = dataclasses.replace(cfg, max_hole_px=k * k - 1)
    assert int((~detect_stain(img, short)[50:150, 50:150]).sum()) == k * k


@pytest.mark.parametrize("seed", range(6))
def test_hole_filling_matches_a_brute_force_flood_fill(seed: int) -> None:
    rng = np.random.default_rng(seed)
    mask = rng.random((40, 50)) < 0.62  # many holes of every size and shape
    img = np.full((*mask.shape, 3), 230, np.uint8)
    img[mask] = (40, 40, 200)
    for max_hole in (1, 2, 5, 20):
        cfg = dataclasses.replace(default_detector_config(), max_hole_px=max_hole, **_PLAIN)
        got = detect_stain(img, cfg)
        np.testing.assert_array_equal(got, _brute_force_fill(mask, max_hole))
        assert (got & ~mask).any() or max_hole == 1  # something was filled


def test_min_area_drops_small_regions() -> None:
    img, _ = _disk_image(radius=5)  # area ~ 81 px
    cfg = default_detector_config()
    assert detect_stain(img, dataclasses.replace(cfg, min_area_px=50)).sum() > 60
    assert not detect_stain(img, dataclasses.replace(cfg, min_area_px=200)).any()


def test_closing_bridges_a_thin_gap() -> None:
    img, _ = _disk_image()
    img[:, 79:81] = TABLE_BGR  # 2 px cut through the stain
    cfg = dataclasses.replace(default_detector_config(), max_hole_px=0)
    assert classify_layout(detect_stain(img, cfg)) == "simple"
    assert classify_layout(detect_stain(img, dataclasses.replace(cfg, close_px=0))) == "complex"


# ---------------------------------------------------------------------------------------
# configuration
# ---------------------------------------------------------------------------------------
def test_config_json_round_trip() -> None:
    cfg = default_detector_config()
    back = DetectorConfig.from_json(cfg.to_json())
    assert back == cfg
    cal = calibrate_detector(
        render_clean_table(light_seed=2), render_scene(seed=2, light_seed=2).image_bgr
    )
    assert DetectorConfig.from_dict(cal.to_dict()) == cal


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"space": "rgb", "lo": (0, 0, 0), "hi": (1, 1, 1)}, "space"),
        ({"space": "lab", "lo": (0, 0), "hi": (1, 1, 1)}, "lo"),
        ({"space": "gray", "lo": (0, 0, 0), "hi": (9,)}, "lo"),
        ({"space": "lab", "lo": (9, 0, 0), "hi": (1, 1, 1)}, "lo"),
        ({"space": "lab", "lo": (0, 0, 0), "hi": (1, 1, 300)}, "hi"),
        ({"space": "lab", "lo": (0, float("nan"), 0), "hi": (1, 1, 1)}, "lo"),
        ({"space": "hsv", "lo": (170, 0, 0), "hi": (190, 255, 255)}, "hue"),
        ({"space": "gray", "lo": "0", "hi": (9,)}, "lo"),
    ],
)
def test_color_rule_validation(kwargs: dict, match: str) -> None:
    with pytest.raises((InvalidInputError, InvalidTypeError), match=match):
        ColorRule(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rules": ()}, "rules"),
        ({"rules": ("red",)}, "rules"),
        ({"combine": "and"}, "combine"),
        ({"combine": "vote", "min_votes": 3}, "min_votes"),
        ({"min_votes": 0}, "min_votes"),
        ({"blur_px": 4}, "blur_px"),
        ({"open_px": -1}, "open_px"),
        ({"close_px": 2.5}, "close_px"),
        ({"max_hole_px": -3}, "max_hole_px"),
        ({"min_area_px": True}, "min_area_px"),
    ],
)
def test_detector_config_validation(kwargs: dict, match: str) -> None:
    base = {"rules": (ColorRule("gray", (0,), (9,)), ColorRule("gray", (5,), (20,)))}
    with pytest.raises((InvalidInputError, InvalidTypeError), match=match):
        DetectorConfig(**{**base, **kwargs})


def test_config_from_dict_rejects_bad_input() -> None:
    d = default_detector_config().to_dict()
    with pytest.raises(InvalidInputError, match="unknown"):
        DetectorConfig.from_dict({**d, "threshold": 3})
    with pytest.raises(InvalidInputError, match="format"):
        DetectorConfig.from_dict({**d, "format": 99})
    with pytest.raises(InvalidInputError, match="rules"):
        DetectorConfig.from_dict({"combine": "or"})
    with pytest.raises(InvalidInputError, match="malformed"):
        DetectorConfig.from_json("{not json")
    with pytest.raises(InvalidInputError, match="rule"):
        DetectorConfig.from_dict({**d, "rules": [{"space": "gray", "low": [0]}]})


# ---------------------------------------------------------------------------------------
# bad input to the detector and the calibration
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("image", "error", "match"),
    [
        ([[[0, 0, 0]]], InvalidTypeError, "image_bgr"),
        (np.zeros((4, 4), np.uint8), InvalidInputError, r"image_bgr.*\(H, W, 3\)"),
        (np.zeros((4, 4, 4), np.uint8), InvalidInputError, "image_bgr"),
        (np.zeros((0, 4, 3), np.uint8), InvalidInputError, "image_bgr.*non-empty"),
        (np.zeros((4, 4, 3), np.float32), InvalidTypeError, "image_bgr.*uint8"),
    ],
)
def test_detect_stain_rejects_bad_image(image, error, match) -> None:
    with pytest.raises(error, match=match):
        detect_stain(image)
    with pytest.raises(error, match=match):
        rule_votes(image)


def test_detect_stain_rejects_bad_config() -> None:
    with pytest.raises(InvalidTypeError, match="config"):
        detect_stain(np.zeros((4, 4, 3), np.uint8), {"rules": []})


def test_calibrate_detector_rejects_bad_input() -> None:
    img = np.full((40, 40, 3), 200, np.uint8)
    with pytest.raises(InvalidInputError, match="same shape"):
        calibrate_detector(img, img[:, :30])
    with pytest.raises(InvalidTypeError, match="clean_bgr"):
        calibrate_detector(img.astype(float), img)
    with pytest.raises(InvalidInputError, match="stained_bgr"):
        calibrate_detector(img, img[..., 0])
    for kwargs, match in [
        ({"diff_threshold": 0.0}, "diff_threshold"),
        ({"max_rules": 0}, "max_rules"),
        ({"percentiles": (90.0, 10.0)}, "percentiles"),
        ({"margin": float("nan")}, "margin"),
        ({"min_cluster_fraction": 2.0}, "min_cluster_fraction"),
        ({"max_table_rate": -1.0}, "max_table_rate"),
    ]:
        with pytest.raises((InvalidInputError, InvalidTypeError), match=match):
            calibrate_detector(img, img, **kwargs)


# ---------------------------------------------------------------------------------------
# cleaning score
# ---------------------------------------------------------------------------------------
def test_cleaning_score_known_values() -> None:
    before = np.zeros((10, 10), bool)
    before[:4] = True  # 40 px
    after = np.zeros_like(before)
    after[0, :10] = True  # 10 px
    assert cleaning_score(before, after) == pytest.approx(75.0)
    assert cleaning_score(before, np.zeros_like(before)) == 100.0
    assert cleaning_score(before, before) == 0.0
    smeared = np.zeros_like(before)
    smeared[:6] = True  # 60 px: the stain grew by half
    assert cleaning_score(before, smeared) == pytest.approx(-50.0)


@given(st.integers(1, 400), st.integers(0, 400))
def test_cleaning_score_formula(n_before: int, n_after: int) -> None:
    before = np.zeros(400, bool)
    before[:n_before] = True
    after = np.zeros(400, bool)
    after[400 - n_after :] = True
    cs = cleaning_score(before.reshape(20, 20), after.reshape(20, 20))
    assert cs == pytest.approx((1 - n_after / n_before) * 100)


def test_cleaning_score_rejects_bad_input() -> None:
    m = np.ones((5, 5), bool)
    with pytest.raises(InvalidInputError, match=r"before.*no stain"):
        cleaning_score(np.zeros((5, 5), bool), m)
    with pytest.raises(InvalidInputError, match="shape"):
        cleaning_score(m, np.ones((5, 6), bool))
    with pytest.raises(InvalidTypeError, match="after"):
        cleaning_score(m, m.astype(float))
    with pytest.raises(InvalidTypeError, match="before"):
        cleaning_score([[True]], m)
    with pytest.raises(InvalidInputError, match="after"):
        cleaning_score(m, np.ones((5, 5, 1), bool))


def test_solid_cleaning_score() -> None:
    m = np.zeros((20, 20), bool)
    assert solid_cleaning_score(m) == 0.0  # nothing seen: not one region
    m[2:5, 2:5] = True
    assert solid_cleaning_score(m) == 100.0
    m[10:12, 10:12] = True  # a second, 4 px piece
    assert solid_cleaning_score(m) == 0.0
    assert solid_cleaning_score(m, min_area=5) == 100.0  # ignoring pieces under 5 px
    m[:] = False
    m[2:5, 2:5] = True
    m[5, 5] = True  # diagonal neighbour of (4, 4): the same 8-connected region
    assert solid_cleaning_score(m) == 100.0
    with pytest.raises(InvalidInputError, match="min_area"):
        solid_cleaning_score(m, min_area=0)
    with pytest.raises(InvalidTypeError, match="after"):
        solid_cleaning_score(m.astype(np.int64))


# ---------------------------------------------------------------------------------------
# layout class
# ---------------------------------------------------------------------------------------
def test_classify_layout_rules() -> None:
    m = np.zeros((10, 10), bool)
    m[4, 4] = True  # one pixel
    assert classify_layout(m) == "simple"
    m[:] = False
    m[:2, :9] = True  # 18 % in one region
    assert classify_layout(m) == "simple"
    m[:2, :] = True  # exactly 20 %: not less than 20 %
    assert classify_layout(m) == "complex"
    m[:] = False
    m[0, 0] = m[9, 9] = True  # two regions
    assert classify_layout(m) == "complex"
    assert classify_layout(m.astype(np.uint8) * 255) == "complex"
    m[8, 8] = True  # diagonal neighbour: one 8-connected region
    assert classify_layout(m) == "complex"  # (0,0) is still apart
    m[0, 0] = False
    assert classify_layout(m) == "simple"


def test_classify_layout_min_area_ignores_crumbs() -> None:
    m = np.zeros((30, 30), bool)
    m[5:15, 5:15] = True
    m[25, 25] = True
    assert classify_layout(m) == "complex"
    assert classify_layout(m, min_area=2) == "simple"


@given(st.integers(0, 2**32 - 1), st.floats(0.02, 0.5))
def test_classify_layout_matches_definition(seed: int, density: float) -> None:
    m = np.random.default_rng(seed).random((12, 15)) < density
    if not m.any():
        return
    _, k = ndimage.label(m, structure=np.ones((3, 3)))
    expected = "simple" if k == 1 and m.mean() < 0.2 else "complex"
    assert classify_layout(m) == expected


def test_classify_layout_rejects_empty_and_bad_masks() -> None:
    with pytest.raises(InvalidInputError, match=r"mask.*no stain"):
        classify_layout(np.zeros((5, 5), bool))
    with pytest.raises(InvalidTypeError, match="mask"):
        classify_layout(np.ones((5, 5), np.float32))
    with pytest.raises(InvalidInputError, match="mask"):
        classify_layout(np.ones((5,), bool))
