"""Arbitrary Surface Pose Interpolator (ASPI, Algorithm 1 of the paper).

Length (~1,410 lines), one module: Algorithm 1 is one pipeline.  The config, the speed
profiles, pose generation, the arc-length table with its refine-and-retry loop and the
planar fast path share private helpers and the tolerances below, and the fast path must
give the general path's poses to rounding; they are read and tested against each other,
so they stay side by side.  The quaternion helpers (``matrix_to_quat``, ``slerp``, ...)
live in :mod:`pushwiper.rotations` and are re-exported here.

A stroke of planar actions ``(x, y, dtheta)`` in the capture frame becomes a 6D tool
trajectory on a surface, in the robot base frame:

1. ``PointInSurface``: the capture-plane point ``(x, y, 0)`` is cast along the capture z
   axis onto the surface (:meth:`Surface.ray_intersect`);
2. ``GetSurfaceNormal``: the unit normal ``n`` there (out of the material);
3. ``GeneratePose``: tool z = ``-n``; tool x = the capture x axis rotated by ``dtheta``
   about the capture z axis, projected into the tangent plane and normalised; tool y =
   z x x;
4. ``BsplineAndTrapVel``: an interpolating B-spline through the waypoint positions
   (``make_splprep``, ``s=0``), re-parameterised by arc length, timed by a trapezoidal
   (or jerk-limited, via ruckig) speed profile over arc length and sampled at
   ``rate_hz``;
5. ``Slerp`` of the waypoint orientations on the same time base (key times = the times
   the profile reaches each waypoint's arc length).

On a curved surface every sample is re-projected onto the surface along the capture
direction and its tool z set to ``-n`` there; the arc length is that of the re-projected
curve, so the speed limits hold on the surface.

``surface=None`` means :func:`pushwiper.surfaces.default_surface`: the plane facing the
camera through base z = 0 (the table plane for ``default_capture_pose()``).
Quaternions are scalar-last ``(x, y, z, w)``.

Arc length and the speed limit: on a plane the arc-length table integrates ``|C'(u)|``
(Simpson's rule per table interval), so the Hermite map ``u(s)``
with slopes ``1 / |C'(u)|`` is consistent; on a curved surface the table is the chord
length of the re-projected curve.  Whatever the surface, the sampled trajectory is then
checked: if the distance between two samples exceeds ``v_max * dt`` (a loopy stroke
whose spline nearly stops, where ``u(s)`` is steep), the table is refined and the
trajectory rebuilt; on a curved surface an excess below 0.1 % (the rounding of its chord
table) lowers the cruise speed by that factor instead.  So consecutive samples never
move faster than ``v_max_mps`` and the reported ``velocities`` (path tangent x profile
speed) agree with finite differences.

Planar fast path: on a :class:`~pushwiper.surfaces.Plane` with at least 4 distinct
waypoints the spline (not-a-knot cubic in chord length, as ``make_splprep(s=0)``), the
arc-length table and the sampling are computed in the plane's 2-D chart, and the
orientation is a rotation about the constant normal whose angle is interpolated linearly
in time (what Slerp does between rotations about one axis).  Same poses as the general
path (to rounding), several times faster.  That planar stage (``_planar_core``: merge,
spline, arc length, profile, sampling, yaw) is the common first stage: the fast path
lifts it onto the plane, and :func:`interpolate_planar` returns it in the capture plane
itself for the 2-D proxy, with no 6-D round trip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pushwiper._validate import as_array, as_rotation, positive
from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.frames import as_transform
from pushwiper.rotations import (
    _clip,
    _rownorm,
    align_z,
    matrix_to_quat,
    quat_of_axes,
    quat_to_matrix,
    quat_x_axis,
    slerp,
)
from pushwiper.stroke import Stroke
from pushwiper.surfaces import Plane, Surface, _default_surface, check_surface
from pushwiper.trajectory import PoseTrajectory

#: Consecutive waypoints closer than this [m] are merged before the spline fit.
DUPLICATE_TOL_M = 1e-6
PROFILES = ("trapezoid", "ruckig")
#: Most samples one trajectory (or segment) may hold; checked before sampling.
MAX_SAMPLES = 1_000_000
#: Most points of the arc-length table (curved surfaces refine it by ``dense_spacing_m``).
MAX_TABLE = 2_000_000
#: Relative slack of the sample-to-sample speed check (rounding only).
SPEED_RTOL = 1e-9
#: Relative slack of the check that a sample step keeps to the profile's progress, under
#: the turn or bend limit (a table that misjudges a loop is refined past it).
PROFILE_RTOL = 0.1
#: Table refinements (x4 each) tried when the speed check fails by more than REFINE_ABOVE.
MAX_REFINE = 4
REFINE_ABOVE = 1e-3
#: Cruise-speed reductions tried when it fails by less (or refining did not help).
MAX_SLOW = 4
#: A tool turn between consecutive (merged) waypoints within this of pi [rad] is refused:
#: a half turn has no shortest direction (Slerp's and the fast path's choices would
#: depend on rounding), see :func:`_yaw_step_error`.
YAW_STEP_TOL = 1e-6
#: Curvature samples per arc-length table interval for max_centripetal_mps2 (a loop tighter
#: than the table's spacing bends hardest between its nodes; with the nodes alone a loop of
#: 0.1 mm radius the policy sampled peaked at 0.89 m/s^2, with 4 samples none of 300
#: jittery and 300 loopy strokes went over the bound; 8 for margin)
BEND_SAMPLES = 8

#: Curvature [1/m] the bend limit counts at most (a micron's radius): where the spline
#: stops exactly on a sample it has none, and the profile needs a speed > 0 at every node.
MAX_BEND_CURVATURE = 1e6

#: Upper bounds of the configuration (SI units); lower bounds are > 0.
CONFIG_MAX = {
    "v_max_mps": 10.0,
    "a_max_mps2": 1000.0,
    "rate_hz": 10_000.0,
    "max_jerk_mps3": 1e6,
    "approach_height_m": 10.0,
    "approach_speed_mps": 10.0,
    "max_turn_rate_radps": 1000.0,
    "max_centripetal_mps2": 1000.0,
}


@dataclass(frozen=True)
class ASPIConfig:
    """ASPI settings (SI units).

    Attributes:
        v_max_mps: cruise speed of the sponge along the path [m/s].
        a_max_mps2: acceleration limit along the path [m/s^2].
        rate_hz: sample rate of the output trajectory [Hz].
        profile: ``"trapezoid"`` (exact, analytic) or ``"ruckig"`` (jerk-limited,
            single-DoF profile over arc length; needs the optional ``ruckig`` package).
        max_jerk_mps3: jerk limit for ``profile="ruckig"`` [m/s^3].
        approach_height_m: height of the approach/retract points above the first/last
            waypoint, along the surface normal [m].
        approach_speed_mps: speed limit of the approach/retract segments [m/s].
        include_approach: prepend an approach and append a retract segment.
        dense_per_span: minimum samples per spline span of the arc-length table.
        dense_spacing_m: on curved surfaces, the table is refined until neighbouring
            samples of the longest span are at most this far apart [m].
        max_turn_rate_radps: limit on how fast the tool turns between waypoints [rad/s];
            None (default, the paper's ASPI): the turn is timed by the path's arc length
            alone, so a yaw step between close waypoints turns fast.  Set, a span ``ds``
            long that turns by ``dtheta`` is held to the speed ``limit ds / dtheta``,
            with ``a_max_mps2`` to slow down and speed up (:class:`LimitCurveProfile`),
            so no span turns faster than the limit (on a curved surface the tilt that
            keeps tool z = -n between waypoints comes on top); a stroke that never asks
            more keeps its timing.  Needs ``profile="trapezoid"``; applied by
            :func:`interpolate` (not by the planar fast path, which it then skips, nor
            by :func:`interpolate_planar`).
        max_centripetal_mps2: limit on the acceleration across the path that its
            curvature kappa asks at speed v, ``v^2 kappa`` [m/s^2]; None (default): not
            limited, so a stroke that bends sharply between close waypoints is taken at
            cruise speed.  Set, the speed is held to ``sqrt(limit / kappa)``, kappa the
            curvature of the path the tool follows, sampled between the arc-length
            table's nodes (the tangent's turn over each sample's chord, which also sees
            a cusp; on a plane also the spline's curvature), with ``a_max_mps2`` to slow
            down and speed up (:class:`LimitCurveProfile`); a stroke that never asks
            more keeps its timing.  Needs
            ``profile="trapezoid"``; applied by :func:`interpolate` as
            ``max_turn_rate_radps`` is.
    """

    v_max_mps: float = 0.06
    a_max_mps2: float = 0.25
    rate_hz: float = 100.0
    profile: str = "trapezoid"
    max_jerk_mps3: float = 5.0
    approach_height_m: float = 0.03
    approach_speed_mps: float = 0.03
    include_approach: bool = False
    dense_per_span: int = 24
    dense_spacing_m: float = 0.001
    max_turn_rate_radps: float | None = None
    max_centripetal_mps2: float | None = None

    def __post_init__(self) -> None:
        positive(self.v_max_mps, "v_max_mps")
        positive(self.a_max_mps2, "a_max_mps2")
        positive(self.rate_hz, "rate_hz")
        positive(self.max_jerk_mps3, "max_jerk_mps3")
        positive(self.approach_height_m, "approach_height_m")
        positive(self.approach_speed_mps, "approach_speed_mps")
        positive(self.dense_spacing_m, "dense_spacing_m")
        if self.profile not in PROFILES:
            raise InvalidInputError(f"profile must be one of {PROFILES}, got {self.profile!r}")
        if not isinstance(self.include_approach, bool):
            raise InvalidTypeError(
                f"include_approach must be a bool, got {type(self.include_approach).__name__}"
            )
        if isinstance(self.dense_per_span, bool) or not isinstance(self.dense_per_span, int):
            raise InvalidTypeError(f"dense_per_span must be an int, got {self.dense_per_span!r}")
        if not 2 <= self.dense_per_span <= 100_000:
            raise InvalidInputError(
                f"dense_per_span must be in [2, 100000], got {self.dense_per_span}"
            )
        for name in ("max_turn_rate_radps", "max_centripetal_mps2"):  # None: not limited
            if getattr(self, name) is not None:
                positive(getattr(self, name), name)
        for name, hi in CONFIG_MAX.items():
            if getattr(self, name) is not None and getattr(self, name) > hi:
                raise InvalidInputError(f"{name} must be <= {hi}, got {getattr(self, name)}")
        if self.dense_spacing_m < 1e-6:
            raise InvalidInputError(
                f"dense_spacing_m must be >= 1e-6 m, got {self.dense_spacing_m}"
            )
        for name in ("max_turn_rate_radps", "max_centripetal_mps2"):
            if getattr(self, name) is not None and self.profile != "trapezoid":
                raise InvalidInputError(
                    f"{name} needs profile='trapezoid' (the speed limit along the path is "
                    f"timed by LimitCurveProfile), got profile={self.profile!r}"
                )


def _timing_limited(cfg: ASPIConfig) -> bool:
    """Whether ``cfg`` limits the turn rate or the bend (then only the general path times it)."""
    return cfg.max_turn_rate_radps is not None or cfg.max_centripetal_mps2 is not None


# ---------------------------------------------------------------------------------------
# speed profiles over arc length
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrapezoidProfile:
    """Time-optimal rest-to-rest profile over a length with speed and acceleration limits.

    Triangular (no cruise) when ``length_m < v_max**2 / a_max``.  Attributes: the
    accelerating time ``t_acc`` [s], the peak speed ``v_peak`` [m/s], ``duration`` [s].
    """

    length_m: float
    v_max: float
    a_max: float

    def __post_init__(self) -> None:
        positive(self.length_m, "length_m")
        positive(self.v_max, "v_max")
        positive(self.a_max, "a_max")
        ta = min(self.v_max / self.a_max, math.sqrt(self.length_m / self.a_max))
        vp = self.a_max * ta
        object.__setattr__(self, "_ta", ta)
        object.__setattr__(self, "_vp", vp)
        object.__setattr__(self, "_T", 2.0 * ta + (self.length_m - vp * ta) / vp)

    @property
    def t_acc(self) -> float:
        return self._ta

    @property
    def v_peak(self) -> float:
        return self._vp

    @property
    def duration(self) -> float:
        return self._T

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arc length s(t) [m] and speed ds/dt [m/s] at times ``t`` (clamped to [0, T])."""
        a, ta, vp, T = self.a_max, self._ta, self._vp, self._T
        t = _clip(np.asarray(t, dtype=float), 0.0, T)
        if t.ndim == 1 and t.size > 1 and t[0] <= t[-1] and np.all(t[1:] >= t[:-1]):
            return self._sorted(t)
        td = T - t
        s_acc = 0.5 * a * t * t
        s_cru = 0.5 * a * ta * ta + vp * (t - ta)
        s_dec = self.length_m - 0.5 * a * td * td
        s = np.where(t < ta, s_acc, np.where(td < ta, s_dec, s_cru))
        v = np.where(t < ta, a * t, np.where(td < ta, a * td, vp))
        return np.minimum(s, self.length_m), v

    def _sorted(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``__call__`` for increasing ``t`` in [0, T]: the same formulas, by slices."""
        a, ta, vp, T, L = self.a_max, self._ta, self._vp, self._T, self.length_m
        i1 = int(t.searchsorted(ta, side="left"))  # t < ta: accelerating
        i2 = max(i1, int(t.searchsorted(T - ta, side="right")))  # T - t < ta: braking
        s = np.empty_like(t)
        v = np.empty_like(t)
        ts = t[:i1]
        s[:i1] = 0.5 * a * ts * ts
        v[:i1] = a * ts
        s[i1:i2] = 0.5 * a * ta * ta + vp * (t[i1:i2] - ta)
        v[i1:i2] = vp
        td = T - t[i2:]
        s[i2:] = L - 0.5 * a * td * td
        v[i2:] = a * td
        return np.minimum(s, L, out=s), v

    @classmethod
    def _trusted(cls, length_m: float, v_max: float, a_max: float) -> TrapezoidProfile:
        """The profile for arguments a producer has already checked (positive, finite
        floats): the same fields, without re-validating (hot path of ASPI)."""
        obj = object.__new__(cls)
        object.__setattr__(obj, "length_m", length_m)
        object.__setattr__(obj, "v_max", v_max)
        object.__setattr__(obj, "a_max", a_max)
        ta = min(v_max / a_max, math.sqrt(length_m / a_max))
        vp = a_max * ta
        object.__setattr__(obj, "_ta", ta)
        object.__setattr__(obj, "_vp", vp)
        object.__setattr__(obj, "_T", 2.0 * ta + (length_m - vp * ta) / vp)
        return obj

    def time_at(self, s: np.ndarray) -> np.ndarray:
        """Inverse of s(t): the time [s] at which arc length ``s`` is reached."""
        a, ta, vp, T, L = self.a_max, self._ta, self._vp, self._T, self.length_m
        s = _clip(np.asarray(s, dtype=float), 0.0, L)
        s_a = 0.5 * a * ta * ta
        t_acc = np.sqrt(2.0 * s / a)
        t_cru = ta + (s - s_a) / vp
        t_dec = T - np.sqrt(np.maximum(2.0 * (L - s) / a, 0.0))
        return np.where(s < s_a, t_acc, np.where(s > L - s_a, t_dec, t_cru))


class _RuckigProfile:
    """Jerk-limited single-DoF rest-to-rest profile over arc length (pip ruckig)."""

    def __init__(self, length_m: float, v_max: float, a_max: float, j_max: float) -> None:
        from pushwiper._deps import require

        rk = require("ruckig", extra="robot")
        inp = rk.InputParameter(1)
        inp.current_position = [0.0]
        inp.target_position = [length_m]
        inp.max_velocity = [v_max]
        inp.max_acceleration = [a_max]
        inp.max_jerk = [j_max]
        self._traj = rk.Trajectory(1)
        result = rk.Ruckig(1).calculate(inp, self._traj)
        if result != rk.Result.Working:
            raise InvalidInputError(f"ruckig could not compute the profile: {result}")
        self.length_m = length_m
        self.duration = float(self._traj.duration)

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = _clip(np.asarray(t, dtype=float), 0.0, self.duration)
        s = np.empty_like(t)
        v = np.empty_like(t)
        for i, ti in enumerate(t.ravel()):
            p, dp, _ = self._traj.at_time(float(ti))
            s.flat[i], v.flat[i] = p[0], dp[0]
        return _clip(s, 0.0, self.length_m), np.maximum(v, 0.0)

    def time_at(self, s: np.ndarray) -> np.ndarray:
        out = np.empty(np.shape(s))
        for i, si in enumerate(np.ravel(s)):
            if si <= 0.0:
                out.flat[i] = 0.0
            elif si >= self.length_m:
                out.flat[i] = self.duration
            else:
                out.flat[i] = self._traj.get_first_time_at_position(0, float(si))
        return out


class LimitCurveProfile:
    """Time-optimal rest-to-rest profile under a speed limit that varies along the path.

    Over nodes ``s_k`` (increasing, from 0) with speed limits ``v_k`` [m/s] and one
    acceleration limit ``a_max`` [m/s^2]: the speed is the largest that obeys the limits
    and can still brake and start within ``a_max`` (a forward and a backward pass), with
    constant acceleration between nodes, so the timing is exact for that piecewise law.
    With a constant limit it is the trapezoid up to the node at which cruising starts.
    """

    def __init__(self, s: np.ndarray, v_limit: np.ndarray, a_max: float) -> None:
        s = as_array(s, "s", shape=(None,))
        if s.size < 3 or s[0] != 0.0 or not np.all(np.diff(s) > 0.0):
            raise InvalidInputError(
                f"s must hold >= 3 strictly increasing arc lengths [m] from 0, got {s.size} "
                f"nodes from {s[0] if s.size else None}"
            )
        lim = as_array(v_limit, "v_limit", shape=(s.size,), finite=False)
        if np.isnan(lim).any() or not np.all(lim[1:-1] > 0.0):
            raise InvalidInputError(
                "v_limit must be > 0 [m/s] at every interior node (inf: not limited), no NaN"
            )
        positive(a_max, "a_max")
        w = np.square(lim)  # the passes run on v^2, a new array
        w[0] = w[-1] = 0.0
        ds = np.diff(s)
        a2 = 2.0 * a_max
        # accelerating from rest, w_k = min(w_lim_k, w_k-1 + 2 a ds), is
        # w_k = min over j <= k of w_lim_j + 2 a (s_k - s_j): the running minimum of
        # w_lim - 2 a s picks j, and w_k is then formed from the short s_k - s_j (formed
        # from 2 a s_k it would lose a small v^2 to rounding); braking to rest the same
        # from the end
        idx = np.arange(s.size)
        x = w - a2 * s
        j = np.maximum.accumulate(np.where(x <= np.minimum.accumulate(x), idx, 0))
        w = w[j] + a2 * (s - s[j])
        x = (w + a2 * s)[::-1]
        j = s.size - 1 - np.maximum.accumulate(np.where(x <= np.minimum.accumulate(x), idx, 0))
        j = j[::-1]  # for node k, the j >= k that limits its braking
        w = w[j] + a2 * (s[j] - s)
        np.minimum(w, lim * lim, out=w)  # a near-tied winner may round above its limit
        w[0] = w[-1] = 0.0
        v = np.sqrt(w)
        dt = 2.0 * ds / (v[:-1] + v[1:])
        self._s, self._v = s, v
        self._acc = (v[1:] ** 2 - v[:-1] ** 2) / (2.0 * ds)
        self._t = np.concatenate(([0.0], np.cumsum(dt)))
        self.length_m = float(s[-1])
        self.duration = float(self._t[-1])
        self.a_max = a_max

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arc length s(t) [m] and speed ds/dt [m/s] at times ``t`` (clamped to [0, T])."""
        t = _clip(np.asarray(t, dtype=float), 0.0, self.duration)
        k = np.minimum(self._t.searchsorted(t, side="right") - 1, self._s.size - 2)
        tau = t - self._t[k]
        v0, acc = self._v[k], self._acc[k]
        s = self._s[k] + v0 * tau + 0.5 * acc * tau * tau
        return np.minimum(s, self.length_m), np.maximum(v0 + acc * tau, 0.0)

    def time_at(self, s: np.ndarray) -> np.ndarray:
        """Inverse of s(t): the time [s] at which arc length ``s`` is reached."""
        s = _clip(np.asarray(s, dtype=float), 0.0, self.length_m)
        k = np.minimum(self._s.searchsorted(s, side="right") - 1, self._s.size - 2)
        d = s - self._s[k]
        v0, acc = self._v[k], self._acc[k]
        # the root of v0 tau + acc tau^2 / 2 = d, in the form that holds for acc = 0 too
        den = v0 + np.sqrt(np.maximum(v0 * v0 + 2.0 * acc * d, 0.0))
        tau = np.divide(2.0 * d, den, out=np.zeros_like(d), where=den > 0.0)
        return self._t[k] + tau


def _profile(length_m: float, v_max: float, a_max: float, cfg: ASPIConfig):
    if cfg.profile == "ruckig":
        # no profile lasts less than length / v_max: refuse an absurd length here, with
        # the sample-count error, before ruckig's own solver raises on it
        check_sample_count(length_m / v_max, cfg.rate_hz, "v_max_mps")
        return _RuckigProfile(length_m, v_max, a_max, cfg.max_jerk_mps3)
    return TrapezoidProfile(length_m, v_max, a_max)


def check_sample_count(duration_s: float, rate_hz: float, name: str) -> None:
    """Raise InvalidInputError naming ``name`` if ``duration_s * rate_hz`` samples would
    exceed :data:`MAX_SAMPLES` (checked before any array is built)."""
    n = duration_s * rate_hz
    if not math.isfinite(n) or n > MAX_SAMPLES:
        raise InvalidInputError(
            f"{name}: the trajectory would last {duration_s:.4g} s = {n:.4g} samples at "
            f"{rate_hz:g} Hz, more than MAX_SAMPLES = {MAX_SAMPLES}; raise {name}"
            if name != "duration_s"
            else f"duration_s = {duration_s:.4g} s is {n:.4g} samples at {rate_hz:g} Hz, "
            f"more than MAX_SAMPLES = {MAX_SAMPLES}"
        )


def sample_times(duration_s: float, rate_hz: float) -> np.ndarray:
    """``k / rate_hz`` for ``k / rate_hz < duration_s``, then ``duration_s`` itself.

    A last interval shorter than 1 us is absorbed (the previous sample moves to the end).
    Raises InvalidInputError beyond :data:`MAX_SAMPLES` samples.
    """
    duration_s = positive(duration_s, "duration_s", allow_zero=True)
    rate_hz = positive(rate_hz, "rate_hz")
    check_sample_count(duration_s, rate_hz, "duration_s")
    dt = 1.0 / rate_hz
    n = math.floor(duration_s * rate_hz + 1e-9)
    t = np.arange(n + 2, dtype=float)
    t *= dt  # k dt for k = 0 .. n, and a slot for the end
    if duration_s - t[n] < 1e-6:
        t[n] = duration_s
        return t[: n + 1] if n > 0 else np.array([0.0, duration_s])
    t[n + 1] = duration_s
    return t


# ---------------------------------------------------------------------------------------
# Algorithm 1, lines 1-6
# ---------------------------------------------------------------------------------------
def _actions_of(stroke: object) -> np.ndarray:
    if isinstance(stroke, Stroke):
        return np.asarray(stroke.actions, dtype=float)
    return np.asarray(Stroke(as_array(stroke, "stroke", shape=(None, 3))).actions, dtype=float)


def _capture_origins(xy: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(N, 2) capture-plane points -> (N, 3) base-frame ray origins."""
    return T[:3, 3] + xy[:, 0:1] * T[:3, 0] + xy[:, 1:2] * T[:3, 1]


def frames_from_normals(
    normals: np.ndarray, x_ref: np.ndarray, name: str = "actions"
) -> np.ndarray:
    """(N, 3, 3) tool rotations with z = -n and x = ``x_ref`` projected into the tangent.

    Raises InvalidInputError naming the first index where ``x_ref`` is (nearly) parallel
    to the normal (the yaw is undefined there).
    """
    norms = np.linalg.norm(normals, axis=1)
    off = ~(np.abs(norms - 1.0) <= 1e-6)  # NaN counts as off
    if np.any(off):
        i = int(np.nonzero(off)[0][0])
        raise InvalidInputError(
            f"normals[{i}] must be a unit vector, got norm {norms[i]:.6g} ({name}[{i}])"
        )
    z = -normals
    x = x_ref - np.einsum("ij,ij->i", x_ref, z)[:, None] * z
    nx = np.linalg.norm(x, axis=1)
    bad = nx < 1e-6
    if np.any(bad):
        i = int(np.nonzero(bad)[0][0])
        raise InvalidInputError(
            f"{name}[{i}]: the reference x axis is parallel to the surface normal "
            f"{np.round(normals[i], 4).tolist()}; the sponge yaw is undefined there "
            "(the surface is seen edge-on from the capture pose)"
        )
    x = x / nx[:, None]
    y = np.cross(z, x)
    return np.stack((x, y, z), axis=2)


def poses_from_actions(
    actions: np.ndarray, T_base_cap: np.ndarray, surface: Surface | None = None
) -> np.ndarray:
    """(n, 3) actions ``(x, y, dtheta)`` in the capture frame -> (n, 4, 4) base-frame tool poses.

    PointInSurface + GetSurfaceNormal + GeneratePose of Algorithm 1 (see the module
    docstring).  Raises SurfaceMissError if an action's ray misses the surface.
    """
    a = as_array(actions, "actions", shape=(None, 3))
    T = as_transform(T_base_cap, "T_base_cap")
    return _poses(a, T, _default_surface(T) if surface is None else check_surface(surface))


def _poses(a: np.ndarray, T: np.ndarray, surf: Surface) -> np.ndarray:
    pts, nrm = surf.ray_intersect(_capture_origins(a[:, :2], T), T[:3, 2])
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    x_ref = c[:, None] * T[:3, 0] + s[:, None] * T[:3, 1]
    out = np.zeros((a.shape[0], 4, 4))
    out[:, :3, :3] = frames_from_normals(nrm, x_ref)
    out[:, :3, 3] = pts
    out[:, 3, 3] = 1.0
    return out


# ---------------------------------------------------------------------------------------
# Algorithm 1, lines 7-11
# ---------------------------------------------------------------------------------------
def _reproject(points: np.ndarray, T: np.ndarray, surf: Surface) -> tuple[np.ndarray, np.ndarray]:
    """Cast base points back onto the surface along the capture z axis."""
    xy = (points - T[:3, 3]) @ T[:3, :2]
    return surf.ray_intersect(_capture_origins(xy, T), T[:3, 2])


def _curve(
    spl, dspl, u: np.ndarray, T: np.ndarray, surf: Surface, planar: bool, with_normals: bool = False
):
    """Points Q(u) of the spline (re-projected onto a curved surface) and dQ/du.

    Re-projection along the capture direction ``d``: ``Q = C + tau d`` with ``n . dQ = 0``,
    hence ``dQ/du = C' - (n . C') / (n . d) d`` (exact, given the normal at Q).
    """
    C = spl(u).T
    dC = dspl(u).T
    if planar:
        n = np.broadcast_to(surf.normal, C.shape)
        out = (C, dC, n)
    else:
        Q, n = _reproject(C, T, surf)
        d = T[:3, 2]
        nd = n @ d
        dQ = dC - (np.einsum("ij,ij->i", n, dC) / nd)[:, None] * d
        out = (Q, dQ, n)
    return out if with_normals else out[:2]


def _interval(xk: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Index i of the knot interval [xk[i], xk[i+1]) holding each x (clamped)."""
    i = np.searchsorted(xk, x, side="right")
    i -= 1
    return _clip(i, 0, xk.size - 2)


def _hermite_at(
    i: np.ndarray, x: np.ndarray, xk: np.ndarray, yk: np.ndarray, dyk: np.ndarray
) -> np.ndarray:
    """Cubic Hermite interpolation of y(x) in the knot intervals ``i`` (see :func:`_hermite`)."""
    h = xk[i + 1] - xk[i]
    tt = (x - xk[i]) / h
    y0, y1 = yk[i], yk[i + 1]
    m0, m1 = h * dyk[i], h * dyk[i + 1]
    # Horner form of (2t^3 - 3t^2 + 1) y0 + (t^3 - 2t^2 + t) m0 + (3t^2 - 2t^3) y1 + (t^3 - t^2) m1
    dy = y1 - y0
    return ((((m0 + m1) - 2.0 * dy) * tt + (3.0 * dy - 2.0 * m0 - m1)) * tt + m0) * tt + y0


def _hermite(x: np.ndarray, xk: np.ndarray, yk: np.ndarray, dyk: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation of y(x) from knots ``xk`` (increasing), values, slopes."""
    return _hermite_at(_interval(xk, x), x, xk, yk, dyk)


def _dense_params(u_knots: np.ndarray, per_span: int) -> tuple[np.ndarray, np.ndarray]:
    """Dense spline parameters containing every knot exactly; also the knots' indices."""
    m = u_knots.size
    frac = np.arange(per_span, dtype=float) / per_span
    ud = (u_knots[:-1, None] + frac[None, :] * np.diff(u_knots)[:, None]).ravel()
    ud = np.append(ud, u_knots[-1])
    return ud, np.arange(m) * per_span


def straight_segment(
    p_from: np.ndarray,
    p_to: np.ndarray,
    rotation: np.ndarray,
    *,
    v_max_mps: float | None = None,
    config: ASPIConfig | None = None,
) -> PoseTrajectory:
    """Straight rest-to-rest move between two (3,) base points [m] at a fixed orientation.

    ``rotation`` is the (3, 3) tool -> base rotation matrix (orthonormal, det +1; anything
    else raises InvalidInputError naming ``rotation``).  Timed by the config's profile
    with ``v_max_mps`` (default: the config's ``approach_speed_mps``) and ``a_max_mps2``,
    sampled at ``rate_hz``.
    """
    cfg = ASPIConfig() if config is None else config
    a = as_array(p_from, "p_from", shape=(3,))
    b = as_array(p_to, "p_to", shape=(3,))
    R = as_rotation(rotation, "rotation")
    v = positive(cfg.approach_speed_mps if v_max_mps is None else v_max_mps, "v_max_mps")
    if v > CONFIG_MAX["approach_speed_mps"]:
        raise InvalidInputError(
            f"v_max_mps must be <= {CONFIG_MAX['approach_speed_mps']} m/s, got {v_max_mps}"
        )
    d = b - a
    L = float(np.linalg.norm(d))
    if L < DUPLICATE_TOL_M:
        raise InvalidInputError(f"p_from and p_to coincide ({L:.3g} m apart)")
    prof = _profile(L, v, cfg.a_max_mps2, cfg)
    check_sample_count(prof.duration, cfg.rate_hz, "v_max_mps")
    t = sample_times(prof.duration, cfg.rate_hz)
    s, sdot = prof(t)
    e = d / L
    q = np.repeat(matrix_to_quat(R[None]), t.size, axis=0)
    return PoseTrajectory(t, a + s[:, None] * e, q, sdot[:, None] * e)


def hold(
    position: np.ndarray, rotation: np.ndarray, duration_s: float, rate_hz: float = 100.0
) -> PoseTrajectory:
    """A pose held still for ``duration_s`` seconds, sampled at ``rate_hz`` [Hz].

    ``position`` (3,) [m] and ``rotation`` (3, 3) tool -> base rotation matrix
    (orthonormal, det +1; anything else raises InvalidInputError naming ``rotation``).
    """
    p = as_array(position, "position", shape=(3,))
    R = as_rotation(rotation, "rotation")
    rate = positive(rate_hz, "rate_hz")
    if rate > CONFIG_MAX["rate_hz"]:
        raise InvalidInputError(f"rate_hz must be <= {CONFIG_MAX['rate_hz']}, got {rate_hz}")
    t = sample_times(positive(duration_s, "duration_s"), rate)
    q = np.repeat(matrix_to_quat(R[None]), t.size, axis=0)
    return PoseTrajectory(t, np.tile(p, (t.size, 1)), q, np.zeros((t.size, 3)))


def concatenate(parts: list[PoseTrajectory], tol_m: float = 1e-6) -> PoseTrajectory:
    """Join trajectories end to start; each next part must start where the last one ended.

    The repeated junction sample is dropped, so the time base stays strictly increasing
    with the parts' own sample spacing.  Raises InvalidInputError at a gap > ``tol_m`` and
    for parts in different frames (as :meth:`PoseTrajectory.then`); the result is in the
    parts' frame.
    """
    tol_m = positive(tol_m, "tol_m", allow_zero=True)
    if isinstance(parts, (str, bytes)) or not hasattr(parts, "__len__"):
        raise InvalidTypeError(
            f"parts must be a list of PoseTrajectory, got {type(parts).__name__}"
        )
    if not parts:
        raise InvalidInputError("parts must hold at least one trajectory")
    for i, p in enumerate(parts):
        if not isinstance(p, PoseTrajectory):
            raise InvalidTypeError(f"parts[{i}] must be a PoseTrajectory, got {type(p).__name__}")
    frame = parts[0].frame
    for i, p in enumerate(parts[1:], start=1):
        if p.frame != frame:
            raise InvalidInputError(
                f"cannot join trajectories in frames {frame!r} and {p.frame!r} "
                f"(parts[0] and parts[{i}])"
            )
    times, pos, quat, vel = (
        [parts[0].times - parts[0].times[0]],
        [parts[0].positions],
        [parts[0].quaternions],
        [parts[0].velocities],
    )
    t_end = float(times[0][-1])
    for i, p in enumerate(parts[1:], start=1):
        gap = float(np.linalg.norm(p.positions[0] - pos[-1][-1]))
        if gap > tol_m:
            raise InvalidInputError(
                f"parts[{i}] starts {gap:.4g} m away from where parts[{i - 1}] ends"
            )
        if len(p) < 2:
            continue
        times.append(p.times[1:] - p.times[0] + t_end)
        pos.append(p.positions[1:])
        quat.append(p.quaternions[1:])
        vel.append(p.velocities[1:])
        t_end = float(times[-1][-1])
    return PoseTrajectory(
        np.concatenate(times), np.vstack(pos), np.vstack(quat), np.vstack(vel), frame
    )


_DEFAULT_CONFIG = ASPIConfig()  # frozen: shared by the calls without a config
_DEFAULT_PLANES: dict[bytes, Plane] = {}
#: bytes of float64 (4, 4) capture poses that passed ``as_transform`` (the capture pose
#: rarely changes between strokes: it is validated once, not on every call)
_VALID_POSES: set[bytes] = set()


def _capture_pose(T_base_cap: object) -> tuple[np.ndarray, bytes]:
    """``as_transform(T_base_cap)`` and its bytes, the validation cached by value."""
    if (
        type(T_base_cap) is np.ndarray
        and T_base_cap.dtype == np.float64
        and T_base_cap.shape == (4, 4)
    ):
        key = T_base_cap.tobytes()
        if key in _VALID_POSES:
            return T_base_cap, key  # what as_transform returns for such an array
    T = as_transform(T_base_cap, "T_base_cap")
    key = T.tobytes()
    if len(_VALID_POSES) >= 64:
        _VALID_POSES.clear()
    _VALID_POSES.add(key)
    return T, key


def _default_plane(T: np.ndarray, key: bytes | None = None) -> Plane:
    """:func:`~pushwiper.surfaces._default_surface` of ``T``, cached (a Plane is immutable;
    the capture pose rarely changes between strokes).  ``key``: ``T.tobytes()``."""
    if key is None:
        key = T.tobytes()
    plane = _DEFAULT_PLANES.get(key)
    if plane is None:
        if len(_DEFAULT_PLANES) >= 16:
            _DEFAULT_PLANES.clear()
        plane = _DEFAULT_PLANES[key] = _default_surface(T)
    return plane


#: Switch of the planar fast path (tests turn it off to compare with the general path).
_FAST = [True]


def _speed_ratio(pos: np.ndarray, t: np.ndarray, v_max: float) -> float:
    """Largest sample-to-sample speed of (N, 3) positions over ``v_max``."""
    step = np.diff(pos, axis=0)
    return math.sqrt(float(np.max(np.einsum("ij,ij->i", step, step) / np.diff(t) ** 2))) / v_max


def _speed_ratio_c(w: np.ndarray, t: np.ndarray, v_max: float) -> float:
    """:func:`_speed_ratio` of (N,) complex chart points."""
    return float((np.abs(w[1:] - w[:-1]) / (t[1:] - t[:-1])).max()) / v_max


class _Retry:
    """What to do when a sampled trajectory breaks the speed limit by ``ratio``: refine
    the arc-length table (x4, at most ``MAX_REFINE`` times) while the excess is above
    ``refine_above`` (a loop where ``u(s)`` is steep; 0 on a plane, whose table is exact
    enough to converge), else lower the profile's cruise speed by the excess (the
    rounding of a chord table on a curved surface)."""

    def __init__(self, v_max: float, per_span: int, refine_above: float = REFINE_ABOVE) -> None:
        self.v_lim = v_max
        self.refine_above = refine_above
        self.per_span = per_span
        self.refines = self.slows = 0
        self.rebuild = True

    def done(self, ratio: float) -> bool:
        if ratio <= 1.0 + SPEED_RTOL or self.slows >= MAX_SLOW:
            return True
        if not (ratio > 1.0 + self.refine_above and self.refine()):
            self.v_lim /= ratio * (1.0 + 1e-9)
            self.slows += 1
        return False

    def refine(self) -> bool:
        """Ask for a table x4 denser; False once ``MAX_REFINE`` refinements are spent."""
        if self.refines >= MAX_REFINE:
            return False
        self.per_span *= 4
        self.refines += 1
        self.rebuild = True
        return True


def _outruns_profile(pos: np.ndarray, s: np.ndarray) -> bool:
    """Whether a sample step of (N, 3) positions is longer than the profile's progress
    over it, ``diff(s)`` [m], by more than ``PROFILE_RTOL`` of it (and a micron).  A step
    is never longer than the arc it spans, so it means the arc-length table misjudged a
    loop tighter than its spacing: the samples lagged and catch up.  (A step shorter
    than the progress is the chord of a turn within one sample.)"""
    d = np.diff(pos, axis=0)
    reach = np.diff(s) * (1.0 + PROFILE_RTOL) + 1e-6
    return bool(np.any(np.einsum("ij,ij->i", d, d) > reach * reach))


def _table_size(m: int, per_span: int) -> int:
    n = (m - 1) * per_span + 1
    if n > MAX_TABLE:
        raise InvalidInputError(
            f"dense_spacing_m / dense_per_span ask for an arc-length table of {n} points "
            f"(> MAX_TABLE = {MAX_TABLE}); raise dense_spacing_m or lower dense_per_span"
        )
    return n


def _simpson_lengths(speed_d: np.ndarray, speed_mid: np.ndarray, ud: np.ndarray) -> np.ndarray:
    """Cumulative arc length at the table parameters ``ud`` (Nd,) by Simpson's rule of
    ``|C'(u)|`` given at the nodes (Nd,) and the interval midpoints (Nd - 1,)."""
    seg = (ud[1:] - ud[:-1]) * (speed_d[:-1] + 4.0 * speed_mid + speed_d[1:]) / 6.0
    out = np.empty(ud.size)
    out[0] = 0.0
    np.cumsum(seg, out=out[1:])
    return out


def _general(a: np.ndarray, T: np.ndarray, surf: Surface, cfg: ASPIConfig):
    """Algorithm 1 lines 7-11 on any surface: (t, pos, quat, vel, normals)."""
    from scipy.interpolate import make_splprep

    poses = _poses(a, T, surf)

    # -- deduplicate consecutive waypoints ------------------------------------------
    P = poses[:, :3, 3]
    with np.errstate(over="ignore"):
        step = _rownorm(np.diff(P, axis=0))
    # the path is no shorter than its chords, so no trajectory is shorter than their sum
    # at v_max: an absurd stroke is refused here, before the spline fit overflows
    check_sample_count(float(np.sum(step)) / cfg.v_max_mps, cfg.rate_hz, "v_max_mps")
    keep = np.concatenate(([True], step > DUPLICATE_TOL_M))
    P, R_key = P[keep], poses[keep, :3, :3]
    m = P.shape[0]
    if m < 2:
        raise InvalidInputError(
            "stroke has zero length: all actions project to the same surface point"
        )
    q_key = matrix_to_quat(R_key)
    # |q_k . q_k+1| = cos(turn / 2): a turn within YAW_STEP_TOL of pi is ambiguous for Slerp
    cos_half = np.abs(np.einsum("ij,ij->i", q_key[1:], q_key[:-1]))
    bad = cos_half <= math.sin(0.5 * YAW_STEP_TOL)
    if bad.any():
        k = int(np.nonzero(bad)[0][0])
        idx = np.nonzero(keep)[0]
        turn = 2.0 * math.acos(min(float(cos_half[k]), 1.0))
        raise _yaw_step_error(int(idx[k]), int(idx[k + 1]), turn)

    # the turn between consecutive waypoint orientations [rad], where it is limited
    turn = None
    if cfg.max_turn_rate_radps is not None:
        turn = 2.0 * np.arccos(np.minimum(cos_half, 1.0))

    # -- B-spline and arc-length table -----------------------------------------------
    spl, u_knots = make_splprep(P.T, s=0, k=min(3, m - 1))
    dspl = spl.derivative(1)
    a_c = cfg.max_centripetal_mps2 if m > 2 else None  # a straight segment has no bend
    planar = bool(getattr(surf, "is_planar", False))
    per_span = cfg.dense_per_span
    if not planar:
        longest = float(np.max(_rownorm(np.diff(P, axis=0))))
        per_span = max(per_span, math.ceil(longest / cfg.dense_spacing_m))
    retry = _Retry(cfg.v_max_mps, per_span, 0.0 if planar else REFINE_ABOVE)
    while True:
        if retry.rebuild:
            retry.rebuild = False
            _table_size(m, retry.per_span)
            ud, knot_idx = _dense_params(u_knots, retry.per_span)
            Qd, dQd = _curve(spl, dspl, ud, T, surf, planar)  # (Nd, 3) points and dQ/du
            speed_d = _rownorm(dQd)
            if planar:
                mid = _rownorm(dspl(0.5 * (ud[:-1] + ud[1:])).T)
                sd = _simpson_lengths(speed_d, mid, ud)
            else:
                sd = np.concatenate(([0.0], np.cumsum(_rownorm(np.diff(Qd, axis=0)))))
            L = float(sd[-1])
            if not (np.all(np.diff(sd) > 0) and np.all(speed_d > 0)):
                raise InvalidInputError("the fitted path has a zero-length piece; check the stroke")
            # u(s) by cubic Hermite: on a plane with the exact slopes 1/|C'(u)|; on a
            # curved surface with second-order finite-difference slopes of the table
            # (robust to height fields whose interpolated normals differ slightly from
            # the bilinear facets)
            du_ds = 1.0 / speed_d if planar else np.gradient(ud, sd)
            v_path = None  # the speed [m/s] the limits allow, at the table's nodes
            if turn is not None:
                v_path = _turn_speed_limit(sd, knot_idx, turn, cfg.max_turn_rate_radps)
            if a_c is not None:  # the speed the curvature allows
                kappa = _peak_curvature_near_nodes(spl, dspl, ud, T, surf, planar)
                with np.errstate(divide="ignore"):
                    v_bend = np.sqrt(a_c / kappa)  # inf where straight, > 0 (kappa capped)
                v_path = v_bend if v_path is None else np.minimum(v_path, v_bend)

        # -- speed profile, sampled -----------------------------------------------------
        slowed = v_path is not None and bool(  # below the trapezoid's speed at some node
            np.any(
                v_path * v_path
                < np.minimum(retry.v_lim**2, 2.0 * cfg.a_max_mps2 * np.minimum(sd, L - sd))
            )
        )
        if slowed:  # the limits ask for less than the paper's timing gives
            prof = LimitCurveProfile(sd, np.minimum(v_path, retry.v_lim), cfg.a_max_mps2)
            # a slow span does not trip the speed check that refines the table where u(s)
            # is steep: monotone slopes keep the samples from going back along the path
            slopes = _monotone_slopes(sd, ud, du_ds)
        else:  # the paper's timing (or the limits ask for nothing it does not give)
            prof = _profile(L, retry.v_lim, cfg.a_max_mps2, cfg)
            slopes = du_ds
        check_sample_count(prof.duration, cfg.rate_hz, "v_max_mps")
        t = sample_times(prof.duration, cfg.rate_hz)
        s, sdot = prof(t)
        u = _hermite(s, sd, ud, slopes)
        pos, tan, nrm = _curve(spl, dspl, u, T, surf, planar, with_normals=True)
        if slowed and _outruns_profile(pos, s) and retry.refine():
            continue  # below v_max the speed check alone does not see it
        if retry.done(_speed_ratio(pos, t, cfg.v_max_mps)):
            break
    tan /= _rownorm(tan)[:, None]
    vel = tan * sdot[:, None]

    # -- orientations: Slerp on the same time base --------------------------------------
    t_key = prof.time_at(sd[knot_idx])
    t_key[0], t_key[-1] = 0.0, prof.duration
    quat = align_z(slerp(t_key, q_key, t), -nrm)
    return t, pos, quat, vel, nrm


def _monotone_slopes(x: np.ndarray, y: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """Slopes ``dy`` (> 0) of an increasing y(x) at nodes ``x``, scaled where needed
    (Fritsch-Carlson) so that the cubic Hermite through them is monotone in every
    interval.

    With its exact slopes 1 / |C'(u)| the Hermite map u(s) overshoots where a node sits on
    a near-cusp of the spline (a slope 40x its neighbours'), and the samples go back along
    the path for a few steps.  At cruise speed that trips the speed check, which refines
    the table; a span slowed by the turn or bend limit does not, so the limited timing
    takes these slopes: within a circle of radius 3 of the secant, each node at the
    smaller scale of its two intervals.
    """
    secant = np.diff(y) / np.diff(x)
    r = np.hypot(dy[:-1] / secant, dy[1:] / secant)
    tau = np.minimum(1.0, 3.0 / r)
    scale = np.ones(x.size)
    scale[:-1] = tau
    np.minimum(scale[1:], tau, out=scale[1:])
    return dy * scale


def _peak_curvature_near_nodes(
    spl, dspl, ud: np.ndarray, T: np.ndarray, surf: Surface, planar: bool
) -> np.ndarray:
    """The path's curvature [1/m] for the bend limit, at the table's nodes ``ud`` (Nd,):
    at each node the largest over the table intervals on either side.

    Each interval is sampled ``BEND_SAMPLES`` times with both its ends (a loop tighter
    than the table's spacing bends hardest between two nodes), and each sample interval
    counts the tangent's turn over its chord, on the path the tool follows: the spline
    on a plane, its re-projection on a curved surface (which can squash a wide turn of
    the spline into a near-cusp).  On a plane it also counts the spline's curvature at
    the samples.  The turn is what sees a cusp, where the path goes back on itself: on a
    straight out-and-back the curvature is 0 (NaN at the stop), the turn pi.  A cusp is
    then taken slowly, at ``sqrt(a_c chord / pi)``, not stopped at."""
    n = BEND_SAMPLES
    frac = np.arange(n) / n
    uf = np.append((ud[:-1, None] + np.diff(ud)[:, None] * frac).ravel(), ud[-1])
    Q, dQ = _curve(spl, dspl, uf, T, surf, planar)
    speed = _rownorm(dQ)
    chord = _rownorm(np.diff(Q, axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):
        tangent = dQ / speed[:, None]
        cos_turn = np.einsum("ij,ij->i", tangent[:-1], tangent[1:])
        turn = np.arccos(np.clip(np.nan_to_num(cos_turn, nan=-1.0), -1.0, 1.0))
        fine = np.nan_to_num(turn / chord, nan=0.0, posinf=np.inf)  # 0/0: no turn, no length
        if planar:  # the spline is the path: its curvature too (NaN where it stops)
            kf = _rownorm(np.cross(dQ, spl.derivative(2)(uf).T)) / speed**3
            kf = np.nan_to_num(kf, nan=np.inf, posinf=np.inf)
            np.maximum(fine, np.maximum(kf[:-1], kf[1:]), out=fine)
    interval = fine.reshape(-1, n).max(axis=1)
    np.minimum(interval, MAX_BEND_CURVATURE, out=interval)
    kappa = np.empty(ud.size)
    kappa[0], kappa[-1] = interval[0], interval[-1]
    np.maximum(interval[:-1], interval[1:], out=kappa[1:-1])
    return kappa


def _turn_speed_limit(
    sd: np.ndarray, knot_idx: np.ndarray, turn: np.ndarray, w_max: float
) -> np.ndarray:
    """The speed [m/s] at which no span turns the tool faster than ``w_max`` [rad/s],
    at the arc-length table's nodes ``sd`` (Nd,).

    Span k, ``ds_k`` long between waypoints that turn by ``turn[k]`` [rad], is held to
    ``w_max ds_k / turn_k`` (inf where it does not turn); a waypoint's node takes the
    lower of its two spans.  A profile under these limits is nowhere in a span faster
    than its limit (the speed squared is linear in s between nodes), so the span lasts
    at least ``turn_k / w_max``, and Slerp, uniform in time between the waypoints' key
    times, turns it at most that fast.
    """
    ds_span = np.diff(sd[knot_idx])
    with np.errstate(divide="ignore"):
        v_span = w_max * ds_span / turn  # inf where the span does not turn
    span = np.minimum(knot_idx.searchsorted(np.arange(sd.size), side="right") - 1, turn.size - 1)
    v = v_span[span]
    v[knot_idx[1:-1]] = np.minimum(v_span[:-1], v_span[1:])
    return v


def _yaw_step_error(i: int, j: int, turn_rad: float) -> InvalidInputError:
    """The error for a tool turn of ~pi between the consecutive waypoints of
    ``actions[i]`` and ``actions[j]`` (merged near-duplicates between them skipped)."""
    return InvalidInputError(
        f"stroke: the sponge turns by {turn_rad:.6f} rad (pi to within {YAW_STEP_TOL:g} rad) "
        f"between actions[{i}] and actions[{j}]; a half turn has no shortest direction, so "
        "the yaw interpolation is ambiguous: keep the yaw step between consecutive actions "
        "below pi in magnitude (insert an intermediate action to turn further)"
    )


_PLANE_GEOMETRY: dict[tuple[int, bytes], tuple] = {}


def _plane_geometry(T: np.ndarray, surf: Plane, T_key: bytes | None = None) -> tuple | None:
    """Constants of the capture pose ``T`` and the plane, cached per (plane, T): ray hits
    ``o + x X + y Y + tau d`` with ``tau = tau0 - x xn - y yn``, in the chart ``c + x A +
    y B`` (complex), capture axes in the chart, the chart axes E (2, 3), the plane's point
    and normal and the quaternion of the frame (u, v, -n) and the (2, 3) read-only pair
    of normals ASPI returns.  None: rays miss the plane.  ``T_key``: ``T.tobytes()``."""
    key = (id(surf), T.tobytes() if T_key is None else T_key)
    hit = _PLANE_GEOMETRY.get(key)
    if hit is not None and hit[0] is surf:
        return hit[1]
    X, Y, d, o = T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3]
    n, e1, e2, p0 = surf.normal, surf.u_axis, surf.v_axis, surf.point
    dn = float(d @ n)
    if dn > -1e-9:
        return None
    xn, yn = float(X @ n) / dn, float(Y @ n) / dn
    tau0 = float((p0 - o) @ n) / dn
    E = np.stack((e1, e2))  # (2, 3) chart axes
    c, A, B = E @ (o - p0 + tau0 * d), E @ (X - xn * d), E @ (Y - yn * d)
    Xe, Ye = E @ X, E @ Y
    geo = (
        xn,
        yn,
        tau0,
        complex(c[0], c[1]),
        complex(A[0], A[1]),
        complex(B[0], B[1]),
        complex(Xe[0], Xe[1]),
        complex(Ye[0], Ye[1]),
        E,
        p0,
        n,
        quat_of_axes(e1, e2, -n),
        _read_only(np.stack((n, n))),
    )
    if len(_PLANE_GEOMETRY) >= 16:
        _PLANE_GEOMETRY.clear()
    _PLANE_GEOMETRY[key] = (surf, geo)  # the plane is kept alive: its id stays its own
    return geo


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _time_at_sorted(prof, s: np.ndarray) -> np.ndarray:
    """``prof.time_at(s)`` for increasing finite ``s`` (trapezoid: the same formulas per
    element in Python floats, for the few waypoint nodes; IEEE ``sqrt``, ``+ - * /`` give
    the same bits as numpy's)."""
    if not isinstance(prof, TrapezoidProfile):
        return prof.time_at(s)
    a, ta, vp, T, L = prof.a_max, prof._ta, prof._vp, prof._T, prof.length_m
    s_a = 0.5 * a * ta * ta
    s_b = L - s_a
    sqrt = math.sqrt
    out = []
    for si in s.tolist():
        si = min(max(si, 0.0), L)
        if si < s_a:  # accelerating
            out.append(sqrt(2.0 * si / a))
        elif si <= s_b:  # cruising
            out.append(ta + (si - s_a) / vp)
        else:  # braking
            out.append(T - sqrt(max(2.0 * (L - si) / a, 0.0)))
    return np.array(out)


def _gtsv(*args):
    """LAPACK ``dgtsv`` (tridiagonal solve with partial pivoting), imported on first use."""
    from scipy.linalg.lapack import dgtsv

    globals()["_gtsv"] = dgtsv
    return dgtsv(*args)


def _planar_fast(
    a: np.ndarray, T: np.ndarray, surf: Plane, cfg: ASPIConfig, T_key: bytes | None = None
):
    """The planar fast path (module docstring); None where the general path must run
    (fewer than 4 distinct waypoints, a ray missing the plane, an undefined yaw: the
    general path raises the proper error for the last two).

    Chart points are complex numbers ``w = u + i v`` [m] of the plane's (u, v) axes."""
    geo = _plane_geometry(T, surf, T_key)
    if geo is None:
        return None
    xn, yn, tau0, c, A, B, Xe, Ye, E, p0, _, q0, nn = geo
    x, y = a[:, 0], a[:, 1]
    if (x * xn + y * yn).max() > tau0:  # some ray meets the plane behind its origin
        return None
    W = c + x * A + y * B  # (n,) waypoints in the chart
    g = np.exp(1j * a[:, 2])  # reference x axis cos + i sin in the capture frame
    g = g.real * Xe + g.imag * Ye  # ... in the chart
    if (np.abs(g) < 1e-6).any():
        return None
    phi = np.angle(g)  # (n,) tool x angle in the chart
    core = _planar_core(W, phi, cfg)
    if core is None:
        return None
    t, pw, tw, phi_t = core
    pos = p0 + pw.view(float).reshape(-1, 2) @ E
    vel = tw.view(float).reshape(-1, 2) @ E
    qx, qy, qz, qw = q0
    if qw * math.cos(0.5 * phi[0]) - qz * math.sin(0.5 * phi[0]) < 0.0:
        qx, qy, qz, qw = -qx, -qy, -qz, -qw  # first sample with w >= 0, as matrix_to_quat
    # q0 (x) (0, 0, sin(phi/2), cos(phi/2)) as one product of [cos, sin] (N, 2) by (2, 4)
    cs = np.exp(0.5j * phi_t).view(float).reshape(-1, 2)
    quat = cs @ np.array(((qx, qy, qz, qw), (qy, -qx, qw, -qz)))
    chart = (c, A, B, Xe, Ye, pw, phi_t)  # the planar stage, for planar_source()
    return t, pos, quat, vel, nn, chart  # nn: the normal at the first and last sample


def _planar_core(W: np.ndarray, phi: np.ndarray, cfg: ASPIConfig):
    """ASPI's planar stage in a 2-D chart: ``(t, w, dw/dt, yaw)`` or None.

    ``W`` (n,) complex waypoints ``x + i y`` [m] and ``phi`` (n,) tool-x angles [rad] in
    the chart.  Merges near-duplicates, fits the not-a-knot cubic in chord length,
    builds the arc-length table, times it with the speed profile, samples at
    ``rate_hz`` and interpolates the angle linearly in time between the waypoints'
    times (shortest arcs, continuous).  Returns the sample times (N,) [s], positions (N,)
    complex [m], velocities (N,) complex [m/s] and angles (N,) [rad]; None for fewer than
    4 distinct waypoints or a singular slope system (the general path decides)."""
    dW = W[1:] - W[:-1]
    h = np.abs(dW)
    keep = h > DUPLICATE_TOL_M
    merged = not keep.all()
    if merged:
        W, phi = W[np.concatenate(([True], keep))], phi[np.concatenate(([True], keep))]
        dW = W[1:] - W[:-1]
        h = np.abs(dW)
    m = W.shape[0]
    # yaw steps between the waypoints, shortest arcs (as Slerp); a half turn is ambiguous
    dphi = phi[1:] - phi[:-1]
    dphi = (dphi + math.pi) % (2.0 * math.pi) - math.pi
    if m > 1 and np.abs(dphi).max() >= math.pi - YAW_STEP_TOL:
        k = int(np.argmax(np.abs(dphi) >= math.pi - YAW_STEP_TOL))
        idx = np.nonzero(np.concatenate(([True], keep)))[0] if merged else np.arange(m)
        raise _yaw_step_error(int(idx[k]), int(idx[k + 1]), abs(float(dphi[k])))
    if m < 4:
        return None

    # -- not-a-knot cubic through W, chord-length parameter (= make_splprep(s=0, k=3)) ---
    u_knots = np.empty(m)
    u_knots[0] = 0.0
    np.cumsum(h, out=u_knots[1:])
    u_knots /= u_knots[-1]
    dx = u_knots[1:] - u_knots[:-1]
    slope = dW / dx
    # tridiagonal system for the slopes dW/du (not-a-knot end rows), LAPACK gtsv
    rhs = np.empty(m, dtype=complex)
    rhs[1:-1] = 3.0 * (dx[1:] * slope[:-1] + dx[:-1] * slope[1:])
    d0 = dx[0] + dx[1]
    rhs[0] = ((dx[0] + 2.0 * d0) * dx[1] * slope[0] + dx[0] ** 2 * slope[1]) / d0
    d1 = dx[-1] + dx[-2]
    rhs[-1] = (dx[-1] ** 2 * slope[-2] + (2.0 * d1 + dx[-1]) * dx[-2] * slope[-1]) / d1
    sub = np.concatenate((dx[1:], [d1]))
    diag = np.concatenate(([dx[1]], 2.0 * (dx[:-1] + dx[1:]), [dx[-2]]))
    sup = np.concatenate(([d0], dx[:-1]))
    _, _, _, S, info = _gtsv(sub, diag, sup, rhs.view(float).reshape(m, 2))
    if info != 0:
        return None  # singular: let the general path (make_splprep) decide
    S = S[:, 0] + 1j * S[:, 1]  # (m,) dW/du at the waypoints
    Sd0, Sd1 = S[:-1] * dx, S[1:] * dx
    # span polynomials in the local t in [0, 1]: c0 + c1 t + c2 t^2 + c3 t^3, each (m-1,)
    c2 = 3.0 * dW - 2.0 * Sd0 - Sd1
    c3 = -2.0 * dW + Sd0 + Sd1
    coef = np.empty((4, m - 1), dtype=complex)  # rows c0, c1, c2, c3; a column per span
    coef[0], coef[1], coef[2], coef[3] = W[:-1], Sd0, c2, c3
    d1c, d2c, d3c = (Sd0 / dx)[:, None], (2.0 * c2 / dx)[:, None], (3.0 * c3 / dx)[:, None]

    retry = _Retry(cfg.v_max_mps, cfg.dense_per_span, 0.0)
    while True:
        if retry.rebuild:
            retry.rebuild = False
            per_span = retry.per_span
            _table_size(m, per_span)
            frac = np.arange(per_span, dtype=float) / per_span
            ud = np.empty((m - 1) * per_span + 1)
            ud[:-1] = (u_knots[:-1, None] + frac[None, :] * dx[:, None]).ravel()
            ud[-1] = 1.0
            # |dW/du| at the table nodes (+ the path end) and the interval midpoints, in
            # one evaluation; Simpson's rule per table interval (each inside one span)
            tt = np.concatenate((frac, frac + 0.5 / per_span, [1.0]))[None, :]
            sp = np.abs((d3c * tt + d2c) * tt + d1c)  # (m-1, 2 per_span + 1)
            speed_d = np.empty(ud.size)
            speed_d[:-1] = sp[:, :per_span].ravel()
            speed_d[-1] = sp[-1, -1]
            sd = _simpson_lengths(speed_d, sp[:, per_span:-1].ravel(), ud)
            L = float(sd[-1])
            if not sp.min() > 0.0:  # a stop of the spline: zero-length table pieces
                raise InvalidInputError("the fitted path has a zero-length piece; check the stroke")
            du_ds = 1.0 / speed_d
            # per table interval k, what the samples in it need, gathered per sample in
            # one take each: the Hermite map u(s) (knot s, width, u, and the Horner
            # coefficients of _hermite_at, same arithmetic) and the span's knot, width and
            # polynomial (rows c0..c3)
            nseg = ud.size - 1
            span = np.arange(nseg) // per_span  # the span holding table interval k
            herm = np.empty((8, nseg))
            hk, m0 = herm[1], herm[3]
            herm[0] = sd[:-1]
            np.subtract(sd[1:], sd[:-1], out=hk)
            herm[2] = ud[:-1]
            np.multiply(hk, du_ds[:-1], out=m0)
            m1 = hk * du_ds[1:]
            dy = ud[1:] - ud[:-1]
            herm[4] = (m0 + m1) - 2.0 * dy
            herm[5] = 3.0 * dy - 2.0 * m0 - m1
            herm[6] = u_knots[span]
            herm[7] = dx[span]
            coef_k = coef.take(span, axis=1)  # (4, nseg)
        if cfg.profile == "trapezoid":  # L > 0 (checked above), v_lim > 0, a_max valid
            prof = TrapezoidProfile._trusted(L, retry.v_lim, cfg.a_max_mps2)
        else:
            prof = _profile(L, retry.v_lim, cfg.a_max_mps2, cfg)
        check_sample_count(prof.duration, cfg.rate_hz, "v_max_mps")
        t = sample_times(prof.duration, cfg.rate_hz)
        s, sdot = prof._sorted(t) if type(prof) is TrapezoidProfile else prof(t)
        ii = sd.searchsorted(s, side="right")  # s >= 0 = sd[0]: ii >= 1
        ii -= 1
        np.minimum(ii, sd.size - 2, out=ii)
        s0, hs, u0, m0s, c3s, c2s, uk, dxs = herm.take(ii, axis=1)  # (8, N)
        tt = (s - s0) / hs
        u = ((c3s * tt + c2s) * tt + m0s) * tt + u0  # _hermite_at(ii, s, sd, ud, du_ds)
        cj = coef_k.take(ii, axis=1)  # (4, N)
        tl = (u - uk) / dxs
        pw = ((cj[3] * tl + cj[2]) * tl + cj[1]) * tl + cj[0]  # (N,) chart
        if retry.done(_speed_ratio_c(pw, t, cfg.v_max_mps)):
            break
    tw = (3.0 * cj[3] * tl + 2.0 * cj[2]) * tl + cj[1]  # tangent in the chart
    tw *= sdot / np.abs(tw)

    # -- the angle phi(t), linear in time between the waypoints' times (as Slerp) --------
    t_key = _time_at_sorted(prof, sd[::per_span])  # the waypoints' nodes (_clip copies)
    t_key[0], t_key[-1] = 0.0, prof.duration
    phi_c = np.empty(m)  # the angles along the shortest arcs dphi (above), as Slerp
    phi_c[0] = phi[0]
    np.cumsum(dphi, out=phi_c[1:])
    phi_c[1:] += phi[0]
    phi_t = np.interp(t, t_key, phi_c)
    return t, pw, tw, phi_t


def interpolate_planar(
    stroke: Stroke | np.ndarray, config: ASPIConfig | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """ASPI's planar stage alone: a stroke -> its timed path in the capture plane.

    The arc length, speed profile, sampling at ``rate_hz`` and yaw interpolation of
    :func:`interpolate`, computed in the capture plane itself with nothing lifted onto a
    surface: what the 2-D proxy executes (:meth:`pushwiper.planar.PlanarPath.from_stroke`).
    It is the stage :func:`interpolate`'s planar fast path runs in a plane's chart, so it
    equals :func:`interpolate` on the plane facing the camera projected back into the
    capture plane, to rounding (~1e-16 m, rad).

    Args:
        stroke: a :class:`~pushwiper.stroke.Stroke` or (n, 3) actions ``(x [m], y [m],
            dtheta [rad])`` in the capture frame.
        config: :class:`ASPIConfig` (defaults if None).

    Returns:
        ``(times (N,) [s] from 0, xy (N, 2) [m], yaw (N,) [rad], continuous)``, or None
        where only the 6-D route applies: fewer than 4 distinct waypoints (a degree 1 or
        2 spline), a singular spline system, ``config.include_approach``,
        ``config.max_turn_rate_radps`` or ``config.max_centripetal_mps2``.
    """
    cfg = _DEFAULT_CONFIG if config is None else config
    if not isinstance(cfg, ASPIConfig):
        raise InvalidTypeError(f"config must be an ASPIConfig, got {type(cfg).__name__}")
    a = _actions_of(stroke)
    if cfg.include_approach or _timing_limited(cfg) or not _FAST[0]:
        return None
    g = np.exp(1j * a[:, 2])  # tool x axis cos + i sin in the capture plane
    core = _planar_core(a[:, 0] + 1j * a[:, 1], np.angle(g), cfg)
    if core is None:
        return None
    t, pw, _, yaw = core
    return t, pw.view(float).reshape(-1, 2), yaw


def planar_source(
    trajectory: PoseTrajectory, T_base_cap: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The capture-plane path ``trajectory`` was lifted from, if :func:`interpolate` made
    it on the plane facing the camera of ``T_base_cap`` (``surface=None``, planar fast
    path, no approach): ``(times (N,) [s], xy (N, 2) [m], yaw (N,) [rad])`` in the capture
    frame, read from the planar stage itself (nothing is projected back).  None for any
    other trajectory; then project it (:meth:`pushwiper.planar.PlanarPath.
    from_pose_trajectory`).  For the default capture pose it is bit-identical to
    :func:`interpolate_planar` of the same stroke."""
    src = getattr(trajectory, "_planar_stage", None)
    if src is None:
        return None
    T_key, t, (c, A, B, Xe, Ye, pw, phi_t) = src
    if _capture_pose(T_base_cap)[1] != T_key:  # validated once per pose, as interpolate
        return None
    if A == 1 and B == 1j and c == 0 and Xe == 1 and Ye == 1j:  # the chart is the frame
        xy, yaw = pw.view(float).reshape(-1, 2), phi_t
    else:  # chart -> capture: invert w = c + x A + y B (and the x-axis map Xe, Ye)
        M = np.array(((A.real, B.real), (A.imag, B.imag)))
        d = (pw - c).view(float).reshape(-1, 2)
        xy = np.linalg.solve(M, d.T).T
        G = np.array(((Xe.real, Ye.real), (Xe.imag, Ye.imag)))
        g = np.linalg.solve(G, np.stack((np.cos(phi_t), np.sin(phi_t))))
        yaw = np.unwrap(np.arctan2(g[1], g[0]))
    return t, xy, yaw


def interpolate(
    stroke: Stroke | np.ndarray,
    T_base_cap: np.ndarray,
    surface: Surface | None = None,
    config: ASPIConfig | None = None,
) -> PoseTrajectory:
    """ASPI: a stroke in the capture frame -> a base-frame ``PoseTrajectory`` on ``surface``.

    Args:
        stroke: a :class:`~pushwiper.stroke.Stroke` or an (n, 3) array of actions
            ``(x [m], y [m], dtheta [rad])`` in the capture frame.
        T_base_cap: (4, 4) capture pose (capture -> base).
        surface: the surface to work on; None = :func:`~pushwiper.surfaces.default_surface`.
        config: :class:`ASPIConfig` (defaults if None).

    Returns:
        Samples at ``1 / rate_hz`` (last one at the exact profile end), positions on the
        surface, quaternions (x, y, z, w) with tool z = -n, velocities from the profile
        (the path tangent times the profile speed).

    Consecutive actions closer than ``DUPLICATE_TOL_M`` are merged (the first one's yaw
    is kept); 2 distinct points give a straight segment (degree 1), 3 a quadratic spline,
    4 or more a cubic.  A stroke whose actions all coincide raises InvalidInputError, and
    so does one whose trajectory would exceed ``MAX_SAMPLES`` samples (the message names
    ``v_max_mps``), before any sample is built.
    """
    cfg = _DEFAULT_CONFIG if config is None else config
    if not isinstance(cfg, ASPIConfig):
        raise InvalidTypeError(f"config must be an ASPIConfig, got {type(cfg).__name__}")
    T, T_key = _capture_pose(T_base_cap)
    surf = _default_plane(T, T_key) if surface is None else check_surface(surface)
    actions = _actions_of(stroke)
    fast = type(surf) is Plane and _FAST[0] and not _timing_limited(cfg)
    out = _planar_fast(actions, T, surf, cfg, T_key) if fast else None
    if out is None:
        t, pos, quat, vel, nrm = _general(actions, T, surf, cfg)
        main = PoseTrajectory(t, pos, quat, vel)
    else:
        t, pos, quat, vel, nrm, chart = out
        main = PoseTrajectory._trusted(t, pos, quat, vel)
        if surface is None:  # the plane facing the camera: its chart is the capture plane
            object.__setattr__(main, "_planar_stage", (T_key, t, chart))
    if not cfg.include_approach:
        return main

    h = cfg.approach_height_m
    quat = main.quaternions
    R0, R1 = quat_to_matrix(quat[[0, -1]])
    approach = straight_segment(pos[0] + h * nrm[0], pos[0], R0, config=cfg)
    retract = straight_segment(pos[-1], pos[-1] + h * nrm[-1], R1, config=cfg)
    return concatenate([approach, main, retract])


__all__ = [
    "ASPIConfig",
    "LimitCurveProfile",
    "TrapezoidProfile",
    "align_z",
    "concatenate",
    "frames_from_normals",
    "hold",
    "interpolate",
    "interpolate_planar",
    "matrix_to_quat",
    "planar_source",
    "poses_from_actions",
    "quat_to_matrix",
    "quat_x_axis",
    "sample_times",
    "slerp",
    "straight_segment",
]
