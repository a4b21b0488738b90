"""Post-processing primitives: geometry of each motion, coverage of the final wipe, order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pushwiper import postprocess as pp
from pushwiper.aspi import ASPIConfig
from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.frames import CaptureFrame, default_capture_pose
from pushwiper.planar import PlanarPath
from pushwiper.stroke import SPONGE, Stroke
from pushwiper.surfaces import Cylinder, Sphere
from pushwiper.trajectory import PoseTrajectory

T_CAP = default_capture_pose()
FRAME = CaptureFrame.orthographic((96, 120), (0.30, 0.24))  # a small area keeps tests fast
ST = pp.StationConfig()
CFG = ASPIConfig()


def _limits_ok(traj: PoseTrajectory, v_max: float) -> None:
    assert np.all(np.diff(traj.times) > 0)
    assert np.linalg.norm(traj.velocities, axis=1).max() <= v_max * (1 + 1e-9)
    fd = np.linalg.norm(np.diff(traj.positions, axis=0), axis=1) / np.diff(traj.times)
    assert fd.max() <= v_max * (1 + 1e-3)
    q = traj.quaternions
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0)


def test_dab_presses_along_the_normal_on_a_sphere():
    sphere = Sphere(np.array([0.45, 0.0, -0.3]), 0.35)
    prim = pp.dab((0.05, -0.04), T_CAP, sphere, yaw_rad=0.3)
    traj = prim.motion
    site = np.array(prim.params["site_m"])
    n = sphere.normals(site[None])[0]
    assert abs(sphere.distance(site[None])[0]) < 1e-12
    # the whole motion stays on the normal line through the site, tool z = -n
    d = traj.positions - site
    assert np.linalg.norm(np.cross(d, n), axis=1).max() < 1e-12
    np.testing.assert_allclose(traj.tool_z(), np.tile(-n, (len(traj), 1)), atol=1e-12)
    h = d @ n  # height above the surface along the normal
    assert h[0] == pytest.approx(ST.transit_height_m) and h[-1] == pytest.approx(
        ST.transit_height_m
    )
    assert h.min() == pytest.approx(-ST.dab_depth_m)
    # dab_count presses, each held dab_dwell_s at the bottom
    at_bottom = np.isclose(h, -ST.dab_depth_m, atol=1e-12)
    runs = np.diff(np.concatenate(([0], at_bottom.astype(int), [0])))
    starts, ends = np.nonzero(runs == 1)[0], np.nonzero(runs == -1)[0]
    assert len(starts) == ST.dab_count
    for a, b in zip(starts, ends, strict=True):
        assert traj.times[b - 1] - traj.times[a] == pytest.approx(ST.dab_dwell_s, abs=1e-9)
    # contact holds lie on the surface at the site; the trajectory is one of them
    assert len(prim.contact) == ST.dab_count
    np.testing.assert_array_equal(prim.trajectory.positions, prim.contact[0].positions)
    for c in prim.contact:
        np.testing.assert_allclose(c.positions, np.tile(site, (len(c), 1)), atol=1e-15)
        assert c.duration == pytest.approx(ST.dab_dwell_s)
    _limits_ok(traj, ST.transit_speed_mps)
    # the yaw is the action's dtheta about the capture z, projected into the tangent plane
    path = PlanarPath.from_pose_trajectory(traj, T_CAP)
    assert path.yaw[0] == pytest.approx(0.3, abs=0.02)


def test_scrape_crosses_the_edge_with_the_long_axis_along_it():
    prim = pp.scrape()
    traj = prim.trajectory
    e, top = ST.scraper_edge_dir, ST.scraper_edge_m
    across = np.cross([0.0, 0.0, 1.0], e)
    np.testing.assert_allclose(
        traj.rotation_matrices()[:, :, 0], np.tile(e, (len(traj), 1)), atol=1e-12
    )
    z_press = top[2] - ST.scrape_press_m
    pressed = np.isclose(traj.positions[:, 2], z_press, atol=1e-12)
    side = (traj.positions - top) @ across
    half = SPONGE.width_m / 2 + ST.scrape_overtravel_m
    assert side[pressed].min() == pytest.approx(-half) and side[pressed].max() == pytest.approx(
        half
    )
    # below the edge top the sponge only moves vertically, beside the edge (never onto it)
    below = traj.positions[:, 2] < top[2] - 1e-9
    descending = below & ~pressed
    np.testing.assert_allclose(np.abs(side[descending]), half, atol=1e-12)
    below = pressed
    # scrape_count separate drags, each crossing the edge line from the same side
    runs = np.diff(np.concatenate(([0], below.astype(int), [0])))
    assert np.count_nonzero(runs == 1) == ST.scrape_count
    assert len(prim.contact) == ST.scrape_count
    for c in prim.contact:
        s = (c.positions - top) @ across
        assert s[0] == pytest.approx(-half) and s[-1] == pytest.approx(half)
        np.testing.assert_allclose(c.positions[:, 2], top[2], atol=1e-15)
    _limits_ok(traj, ST.transit_speed_mps)
    assert traj.positions[0, 2] == pytest.approx(top[2] + ST.transit_height_m)


def test_rinse_dips_and_swirls():
    prim = pp.rinse()
    traj = prim.trajectory
    c = ST.rinse_water_surface_m
    low = c[2] - ST.rinse_depth_m
    assert traj.positions[:, 2].min() == pytest.approx(low)
    under = np.isclose(traj.positions[:, 2], low, atol=1e-12)
    r = np.linalg.norm(traj.positions[under, :2] - c[:2], axis=1)
    assert r.max() == pytest.approx(ST.rinse_radius_m, abs=1e-12)
    # the swirl angle winds rinse_circles times
    on_circle = under & np.isclose(
        np.linalg.norm(traj.positions[:, :2] - c[:2], axis=1), ST.rinse_radius_m
    )
    ang = np.unwrap(np.arctan2(*(traj.positions[on_circle, :2] - c[:2]).T[::-1]))
    assert (ang.max() - ang.min()) == pytest.approx(2 * math.pi * ST.rinse_circles, abs=1e-6)
    assert prim.contact == ()
    _limits_ok(traj, ST.transit_speed_mps)


def test_squeeze_presses_on_the_plate():
    prim = pp.squeeze()
    z = prim.trajectory.positions[:, 2]
    plate = ST.squeeze_plate_m
    assert z.min() == pytest.approx(plate[2] - ST.squeeze_depth_m)
    bottoms = np.isclose(z, plate[2] - ST.squeeze_depth_m)
    runs = np.diff(np.concatenate(([0], bottoms.astype(int), [0])))
    assert np.count_nonzero(runs == 1) == ST.squeeze_count
    assert prim.params["force_n"] == ST.squeeze_force_n
    assert len(prim.contact) == ST.squeeze_count
    _limits_ok(prim.trajectory, ST.transit_speed_mps)


def _coverage(path: PlanarPath, bounds, n=(40, 50)) -> tuple[float, np.ndarray]:
    """Fraction of a grid over ``bounds`` covered by the sponge at some path sample, and
    the uncovered grid points."""
    x0, x1, y0, y1 = bounds
    gx, gy = np.meshgrid(
        np.linspace(x0 + 1e-4, x1 - 1e-4, n[1]), np.linspace(y0 + 1e-4, y1 - 1e-4, n[0])
    )
    g = np.column_stack((gx.ravel(), gy.ravel()))
    covered = np.zeros(len(g), bool)
    for (x, y), yaw in zip(path.xy[::3], path.yaw[::3], strict=True):
        c, s = math.cos(yaw), math.sin(yaw)
        d = g - (x, y)
        lx, ly = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
        covered |= (np.abs(lx) <= SPONGE.length_m / 2) & (np.abs(ly) <= SPONGE.width_m / 2)
    return float(covered.mean()), g[~covered]


def test_final_wipe_covers_the_work_area_and_stays_inside():
    prim = pp.final_wipe(T_CAP, FRAME)
    (contact,) = prim.contact
    assert prim.trajectory is contact  # run under the controller like a stroke
    path = PlanarPath.from_pose_trajectory(contact, T_CAP)
    cov, missed = _coverage(path, FRAME.bounds_m)
    assert cov >= 0.99
    # the only misses: the rounded corners' patches at the area's corners
    x0, x1, y0, y1 = FRAME.bounds_m
    corners = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]])
    d = np.linalg.norm(missed[:, None, :] - corners[None], axis=2).min(axis=1)
    assert missed.size == 0 or d.max() < 0.015
    # sponge corners stay inside the work area (1 mm for the spline's ringing at joints)
    x0, x1, y0, y1 = FRAME.bounds_m
    hx, hy = SPONGE.width_m / 2, SPONGE.length_m / 2  # yaw pi/2
    assert path.xy[:, 0].min() - hx >= x0 - 1e-3 and path.xy[:, 0].max() + hx <= x1 + 1e-3
    assert path.xy[:, 1].min() - hy >= y0 - 1e-3 and path.xy[:, 1].max() + hy <= y1 + 1e-3
    assert np.abs(contact.positions[:, 2]).max() < 1e-12  # on the table plane
    _limits_ok(prim.motion, CFG.v_max_mps)
    assert prim.motion.positions[0, 2] == pytest.approx(ST.transit_height_m)
    assert prim.motion.positions[-1, 2] == pytest.approx(ST.transit_height_m)


def test_final_wipe_on_a_concave_cylinder_follows_the_surface():
    trough = Cylinder(np.array([0.45, 0.0, 0.3]), np.array([1.0, 0.0, 0.0]), 0.3, convex=False)
    prim = pp.final_wipe(T_CAP, FRAME, trough)
    (contact,) = prim.contact
    assert np.abs(trough.distance(contact.positions)).max() < 1e-9
    n = trough.normals(contact.positions)
    ang = np.arctan2(
        np.linalg.norm(np.cross(contact.tool_z(), -n), axis=1),
        np.einsum("ij,ij->i", contact.tool_z(), -n),
    )
    assert ang.max() < 1e-9


def test_wipe_path_rows_and_spacing():
    acts = pp.wipe_path((-0.25, 0.25, -0.2, 0.2), overlap=0.2)
    ys, counts = np.unique(acts[:, 1], return_counts=True)
    rows = ys[counts >= 3]
    spacing = np.diff(rows)
    assert np.all(spacing <= SPONGE.length_m * 0.8 + 1e-12)
    assert rows[0] == pytest.approx(-0.2 + SPONGE.length_m / 2)
    assert rows[-1] == pytest.approx(0.2 - SPONGE.length_m / 2)
    steps = np.linalg.norm(np.diff(acts[:, :2], axis=0), axis=1)
    assert steps.max() <= 0.01 + 1e-12 and steps.min() > 0
    with pytest.raises(InvalidInputError, match="too small"):
        pp.wipe_path((0.0, 0.05, 0.0, 0.05))


def _uncovered_pixel_centres(actions: np.ndarray, frame: CaptureFrame) -> np.ndarray:
    """Pixel centres [m] of ``frame`` that no sponge face of the path ever covers (the
    hull of each pair of consecutive faces, as the sponge sweeps between samples)."""
    from shapely import contains_xy

    h, w = frame.image_shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    xy = frame.pixels_to_metres(np.column_stack((u.ravel(), v.ravel())))
    region = Stroke(actions, frame.bounds_m).swept_region().buffer(1e-9)
    return xy[~contains_xy(region, *xy.T)]


@pytest.mark.parametrize("yaw", [math.pi / 2, 0.0, math.pi, -math.pi / 2])
@pytest.mark.parametrize(("overlap", "radius"), [(0.0, 0.015), (0.2, 0.015), (0.1, 0.03)])
def test_wipe_path_misses_only_two_rounded_corners_at_any_axis_yaw(yaw, overlap, radius):
    frame = CaptureFrame.orthographic((240, 300), (0.5, 0.4))
    x0, x1, y0, y1 = frame.bounds_m
    acts = pp.wipe_path(frame.bounds_m, yaw_rad=yaw, overlap=overlap, corner_radius_m=radius)
    missed = _uncovered_pixel_centres(acts, frame)
    corners = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]])
    cheb = np.abs(missed[:, None, :] - corners[None]).max(axis=2)  # (M, 4)
    assert np.all(cheb.min(axis=1) <= radius), "uncovered area away from the corners"
    assert np.count_nonzero((cheb <= radius).any(axis=0)) <= 2


def test_wipe_yaw_must_be_a_multiple_of_half_pi():
    with pytest.raises(InvalidInputError, match="yaw_rad must be a multiple of pi/2"):
        pp.wipe_path(FRAME.bounds_m, yaw_rad=math.pi / 4)
    with pytest.raises(InvalidInputError, match="wipe_yaw_rad must be a multiple of pi/2"):
        pp.StationConfig(wipe_yaw_rad=0.3)
    for yaw in (-math.pi, -math.pi / 2, 0.0, math.pi / 2, math.pi):
        assert pp.StationConfig(wipe_yaw_rad=yaw).wipe_yaw_rad == yaw


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"overlap": -0.5}, "overlap"),
        ({"overlap": 1.0}, "overlap"),
        ({"overlap": math.nan}, "overlap"),
        ({"yaw_rad": math.nan}, "yaw_rad"),
        ({"margin_m": math.nan}, "margin_m"),
        ({"margin_m": -0.05}, "margin_m"),
        ({"bounds_m": (math.nan, 0.25, -0.2, 0.2)}, "bounds_m"),
        ({"bounds_m": (0.25, -0.25, -0.2, 0.2)}, "bounds_m"),
        ({"bounds_m": (0.0, 1.0)}, "bounds_m"),
    ],
)
def test_wipe_path_refuses_bad_input_naming_it(kwargs, argument):
    kw = {"bounds_m": (-0.25, 0.25, -0.2, 0.2), **kwargs}
    with pytest.raises(InvalidInputError, match=argument):
        pp.wipe_path(kw.pop("bounds_m"), **kw)


def test_squeeze_lift_is_a_validated_station_field():
    assert ST.squeeze_lift_m == 0.01
    with pytest.raises(InvalidInputError, match=r"squeeze_lift_m .* transit_height_m"):
        pp.StationConfig(transit_height_m=0.006, dab_lift_m=0.005)  # default lift 0.01
    with pytest.raises(InvalidInputError, match="squeeze_lift_m"):
        pp.StationConfig(squeeze_lift_m=math.nan)
    st = pp.StationConfig(squeeze_lift_m=0.02)
    z = pp.squeeze(stations=st).trajectory.positions[:, 2]
    plate_z = st.squeeze_plate_m[2]
    # between the presses the sponge rises to the lift, not to the transit height
    between = z[np.argmax(z < plate_z) : len(z) - np.argmax(z[::-1] < plate_z)]
    assert between.max() == pytest.approx(plate_z + 0.02)


def test_sequence_is_the_papers_order():
    seq = pp.post_processing_sequence((0.0, 0.0), T_CAP, FRAME)
    assert (
        tuple(p.kind for p in seq)
        == pp.SEQUENCE
        == ("dab", "scrape", "rinse", "squeeze", "final_wipe")
    )
    for p in seq:
        assert p.trajectory.frame == "base" and p.motion.frame == "base"
        # every motion starts and ends at rest at its transit height
        assert np.linalg.norm(p.motion.velocities[[0, -1]], axis=1).max() < 1e-12
        assert p.motion.positions[0, 2] >= ST.transit_height_m - 1e-12
    # uniform signature: station primitives accept (T_base_cap, surface) and ignore them
    np.testing.assert_array_equal(
        pp.scrape(T_CAP, None).trajectory.positions, pp.scrape().trajectory.positions
    )


def test_validation():
    with pytest.raises(InvalidInputError, match="kind"):
        pp.Primitive("mop", pp.rinse().trajectory)
    with pytest.raises(InvalidTypeError, match="trajectory"):
        pp.Primitive("dab", np.zeros((3, 3)))
    with pytest.raises(InvalidInputError, match="scrape_count"):
        pp.StationConfig(scrape_count=0)
    with pytest.raises(InvalidInputError, match="scraper_edge_dir"):
        pp.StationConfig(scraper_edge_dir=np.array([0.0, 0.0, 1.0]))
    with pytest.raises(InvalidInputError, match="dab_lift_m"):
        pp.StationConfig(dab_lift_m=0.2)
    with pytest.raises(InvalidInputError, match="wipe_overlap"):
        pp.StationConfig(wipe_overlap=0.95)
    with pytest.raises(InvalidInputError, match="pile_xy_m"):
        pp.dab((0.0, np.nan), T_CAP)
    with pytest.raises(InvalidTypeError, match="stations"):
        pp.scrape(stations={})
    with pytest.raises(InvalidTypeError, match="frame"):
        pp.final_wipe(T_CAP, (480, 640))
    with pytest.raises(InvalidInputError, match="T_base_cap"):
        pp.rinse(np.eye(3))
