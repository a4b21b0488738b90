"""Surface geometry against analytic truth (ray hits, normals, charts), property-based."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pushwiper.errors import InvalidInputError, SurfaceMissError
from pushwiper.frames import CaptureFrame, default_capture_pose
from pushwiper.surfaces import Cylinder, HeightField, Plane, Sphere, Surface, default_surface

T_CAP = default_capture_pose()
DOWN = np.array([0.0, 0.0, -1.0])

coord = st.floats(-0.1, 0.1)
tilt = st.floats(-0.25, 0.25)


def _dir(ax: float, ay: float) -> np.ndarray:
    d = np.array([math.tan(ax), math.tan(ay), -1.0])
    return d / np.linalg.norm(d)


def _cross_ray(p: np.ndarray, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.cross(p - o, d), axis=1)


SURFACES = {
    "plane": Plane(np.array([0.4, 0.0, 0.02]), np.array([0.1, -0.2, 1.0])),
    "cyl_convex": Cylinder(np.array([0.45, 0.0, -0.4]), np.array([1.0, 0.2, 0.0]), 0.45),
    "cyl_concave": Cylinder(np.array([0.45, 0.0, 0.3]), np.array([0.1, 1.0, 0.0]), 0.3, False),
    "sph_convex": Sphere(np.array([0.45, 0.0, -0.5]), 0.55),
    "sph_concave": Sphere(np.array([0.45, 0.0, 0.35]), 0.4, convex=False),
    "heightfield": HeightField.from_function(
        lambda x, y: 0.02 * np.sin(6 * x) * np.cos(4 * y), (0.1, 0.8), (-0.3, 0.3), (121, 121)
    ),
}


@pytest.mark.parametrize("name", list(SURFACES))
def test_protocol(name):
    assert isinstance(SURFACES[name], Surface)


# -- ray hits: on the surface, on the ray, facing the ray ------------------------------------
@pytest.mark.parametrize("name", list(SURFACES))
@given(x=coord, y=coord, ax=tilt, ay=tilt)
def test_ray_hit_on_surface_and_ray(name, x, y, ax, ay):
    surf = SURFACES[name]
    o = np.array([[0.45 + x, y, 0.45]])
    d = _dir(ax, ay)
    p, n = surf.ray_intersect(o, d)
    assert abs(surf.distance(p)[0]) < 1e-9
    assert _cross_ray(p, o, d)[0] < 1e-9
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(n, surf.normals(p), atol=1e-9)
    assert float(n[0] @ d) < 0  # the visible side faces the ray


@given(x=coord, y=coord, ax=tilt, ay=tilt)
def test_quadric_normals_are_radial(x, y, ax, ay):
    o = np.array([[0.45 + x, y, 0.45]])
    d = _dir(ax, ay)
    for s, sign in ((SURFACES["sph_convex"], 1.0), (SURFACES["sph_concave"], -1.0)):
        p, n = s.ray_intersect(o, d)
        assert abs(np.linalg.norm(p[0] - s.center) - s.radius) < 1e-12
        np.testing.assert_allclose(n[0], sign * (p[0] - s.center) / s.radius, atol=1e-12)
    c = SURFACES["cyl_convex"]
    p, n = c.ray_intersect(o, d)
    rel = p[0] - c.axis_point
    rad = rel - (rel @ c.axis) * c.axis
    assert abs(np.linalg.norm(rad) - c.radius) < 1e-12
    np.testing.assert_allclose(n[0], rad / c.radius, atol=1e-12)


@given(x=coord, y=coord, ax=tilt, ay=tilt)
def test_hit_is_first_visible_crossing_brute_force(x, y, ax, ay):
    """Sampling the ray: a convex surface is not crossed earlier; a concave hit is the exit."""
    o = np.array([0.45 + x, y, 0.45])
    d = _dir(ax, ay)
    for key in ("sph_convex", "cyl_convex", "heightfield"):
        s = SURFACES[key]
        p, _ = s.ray_intersect(o[None], d)
        t_hit = float((p[0] - o) @ d)
        ts = np.linspace(0.0, t_hit - 1e-6, 400)
        assert np.all(s.distance(o + ts[:, None] * d) > 0)
    s = SURFACES["sph_concave"]
    p, _ = s.ray_intersect(o[None], d)
    t_hit = float((p[0] - o) @ d)
    assert np.linalg.norm(o + (t_hit + 1e-4) * d - s.center) > s.radius


# -- charts ------------------------------------------------------------------------------------
CHARTED = ["plane", "cyl_convex", "cyl_concave", "sph_convex", "sph_concave"]


@pytest.mark.parametrize("name", CHARTED)
@given(u=st.floats(-0.2, 0.2), v=st.floats(-0.2, 0.2))
def test_chart_round_trip(name, u, v):
    s = SURFACES[name]
    p = s.point_at(np.array([[u, v]]))
    assert abs(s.distance(p)[0]) < 1e-12
    np.testing.assert_allclose(s.surface_coords(p), [[u, v]], atol=1e-12)


@pytest.mark.parametrize("name", [*CHARTED, "heightfield"])
@given(x=coord, y=coord)
def test_chart_orientation_uv_minus_n_right_handed(name, x, y):
    s = SURFACES[name]
    p, n = s.ray_intersect(np.array([[0.45 + x, y, 0.45]]), DOWN)
    # finite differences of the chart along two tangent directions
    t1 = np.cross(n[0], [0.3, 1.0, 0.1])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n[0], t1)
    h = 1e-5
    pa, _ = s.ray_intersect(p + h * t1 + 0.1 * n, -n[0])
    pb, _ = s.ray_intersect(p + h * t2 + 0.1 * n, -n[0])
    J = (
        np.column_stack(
            (
                (s.surface_coords(pa) - s.surface_coords(p))[0],
                (s.surface_coords(pb) - s.surface_coords(p))[0],
            )
        )
        / h
    )  # d(u, v)/d(t1, t2)
    # (t1, t2, n) is right-handed; (du, dv, -n) right-handed <=> det(J) < 0
    assert np.linalg.det(J) < 0


@given(u=st.floats(-0.2, 0.2), v=st.floats(-0.3, 0.3))
def test_cylinder_chart_is_an_isometry(u, v):
    """The cylinder is developable: unit-speed, orthogonal coordinate lines."""
    for s in (SURFACES["cyl_convex"], SURFACES["cyl_concave"]):
        h = 1e-6
        p = s.point_at(np.array([[u, v], [u + h, v], [u, v + h]]))
        du, dv = (p[1] - p[0]) / h, (p[2] - p[0]) / h
        assert np.linalg.norm(du) == pytest.approx(1.0, abs=1e-6)
        assert np.linalg.norm(dv) == pytest.approx(1.0, abs=1e-6)
        assert abs(du @ dv) < 1e-6


@given(x=coord, y=coord)
def test_sphere_chart_radius_is_great_circle_distance(x, y):
    for s in (SURFACES["sph_convex"], SURFACES["sph_concave"]):
        p, _ = s.ray_intersect(np.array([[0.45 + x, y, 0.45]]), DOWN)
        a, b = p[0] - s.center, s.pole - s.center
        ang = math.atan2(np.linalg.norm(np.cross(a, b)), a @ b)
        assert np.linalg.norm(s.surface_coords(p)[0]) == pytest.approx(s.radius * ang, abs=1e-12)


def test_facing_plane_chart_is_capture_xy():
    plane = Plane.facing(T_CAP, 0.45)
    xy = np.array([[0.1, -0.05], [-0.2, 0.13]])
    p, n = plane.project(xy[:, 0], xy[:, 1], T_CAP)
    np.testing.assert_allclose(plane.surface_coords(p), xy, atol=1e-15)
    np.testing.assert_allclose(n, np.tile([0, 0, 1.0], (2, 1)))
    assert default_surface(T_CAP).surface_coords(p) == pytest.approx(xy)


def test_project_scalar_and_array():
    s = SURFACES["sph_convex"]
    p, n = s.project(0.0, 0.0, T_CAP)
    assert p.shape == (3,) and n.shape == (3,)
    np.testing.assert_allclose(p, [0.45, 0.0, 0.05], atol=1e-12)  # top of the dome
    P, _ = s.project(np.array([0.0, 0.1]), np.array([0.0, 0.0]), T_CAP)
    assert P.shape == (2, 3)


# -- height field -------------------------------------------------------------------------------
@given(ax=tilt, ay=tilt, x=coord, y=coord)
def test_heightfield_of_a_plane_is_exact(ax, ay, x, y):
    """Bilinear interpolation is exact for a linear height: compare with the analytic plane."""
    a, b, c = 0.2, -0.1, 0.03
    hf = HeightField.from_function(lambda X, Y: a * X + b * Y + c, (0.0, 0.9), (-0.4, 0.4), (9, 7))
    plane = Plane(np.array([0.0, 0.0, c]), np.array([-a, -b, 1.0]))
    o = np.array([[0.45 + x, y, 0.45]])
    d = _dir(ax, ay)
    p1, n1 = hf.ray_intersect(o, d)
    p2, n2 = plane.ray_intersect(o, d)
    np.testing.assert_allclose(p1, p2, atol=1e-11)
    np.testing.assert_allclose(n1, n2, atol=1e-12)


def test_heightfield_of_a_cylinder_converges():
    r = 0.3
    hf = HeightField.from_function(
        lambda X, Y: np.sqrt(r * r - (X - 0.45) ** 2) - r, (0.2, 0.7), (-0.2, 0.2), (41, 201)
    )
    cyl = Cylinder(np.array([0.45, 0.0, -r]), np.array([0.0, 1.0, 0.0]), r)
    o = np.column_stack((np.linspace(0.3, 0.5, 7), np.linspace(-0.1, 0.1, 7), np.full(7, 0.45)))
    d = _dir(0.2, -0.1)
    p1, n1 = hf.ray_intersect(o, d)
    p2, n2 = cyl.ray_intersect(o, d)
    # bilinear height error <= h^2/8 max|z''| (h = 2.5 mm, |z''| <= 5.2 /m for |x| <= 0.15),
    # turned into a position error along the ray by 1 / |d . n| (<= 1.3 here)
    assert np.abs(p1 - p2).max() < 0.0025**2 / 8 * 5.2 * 1.3
    assert np.abs(n1 - n2).max() < 1e-4
    # chart: u is the arc length around the axis (exact up to quadrature), v = -y
    uv = hf.surface_coords(p2)
    phi = np.arctan2(p2[:, 0] - 0.45, p2[:, 2] + r)
    np.testing.assert_allclose(uv[:, 0], r * phi, atol=2e-5)
    np.testing.assert_allclose(uv[:, 1], -p2[:, 1], atol=1e-12)


def test_heightfield_from_orthographic_depth_of_table():
    frame = CaptureFrame.orthographic((48, 64), (0.5, 0.4))
    depth = np.full(frame.image_shape, 0.45)
    depth[10:20, 30:40] = 0.40  # a 5 cm block
    hf = HeightField.from_depth(depth, frame, T_CAP)
    # grid axes = base axes, origin at the camera
    np.testing.assert_allclose(hf.T_base_grid[:3, :3], np.eye(3), atol=1e-15)
    np.testing.assert_allclose(hf.T_base_grid[:3, 3], T_CAP[:3, 3], atol=1e-15)
    # pixel (u, v) -> capture (x, y) -> base (0.45 + x, -y); height = 0.45 - depth
    u, v = 35, 15
    x, y = (u - frame.cx) * frame.sx, (v - frame.cy) * frame.sy
    p, _ = hf.project(x, y, T_CAP)
    np.testing.assert_allclose(p, [0.45 + x, -y, 0.05], atol=1e-12)
    p0, _ = hf.project(0.2, -0.15, T_CAP)
    assert abs(p0[2]) < 1e-12
    # chart (u, v) ~ capture (x, y) on the flat part
    np.testing.assert_allclose(hf.surface_coords(p0[None])[0], [0.2, -0.15], atol=1e-9)


def test_heightfield_from_pinhole_depth_of_tilted_plane():
    wd, f = 0.45, 400.0
    H, W = 60, 80
    frame = CaptureFrame.pinhole((H, W), f, f, (W - 1) / 2, (H - 1) / 2, wd)
    # plane in the capture frame: z = wd + 0.2 x  ->  depth along pixel ray (X=x_n Z)
    u = np.tile(np.arange(W, dtype=float), (H, 1))
    xn = (u - frame.cx) / f
    depth = wd / (1.0 - 0.2 * xn)
    hf = HeightField.from_depth(depth, frame, T_CAP, projection="pinhole", working_distance_m=wd)
    xs = np.linspace(-0.03, 0.03, 5)
    p, _ = hf.project(xs, np.zeros(5), T_CAP)
    # capture point (x, 0, wd + 0.2 x) -> base z = 0.45 - depth
    # exact up to the bilinear interpolation of depth (1/(1 - 0.2 x_n) is not linear in u)
    np.testing.assert_allclose(p[:, 2], 0.45 - (wd + 0.2 * xs), atol=1e-7)


def test_heightfield_errors():
    hf = SURFACES["heightfield"]
    with pytest.raises(SurfaceMissError, match="ray 1"):
        hf.ray_intersect(np.array([[0.45, 0.0, 0.45], [2.0, 0.0, 0.45]]), DOWN)
    with pytest.raises(SurfaceMissError, match="look down"):
        hf.ray_intersect(np.array([[0.45, 0.0, 0.45]]), np.array([0.0, 0.0, 1.0]))
    with pytest.raises(SurfaceMissError, match="inside the material"):
        hf.ray_intersect(np.array([[0.45, 0.0, -0.1]]), DOWN)
    with pytest.raises(SurfaceMissError, match="beside"):  # oblique, leaves the grid
        hf.ray_intersect(np.array([[0.75, 0.0, 0.45]]), _dir(0.3, 0.0))
    with pytest.raises(InvalidInputError, match="heights"):
        HeightField(np.zeros((1, 5)), (0, 1), (0, 1))
    with pytest.raises(InvalidInputError, match="x_range"):
        HeightField(np.zeros((3, 3)), (1, 0), (0, 1))
    with pytest.raises(InvalidInputError, match="depth_m"):
        HeightField.from_depth(np.zeros((48, 64)), CaptureFrame.orthographic((48, 64)), T_CAP)


# -- misses and validation ------------------------------------------------------------------------
def test_misses_name_the_first_missing_ray():
    s = SURFACES["sph_convex"]
    o = np.array([[0.45, 0.0, 0.45], [0.45, 0.1, 0.45], [1.6, 0.0, 0.45]])
    with pytest.raises(SurfaceMissError, match=r"ray 2 .*beside"):
        s.ray_intersect(o, DOWN)
    with pytest.raises(SurfaceMissError, match="inside the material"):
        s.ray_intersect(np.array([[0.45, 0.0, -0.3]]), DOWN)
    with pytest.raises(SurfaceMissError, match="behind"):
        s.ray_intersect(np.array([[0.45, 0.0, -1.2]]), DOWN)
    with pytest.raises(SurfaceMissError, match="parallel"):
        SURFACES["cyl_convex"].ray_intersect(o, np.array([1.0, 0.2, 0.0]))
    with pytest.raises(SurfaceMissError, match="visible"):
        SURFACES["plane"].ray_intersect(o, -DOWN)


def test_validation():
    with pytest.raises(InvalidInputError, match="radius"):
        Sphere(np.zeros(3), -1.0)
    with pytest.raises(InvalidInputError, match="axis"):
        Cylinder(np.zeros(3), np.zeros(3), 0.1)
    with pytest.raises(InvalidInputError, match="up"):
        Cylinder(np.zeros(3), np.array([0, 0, 1.0]), 0.1, up=np.array([0, 0, 1.0]))
    with pytest.raises(InvalidInputError, match="normal"):
        Plane(np.zeros(3), np.zeros(3))
    with pytest.raises(InvalidInputError, match="origins"):
        SURFACES["plane"].ray_intersect(np.zeros((3, 2)), DOWN)
    with pytest.raises(InvalidInputError, match="finite"):
        SURFACES["plane"].ray_intersect(np.array([[np.nan, 0, 1.0]]), DOWN)
    with pytest.raises(InvalidInputError, match="convex"):
        Sphere(np.zeros(3), 1.0, convex="yes")
    with pytest.raises(InvalidInputError, match="pi"):
        SURFACES["sph_convex"].point_at(np.array([[2.0, 0.0]]))


@pytest.mark.parametrize("name", list(SURFACES))
@given(
    n=st.integers(1, 5),
    bad=st.sampled_from([np.nan, np.inf, -np.inf]),
    where=st.integers(0, 14),
)
def test_property_non_finite_origins_are_refused(name, n, bad, where):
    o = np.tile([0.45, 0.0, 0.45], (n, 1))
    o.flat[where % o.size] = bad
    with pytest.raises(InvalidInputError, match="origins must be finite"):
        SURFACES[name].ray_intersect(o, DOWN)


@given(r=st.one_of(st.floats(max_value=0.0), st.just(np.nan), st.just(np.inf)))
def test_property_bad_radius_is_refused(r):
    with pytest.raises(InvalidInputError, match="radius"):
        Sphere(np.zeros(3), r)
    with pytest.raises(InvalidInputError, match="radius"):
        Cylinder(np.zeros(3), np.array([1.0, 0, 0]), r)


@pytest.mark.parametrize(
    ("x_range", "y_range", "match"),
    [
        ((0, 1, 2), (0, 1), r"x_range must have shape \(2,\)"),
        ((0, 1), 1.0, r"y_range must have shape \(2,\)"),
        ((0, np.nan), (0, 1), "x_range must be finite"),
        ((0, 1), (0, np.inf), "y_range must be finite"),
        ((1, 1), (0, 1), "x_range must be increasing"),
        ((0, 1), (1, 0), "y_range must be increasing"),
    ],
)
def test_heightfield_ranges_are_two_finite_increasing_values(x_range, y_range, match):
    with pytest.raises(InvalidInputError, match=match):
        HeightField(np.zeros((3, 3)), x_range, y_range)
    with pytest.raises(InvalidInputError, match=match):
        HeightField.from_function(lambda x, y: 0 * x, x_range, y_range, shape=(3, 3))
