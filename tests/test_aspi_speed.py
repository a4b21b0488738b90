"""ASPI keeps its speed limit on any stroke; the planar fast path equals the general path;
size/time arguments are bounded before any work."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pushwiper import aspi
from pushwiper.errors import InvalidInputError
from pushwiper.frames import default_capture_pose, transform_from
from pushwiper.stroke import Stroke
from pushwiper.surfaces import Plane

T_CAP = default_capture_pose()


def random_stroke(seed: int, yaw: float = 3.0) -> Stroke:
    """16 uniformly random actions in the default work area: loopy splines, tight turns."""
    rng = np.random.default_rng(seed)
    return Stroke(
        np.column_stack(
            (
                rng.uniform(-0.2, 0.2, 16),
                rng.uniform(-0.15, 0.15, 16),
                rng.uniform(-yaw, yaw, 16),
            )
        )
    )


def smooth_stroke() -> Stroke:
    th = np.linspace(0.0, math.pi, 16)
    return Stroke(np.column_stack((0.12 * np.cos(th), 0.08 * np.sin(th), 0.4 * th)))


def fine_trajectory(stroke: Stroke, T, surface=None, config=None):
    """The same trajectory sampled 20x finer (its samples include the coarse ones but the
    last): a 100 Hz chord cuts the corner of a cusp a loopy spline turns within one
    sample, and hides how far the tangent turns between two samples."""
    cfg = config or aspi.ASPIConfig()
    return aspi.interpolate(stroke, T, surface, replace(cfg, rate_hz=20 * cfg.rate_hz))


def _turns(v: np.ndarray) -> np.ndarray:
    """(N-1,) angles [rad] between consecutive velocity vectors (0 where one is zero)."""
    n = np.linalg.norm(v, axis=1)
    cos = np.einsum("ij,ij->i", v[1:], v[:-1]) / np.maximum(n[1:] * n[:-1], 1e-300)
    return np.where((n[1:] > 0) & (n[:-1] > 0), np.arccos(np.clip(cos, -1.0, 1.0)), 0.0)


def turn_between_samples(tr, fine) -> np.ndarray:
    """(N-1,) how far the velocity's direction turns over each sample interval of ``tr``
    [rad]: the turn of the fine samples within it and its two neighbours (a turn and a
    turn back both count), and at least the angle between its two end velocities.

    The neighbours because on a curved surface ``fine`` is the same path timed up to
    tens of ms apart (its arc-length table is refined at its own rate); the end angle
    because there a cusp of one timing may fall outside the other's window."""
    cum = np.interp(
        tr.times, fine.times, np.concatenate(([0.0], np.cumsum(_turns(fine.velocities))))
    )
    turn = np.diff(cum)
    window = turn.copy()
    window[1:] += turn[:-1]
    window[:-1] += turn[1:]
    return np.maximum(window, _turns(tr.velocities))


def check_speed_and_velocities(tr, v_max: float, a_max: float, fine) -> None:
    """``fine``: the same trajectory from :func:`fine_trajectory`."""
    dp = np.diff(tr.positions, axis=0)
    dt = np.diff(tr.times)
    chord = np.linalg.norm(dp, axis=1)
    # sample-to-sample speed within the limit (rounding only)
    assert np.all(chord / dt <= v_max * (1 + 1e-9)), (chord / dt).max() / v_max
    vn = np.linalg.norm(tr.velocities, axis=1)
    assert np.all(vn <= v_max * (1 + 1e-12))
    # each step no longer than the reported speeds allow (arc >= chord; + a dt for the
    # interval where the profile changes phase)
    assert np.all(chord <= (np.maximum(vn[1:], vn[:-1]) + a_max * dt) * dt * (1 + 1e-9))
    # the path travelled equals the integral of the reported speed: not less than the
    # chords (up to the trapezoid rule's error where the profile changes phase within a
    # sample), and the finely sampled path's length
    integral = float(np.sum(0.5 * (vn[1:] + vn[:-1]) * dt))
    arc_m = float(np.linalg.norm(np.diff(fine.positions, axis=0), axis=1).sum())
    assert chord.sum() <= integral * (1 + 1e-5)
    assert abs(arc_m - integral) <= 1e-3 * integral
    # finite differences agree with the reported velocities: the mean velocity over an
    # interval, minus the mean of its end velocities, is the mean of (v(t) - v0) / 2 +
    # (v(t) - v1) / 2, so at most half the velocity's total variation within it: a_max dt
    # in speed plus v_max times the tangent's turn in direction (|v e1 - v e2| <= v
    # angle).  Over 900 strokes on the plane and 882 on a sphere (300 seeds, 3 speeds)
    # the largest error was 0.77 of that.  Mostly the turn is tiny: 95 % of the intervals
    # within 1 % of v_max.
    err = np.linalg.norm(dp / dt[:, None] - 0.5 * (tr.velocities[1:] + tr.velocities[:-1]), axis=1)
    bound = 0.5 * (a_max * dt + v_max * turn_between_samples(tr, fine))
    assert np.all(err <= bound * (1 + 1e-6) + 1e-12), (err / bound).max()
    assert np.quantile(err, 0.95) <= 0.01 * v_max


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), v_max=st.sampled_from([0.02, 0.06, 0.2]))
@example(seed=262, v_max=0.2)  # 1.1 % of its intervals turn 0.35-3 rad within a sample
def test_property_speed_limit_holds_on_loopy_strokes(seed, v_max):
    cfg = aspi.ASPIConfig(v_max_mps=v_max)
    s = random_stroke(seed)
    tr = aspi.interpolate(s, T_CAP, None, cfg)
    check_speed_and_velocities(tr, v_max, 0.25, fine_trajectory(s, T_CAP, None, cfg))


def test_speed_integral_matches_a_cusp_the_samples_cut():
    """A loop that turns within one 100 Hz sample (hypothesis found it): the chords run
    0.1% short of the reported speed's integral, the 20x finer path does not."""
    s, cfg = random_stroke(10000), aspi.ASPIConfig(v_max_mps=0.2)
    tr = aspi.interpolate(s, T_CAP, None, cfg)
    check_speed_and_velocities(tr, 0.2, 0.25, fine_trajectory(s, T_CAP, None, cfg))


@pytest.mark.parametrize("seed", range(3))
def test_speed_limit_holds_on_curved_surfaces(seed):
    from pushwiper.surfaces import Sphere

    sphere = Sphere(np.array([0.0, 0.0, -0.5]), 0.6)
    s = Stroke(random_stroke(seed).actions * [0.5, 0.5, 1.0])
    tr = aspi.interpolate(s, T_CAP, sphere)
    check_speed_and_velocities(tr, 0.06, 0.25, fine_trajectory(s, T_CAP, sphere))


def test_velocities_at_a_cusp_on_a_sphere_that_the_finer_timing_moves():
    """At 0.02 m/s on the sphere, stroke 10 reverses within one sample at t = 51.92 s:
    the two end velocities point 168 deg apart, while the 20x finer trajectory, its table
    refined at its own rate, runs 75 ms later there and turns by 0.02 rad in that window.
    The end angle bounds the turn; the whole check holds."""
    from pushwiper.surfaces import Sphere

    sphere = Sphere(np.array([0.0, 0.0, -0.5]), 0.6)
    s, cfg = Stroke(random_stroke(10).actions * [0.5, 0.5, 1.0]), aspi.ASPIConfig(v_max_mps=0.02)
    tr = aspi.interpolate(s, T_CAP, sphere, cfg)
    check_speed_and_velocities(tr, 0.02, 0.25, fine_trajectory(s, T_CAP, sphere, cfg))


def test_smooth_stroke_velocities_match_finite_differences():
    tr = aspi.interpolate(smooth_stroke(), T_CAP)
    fd = np.diff(tr.positions, axis=0) / np.diff(tr.times)[:, None]
    mean_v = 0.5 * (tr.velocities[1:] + tr.velocities[:-1])
    assert np.abs(fd - mean_v).max() < 2e-4  # m/s, against v_max 0.06
    check_speed_and_velocities(tr, 0.06, 0.25, fine_trajectory(smooth_stroke(), T_CAP))


def _both(stroke, T, surface=None, config=None):
    fast = aspi.interpolate(stroke, T, surface, config)
    aspi._FAST[0] = False
    try:
        general = aspi.interpolate(stroke, T, surface, config)
    finally:
        aspi._FAST[0] = True
    return fast, general


def _assert_same(a, b):
    assert len(a) == len(b)
    np.testing.assert_allclose(a.times, b.times, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.velocities, b.velocities, rtol=0, atol=1e-9)
    dots = np.abs(np.einsum("ij,ij->i", a.quaternions, b.quaternions))
    assert np.all(dots > 1 - 1e-12)
    assert np.all(np.einsum("ij,ij->i", a.quaternions[1:], a.quaternions[:-1]) > 0)


@pytest.mark.parametrize("seed", range(6))
def test_planar_fast_path_gives_the_general_paths_poses(seed):
    tilted = transform_from(
        T_CAP[:3, 3], Rotation.from_euler("xy", [0.2, -0.15]).as_matrix() @ T_CAP[:3, :3]
    )
    stroke = smooth_stroke() if seed == 0 else random_stroke(seed, yaw=1.0)
    _assert_same(*_both(stroke, T_CAP))
    # an oblique view of a tilted table plane, ruckig timing, approach segments
    plane = Plane(np.array([0.0, 0.0, 0.01]), np.array([0.05, -0.03, 1.0]))
    _assert_same(*_both(stroke, tilted, plane))
    cfg = aspi.ASPIConfig(profile="ruckig", include_approach=True)
    _assert_same(*_both(stroke, T_CAP, None, cfg))


def test_fast_path_spline_interpolates_and_follows_yaw():
    """Independent truth: the trajectory passes through every waypoint with the waypoint's
    tool x axis (the capture x axis rotated by dtheta), tool z = -base z."""
    s = smooth_stroke()
    tr = aspi.interpolate(s, T_CAP)
    poses = aspi.poses_from_actions(s.actions, T_CAP)
    R = tr.rotation_matrices()
    for p in poses:
        k = int(np.argmin(np.linalg.norm(tr.positions - p[:3, 3], axis=1)))
        assert np.linalg.norm(tr.positions[k] - p[:3, 3]) < 0.6e-3  # within a sample
        assert abs(float(R[k, :, 0] @ p[:3, 0])) > math.cos(0.02)
    np.testing.assert_allclose(R[:, :, 2], np.tile([0.0, 0.0, -1.0], (len(tr), 1)), atol=1e-12)


def test_arc_length_of_a_circular_stroke():
    """A stroke sampled on a circle of radius 0.1 m: the spline's length (from the
    trapezoid duration) is the arc length r * angle."""
    r, ang = 0.1, 1.5 * math.pi
    th = np.linspace(0, ang, 16)
    s = Stroke(np.column_stack((r * np.cos(th), r * np.sin(th), th)))
    cfg = aspi.ASPIConfig()
    tr = aspi.interpolate(s, T_CAP, None, cfg)
    vmax, amax = cfg.v_max_mps, cfg.a_max_mps2
    length = (tr.duration - vmax / amax) * vmax  # cruise profile: T = L / v + v / a
    assert abs(length - r * ang) < 2e-4 * r * ang


def test_time_and_size_bounds_are_checked_before_work():
    t0 = time.perf_counter()
    with pytest.raises(InvalidInputError, match="v_max_mps"):
        aspi.interpolate(smooth_stroke(), T_CAP, None, aspi.ASPIConfig(v_max_mps=1e-7))
    with pytest.raises(InvalidInputError, match="v_max_mps"):
        aspi.straight_segment(np.zeros(3), np.ones(3), np.eye(3), v_max_mps=1e-9)
    with pytest.raises(InvalidInputError, match="duration_s"):
        aspi.hold(np.zeros(3), np.eye(3), 1e9)
    with pytest.raises(InvalidInputError, match="duration_s"):
        aspi.sample_times(1e12, 100.0)
    assert time.perf_counter() - t0 < 1.0
    for field, value in [
        ("rate_hz", 1e6),
        ("v_max_mps", 100.0),
        ("dense_per_span", 10**7),
        ("dense_spacing_m", 1e-9),
        ("approach_height_m", 1e3),
    ]:
        with pytest.raises(InvalidInputError, match=field):
            aspi.ASPIConfig(**{field: value})
    with pytest.raises(InvalidInputError, match="rate_hz"):
        aspi.hold(np.zeros(3), np.eye(3), 1.0, rate_hz=1e9)


def test_waypoint_times_equal_the_profiles_inverse_bit_for_bit():
    """The scalar inverse used for the waypoints' key times = ``TrapezoidProfile.time_at``
    (numpy) exactly, in all three phases and for a triangular profile."""
    for length, v, a in ((0.3, 0.06, 0.25), (0.004, 0.06, 0.25), (1.7, 0.1, 0.05)):
        prof = aspi.TrapezoidProfile(length, v, a)
        s = np.sort(np.concatenate((np.linspace(0.0, length, 97), [length * 0.5])))
        np.testing.assert_array_equal(aspi._time_at_sorted(prof, s), prof.time_at(s))
        trusted = aspi.TrapezoidProfile._trusted(length, v, a)
        assert (trusted.t_acc, trusted.v_peak, trusted.duration) == (
            prof.t_acc,
            prof.v_peak,
            prof.duration,
        )


def test_capture_pose_is_validated_once_and_bad_poses_never_pass():
    """The validation cache is keyed by value: a pose that fails ``as_transform`` fails
    every call; an equal pose (another array) reuses the check and gives the same poses."""
    bad = T_CAP.copy()
    bad[:3, :3] *= 1.01
    for _ in range(2):
        with pytest.raises(InvalidInputError, match="T_base_cap"):
            aspi.interpolate(smooth_stroke(), bad)
    a = aspi.interpolate(smooth_stroke(), T_CAP)
    b = aspi.interpolate(smooth_stroke(), T_CAP.copy())
    c = aspi.interpolate(smooth_stroke(), T_CAP.tolist())  # not an array: validated again
    for x in (b, c):
        np.testing.assert_array_equal(x.positions, a.positions)
        np.testing.assert_array_equal(x.quaternions, a.quaternions)
