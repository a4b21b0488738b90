"""pushwiper.stroke: validation, yaw wrapping, JSON, resampling and sponge footprints."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.stroke import (
    N_ACTIONS,
    ROTATION_ARM_M,
    SPONGE,
    STROKE_FORMAT,
    SpongeSize,
    Stroke,
    canonical_yaw,
    centre_limits,
    resample_polyline,
    sponge_corners,
    sponge_footprint,
    straight_stroke,
)

finite = st.floats(-0.3, 0.3)
yaws = st.floats(-20.0, 20.0)
action_arrays = st.integers(2, 20).flatmap(
    lambda n: st.tuples(
        arrays(np.float64, (n, 2), elements=finite), arrays(np.float64, (n,), elements=yaws)
    ).map(lambda t: np.column_stack(t))
)


def line(n: int = 16) -> np.ndarray:
    return np.column_stack((np.linspace(-0.1, 0.1, n), np.zeros(n), np.zeros(n)))


# ---------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------
def test_defaults() -> None:
    assert N_ACTIONS == 16
    assert (SPONGE.length_m, SPONGE.width_m) == (0.11, 0.07)
    s = Stroke(line())
    assert len(s) == 16 and s.actions.shape == (16, 3)
    assert s.positions.shape == (16, 2) and s.yaws.shape == (16,)
    assert s.length_m == pytest.approx(0.2)


@pytest.mark.parametrize(
    ("actions", "error", "match"),
    [
        (np.zeros((16, 2)), InvalidInputError, r"actions must have shape \(N, 3\)"),
        (np.zeros(48), InvalidInputError, "actions"),
        (np.zeros((1, 3)), InvalidInputError, "at least 2"),
        (np.zeros((0, 3)), InvalidInputError, "at least 2"),
        (np.array([[0, 0, 0], [np.nan, 0, 0]]), InvalidInputError, "actions must be finite"),
        (np.array([[0, 0, 0], [0, np.inf, 0]]), InvalidInputError, "actions must be finite"),
        (np.zeros((4, 3), bool), InvalidTypeError, "actions"),
        ([["a", "b", "c"], [1, 2, 3]], InvalidTypeError, "actions"),
    ],
)
def test_stroke_rejects_bad_actions(actions, error, match) -> None:
    with pytest.raises(error, match=match):
        Stroke(actions)


def test_stroke_bounds_are_checked_not_clipped() -> None:
    bounds = (-0.25, 0.25, -0.2, 0.2)
    ok = Stroke(line(), bounds)
    assert ok.bounds_m == bounds
    a = line()
    a[5, 1] = 0.21
    with pytest.raises(InvalidInputError, match=r"actions\[5\].*outside the work area"):
        Stroke(a, bounds)
    with pytest.raises(InvalidInputError, match="bounds_m"):
        Stroke(line(), (0.25, -0.25, -0.2, 0.2))
    # on the boundary is inside
    a[5, 1] = 0.2
    assert Stroke(a, bounds).actions[5, 1] == 0.2


@given(action_arrays)
def test_yaw_is_wrapped_and_congruent(a: np.ndarray) -> None:
    s = Stroke(a)
    y = s.yaws
    assert np.all(y >= -math.pi) and np.all(y < math.pi)
    # same angle: the difference is a multiple of 2 pi
    k = (a[:, 2] - y) / (2 * math.pi)
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    np.testing.assert_array_equal(s.positions, a[:, :2])


def test_yaw_wrap_known_values() -> None:
    a = np.zeros((4, 3))
    a[:, 2] = [math.pi, -math.pi, 3 * math.pi / 2, -7.0]
    np.testing.assert_allclose(
        Stroke(a).yaws, [-math.pi, -math.pi, -math.pi / 2, -7.0 + 2 * math.pi]
    )


def test_stroke_is_immutable_and_copies_input() -> None:
    a = line()
    s = Stroke(a)
    a[0, 0] = 99.0
    assert s.actions[0, 0] == pytest.approx(-0.1)
    with pytest.raises(ValueError, match="read-only"):
        s.actions[0, 0] = 1.0


# ---------------------------------------------------------------------------------------
# JSON
# ---------------------------------------------------------------------------------------
@given(action_arrays, st.booleans())
def test_json_round_trip_exact(a: np.ndarray, with_bounds: bool) -> None:
    bounds = (-0.5, 0.5, -0.5, 0.5) if with_bounds else None
    s = Stroke(a, bounds, {"source": "test", "step": 3})
    back = Stroke.from_json(s.to_json())
    assert np.array_equal(back.actions, s.actions)  # exact: repr of floats round-trips
    assert back.bounds_m == s.bounds_m
    assert back.meta == s.meta


def test_json_rejects_bad_documents() -> None:
    with pytest.raises(InvalidInputError, match="malformed"):
        Stroke.from_json("{")
    with pytest.raises(InvalidInputError, match="actions"):
        Stroke.from_json('{"format": 1}')
    with pytest.raises(InvalidInputError, match="format"):
        Stroke.from_dict({"format": STROKE_FORMAT + 1, "actions": line().tolist()})
    with pytest.raises(InvalidInputError, match="actions"):
        Stroke.from_dict({"actions": [[0.0, 0.0]]})
    with pytest.raises(InvalidInputError, match="actions"):
        Stroke.from_json("[1, 2, 3]")


# ---------------------------------------------------------------------------------------
# resampling
# ---------------------------------------------------------------------------------------
def point_at(points: np.ndarray, s: float) -> np.ndarray:
    """The point at arc length ``s`` along the polyline ``points`` (walks the segments)."""
    for p0, p1 in itertools.pairwise(points):
        L = float(np.linalg.norm(p1 - p0))
        if s <= L:
            return p0 + (p1 - p0) * (s / L)
        s -= L
    return points[-1]


def arc_positions(points: np.ndarray, qs: np.ndarray) -> np.ndarray:
    """Arc lengths along ``points`` of the points ``qs`` (first segment that holds them)."""
    seg_len = np.linalg.norm(np.diff(points, axis=0), axis=1)
    start = np.concatenate(([0.0], np.cumsum(seg_len)))
    out = []
    for q in qs:
        for j, L in enumerate(seg_len):
            p0, seg = points[j], points[j + 1] - points[j]
            t = float(np.dot(q - p0, seg) / (L * L))
            if -1e-9 <= t <= 1 + 1e-9 and np.linalg.norm(p0 + t * seg - q) < 1e-9:
                out.append(start[j] + t * L)
                break
        else:
            raise AssertionError(f"{q} is not on the polyline")
    return np.array(out)


def test_resample_spacing_along_an_l_shaped_path() -> None:
    pts = np.array([[0.0, 0.0], [0.3, 0.0], [0.3, 0.15]])  # length 0.45 m
    s = resample_polyline(pts)
    assert len(s) == 16
    arc = arc_positions(pts, s.positions)
    np.testing.assert_allclose(arc, np.linspace(0.0, 0.45, 16), atol=1e-12)
    np.testing.assert_allclose(s.positions[[0, -1]], pts[[0, -1]])


@given(
    arrays(np.float64, st.tuples(st.integers(2, 12), st.just(2)), elements=st.floats(-0.3, 0.3)),
    st.integers(2, 40),
)
def test_resample_random_polyline_is_evenly_spaced(pts: np.ndarray, n: int) -> None:
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    if seg.sum() == 0:
        with pytest.raises(InvalidInputError, match="zero length"):
            resample_polyline(pts, n=n)
        return
    if seg.sum() < 1e-6:
        return  # sub-micrometre paths: spacing below the test's tolerance
    s = resample_polyline(pts, n=n)
    assert len(s) == n
    keep = np.concatenate(([True], seg > 0))
    targets = np.linspace(0, seg.sum(), n)
    expected = np.array([point_at(pts[keep], t) for t in targets])
    np.testing.assert_allclose(s.positions, expected, atol=1e-9)


def test_resample_yaw_is_broadside_to_travel() -> None:
    for heading in (0.0, 0.7, math.pi / 2, 2.5, -2.0):
        d = np.array([math.cos(heading), math.sin(heading)])
        s = resample_polyline(np.array([[0.0, 0.0], 0.2 * d]))
        for yaw in s.yaws:
            long_axis = np.array([math.cos(yaw), math.sin(yaw)])
            assert abs(np.dot(long_axis, d)) < 1e-9  # motion along the short axis
        # pushing along capture +y at zero yaw: heading pi/2 gives yaw 0
    s = resample_polyline(np.array([[0.0, 0.0], [0.0, 0.2]]))
    np.testing.assert_allclose(s.yaws, 0.0, atol=1e-12)


def test_resample_given_yaws_interpolates_the_short_way_through_pi() -> None:
    pts = np.array([[0.0, 0.0], [0.1, 0.0]])
    s = resample_polyline(pts, np.array([math.pi - 0.1, -math.pi + 0.1]), n=3)
    # the middle action is at +-pi (a 0.2 rad turn), not at 0 (a 6.08 rad turn)
    assert abs(abs(s.yaws[1]) - math.pi) < 1e-9
    np.testing.assert_allclose(s.yaws[[0, 2]], [math.pi - 0.1, -math.pi + 0.1])


def test_resample_duplicate_points_and_given_yaws() -> None:
    pts = np.array([[0.0, 0.0], [0.0, 0.0], [0.2, 0.0], [0.2, 0.0]])
    s = resample_polyline(pts, np.array([0.0, 0.0, 1.0, 1.0]), n=5)
    np.testing.assert_allclose(s.positions[:, 0], np.linspace(0, 0.2, 5))
    np.testing.assert_allclose(s.yaws, np.linspace(0, 1.0, 5))


@pytest.mark.parametrize("jitter_m", [0.0, 1e-6])
def test_resample_keeps_a_rotation_in_place_with_a_rotation_arm(jitter_m) -> None:
    # 0.2 m along x at yaw 0, then a quarter turn on the spot (centre still, or jittering)
    k = 50
    turn = np.linspace(0.0, math.pi / 2, k + 1)[1:]
    wobble = jitter_m * np.column_stack((np.sin(7 * turn), np.cos(5 * turn)))
    pts = np.vstack(([[0.0, 0.0], [0.2, 0.0]], np.array([0.2, 0.0]) + wobble))
    yaws = np.concatenate(([0.0, 0.0], turn))
    arm = ROTATION_ARM_M
    s = resample_polyline(pts, yaws, n=16, rotation_arm_m=arm)
    # truth: the parameter runs 0.2 m of travel, then arm * pi/2 of turning
    t = np.linspace(0.0, 0.2 + arm * math.pi / 2, 16)
    np.testing.assert_allclose(s.positions[:, 0], np.minimum(t, 0.2), atol=3 * jitter_m + 1e-12)
    np.testing.assert_allclose(s.yaws, np.clip((t - 0.2) / arm, 0.0, None), atol=1e-3)
    assert s.yaws[-1] == pytest.approx(math.pi / 2)
    # without the arm the turn gets no action of its own (arc length only: as before)
    if jitter_m == 0.0:
        plain = resample_polyline(pts, yaws, n=16)
        np.testing.assert_allclose(plain.positions[:, 0], np.linspace(0.0, 0.2, 16))
    with pytest.raises(InvalidInputError, match="rotation_arm_m needs yaws"):
        resample_polyline(pts, n=16, rotation_arm_m=arm)
    with pytest.raises(InvalidInputError, match="rotation_arm_m"):
        resample_polyline(pts, yaws, rotation_arm_m=-1.0)


def test_resample_keeps_bounds_and_stroke_resampled() -> None:
    bounds = (-0.25, 0.25, -0.2, 0.2)
    s = resample_polyline(np.array([[-0.2, 0.0], [0.2, 0.0]]), bounds_m=bounds, n=8)
    assert s.bounds_m == bounds
    r = s.resampled(16)
    assert len(r) == 16 and r.bounds_m == bounds
    np.testing.assert_allclose(r.positions[:, 0], np.linspace(-0.2, 0.2, 16))
    with pytest.raises(InvalidInputError, match="outside"):
        resample_polyline(np.array([[-0.3, 0.0], [0.2, 0.0]]), bounds_m=bounds)


@pytest.mark.parametrize(
    ("args", "kwargs", "error", "match"),
    [
        ((np.zeros((1, 2)),), {}, InvalidInputError, "at least 2 points"),
        ((np.zeros((3, 3)),), {}, InvalidInputError, "points_m"),
        ((np.array([[0, 0], [np.nan, 1]]),), {}, InvalidInputError, "points_m must be finite"),
        ((np.zeros((3, 2)),), {}, InvalidInputError, "zero length"),
        ((np.eye(2),), {"n": 1}, InvalidInputError, "n must be"),
        ((np.eye(2),), {"n": 2.5}, InvalidInputError, "n must be"),
        ((np.eye(2), np.zeros(3)), {}, InvalidInputError, "yaws"),
        ((np.eye(2), np.array([0.0, np.nan])), {}, InvalidInputError, "yaws must be finite"),
        ((np.eye(2, dtype=bool),), {}, InvalidTypeError, "points_m"),
    ],
)
def test_resample_validation(args, kwargs, error, match) -> None:
    with pytest.raises(error, match=match):
        resample_polyline(*args, **kwargs)


# ---------------------------------------------------------------------------------------
# sponge footprint
# ---------------------------------------------------------------------------------------
@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-10.0, 10.0))
def test_footprint_area_and_centre(x: float, y: float, yaw: float) -> None:
    poly = sponge_footprint(x, y, yaw)
    assert poly.is_valid
    assert poly.area == pytest.approx(0.11 * 0.07, rel=1e-9)
    assert poly.centroid.x == pytest.approx(x, abs=1e-12)
    assert poly.centroid.y == pytest.approx(y, abs=1e-12)


def test_sponge_corners_long_side_follows_yaw() -> None:
    c = sponge_corners(0.0, 0.0, 0.0)
    np.testing.assert_allclose(np.ptp(c, axis=0), [0.11, 0.07])
    c = sponge_corners(0.1, -0.1, math.pi / 2)
    np.testing.assert_allclose(np.ptp(c, axis=0), [0.07, 0.11], atol=1e-12)
    small = SpongeSize(0.2, 0.1)
    assert sponge_footprint(0, 0, 0.3, small).area == pytest.approx(0.02)


def test_stroke_footprints_and_swept_region() -> None:
    s = Stroke(line())
    fps = s.footprints()
    assert len(fps) == 16
    assert all(f.area == pytest.approx(0.0077) for f in fps)
    swept = s.swept_region()
    for f in fps:
        assert swept.buffer(1e-9).contains(f)
    # sponge (long side along x) pushed 0.2 m along x: a 0.31 x 0.07 m rectangle
    assert swept.area == pytest.approx(0.31 * 0.07, rel=1e-9)
    # broadside push along y at zero yaw: 0.11 x (0.07 + 0.2)
    a = np.column_stack((np.zeros(16), np.linspace(0, 0.2, 16), np.zeros(16)))
    assert Stroke(a).swept_region().area == pytest.approx(0.11 * 0.27, rel=1e-9)


def test_sponge_size_validation() -> None:
    with pytest.raises(InvalidInputError, match="length_m"):
        SpongeSize(0.0, 0.07)
    with pytest.raises(InvalidInputError, match="width_m"):
        SpongeSize(0.11, float("nan"))
    with pytest.raises(InvalidTypeError, match="width_m"):
        SpongeSize(0.11, "7 cm")


def test_canonical_yaw_folds_half_turns():
    for y in np.linspace(-7, 7, 57):
        c = canonical_yaw(y)
        assert -math.pi / 2 <= c < math.pi / 2
        assert abs(math.sin(c - y)) < 1e-9  # same axis up to a half turn


@given(st.floats(-math.pi, math.pi), st.floats(0.0, 0.02))
def test_centre_limits_put_the_face_exactly_inside(yaw, margin):
    """At the corners of the centre box the sponge face touches the work area shrunk by
    the margin, inside it everywhere (corners from sponge_corners, the truth)."""
    bounds = (-0.25, 0.25, -0.2, 0.2)
    x0, x1, y0, y1 = centre_limits(bounds, yaw, margin_m=margin)
    for x, y in itertools.product((x0, x1), (y0, y1)):
        c = sponge_corners(x, y, yaw)
        assert c[:, 0].min() >= bounds[0] + margin - 1e-12
        assert c[:, 0].max() <= bounds[1] - margin + 1e-12
        assert c[:, 1].min() >= bounds[2] + margin - 1e-12
        assert c[:, 1].max() <= bounds[3] - margin + 1e-12
    c = sponge_corners(x0, y0, yaw)
    assert math.isclose(c[:, 0].min(), bounds[0] + margin, abs_tol=1e-12)
    assert math.isclose(c[:, 1].min(), bounds[2] + margin, abs_tol=1e-12)


def test_straight_stroke_is_evenly_spaced_and_broadside():
    s = straight_stroke(np.array([0.0, 0.0]), np.array([0.0, 0.15]))
    a = s.actions
    assert a.shape == (N_ACTIONS, 3)
    np.testing.assert_allclose(np.diff(a[:, 1]), 0.01, atol=1e-15)
    # travel along +y: the long side (tool x) lies along x, yaw 0 after folding
    assert np.all(a[:, 2] == canonical_yaw(math.pi / 2 - math.pi / 2))
    t = straight_stroke([0.0, 0.0], [0.1, 0.0], n=3, yaw=0.4, bounds_m=(-0.25, 0.25, -0.2, 0.2))
    np.testing.assert_allclose(t.actions, [[0, 0, 0.4], [0.05, 0, 0.4], [0.1, 0, 0.4]])
    with pytest.raises(InvalidInputError, match="start_m"):
        straight_stroke(np.zeros(3), np.zeros(2))


def test_equality_compares_the_actions_and_bounds_not_meta():
    a = Stroke(np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.2]]), meta={"planner": "x"})
    assert Stroke.from_json(a.to_json()) == a
    assert a == Stroke(a.actions.copy())
    assert a != Stroke(a.actions + 1e-12)
    assert a != Stroke(a.actions, (-1.0, 1.0, -1.0, 1.0))
    assert a != "stroke"
