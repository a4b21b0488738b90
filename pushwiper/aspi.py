"""Arbitrary Surface Pose Interpolator (ASPI, Algorithm 1 of the paper).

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pushwiper._validate import as_array, positive
from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.frames import as_transform
from pushwiper.stroke import Stroke
from pushwiper.surfaces import Surface, _default_surface
from pushwiper.trajectory import PoseTrajectory

#: Consecutive waypoints closer than this [m] are merged before the spline fit.
DUPLICATE_TOL_M = 1e-6
PROFILES = ("trapezoid", "ruckig")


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
        if self.dense_per_span < 2:
            raise InvalidInputError(f"dense_per_span must be >= 2, got {self.dense_per_span}")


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

    @property
    def t_acc(self) -> float:
        return min(self.v_max / self.a_max, math.sqrt(self.length_m / self.a_max))

    @property
    def v_peak(self) -> float:
        return self.a_max * self.t_acc

    @property
    def duration(self) -> float:
        ta, vp = self.t_acc, self.v_peak
        return 2.0 * ta + (self.length_m - vp * ta) / vp

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arc length s(t) [m] and speed ds/dt [m/s] at times ``t`` (clamped to [0, T])."""
        a, ta, vp, T = self.a_max, self.t_acc, self.v_peak, self.duration
        t = _clip(np.asarray(t, dtype=float), 0.0, T)
        td = T - t
        s_acc = 0.5 * a * t * t
        s_cru = 0.5 * a * ta * ta + vp * (t - ta)
        s_dec = self.length_m - 0.5 * a * td * td
        s = np.where(t < ta, s_acc, np.where(td < ta, s_dec, s_cru))
        v = np.where(t < ta, a * t, np.where(td < ta, a * td, vp))
        return np.minimum(s, self.length_m), v

    def time_at(self, s: np.ndarray) -> np.ndarray:
        """Inverse of s(t): the time [s] at which arc length ``s`` is reached."""
        a, ta, vp, T, L = self.a_max, self.t_acc, self.v_peak, self.duration, self.length_m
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


def _clip(a: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``np.clip`` without its wrapper overhead (hot path of ASPI)."""
    return np.minimum(np.maximum(a, lo), hi)


def _rownorm(a: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row of an (N, k) array."""
    return np.sqrt(np.einsum("ij,ij->i", a, a))


def _profile(length_m: float, v_max: float, a_max: float, cfg: ASPIConfig):
    if cfg.profile == "ruckig":
        return _RuckigProfile(length_m, v_max, a_max, cfg.max_jerk_mps3)
    return TrapezoidProfile(length_m, v_max, a_max)


def sample_times(duration_s: float, rate_hz: float) -> np.ndarray:
    """``k / rate_hz`` for ``k / rate_hz < duration_s``, then ``duration_s`` itself.

    A last interval shorter than 1 us is absorbed (the previous sample moves to the end).
    """
    dt = 1.0 / rate_hz
    n = math.floor(duration_s * rate_hz + 1e-9)
    t = np.arange(n + 1, dtype=float) * dt
    if duration_s - t[-1] < 1e-6:
        t[-1] = duration_s
        return t if t.size > 1 else np.array([0.0, duration_s])
    return np.append(t, duration_s)


# ---------------------------------------------------------------------------------------
# vectorised rotation helpers (scalar-last quaternions), faster than scipy for small N
# ---------------------------------------------------------------------------------------
def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> (N, 4) unit quaternions (x, y, z, w), w >= 0.

    Shepperd's method: each row uses the largest of the four squared components.
    """
    m00, m11, m22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack((1 + 2 * m00 - tr, 1 + 2 * m11 - tr, 1 + 2 * m22 - tr, 1 + tr), axis=1)
    k = np.argmax(cand, axis=1)
    r = np.sqrt(np.maximum(np.take_along_axis(cand, k[:, None], axis=1)[:, 0], 1e-300))
    f = 0.5 / r  # r = 2 |q_k|
    dx = (R[:, 2, 1] - R[:, 1, 2]) * f
    dy = (R[:, 0, 2] - R[:, 2, 0]) * f
    dz = (R[:, 1, 0] - R[:, 0, 1]) * f
    sxy = (R[:, 0, 1] + R[:, 1, 0]) * f
    sxz = (R[:, 0, 2] + R[:, 2, 0]) * f
    syz = (R[:, 1, 2] + R[:, 2, 1]) * f
    h = 0.5 * r
    allq = np.stack(
        (
            np.column_stack((h, sxy, sxz, dx)),
            np.column_stack((sxy, h, syz, dy)),
            np.column_stack((sxz, syz, h, dz)),
            np.column_stack((dx, dy, dz, h)),
        )
    )  # (4, N, 4)
    q = allq[k, np.arange(R.shape[0])]
    q /= _rownorm(q)[:, None]
    q[q[:, 3] < 0] *= -1.0
    return q


def quat_x_axis(q: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (x, y, z, w) -> (N, 3) first column of their rotation matrices."""
    x, y, z, w = q.T
    return np.column_stack((1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (x, y, z, w) -> (N, 3, 3) rotation matrices."""
    x, y, z, w = q.T
    return np.stack(
        (
            np.column_stack((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w))),
            np.column_stack((2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w))),
            np.column_stack((2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y))),
        ),
        axis=1,
    )


def align_z(q: np.ndarray, z_target: np.ndarray) -> np.ndarray:
    """Rotate each (N, 4) quaternion (x, y, z, w) by the smallest rotation that takes its
    z axis onto the unit ``z_target`` (N, 3); the x axis moves as little as possible.

    Used for the interpolated samples: Slerp gives the yaw, the surface gives tool z.
    """
    x, y, z, w = q.T
    zs = np.column_stack((2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)))
    zt = z_target
    c = np.column_stack(
        (
            zs[:, 1] * zt[:, 2] - zs[:, 2] * zt[:, 1],
            zs[:, 2] * zt[:, 0] - zs[:, 0] * zt[:, 2],
            zs[:, 0] * zt[:, 1] - zs[:, 1] * zt[:, 0],
        )
    )
    w_c = 1.0 + np.einsum("ij,ij->i", zs, zt)
    if np.any(w_c < 1e-9):
        i = int(np.nonzero(w_c < 1e-9)[0][0])
        raise InvalidInputError(f"sample {i}: the interpolated tool z is opposite to -n")
    qc = np.column_stack((c, w_c))
    qc /= _rownorm(qc)[:, None]
    ax, ay, az, aw = qc.T
    out = np.column_stack(
        (
            aw * x + ax * w + ay * z - az * y,
            aw * y - ax * z + ay * w + az * x,
            aw * z + ax * y - ay * x + az * w,
            aw * w - ax * x - ay * y - az * z,
        )
    )
    return out / _rownorm(out)[:, None]


def slerp(t_key: np.ndarray, q_key: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of (K, 4) key quaternions at (K,) increasing times.

    Keys are made sign-continuous first (shortest arc); ``t`` is clamped to the span.
    """
    q = q_key.copy()
    for i in range(1, q.shape[0]):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    t = _clip(t, t_key[0], t_key[-1])
    i = _clip(np.searchsorted(t_key, t, side="right") - 1, 0, t_key.size - 2)
    h = (t - t_key[i]) / (t_key[i + 1] - t_key[i])
    q0, q1 = q[i], q[i + 1]
    c = _clip(np.einsum("ij,ij->i", q0, q1), -1.0, 1.0)
    om = np.arccos(c)
    so = np.sin(om)
    small = so < 1e-9
    w0 = np.where(small, 1.0 - h, np.sin((1.0 - h) * om) / np.where(small, 1.0, so))
    w1 = np.where(small, h, np.sin(h * om) / np.where(small, 1.0, so))
    out = w0[:, None] * q0 + w1[:, None] * q1
    return out / _rownorm(out)[:, None]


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
    return _poses(a, T, _default_surface(T) if surface is None else surface)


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


def _hermite(x: np.ndarray, xk: np.ndarray, yk: np.ndarray, dyk: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation of y(x) from knots ``xk`` (increasing), values, slopes."""
    i = _clip(np.searchsorted(xk, x, side="right") - 1, 0, xk.size - 2)
    h = xk[i + 1] - xk[i]
    tt = (x - xk[i]) / h
    t2, t3 = tt * tt, tt * tt * tt
    return (
        (2 * t3 - 3 * t2 + 1) * yk[i]
        + (t3 - 2 * t2 + tt) * h * dyk[i]
        + (-2 * t3 + 3 * t2) * yk[i + 1]
        + (t3 - t2) * h * dyk[i + 1]
    )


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
    """Straight rest-to-rest move between two (3,) base points at a fixed (3, 3) orientation.

    Timed by the config's profile with ``v_max_mps`` (default: the config's
    ``approach_speed_mps``) and ``a_max_mps2``, sampled at ``rate_hz``.
    """
    cfg = ASPIConfig() if config is None else config
    a = as_array(p_from, "p_from", shape=(3,))
    b = as_array(p_to, "p_to", shape=(3,))
    R = as_array(rotation, "rotation", shape=(3, 3))
    v = positive(cfg.approach_speed_mps if v_max_mps is None else v_max_mps, "v_max_mps")
    d = b - a
    L = float(np.linalg.norm(d))
    if L < DUPLICATE_TOL_M:
        raise InvalidInputError(f"p_from and p_to coincide ({L:.3g} m apart)")
    prof = _profile(L, v, cfg.a_max_mps2, cfg)
    t = sample_times(prof.duration, cfg.rate_hz)
    s, sdot = prof(t)
    e = d / L
    q = np.repeat(matrix_to_quat(R[None]), t.size, axis=0)
    return PoseTrajectory(t, a + s[:, None] * e, q, sdot[:, None] * e)


def hold(
    position: np.ndarray, rotation: np.ndarray, duration_s: float, rate_hz: float = 100.0
) -> PoseTrajectory:
    """A pose held still for ``duration_s`` seconds, sampled at ``rate_hz``."""
    p = as_array(position, "position", shape=(3,))
    R = as_array(rotation, "rotation", shape=(3, 3))
    t = sample_times(positive(duration_s, "duration_s"), positive(rate_hz, "rate_hz"))
    q = np.repeat(matrix_to_quat(R[None]), t.size, axis=0)
    return PoseTrajectory(t, np.tile(p, (t.size, 1)), q, np.zeros((t.size, 3)))


def concatenate(parts: list[PoseTrajectory], tol_m: float = 1e-6) -> PoseTrajectory:
    """Join trajectories end to start; each next part must start where the last one ended.

    The repeated junction sample is dropped, so the time base stays strictly increasing
    with the parts' own sample spacing.  Raises InvalidInputError at a gap > ``tol_m``.
    """
    if not parts:
        raise InvalidInputError("parts must hold at least one trajectory")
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
    return PoseTrajectory(np.concatenate(times), np.vstack(pos), np.vstack(quat), np.vstack(vel))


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
    4 or more a cubic.  A stroke whose actions all coincide raises InvalidInputError.
    """
    from scipy.interpolate import make_splprep

    cfg = ASPIConfig() if config is None else config
    if not isinstance(cfg, ASPIConfig):
        raise InvalidTypeError(f"config must be an ASPIConfig, got {type(cfg).__name__}")
    T = as_transform(T_base_cap, "T_base_cap")
    surf = _default_surface(T) if surface is None else surface
    poses = _poses(_actions_of(stroke), T, surf)

    # -- deduplicate consecutive waypoints ------------------------------------------
    P = poses[:, :3, 3]
    step = _rownorm(np.diff(P, axis=0))
    keep = np.concatenate(([True], step > DUPLICATE_TOL_M))
    P, R_key = P[keep], poses[keep, :3, :3]
    m = P.shape[0]
    if m < 2:
        raise InvalidInputError(
            "stroke has zero length: all actions project to the same surface point"
        )

    # -- B-spline and arc-length table -----------------------------------------------
    spl, u_knots = make_splprep(P.T, s=0, k=min(3, m - 1))
    dspl = spl.derivative(1)
    planar = bool(getattr(surf, "is_planar", False))
    per_span = cfg.dense_per_span
    if not planar:
        longest = float(np.max(_rownorm(np.diff(P, axis=0))))
        per_span = max(per_span, math.ceil(longest / cfg.dense_spacing_m))
    ud, knot_idx = _dense_params(u_knots, per_span)
    Qd, dQd = _curve(spl, dspl, ud, T, surf, planar)  # (Nd, 3) points and dQ/du
    sd = np.concatenate(([0.0], np.cumsum(_rownorm(np.diff(Qd, axis=0)))))
    speed_d = _rownorm(dQd)
    L = float(sd[-1])
    if not (np.all(np.diff(sd) > 0) and np.all(speed_d > 0)):
        raise InvalidInputError("the fitted path has a zero-length piece; check the stroke")

    # -- speed profile, sampled ---------------------------------------------------------
    prof = _profile(L, cfg.v_max_mps, cfg.a_max_mps2, cfg)
    t = sample_times(prof.duration, cfg.rate_hz)
    s, sdot = prof(t)
    # u(s) by cubic Hermite: on a plane with the exact slopes 1/|C'(u)|; on a curved
    # surface with second-order finite-difference slopes of the table (robust to height
    # fields whose interpolated normals differ slightly from the bilinear facets)
    du_ds = 1.0 / speed_d if planar else np.gradient(ud, sd)
    u = _hermite(s, sd, ud, du_ds)
    pos, tan, nrm = _curve(spl, dspl, u, T, surf, planar, with_normals=True)
    tan /= _rownorm(tan)[:, None]
    vel = tan * sdot[:, None]

    # -- orientations: Slerp on the same time base --------------------------------------
    t_key = prof.time_at(sd[knot_idx])
    t_key[0], t_key[-1] = 0.0, prof.duration
    quat = align_z(slerp(t_key, matrix_to_quat(R_key), t), -nrm)
    main = PoseTrajectory(t, pos, quat, vel)
    if not cfg.include_approach:
        return main

    h = cfg.approach_height_m
    R0, R1 = quat_to_matrix(quat[[0, -1]])
    approach = straight_segment(pos[0] + h * nrm[0], pos[0], R0, config=cfg)
    retract = straight_segment(pos[-1], pos[-1] + h * nrm[-1], R1, config=cfg)
    return concatenate([approach, main, retract])


__all__ = [
    "ASPIConfig",
    "TrapezoidProfile",
    "align_z",
    "concatenate",
    "frames_from_normals",
    "hold",
    "interpolate",
    "matrix_to_quat",
    "poses_from_actions",
    "quat_to_matrix",
    "quat_x_axis",
    "sample_times",
    "slerp",
    "straight_segment",
]
