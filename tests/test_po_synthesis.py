"""PO trajectory synthesis: global sweeps on binary stain maps, rendering, hand labelling."""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pushwiper.baselines.po_synthesis import (
    COLOR_END,
    COLOR_STAIN,
    COLOR_START,
    LabelSession,
    SweepConfig,
    label_interactively,
    render_plan,
    save_plan_png,
    stain_regions,
    synthesise_sweep,
    synthesise_sweep_path,
)
from pushwiper.errors import InvalidInputError, InvalidTypeError, NothingToClean
from pushwiper.frames import CaptureFrame
from pushwiper.stroke import SPONGE, Stroke

FRAME = CaptureFrame.orthographic()  # 480 x 640 px over 0.50 x 0.40 m


def _mask() -> np.ndarray:
    return np.zeros(FRAME.image_shape, dtype=bool)


def _rect(mask, u0, v0, u1, v1):
    mask[v0:v1, u0:u1] = True
    return mask


def _covered_fraction(mask: np.ndarray, stroke: Stroke) -> float:
    """Fraction of stain pixels under the sponge's swept region (brute force, shapely)."""
    from shapely import contains_xy

    pts = FRAME.mask_points_m(mask)
    return float(contains_xy(stroke.swept_region(), pts[:, 0], pts[:, 1]).mean())


def _dense_covered_fraction(mask: np.ndarray, path: np.ndarray) -> float:
    """Stain pixels within a broadside swath (half-width = half the sponge's long side)."""
    pts = FRAME.mask_points_m(mask)
    covered = np.zeros(len(pts), dtype=bool)
    for a, b in itertools.pairwise(path):
        d = b - a
        t = np.clip(((pts - a) @ d) / (d @ d), 0.0, 1.0)
        dist = np.linalg.norm(pts - (a + t[:, None] * d), axis=1)
        covered |= dist <= SPONGE.length_m / 2
    return float(covered.mean())


# -- analytic cases -------------------------------------------------------------------------
def test_horizontal_bar_is_one_straight_lane_with_lead_in_and_out():
    mask = _rect(_mask(), 200, 230, 440, 250)  # 240 x 20 px bar, one lane
    cfg = SweepConfig()
    path = synthesise_sweep_path(mask, FRAME, cfg)
    pts = FRAME.mask_points_m(mask)
    assert path.shape == (2, 2)
    # one lane through the bar's mid-row, from lead_m before its first pixel to after its last
    np.testing.assert_allclose(path[:, 1], pts[:, 1].min() + np.ptp(pts[:, 1]) / 2, atol=1e-12)
    np.testing.assert_allclose(
        sorted(path[:, 0]), [pts[:, 0].min() - cfg.lead_m, pts[:, 0].max() + cfg.lead_m]
    )
    stroke = synthesise_sweep(mask, FRAME, cfg)
    assert len(stroke) == 16
    # straight lane: actions evenly spaced, yaw broadside (long side perpendicular to +-x)
    np.testing.assert_allclose(np.diff(stroke.positions[:, 0]).std(), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.cos(stroke.yaws)), 0.0, atol=1e-9)
    assert _covered_fraction(mask, stroke) == 1.0


def test_tall_bar_sweeps_along_y():
    mask = _rect(_mask(), 300, 60, 330, 420)
    path = synthesise_sweep_path(mask, FRAME)
    np.testing.assert_allclose(path[:, 0], path[0, 0])  # lanes along y: x fixed
    assert np.ptp(path[:, 1]) > 0.29


def test_lane_count_follows_spacing():
    # a 300 x 200 px block: 0.234 m x 0.167 m -> ceil(0.167 / 0.05) = 4 lanes along x
    mask = _rect(_mask(), 170, 140, 470, 340)
    cfg = SweepConfig(lane_spacing_m=0.05)
    path = synthesise_sweep_path(mask, FRAME, cfg)
    span = np.ptp(FRAME.mask_points_m(mask)[:, 1])
    n = math.ceil(span / 0.05)
    assert path.shape == (2 * n, 2)
    lane_y = path[::2, 1]
    np.testing.assert_allclose(np.abs(np.diff(lane_y)), span / n, atol=1e-12)
    # boustrophedon: consecutive lanes run in opposite directions
    dirs = np.sign(path[1::2, 0] - path[::2, 0])
    assert np.all(dirs[1:] == -dirs[:-1])
    assert _dense_covered_fraction(mask, path) == 1.0


def test_two_regions_are_chained_nearest_first():
    mask = _rect(_mask(), 60, 60, 140, 100)  # top-left
    _rect(mask, 480, 360, 580, 400)  # bottom-right
    _rect(mask, 300, 220, 360, 260)  # middle
    regions = stain_regions(mask, FRAME)
    assert len(regions) == 3
    path = synthesise_sweep_path(mask, FRAME)
    # visits top-left, then middle, then bottom-right: each region's centroid is nearest to
    # a path vertex of the right index range, and the vertex order is monotone
    order = []
    for r in (regions_sorted := sorted(regions, key=lambda p: p[:, 0].mean())):
        c = r.mean(axis=0)
        order.append(int(np.argmin(np.linalg.norm(path - c, axis=1))))
    assert order == sorted(order), (order, [r.mean(axis=0) for r in regions_sorted])
    stroke = synthesise_sweep(mask, FRAME)
    assert stroke.meta["regions"] == 3
    assert stroke.meta["dense_path_length_m"] > 0.5  # one long global path


def test_translation_equivariance():
    base = _rect(_mask(), 200, 150, 300, 260)
    moved = _rect(_mask(), 237, 171, 337, 281)
    p0 = synthesise_sweep_path(base, FRAME)
    p1 = synthesise_sweep_path(moved, FRAME)
    np.testing.assert_allclose(p1 - p0, np.tile([37 * FRAME.sx, 21 * FRAME.sy], (len(p0), 1)))


def test_digits_are_mostly_covered_and_orientation_changes_are_large():
    mask = np.zeros(FRAME.image_shape, np.uint8)
    cv2.putText(mask, "38", (100, 300), cv2.FONT_HERSHEY_SIMPLEX, 6, 1, 25)
    cv2.circle(mask, (520, 100), 30, 1, -1)
    mask = mask.astype(bool)
    path = synthesise_sweep_path(mask, FRAME)
    assert _dense_covered_fraction(mask, path) > 0.97
    stroke = synthesise_sweep(mask, FRAME)
    assert _covered_fraction(mask, stroke) > 0.85
    assert stroke.meta["total_yaw_change_rad"] > math.pi  # at least one U-turn of the sponge


# -- properties -----------------------------------------------------------------------------
@st.composite
def _blob_masks(draw):
    mask = _mask()
    for _ in range(draw(st.integers(1, 4))):
        u = draw(st.integers(0, 639))
        v = draw(st.integers(0, 479))
        w = draw(st.integers(1, 120))
        h = draw(st.integers(1, 120))
        mask[v : v + h, u : u + w] = True
    return mask


@given(_blob_masks())
def test_sweep_is_valid_inside_margin_and_reaches_every_region(mask):
    cfg = SweepConfig()
    stroke = synthesise_sweep(mask, FRAME, cfg)
    assert stroke.actions.shape == (16, 3)
    assert np.all(np.isfinite(stroke.actions))
    x0, x1, y0, y1 = FRAME.bounds_m
    m = cfg.margin_m - 1e-12
    assert np.all((stroke.positions[:, 0] >= x0 + m) & (stroke.positions[:, 0] <= x1 - m))
    assert np.all((stroke.positions[:, 1] >= y0 + m) & (stroke.positions[:, 1] <= y1 - m))
    path = synthesise_sweep_path(mask, FRAME, cfg)
    for r in stain_regions(mask, FRAME, merge_radius_m=cfg.merge_radius_m):
        # the dense path passes within reach of the sponge of some pixel of each region
        # (regions squeezed against the border are reached from the margin)
        assert _point_to_polyline(r, path) <= SPONGE.length_m / 2 + cfg.margin_m


def _point_to_polyline(points: np.ndarray, path: np.ndarray) -> float:
    best = np.inf
    for a, b in itertools.pairwise(path):
        d = b - a
        t = np.clip(((points - a) @ d) / max(d @ d, 1e-18), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(points - (a + t[:, None] * d), axis=1).min()))
    return best


@given(_blob_masks())
def test_yaw_is_broadside_to_travel(mask):
    stroke = synthesise_sweep(mask, FRAME)
    d = np.gradient(stroke.positions, axis=0)
    travel = np.arctan2(d[:, 1], d[:, 0])
    # the sponge's long axis (tool x) is perpendicular to the local direction of travel
    np.testing.assert_allclose(np.cos(stroke.yaws - travel), 0.0, atol=1e-9)


def test_deterministic():
    mask = _rect(_mask(), 100, 100, 200, 300)
    _rect(mask, 400, 50, 500, 100)
    a = synthesise_sweep(mask, FRAME)
    b = synthesise_sweep(mask.copy(), FRAME)
    np.testing.assert_array_equal(a.actions, b.actions)


# -- validation -----------------------------------------------------------------------------
def test_empty_mask_raises_nothing_to_clean():
    with pytest.raises(NothingToClean):
        synthesise_sweep(_mask(), FRAME)


def test_bad_inputs_name_the_argument():
    with pytest.raises(InvalidTypeError, match="mask"):
        synthesise_sweep(np.zeros((480, 640), dtype=float), FRAME)
    with pytest.raises(InvalidInputError, match="image_shape"):
        synthesise_sweep(np.ones((96, 96), dtype=bool), FRAME)
    with pytest.raises(InvalidInputError, match="frame is required"):
        synthesise_sweep(np.ones((96, 96), dtype=bool))
    with pytest.raises(InvalidTypeError, match="frame"):
        synthesise_sweep(_rect(_mask(), 1, 1, 5, 5), frame="default")
    with pytest.raises(InvalidInputError, match="lane_spacing_m"):
        SweepConfig(lane_spacing_m=0.0)
    with pytest.raises(InvalidInputError, match="n_actions"):
        SweepConfig(n_actions=1)
    with pytest.raises(InvalidInputError, match="margin_m"):
        synthesise_sweep(_rect(_mask(), 1, 1, 5, 5), FRAME, SweepConfig(margin_m=0.3))


def test_policy_sized_frame_works():
    small = FRAME.resized((96, 96))
    mask = np.zeros((96, 96), bool)
    mask[40:60, 20:70] = True
    stroke = synthesise_sweep(mask, small)
    assert stroke.actions.shape == (16, 3)


# -- rendering ------------------------------------------------------------------------------
def _near(img: np.ndarray, color, uv, radius: int = 60) -> bool:
    u, v = (round(c) for c in uv)
    patch = img[max(v - radius, 0) : v + radius, max(u - radius, 0) : u + radius]
    return bool(np.all(patch == np.array(color, dtype=np.uint8), axis=-1).any())


def test_render_marks_start_blue_end_green_and_stain(tmp_path):
    mask = _rect(_mask(), 200, 150, 450, 330)
    stroke = synthesise_sweep(mask, FRAME)
    img = render_plan(mask, stroke, FRAME, path_m=synthesise_sweep_path(mask, FRAME))
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    start_uv = FRAME.metres_to_pixels(stroke.positions[:1])[0]
    end_uv = FRAME.metres_to_pixels(stroke.positions[-1:])[0]
    assert _near(img, COLOR_START, start_uv) and not _near(img, COLOR_START, end_uv, 10)
    assert _near(img, COLOR_END, end_uv)
    # a stain pixel far from the path keeps the stain colour
    assert np.all(img[150 + 2, 200 + 2] == COLOR_STAIN) or _near(img, COLOR_STAIN, (210, 160), 8)
    big = render_plan(mask, stroke, FRAME, scale=0.5)
    assert big.shape == (240, 320, 3)
    out = save_plan_png(tmp_path / "plan.png", mask, stroke, FRAME)
    back = cv2.imread(str(out))[:, :, ::-1]
    np.testing.assert_array_equal(back, render_plan(mask, stroke, FRAME))


# -- interactive labelling ------------------------------------------------------------------
def test_label_session_records_and_undoes():
    s = LabelSession(FRAME)
    s.press((100.5, 200.5))
    for u in range(110, 400, 10):
        s.move((u + 0.5, 200.5))
    s.rotate()  # while dragging: the yaw changes from here on
    s.release((400.5, 200.5))
    stroke = s.accept()
    assert stroke is not None and len(stroke) == 16
    np.testing.assert_allclose(stroke.positions[0], FRAME.pixels_to_metres([[100, 200]])[0])
    np.testing.assert_allclose(stroke.positions[-1], FRAME.pixels_to_metres([[400, 200]])[0])
    # the rotation came before the last point: the last recorded yaw is +15 deg
    assert stroke.yaws[0] == 0.0 and stroke.yaws[-1] == pytest.approx(math.pi / 12)
    s.press((10, 10))
    s.undo()  # drops the drag
    assert s.drag == [] and len(s.accepted) == 1
    s.undo()  # drops the accepted stroke
    assert s.accepted == []
    assert s.accept() is None  # nothing to accept


def test_label_session_keeps_a_rotation_while_the_cursor_is_still():
    step = math.pi / 12
    # turn at the end of a drag: the drag stays at yaw 0, the stroke ends turned by 30 deg
    s = LabelSession(FRAME)
    s.press((100, 240))
    s.move((300, 240))
    s.move((500, 240))
    s.rotate(+1)
    s.rotate(+1)
    end = s.accept()
    moving = end.positions[:, 0] < end.positions[-1, 0] - 1e-12
    assert moving.sum() >= 12 and np.all(end.yaws[moving] == 0.0)  # not smeared
    assert end.yaws[-1] == pytest.approx(2 * step)
    np.testing.assert_allclose(np.diff(end.yaws[~moving]), np.diff(end.yaws[~moving]).mean())
    # turn before moving: the whole drag is at 30 deg
    s = LabelSession(FRAME)
    s.press((100, 240))
    s.rotate(+1)
    s.rotate(+1)
    s.move((300, 240))
    s.move((500, 240))
    start = s.accept()
    still = start.positions[:, 0] == start.positions[0, 0]
    assert start.yaws[0] == 0.0 and np.all(start.yaws[~still] == pytest.approx(2 * step))


def test_interactive_mode_headless_with_posted_events():
    import pygame

    mask = _rect(_mask(), 200, 200, 400, 260)

    def post():
        ev = pygame.event.post
        ev(pygame.event.Event(pygame.MOUSEBUTTONDOWN, pos=(150, 230), button=1))
        for u in range(160, 460, 20):
            ev(pygame.event.Event(pygame.MOUSEMOTION, pos=(u, 230), rel=(20, 0), buttons=(1, 0, 0)))
        ev(pygame.event.Event(pygame.MOUSEBUTTONUP, pos=(460, 230), button=1))
        ev(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_RETURN, mod=0, unicode="\r"))
        # a second stroke, rotated twice, then undone, then a third one accepted
        ev(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_r, mod=0, unicode="r"))
        ev(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_r, mod=0, unicode="r"))
        ev(pygame.event.Event(pygame.MOUSEBUTTONDOWN, pos=(300, 100), button=1))
        ev(pygame.event.Event(pygame.MOUSEMOTION, pos=(300, 300), rel=(0, 200), buttons=(1, 0, 0)))
        ev(pygame.event.Event(pygame.MOUSEBUTTONUP, pos=(300, 300), button=1))
        ev(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_BACKSPACE, mod=0, unicode="\b"))
        ev(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_r, mod=pygame.KMOD_SHIFT, unicode="R"))
        ev(pygame.event.Event(pygame.MOUSEBUTTONDOWN, pos=(320, 400), button=1))
        ev(pygame.event.Event(pygame.MOUSEMOTION, pos=(320, 300), rel=(0, -100), buttons=(1, 0, 0)))
        ev(pygame.event.Event(pygame.MOUSEBUTTONUP, pos=(320, 300), button=1))
        ev(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_KP_ENTER, mod=0, unicode="\r"))
        ev(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_ESCAPE, mod=0, unicode="\x1b"))

    strokes = label_interactively(mask, FRAME, on_ready=post, max_frames=200)
    assert len(strokes) == 2
    first, second = strokes
    np.testing.assert_allclose(first.positions[0], FRAME.pixels_to_metres([[149.5, 229.5]])[0])
    np.testing.assert_allclose(first.positions[-1], FRAME.pixels_to_metres([[459.5, 229.5]])[0])
    np.testing.assert_allclose(first.yaws, 0.0)
    # two +15 deg turns then one -15 deg: +15 deg
    np.testing.assert_allclose(second.yaws, math.pi / 12)
    assert second.positions[0, 1] > second.positions[-1, 1]  # dragged upwards
    assert all(s.meta["planner"] == "hand_label" for s in strokes)


def test_interactive_mode_scaled_window():
    import pygame

    mask = _rect(_mask(), 200, 200, 400, 260)

    def post():
        ev = pygame.event.post
        ev(pygame.event.Event(pygame.MOUSEBUTTONDOWN, pos=(50, 60), button=1))
        ev(pygame.event.Event(pygame.MOUSEMOTION, pos=(250, 60), rel=(200, 0), buttons=(1, 0, 0)))
        ev(pygame.event.Event(pygame.MOUSEBUTTONUP, pos=(250, 60), button=1))
        ev(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_RETURN, mod=0, unicode="\r"))
        ev(pygame.event.Event(pygame.QUIT))

    (stroke,) = label_interactively(mask, FRAME, scale=0.5, on_ready=post, max_frames=100)
    # window pixel (50, 60) at scale 0.5 is mask pixel (99.5, 119.5)
    np.testing.assert_allclose(stroke.positions[0], FRAME.pixels_to_metres([[99.5, 119.5]])[0])


# -- command line -----------------------------------------------------------------------------
def test_synth_command_writes_plan_png(tmp_path, capsys):
    from pushwiper.cli import main

    mask = _rect(_mask(), 200, 150, 450, 330)
    src = tmp_path / "mask.png"
    cv2.imwrite(str(src), mask.astype(np.uint8) * 255)
    out = tmp_path / "plan.png"
    assert main(["synth", str(src), "--output", str(out)]) == 0
    printed = capsys.readouterr().out.splitlines()[0]
    stroke = Stroke.from_json(printed)
    np.testing.assert_allclose(stroke.actions, synthesise_sweep(mask, FRAME).actions)
    img = cv2.imread(str(out))
    assert img.shape == (480, 640, 3)
    assert main(["synth", str(tmp_path / "missing.png"), "--output", str(out)]) == 2


def test_synth_interactive_refuses_where_no_window_can_open(tmp_path, capsys, monkeypatch):
    """Headless, the window is invisible and the loop waits for ever: refused, by name."""
    from pushwiper.cli import main
    from pushwiper.commands.synth import headless_reason

    src = tmp_path / "mask.png"
    cv2.imwrite(str(src), _rect(_mask(), 200, 150, 450, 330).astype(np.uint8) * 255)
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    assert main(["synth", str(src), "--interactive", "--strokes", str(tmp_path / "s.json")]) == 2
    assert "SDL_VIDEODRIVER=dummy shows no window" in capsys.readouterr().err
    assert not (tmp_path / "s.json").exists()
    assert headless_reason({}, "linux") == "no DISPLAY or WAYLAND_DISPLAY is set"
    assert headless_reason({"DISPLAY": ":0"}, "linux") is None
    assert headless_reason({"SDL_VIDEODRIVER": "x11"}, "linux") is None
    assert headless_reason({}, "darwin") is None


# -- reversals: a half turn of the broadside yaw is no turn of the face --------------------
def test_a_reversal_of_travel_keeps_the_face_and_passes_aspi():
    """Out along a line and back: the travel direction turns by pi between two actions.
    The sponge's face is the same after a half turn, so the actions keep one yaw (before
    the fold the step was exactly pi, which has no shortest direction: ASPI refused it)."""
    from pushwiper.aspi import interpolate
    from pushwiper.frames import default_capture_pose
    from pushwiper.stroke import resample_polyline

    stroke = resample_polyline(np.array([[-0.1, 0.02], [0.1, 0.02], [-0.05, 0.02]]), n=16)
    np.testing.assert_allclose(stroke.yaws, -math.pi / 2, atol=1e-12)
    interpolate(stroke.actions, default_capture_pose())  # raises on a half-turn step


@given(_blob_masks())
def test_no_sweep_turns_the_sponge_by_a_half_turn_between_actions(mask):
    stroke = synthesise_sweep(mask, FRAME)
    step = np.diff(stroke.yaws)
    step = (step + math.pi) % (2 * math.pi) - math.pi
    assert np.all(math.pi - np.abs(step) >= 1e-3)


def test_po_synth_drives_a_proxy_episode_whose_masks_made_a_half_turn(tmp_path, capsys):
    """The masks of this episode (ketchup, complex, seed 3) once gave a sweep that went out
    and back along the margin, and `pushwiper demo --planner po_synth` stopped on ASPI's
    half-turn refusal at the second stroke."""
    from pushwiper.cli import main

    argv = ["demo", "--planner", "po_synth", "--material", "ketchup", "--layout", "complex"]
    argv += ["--seed", "3", "--max_strokes", "3", "--no_post", "--video", "none"]
    assert main([*argv, "--output_dir", str(tmp_path)]) == 0
    (run,) = tmp_path.glob("run_*")
    assert len(list((run / "strokes").glob("*.json"))) == 3
