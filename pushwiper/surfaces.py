"""Surfaces the sponge works on: plane, cylinder, sphere (convex or concave), height field.

Length (~800 lines), one module: every surface answers the same two questions under
the same conventions (normal orientation, chart handedness, the miss error) through one
base class and shared ray helpers; side by side a reader can check the conventions
across plane, cylinder, sphere and height field (the largest, ~290 lines with its
pinhole resampling).

Every surface answers the two questions ASPI asks (Algorithm 1, ``PointInSurface`` and
``GetSurfaceNormal``):

* ``ray_intersect(origins, direction)``: where rays cast along one direction first hit the
  *visible* side of the surface, and the unit normal there;
* ``surface_coords(points)``: intrinsic (u, v) coordinates [m] of points on the surface,
  so a stain can live in the surface's own chart.

Conventions (all positions in the robot base frame, metres):

* Normals point *out of the material*, towards the side the camera looks from; the tool
  z axis is ``-n`` (into the surface).
* (u, v) charts are oriented like the capture frame of a camera looking along ``-n``:
  ``(dp/du, dp/dv, -n)`` is right-handed.  For ``default_capture_pose()`` looking at a
  surface below it, (u, v) therefore runs like the capture (x, y) near the chart origin.
* A ray that misses raises :class:`~pushwiper.errors.SurfaceMissError` naming the first
  missing ray.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from pushwiper._validate import as_array, finite, hw_shape, positive
from pushwiper.errors import InvalidInputError, InvalidTypeError, SurfaceMissError


@runtime_checkable
class Surface(Protocol):
    """What ASPI needs from a surface (base frame, metres)."""

    def ray_intersect(
        self, origins: np.ndarray, direction: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) origins, (3,) direction -> (N, 3) first visible hits, (N, 3) unit normals."""
        ...

    def surface_coords(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) points on the surface -> (N, 2) intrinsic (u, v) [m]."""
        ...


# ---------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------
def _unit(v: object, name: str) -> np.ndarray:
    a = as_array(v, name, shape=(3,))
    n = float(np.linalg.norm(a))
    if n < 1e-9:
        raise InvalidInputError(f"{name} must be a non-zero 3-vector, got {a}")
    return a / n


def _perp_unit(v: np.ndarray, axis: np.ndarray, name: str) -> np.ndarray:
    """Unit component of ``v`` perpendicular to unit ``axis`` (error if ``v`` is parallel)."""
    p = v - np.dot(v, axis) * axis
    n = float(np.linalg.norm(p))
    if n < 1e-6:
        raise InvalidInputError(f"{name} must not be parallel to the axis/normal, got {v}")
    return p / n


def _default_perp(axis: np.ndarray, preferred: np.ndarray) -> np.ndarray:
    """``preferred`` made perpendicular to ``axis``; falls back to base x, then base y."""
    for cand in (preferred, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        p = cand - np.dot(cand, axis) * axis
        n = float(np.linalg.norm(p))
        if n > 1e-6:
            return p / n
    raise AssertionError("unreachable: two orthogonal candidates cannot both be parallel")


def _rays(origins: object, direction: object) -> tuple[np.ndarray, np.ndarray]:
    o = as_array(origins, "origins", shape=(None, 3))
    d = _unit(direction, "direction")
    return o, d


def _miss(mask: np.ndarray, origins: np.ndarray, d: np.ndarray, surface: str, why: str):
    i = int(np.nonzero(mask)[0][0])
    raise SurfaceMissError(
        f"ray {i} (origin {np.round(origins[i], 4).tolist()}, direction "
        f"{np.round(d, 4).tolist()}) misses the {surface}: {why}"
    )


class _SurfaceBase:
    """Shared conveniences built on ``ray_intersect``."""

    def ray_intersect(
        self, origins: np.ndarray, direction: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - overridden
        raise NotImplementedError

    def project(
        self, x: float | np.ndarray, y: float | np.ndarray, T_base_cap: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Surface point and unit normal below capture-plane point(s) ``(x, y)`` [m].

        The ray starts at ``(x, y, 0)`` in the capture frame and runs along the capture
        z axis.  Scalars give (3,), (3,); arrays of shape (N,) give (N, 3), (N, 3).
        """
        from pushwiper.frames import as_transform

        T = as_transform(T_base_cap, "T_base_cap")
        scalar = np.ndim(x) == 0 and np.ndim(y) == 0
        xs = np.atleast_1d(as_array(x, "x", shape=None))
        ys = np.atleast_1d(as_array(y, "y", shape=None))
        if xs.shape != ys.shape or xs.ndim != 1:
            raise InvalidInputError(
                f"x and y must be scalars or equal 1-D arrays, got {xs.shape}, {ys.shape}"
            )
        origins = T[:3, 3] + np.outer(xs, T[:3, 0]) + np.outer(ys, T[:3, 1])
        p, n = self.ray_intersect(origins, T[:3, 2])
        return (p[0], n[0]) if scalar else (p, n)

    @property
    def is_planar(self) -> bool:
        """True for surfaces whose ray hits need no re-projection (planes)."""
        return False


# ---------------------------------------------------------------------------------------
# plane
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Plane(_SurfaceBase):
    """Infinite plane through ``point`` with unit ``normal`` (out of the material).

    Chart: ``u = (p - point) . u_axis``, ``v = (p - point) . v_axis`` [m] with
    ``u_axis`` defaulting to base x projected into the plane (base y if x is normal to
    it) and ``v_axis = u_axis x normal`` (so ``(u, v, -n)`` is right-handed).  Rays hit
    only the side the normal faces.
    """

    point: np.ndarray
    normal: np.ndarray
    u_axis: np.ndarray | None = None
    v_axis: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        p = as_array(self.point, "point", shape=(3,)).copy()
        n = _unit(self.normal, "normal")
        if self.u_axis is None:
            u = _default_perp(n, np.array([1.0, 0.0, 0.0]))
        else:
            u = _perp_unit(_unit(self.u_axis, "u_axis"), n, "u_axis")
        v = np.cross(u, n)
        for name, a in (("point", p), ("normal", n), ("u_axis", u), ("v_axis", v)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @classmethod
    def facing(cls, T_base_cap: np.ndarray, distance_m: float) -> Plane:
        """The plane ``distance_m`` in front of the capture pose, facing the camera.

        Normal = -capture z; chart (u, v) = capture (x, y) (origin on the optical axis).
        """
        from pushwiper.frames import as_transform

        T = as_transform(T_base_cap, "T_base_cap")
        d = positive(distance_m, "distance_m")
        return cls(T[:3, 3] + d * T[:3, 2], -T[:3, 2], T[:3, 0])

    @classmethod
    def table(cls, height_m: float = 0.0) -> Plane:
        """The horizontal plane z = ``height_m`` of the base, normal +z, (u, v) = (x, -y)."""
        h = finite(height_m, "height_m")
        return cls(np.array([0.0, 0.0, h]), np.array([0.0, 0.0, 1.0]))

    @property
    def is_planar(self) -> bool:
        return True

    def ray_intersect(
        self, origins: np.ndarray, direction: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        o, d = _rays(origins, direction)
        dn = float(np.dot(d, self.normal))
        if dn > -1e-9:
            raise SurfaceMissError(
                f"direction {np.round(d, 4).tolist()} does not point at the plane's visible "
                f"side (direction . normal = {dn:.3g} must be < 0)"
            )
        t = ((self.point - o) @ self.normal) / dn
        if o.shape[0] and np.any(t < 0):
            _miss(t < 0, o, d, "plane", "the plane lies behind the ray origin")
        pts = o + t[:, None] * d
        # remove the rounding residue along the normal so points lie on the plane exactly
        pts -= ((pts - self.point) @ self.normal)[:, None] * self.normal
        return pts, np.broadcast_to(self.normal, pts.shape).copy()

    def normals(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) unit normals at (N, 3) points."""
        p = as_array(points, "points", shape=(None, 3))
        return np.broadcast_to(self.normal, p.shape).copy()

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed distance [m] along the normal (> 0 outside the material)."""
        p = as_array(points, "points", shape=(None, 3))
        return (p - self.point) @ self.normal

    def surface_coords(self, points: np.ndarray) -> np.ndarray:
        p = as_array(points, "points", shape=(None, 3)) - self.point
        return np.column_stack((p @ self.u_axis, p @ self.v_axis))

    def point_at(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) chart coordinates [m] -> (N, 3) points on the plane."""
        uv = as_array(uv, "uv", shape=(None, 2))
        return self.point + np.outer(uv[:, 0], self.u_axis) + np.outer(uv[:, 1], self.v_axis)


def default_surface(T_base_cap: np.ndarray) -> Plane:
    """What ``surface=None`` means: the plane facing the camera through base z = 0.

    ``Plane.facing(T_base_cap, d)`` with ``d`` the distance along the capture z axis from
    the capture origin to the base plane z = 0 (for ``default_capture_pose()`` this is
    the table plane z = 0 itself).  Raises if the capture axis does not look down at
    z = 0; pass an explicit surface then.
    """
    from pushwiper.frames import as_transform

    return _default_surface(as_transform(T_base_cap, "T_base_cap"))


def check_surface(surface: object, name: str = "surface") -> Surface:
    """``surface`` if it has what ASPI calls (``ray_intersect``, ``surface_coords``), else
    InvalidTypeError naming ``name`` (a string such as ``"plane"`` is not a surface)."""
    if not (
        callable(getattr(surface, "ray_intersect", None))
        and callable(getattr(surface, "surface_coords", None))
    ):
        raise InvalidTypeError(
            f"{name} must be a Surface (Plane, Cylinder, Sphere, HeightField or an object "
            f"with ray_intersect and surface_coords), got {type(surface).__name__}"
        )
    return surface  # type: ignore[return-value]


def _default_surface(T: np.ndarray) -> Plane:
    zz, pz = float(T[2, 2]), float(T[2, 3])
    if zz > -1e-6 or pz <= 0.0:
        raise InvalidInputError(
            "surface=None needs a capture pose above base z = 0 whose z axis looks down "
            f"(got camera height {pz:.4f} m, capture z . base z = {zz:.4f}); pass a Surface"
        )
    return Plane(T[:3, 3] + (pz / -zz) * T[:3, 2], -T[:3, 2], T[:3, 0])


# ---------------------------------------------------------------------------------------
# quadrics: cylinder and sphere
# ---------------------------------------------------------------------------------------
def _quadric_hits(
    o: np.ndarray,
    d: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    convex: bool,
    name: str,
) -> np.ndarray:
    """Ray parameters of the visible hit of ``a t^2 + 2 b t + c = 0`` (convex: near root).

    ``c < 0`` means the origin is inside the radius.  Convex surfaces are seen from
    outside (near root, must be >= 0); concave ones from inside the radius (far root).
    """
    disc = b * b - a * c
    miss = disc < 0
    if np.any(miss):
        _miss(miss, o, d, name, "the ray passes beside it")
    sq = np.sqrt(np.maximum(disc, 0.0))
    if convex:
        t = (-b - sq) / a
        inside = c < 0
        if np.any(inside):
            _miss(inside, o, d, name, "the ray starts inside the material")
        behind = t < 0
        if np.any(behind):
            _miss(behind, o, d, name, "the surface lies behind the ray origin")
    else:
        t = (-b + sq) / a
        behind = t < 0
        if np.any(behind):
            _miss(behind, o, d, name, "the surface lies behind the ray origin")
    return t


@dataclass(frozen=True, eq=False)
class Cylinder(_SurfaceBase):
    """Circular cylinder of ``radius`` about the line ``axis_point + s * axis``.

    ``convex=True``: the material is inside (a pipe seen from outside), normals point
    away from the axis.  ``convex=False``: the material is outside the radius (the inside
    of a half-pipe or trough), normals point towards the axis; a ray crossing the whole
    cylinder hits the far wall.

    Chart: ``u`` = axial coordinate ``(p - axis_point) . axis`` [m], ``v`` = arc length
    ``radius * phi`` [m] around the axis, ``phi`` in (-pi, pi] measured from the line
    where the normal is ``up`` (projected perpendicular to the axis; default base +z),
    oriented so ``(dp/du, dp/dv, -n)`` is right-handed.
    """

    axis_point: np.ndarray
    axis: np.ndarray
    radius: float
    convex: bool = True
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    e_ref: np.ndarray = field(init=False)
    e_side: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        c = as_array(self.axis_point, "axis_point", shape=(3,)).copy()
        a = _unit(self.axis, "axis")
        r = positive(self.radius, "radius")
        if not isinstance(self.convex, bool):
            raise InvalidInputError(f"convex must be a bool, got {self.convex!r}")
        up = _unit(self.up, "up")
        n0 = _perp_unit(up, a, "up")  # normal on the reference line
        e_ref = n0 if self.convex else -n0  # axis -> reference line
        e_side = np.cross(a, n0)  # dp/dv at phi = 0 for (u, v, -n) right-handed
        object.__setattr__(self, "radius", r)
        for name, v in (
            ("axis_point", c),
            ("axis", a),
            ("up", up),
            ("e_ref", e_ref),
            ("e_side", e_side),
        ):
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    def _radial(self, p: np.ndarray) -> np.ndarray:
        rel = p - self.axis_point
        return rel - (rel @ self.axis)[:, None] * self.axis

    def normals(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) unit normals at (N, 3) points (radial direction, sign by convexity)."""
        rad = self._radial(as_array(points, "points", shape=(None, 3)))
        nr = np.linalg.norm(rad, axis=1)
        if np.any(nr < 1e-12):
            raise InvalidInputError("points on the cylinder axis have no normal")
        n = rad / nr[:, None]
        return n if self.convex else -n

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed distance [m] along the normal (> 0 outside the material)."""
        nr = np.linalg.norm(self._radial(as_array(points, "points", shape=(None, 3))), axis=1)
        return nr - self.radius if self.convex else self.radius - nr

    def ray_intersect(
        self, origins: np.ndarray, direction: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        o, d = _rays(origins, direction)
        d_perp = d - np.dot(d, self.axis) * self.axis
        a = float(d_perp @ d_perp)
        if a < 1e-12:
            raise SurfaceMissError(
                f"direction {np.round(d, 4).tolist()} is parallel to the cylinder axis"
            )
        rel = self._radial(o)
        b = rel @ d_perp
        c = np.einsum("ij,ij->i", rel, rel) - self.radius**2
        kind = "convex cylinder" if self.convex else "concave cylinder"
        t = _quadric_hits(o, d, np.full(o.shape[0], a), b, c, self.convex, kind)
        pts = o + t[:, None] * d
        n = self.normals(pts)
        # snap radially onto the surface (removes the rounding residue of the root)
        sgn = 1.0 if self.convex else -1.0
        pts = pts - sgn * self.distance(pts)[:, None] * n
        return pts, n

    def surface_coords(self, points: np.ndarray) -> np.ndarray:
        p = as_array(points, "points", shape=(None, 3))
        rel = p - self.axis_point
        u = rel @ self.axis
        phi = np.arctan2(rel @ self.e_side, rel @ self.e_ref)
        return np.column_stack((u, self.radius * phi))

    def point_at(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) chart coordinates [m] -> (N, 3) points on the cylinder."""
        uv = as_array(uv, "uv", shape=(None, 2))
        phi = uv[:, 1] / self.radius
        return (
            self.axis_point
            + np.outer(uv[:, 0], self.axis)
            + self.radius * (np.outer(np.cos(phi), self.e_ref) + np.outer(np.sin(phi), self.e_side))
        )


@dataclass(frozen=True, eq=False)
class Sphere(_SurfaceBase):
    """Sphere of ``radius`` about ``center``; convex (a dome) or concave (a bowl).

    Chart (azimuthal equidistant about the pole ``q0`` where the normal equals ``up``:
    the top of a dome, the bottom of a bowl): ``(u, v) = rho * (cos a, sin a)`` with
    ``rho`` the great-circle distance [m] from ``q0`` and ``a`` the bearing from
    ``e_u`` (``u_dir`` projected into the tangent plane at ``q0``, default base x)
    towards ``e_v = e_u x up``.  Distances from ``q0`` are exact arc lengths; valid for
    ``rho < pi * radius``.
    """

    center: np.ndarray
    radius: float
    convex: bool = True
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    u_dir: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    w0: np.ndarray = field(init=False)
    e_u: np.ndarray = field(init=False)
    e_v: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        c = as_array(self.center, "center", shape=(3,)).copy()
        r = positive(self.radius, "radius")
        if not isinstance(self.convex, bool):
            raise InvalidInputError(f"convex must be a bool, got {self.convex!r}")
        up = _unit(self.up, "up")
        e_u = _default_perp(up, _unit(self.u_dir, "u_dir"))
        e_v = np.cross(e_u, up)
        w0 = up if self.convex else -up  # centre -> pole direction
        object.__setattr__(self, "radius", r)
        for name, v in (("center", c), ("up", up), ("w0", w0.copy()), ("e_u", e_u), ("e_v", e_v)):
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    @property
    def pole(self) -> np.ndarray:
        """(3,) chart origin q0 [m]."""
        return self.center + self.radius * self.w0

    def normals(self, points: np.ndarray) -> np.ndarray:
        rel = as_array(points, "points", shape=(None, 3)) - self.center
        nr = np.linalg.norm(rel, axis=1)
        if np.any(nr < 1e-12):
            raise InvalidInputError("the sphere centre has no normal")
        n = rel / nr[:, None]
        return n if self.convex else -n

    def distance(self, points: np.ndarray) -> np.ndarray:
        nr = np.linalg.norm(as_array(points, "points", shape=(None, 3)) - self.center, axis=1)
        return nr - self.radius if self.convex else self.radius - nr

    def ray_intersect(
        self, origins: np.ndarray, direction: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        o, d = _rays(origins, direction)
        rel = o - self.center
        b = rel @ d
        c = np.einsum("ij,ij->i", rel, rel) - self.radius**2
        kind = "convex sphere" if self.convex else "concave sphere"
        t = _quadric_hits(o, d, np.ones(o.shape[0]), b, c, self.convex, kind)
        pts = o + t[:, None] * d
        rel = pts - self.center
        w = rel / np.linalg.norm(rel, axis=1)[:, None]
        pts = self.center + self.radius * w
        return pts, (w if self.convex else -w)

    def surface_coords(self, points: np.ndarray) -> np.ndarray:
        rel = as_array(points, "points", shape=(None, 3)) - self.center
        w = rel / np.linalg.norm(rel, axis=1)[:, None]
        cz = w @ self.w0
        tu, tv = w @ self.e_u, w @ self.e_v
        st = np.hypot(tu, tv)
        beta = np.arctan2(st, cz)
        scale = np.where(st > 1e-15, self.radius * beta / np.where(st > 1e-15, st, 1.0), 0.0)
        # e_v is defined with ``up``; on a bowl the pole normal is also ``up``
        return np.column_stack((scale * tu, scale * tv))

    def point_at(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) chart coordinates [m] -> (N, 3) points on the sphere (rho < pi r)."""
        uv = as_array(uv, "uv", shape=(None, 2))
        rho = np.hypot(uv[:, 0], uv[:, 1])
        if np.any(rho >= math.pi * self.radius):
            raise InvalidInputError(
                f"uv must lie within pi * radius = {math.pi * self.radius:.4f} m of the pole"
            )
        beta = rho / self.radius
        safe = np.where(rho > 0, rho, 1.0)
        dirs = (np.outer(uv[:, 0], self.e_u) + np.outer(uv[:, 1], self.e_v)) / safe[:, None]
        w = np.outer(np.cos(beta), self.w0) + np.sin(beta)[:, None] * dirs
        return self.center + self.radius * w


# ---------------------------------------------------------------------------------------
# height field
# ---------------------------------------------------------------------------------------
_FLIP_YZ = np.diag([1.0, -1.0, -1.0, 1.0])


def _range(value: object, name: str, axis: str) -> tuple[float, float]:
    """Check a grid extent: two finite values ``(min, max)`` [m] with ``max > min``."""
    lo, hi = as_array(value, name, shape=(2,)).tolist()
    if not hi > lo:
        raise InvalidInputError(
            f"{name} must be increasing ({axis}_min, {axis}_max) [m], got {value!r}"
        )
    return lo, hi


@dataclass(frozen=True, eq=False)
class HeightField(_SurfaceBase):
    """Surface ``z = h(x, y)`` over a rectangle of a grid frame; material below.

    ``heights[i, j]`` is the height [m] at ``x = x_range[0] + j dx``, ``y = y_range[0] +
    i dy`` of the grid frame ``T_base_grid`` (grid -> base; identity = the base frame).
    Heights are bilinear between grid nodes; normals come from the central-difference
    gradients (``np.gradient``), bilinearly interpolated, so they are continuous.

    Rays must come from the +z side of the grid frame.  Vertical rays (along grid -z)
    are answered exactly by one height lookup; oblique rays are marched at half a cell
    and refined by bisection, and the hit is snapped onto the surface (|z - h| ~ 1e-16).

    Chart: ``u`` = arc length along the grid row through the point, from the grid centre
    column; ``v`` = minus the arc length along the grid column, from the centre row (both
    from the bilinear gradients; ``(dp/du, dp/dv, -n)`` is right-handed).  Exact for
    surfaces extruded along one grid axis, approximate where the surface is doubly curved.
    """

    heights: np.ndarray
    x_range: tuple[float, float]
    y_range: tuple[float, float]
    T_base_grid: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        from pushwiper.frames import as_transform

        h = as_array(self.heights, "heights", shape=(None, None)).copy()
        if h.shape[0] < 2 or h.shape[1] < 2:
            raise InvalidInputError(f"heights must be at least 2 x 2, got {h.shape}")
        x0, x1 = _range(self.x_range, "x_range", "x")
        y0, y1 = _range(self.y_range, "y_range", "y")
        T = as_transform(self.T_base_grid, "T_base_grid").copy()
        dx, dy = (x1 - x0) / (h.shape[1] - 1), (y1 - y0) / (h.shape[0] - 1)
        gy, gx = np.gradient(h, dy, dx)
        # chart tables: arc length along rows (u) and columns (v) from the centre lines
        sx = np.sqrt(1.0 + gx * gx)
        sy = np.sqrt(1.0 + gy * gy)
        Ux = np.concatenate(
            (np.zeros((h.shape[0], 1)), np.cumsum(0.5 * (sx[:, 1:] + sx[:, :-1]) * dx, axis=1)),
            axis=1,
        )
        Vy = np.concatenate(
            (np.zeros((1, h.shape[1])), np.cumsum(0.5 * (sy[1:] + sy[:-1]) * dy, axis=0)), axis=0
        )
        jc, ic = (h.shape[1] - 1) / 2.0, (h.shape[0] - 1) / 2.0
        j0, i0 = math.floor(jc), math.floor(ic)
        j1, i1 = min(j0 + 1, h.shape[1] - 1), min(i0 + 1, h.shape[0] - 1)
        U = Ux - (Ux[:, j0] + (jc - j0) * (Ux[:, j1] - Ux[:, j0]))[:, None]
        V = -(Vy - (Vy[i0] + (ic - i0) * (Vy[i1] - Vy[i0]))[None, :])
        object.__setattr__(self, "x_range", (x0, x1))
        object.__setattr__(self, "y_range", (y0, y1))
        for name, a in (("heights", h), ("T_base_grid", T)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "_dx", dx)
        object.__setattr__(self, "_dy", dy)
        object.__setattr__(self, "_tables", np.stack((h, gx, gy, U, V)))  # (5, H, W)
        object.__setattr__(self, "_hmin", float(h.min()))
        object.__setattr__(self, "_hmax", float(h.max()))

    # -- constructors ----------------------------------------------------------------
    @classmethod
    def from_function(
        cls,
        fn,
        x_range: tuple[float, float],
        y_range: tuple[float, float],
        shape: tuple[int, int] = (101, 101),
        T_base_grid: np.ndarray | None = None,
    ) -> HeightField:
        """Sample ``fn(x, y) -> z`` (vectorised, grid frame, metres) on a (rows, cols) grid."""
        x_range = _range(x_range, "x_range", "x")
        y_range = _range(y_range, "y_range", "y")
        ny, nx = hw_shape(shape, "shape")
        if min(ny, nx) < 2:
            raise InvalidInputError(f"shape must be at least (2, 2) grid points, got {shape!r}")
        xs = np.linspace(x_range[0], x_range[1], nx)
        ys = np.linspace(y_range[0], y_range[1], ny)
        X, Y = np.meshgrid(xs, ys)
        Tg = np.eye(4) if T_base_grid is None else T_base_grid
        return cls(np.asarray(fn(X, Y), dtype=float), x_range, y_range, Tg)

    @classmethod
    def from_depth(
        cls,
        depth_m: np.ndarray,
        frame,
        T_base_cap: np.ndarray,
        *,
        projection: str = "orthographic",
        working_distance_m: float | None = None,
    ) -> HeightField:
        """Height field from a depth image seen from the capture pose.

        Args:
            depth_m: (H, W) distance [m] along the capture z axis for every pixel of
                ``frame`` (finite and > 0; fill holes before).
            frame: the :class:`~pushwiper.frames.CaptureFrame` of the image.
            T_base_cap: (4, 4) capture pose.
            projection: ``"orthographic"`` (pixel (u, v) sees capture (x, y) = frame
                mapping at any depth) or ``"pinhole"`` (a ray through the pixel; the
                frame's metres per pixel hold at ``working_distance_m``).

        The grid frame is the capture frame with y and z flipped (so grid z points back
        at the camera and height = -depth); for ``default_capture_pose()`` its axes are
        the base axes and its origin is the camera.  A pinhole image is resampled onto
        the regular grid of the frame's footprint at the working distance (fixed-point
        iteration per node).
        """
        from pushwiper.frames import CaptureFrame, as_transform

        if not isinstance(frame, CaptureFrame):
            raise InvalidInputError(f"frame must be a CaptureFrame, got {type(frame).__name__}")
        D = as_array(depth_m, "depth_m", shape=frame.image_shape)
        if np.any(D <= 0):
            raise InvalidInputError("depth_m must be > 0 everywhere (fill holes first)")
        T = as_transform(T_base_cap, "T_base_cap")
        H, W = frame.image_shape
        xs = (np.arange(W) - frame.cx) * frame.sx
        ys_cap = (np.arange(H) - frame.cy) * frame.sy
        if projection == "orthographic":
            Z = D
        elif projection == "pinhole":
            wd = positive(
                working_distance_m if working_distance_m is not None else float("nan"),
                "working_distance_m",
            )
            Z = _pinhole_resample(D, frame, wd)
        else:
            raise InvalidInputError(
                f"projection must be 'orthographic' or 'pinhole', got {projection!r}"
            )
        heights = -Z[::-1, :]  # grid y = -capture y: flip rows so y ascends
        y_grid = -ys_cap[::-1]
        return cls(heights, (xs[0], xs[-1]), (y_grid[0], y_grid[-1]), T @ _FLIP_YZ)

    # -- evaluation ------------------------------------------------------------------
    def _inside(self, x: np.ndarray, y: np.ndarray, tol: float = 1e-12) -> np.ndarray:
        x0, x1 = self.x_range
        y0, y1 = self.y_range
        return (x >= x0 - tol) & (x <= x1 + tol) & (y >= y0 - tol) & (y <= y1 + tol)

    def _interp(self, x: np.ndarray, y: np.ndarray, which: slice | int) -> np.ndarray:
        """Bilinear interpolation of table(s) at grid-frame (x, y) (clamped to the grid)."""
        tab = self._tables[which]
        Hn, Wn = self.heights.shape
        fx = np.clip((x - self.x_range[0]) / self._dx, 0.0, Wn - 1.0)
        fy = np.clip((y - self.y_range[0]) / self._dy, 0.0, Hn - 1.0)
        j = np.minimum(fx.astype(np.intp), Wn - 2)
        i = np.minimum(fy.astype(np.intp), Hn - 2)
        a, b = fx - j, fy - i
        t00, t01 = tab[..., i, j], tab[..., i, j + 1]
        t10, t11 = tab[..., i + 1, j], tab[..., i + 1, j + 1]
        return (1 - b) * ((1 - a) * t00 + a * t01) + b * ((1 - a) * t10 + a * t11)

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        """(N,) bilinear heights [m] at (N, 2) grid-frame points (must be inside the grid)."""
        xy = as_array(xy, "xy", shape=(None, 2))
        out = ~self._inside(xy[:, 0], xy[:, 1])
        if np.any(out):
            i = int(np.nonzero(out)[0][0])
            raise SurfaceMissError(f"xy[{i}] = {xy[i].tolist()} lies outside the height field")
        return self._interp(xy[:, 0], xy[:, 1], 0)

    def _to_grid(self, p: np.ndarray) -> np.ndarray:
        return (p - self.T_base_grid[:3, 3]) @ self.T_base_grid[:3, :3]

    def _normals_grid(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        g = self._interp(x, y, slice(1, 3))  # (2, N): dh/dx, dh/dy
        n = np.column_stack((-g[0], -g[1], np.ones_like(x)))
        return n / np.linalg.norm(n, axis=1)[:, None]

    def normals(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) unit normals (base frame) at the grid (x, y) of (N, 3) base points."""
        g = self._to_grid(as_array(points, "points", shape=(None, 3)))
        return self._normals_grid(g[:, 0], g[:, 1]) @ self.T_base_grid[:3, :3].T

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(N,) height of the points above the surface along grid z [m] (> 0 outside)."""
        g = self._to_grid(as_array(points, "points", shape=(None, 3)))
        return g[:, 2] - self._interp(g[:, 0], g[:, 1], 0)

    def ray_intersect(
        self, origins: np.ndarray, direction: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        o_b, d_b = _rays(origins, direction)
        R = self.T_base_grid[:3, :3]
        o = self._to_grid(o_b)
        d = d_b @ R
        if d[2] > -1e-6:
            raise SurfaceMissError(
                f"direction {np.round(d_b, 4).tolist()} does not look down onto the height "
                "field (it must have a negative grid-z component)"
            )
        n_rays = o.shape[0]
        if abs(d[0]) < 1e-15 and abs(d[1]) < 1e-15:
            x, y = o[:, 0], o[:, 1]
            out = ~self._inside(x, y)
            if np.any(out):
                _miss(out, o_b, d_b, "height field", "it passes beside the grid")
            z = self._interp(x, y, 0)
            if np.any(z > o[:, 2]):
                _miss(z > o[:, 2], o_b, d_b, "height field", "the ray starts inside the material")
            pts = np.column_stack((x, y, z))
        else:
            pts = self._march(o, d, o_b, d_b)
        n = self._normals_grid(pts[:, 0], pts[:, 1])
        pts_b = pts @ R.T + self.T_base_grid[:3, 3]
        return pts_b, (n @ R.T if n_rays else n)

    def _march(self, o: np.ndarray, d: np.ndarray, o_b: np.ndarray, d_b: np.ndarray) -> np.ndarray:
        def f(t: np.ndarray) -> np.ndarray:  # > 0 above the surface or off the grid
            x, y = o[:, :1] + t * d[0], o[:, 1:2] + t * d[1]
            val = o[:, 2:3] + t * d[2] - self._interp(x, y, 0)
            return np.where(self._inside(x, y), val, np.inf)

        t0 = np.maximum((self._hmax - o[:, 2]) / d[2], 0.0)
        t1 = (self._hmin - o[:, 2]) / d[2]
        if np.any(t1 < 0):
            _miss(t1 < 0, o_b, d_b, "height field", "the surface lies behind the ray origin")
        span = float(np.max(t1 - t0)) + 1e-12
        step_t = 0.5 * min(self._dx, self._dy) / max(math.hypot(d[0], d[1]), 1e-12)
        n_steps = int(min(max(math.ceil(span / step_t), 1), 20000)) + 1
        frac = np.linspace(0.0, 1.0, n_steps)[None, :]
        tt = t0[:, None] + frac * (t1 - t0)[:, None] * (1 + 1e-9)
        fv = f(tt)
        if np.any(fv[:, 0] < 0):
            _miss(fv[:, 0] < 0, o_b, d_b, "height field", "the ray starts inside the material")
        below = fv <= 0
        hit = below.any(axis=1)
        if not np.all(hit):
            _miss(~hit, o_b, d_b, "height field", "it passes beside the grid")
        k = np.argmax(below, axis=1)
        rows = np.arange(o.shape[0])
        lo, hi = tt[rows, np.maximum(k - 1, 0)], tt[rows, k]
        for _ in range(48):
            mid = 0.5 * (lo + hi)
            fm = f(mid[:, None])[:, 0]
            up = fm > 0
            lo = np.where(up, mid, lo)
            hi = np.where(up, hi, mid)
            if float(np.max(hi - lo)) < 1e-13:
                break
        t = hi
        x, y = o[:, 0] + t * d[0], o[:, 1] + t * d[1]
        return np.column_stack((x, y, self._interp(x, y, 0)))

    def surface_coords(self, points: np.ndarray) -> np.ndarray:
        g = self._to_grid(as_array(points, "points", shape=(None, 3)))
        out = ~self._inside(g[:, 0], g[:, 1], tol=1e-9)
        if np.any(out):
            i = int(np.nonzero(out)[0][0])
            raise SurfaceMissError(f"points[{i}] lies outside the height field")
        uv = self._interp(g[:, 0], g[:, 1], slice(3, 5))
        return uv.T.copy()

    def point_at_xy(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) grid-frame (x, y) [m] -> (N, 3) base-frame surface points."""
        xy = as_array(xy, "xy", shape=(None, 2))
        z = self.height_at(xy)
        return np.column_stack((xy, z)) @ self.T_base_grid[:3, :3].T + self.T_base_grid[:3, 3]


def _pinhole_resample(D: np.ndarray, frame, wd: float, iters: int = 30) -> np.ndarray:
    """Depth Z on the regular grid of capture (x, y) at the working distance.

    A pinhole pixel (u, v) with depth Z sees capture x = (u - cx) sx Z / wd.  For every
    grid node (x, y) solve Z = D(u(Z), v(Z)) by fixed-point iteration (bilinear D).
    """
    H, W = D.shape
    X, Y = np.meshgrid((np.arange(W) - frame.cx) * frame.sx, (np.arange(H) - frame.cy) * frame.sy)
    Z = np.full(D.shape, float(np.median(D)))
    for _ in range(iters):
        u = np.clip(X * wd / (Z * frame.sx) + frame.cx, 0.0, W - 1.0)
        v = np.clip(Y * wd / (Z * frame.sy) + frame.cy, 0.0, H - 1.0)
        j = np.minimum(u.astype(np.intp), W - 2)
        i = np.minimum(v.astype(np.intp), H - 2)
        a, b = u - j, v - i
        Zn = (1 - b) * ((1 - a) * D[i, j] + a * D[i, j + 1]) + b * (
            (1 - a) * D[i + 1, j] + a * D[i + 1, j + 1]
        )
        if float(np.max(np.abs(Zn - Z))) < 1e-12:
            return Zn
        Z = Zn
    if float(np.max(np.abs(Zn - Z))) > 1e-9:
        raise InvalidInputError(
            "depth_m: pinhole resampling did not converge (depth too steep for the view)"
        )
    return Zn


__all__ = ["Cylinder", "HeightField", "Plane", "Sphere", "Surface", "default_surface"]
