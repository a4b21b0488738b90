"""ASPI (Algorithm 1) against analytic truth: straight strokes, trapezoid timing, limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pushwiper import aspi
from pushwiper.aspi import ASPIConfig, TrapezoidProfile, interpolate, poses_from_actions
from pushwiper.errors import InvalidInputError, InvalidTypeError, SurfaceMissError
from pushwiper.frames import default_capture_pose, transform_from
from pushwiper.planar import PlanarPath
from pushwiper.stroke import Stroke
from pushwiper.surfaces import Cylinder, HeightField, Plane, Sphere, default_surface

T_CAP = default_capture_pose()


def _straight(n: int = 16, length: float = 0.3, angle: float = 0.4, yaw: float = 0.2) -> Stroke:
    s = np.linspace(-length / 2, length / 2, n)
    return Stroke(np.column_stack((s * math.cos(angle), s * math.sin(angle), np.full(n, yaw))))


def _tilted_capture() -> np.ndarray:
    R = Rotation.from_euler("xyz", [math.pi + 0.3, 0.2, 0.5]).as_matrix()
    return transform_from(np.array([0.4, 0.1, 0.5]), R)


# -- surface=None ------------------------------------------------------------------------
def test_default_surface_is_table_plane_for_default_capture_pose():
    plane = default_surface(T_CAP)
    np.testing.assert_allclose(plane.normal, [0, 0, 1], atol=1e-15)
    assert abs(plane.point[2]) < 1e-15
    traj = interpolate(_straight(), T_CAP)
    assert np.abs(traj.positions[:, 2]).max() < 1e-12
    np.testing.assert_allclose(traj.tool_z(), np.tile([0.0, 0.0, -1.0], (len(traj), 1)), atol=1e-12)


def test_default_surface_refuses_camera_looking_up():
    T = transform_from(np.array([0.0, 0.0, 0.5]), np.eye(3))  # capture z = base +z
    with pytest.raises(InvalidInputError, match="looks down"):
        interpolate(_straight(), T)


# -- straight stroke: straight path, exact trapezoid timing ------------------------------
@pytest.mark.parametrize("T_cap", [T_CAP, _tilted_capture()], ids=["down", "tilted"])
@pytest.mark.parametrize("length", [0.3, 0.05, 0.0144])  # cruise, triangular, boundary
def test_straight_stroke_is_straight_with_trapezoid_timing(T_cap, length):
    cfg = ASPIConfig()
    stroke = _straight(length=length)
    traj = interpolate(stroke, T_cap, Plane.facing(T_cap, 0.45), cfg)
    v, a = cfg.v_max_mps, cfg.a_max_mps2
    expected = length / v + v / a if length >= v * v / a else 2.0 * math.sqrt(length / a)
    assert traj.duration == pytest.approx(expected, rel=1e-12, abs=1e-12)
    # every sample on the segment between the first and last waypoint
    p0, p1 = traj.positions[0], traj.positions[-1]
    assert np.linalg.norm(p1 - p0) == pytest.approx(length, rel=1e-9)
    e = (p1 - p0) / np.linalg.norm(p1 - p0)
    d = traj.positions - p0
    off_line = np.linalg.norm(d - np.outer(d @ e, e), axis=1)
    assert off_line.max() < 1e-12
    # position along the line equals the analytic trapezoid s(t)
    s_true, v_true = TrapezoidProfile(length, v, a)(traj.times)
    np.testing.assert_allclose(d @ e, s_true, atol=1e-9)
    np.testing.assert_allclose(traj.velocities @ e, v_true, atol=1e-12)
    # uniform sampling at rate_hz, last sample at the exact end
    np.testing.assert_allclose(np.diff(traj.times)[:-1], 1.0 / cfg.rate_hz, atol=1e-12)
    assert 0 < np.diff(traj.times)[-1] <= 1.0 / cfg.rate_hz + 1e-12


def test_trapezoid_profile_analytic_values():
    p = TrapezoidProfile(0.3, 0.06, 0.25)
    assert p.duration == pytest.approx(0.3 / 0.06 + 0.06 / 0.25)
    assert p.t_acc == pytest.approx(0.24)
    s, v = p(np.array([0.0, 0.24, 2.0, p.duration]))
    np.testing.assert_allclose(s, [0.0, 0.5 * 0.25 * 0.24**2, 0.0072 + 0.06 * (2.0 - 0.24), 0.3])
    np.testing.assert_allclose(v, [0.0, 0.06, 0.06, 0.0], atol=1e-15)
    tq = np.linspace(0, p.duration, 101)
    np.testing.assert_allclose(p.time_at(p(tq)[0]), tq, atol=1e-12)
    tri = TrapezoidProfile(0.004, 0.06, 0.25)
    assert tri.v_peak < 0.06
    assert tri.duration == pytest.approx(2 * math.sqrt(0.004 / 0.25))


# -- limits on a curvy stroke: sampled and analytic ---------------------------------------
def _curvy() -> Stroke:
    th = np.linspace(0.0, 1.5 * math.pi, 16)
    return Stroke(np.column_stack((0.12 * np.cos(th), 0.08 * np.sin(2 * th), 0.5 * th)))


def test_velocity_and_acceleration_within_limits():
    cfg = ASPIConfig(v_max_mps=0.08, a_max_mps2=0.3)
    traj = interpolate(_curvy(), T_CAP, None, cfg)
    speed = np.linalg.norm(traj.velocities, axis=1)
    assert speed.max() <= cfg.v_max_mps * (1 + 1e-12)
    assert speed.max() == pytest.approx(cfg.v_max_mps)  # it does cruise
    # analytic tangential acceleration of the profile
    dv = np.diff(speed) / np.diff(traj.times)
    assert np.abs(dv).max() <= cfg.a_max_mps2 * (1 + 1e-9)
    # sampled: finite-difference speed of the positions
    fd = np.linalg.norm(np.diff(traj.positions, axis=0), axis=1) / np.diff(traj.times)
    assert fd.max() <= cfg.v_max_mps * (1 + 1e-3)


def test_orientation_continuous_and_follows_yaw():
    traj = interpolate(_curvy(), T_CAP)
    q = traj.quaternions
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0)  # no sign flips
    rots = traj.rotations()
    step = (rots[1:] * rots[:-1].inv()).magnitude()
    assert step.max() < 0.05  # rad per 10 ms sample
    # at the start and end the sponge yaw equals the first / last action's dtheta
    path = PlanarPath.from_pose_trajectory(traj, T_CAP)
    acts = _curvy().actions
    assert path.yaw[0] == pytest.approx(acts[0, 2], abs=1e-9)
    assert aspi_wrap(path.yaw[-1] - acts[-1, 2]) == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(path.xy[[0, -1]], acts[[0, -1], :2], atol=1e-12)


def aspi_wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def test_waypoints_are_interpolated():
    """The spline passes through every action (s=0) at the Slerp key times."""
    stroke = _curvy()
    traj = interpolate(stroke, T_CAP, None, ASPIConfig(rate_hz=2000.0))
    path = PlanarPath.from_pose_trajectory(traj, T_CAP)
    d = np.linalg.norm(path.xy[:, None, :] - stroke.positions[None, :, :], axis=2)
    assert d.min(axis=0).max() < 0.06 / 2000.0  # within one sample step


# -- duplicates and too few points ---------------------------------------------------------
def test_duplicates_and_few_points():
    two = Stroke(np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]))
    t2 = interpolate(two, T_CAP)
    assert t2.duration == pytest.approx(0.1 / 0.06 + 0.06 / 0.25)
    dup = Stroke(np.array([[0, 0, 0], [0, 0, 0], [0.05, 0.02, 0], [0.05, 0.02, 0], [0.1, 0, 0]]))
    t3 = interpolate(dup, T_CAP)  # 3 distinct points -> quadratic spline
    assert np.isfinite(t3.positions).all()
    with pytest.raises(InvalidInputError, match="zero length"):
        interpolate(Stroke(np.zeros((4, 3))), T_CAP)


# -- approach and retract ------------------------------------------------------------------
def test_approach_and_retract_segments():
    cfg = ASPIConfig(include_approach=True, approach_height_m=0.03)
    traj = interpolate(_straight(), T_CAP, None, cfg)
    base = interpolate(_straight(), T_CAP)
    assert traj.positions[0, 2] == pytest.approx(0.03)
    assert traj.positions[-1, 2] == pytest.approx(0.03)
    seg = TrapezoidProfile(0.03, cfg.approach_speed_mps, cfg.a_max_mps2).duration
    assert traj.duration == pytest.approx(base.duration + 2 * seg, abs=1e-9)
    assert np.all(np.diff(traj.times) > 0)
    assert np.linalg.norm(traj.velocities, axis=1).max() <= cfg.v_max_mps * (1 + 1e-12)


# -- poses_from_actions: GeneratePose --------------------------------------------------------
def test_generate_pose_yaw_and_degenerate_case():
    acts = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, math.pi / 2]])
    P = poses_from_actions(acts, T_CAP)
    np.testing.assert_allclose(P[0, :3, 0], T_CAP[:3, 0], atol=1e-15)  # tool x = capture x
    np.testing.assert_allclose(P[1, :3, 0], T_CAP[:3, 1], atol=1e-15)  # rotated by pi/2
    for R in P[:, :3, :3]:
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
    # a grazing plane: its normal is almost the capture x axis (seen nearly edge-on)
    grazing = Plane(np.zeros(3), np.array([1.0, 0.0, 1e-7]))
    with pytest.raises(InvalidInputError, match="parallel"):
        poses_from_actions(np.array([[0.0, 0.0, 0.0]]), T_CAP, grazing)


def test_input_validation():
    with pytest.raises(InvalidInputError, match="v_max_mps"):
        ASPIConfig(v_max_mps=0.0)
    with pytest.raises(InvalidInputError, match="profile"):
        ASPIConfig(profile="cubic")
    with pytest.raises(InvalidTypeError, match="include_approach"):
        ASPIConfig(include_approach=1)
    with pytest.raises(InvalidInputError, match="shape"):
        interpolate(np.zeros((5, 2)), T_CAP)
    with pytest.raises(InvalidInputError, match="T_base_cap"):
        interpolate(_straight(), np.eye(3))
    with pytest.raises(InvalidTypeError, match="config"):
        interpolate(_straight(), T_CAP, None, {"v_max_mps": 1.0})
    with pytest.raises(SurfaceMissError, match="behind"):
        interpolate(_straight(), T_CAP, Plane.table(1.0))


@given(
    st.floats(0.01, 0.4),
    st.floats(0.005, 0.3),
    st.floats(0.05, 2.0),
    st.floats(-math.pi, math.pi),
)
def test_property_straight_duration(length, v_max, a_max, angle):
    cfg = ASPIConfig(v_max_mps=v_max, a_max_mps2=a_max)
    traj = interpolate(_straight(n=5, length=length, angle=angle), T_CAP, None, cfg)
    expected = (
        length / v_max + v_max / a_max
        if length >= v_max * v_max / a_max
        else 2.0 * math.sqrt(length / a_max)
    )
    assert traj.duration == pytest.approx(expected, rel=1e-9)
    assert np.linalg.norm(traj.velocities, axis=1).max() <= v_max * (1 + 1e-12)


def test_ruckig_profile_is_jerk_limited():
    pytest.importorskip("ruckig")
    cfg = ASPIConfig(profile="ruckig", max_jerk_mps3=2.0, rate_hz=500.0)
    traj = interpolate(_straight(length=0.2), T_CAP, None, cfg)
    trap = interpolate(_straight(length=0.2), T_CAP)
    assert traj.duration > trap.duration  # jerk limit costs time
    speed = np.linalg.norm(traj.velocities, axis=1)
    assert speed.max() <= cfg.v_max_mps * (1 + 1e-9)
    acc = np.diff(speed) / np.diff(traj.times)
    assert np.abs(acc).max() <= cfg.a_max_mps2 * (1 + 1e-3)
    jerk = np.diff(acc) / np.diff(traj.times)[1:]
    assert np.abs(jerk[:-2]).max() <= cfg.max_jerk_mps3 * 1.05
    assert np.linalg.norm(traj.positions[-1] - trap.positions[-1]) < 1e-9


def test_module_exports():
    assert set(aspi.__all__) >= {"ASPIConfig", "interpolate", "poses_from_actions"}


# -- curved surfaces: samples on the surface with tool z = -n ---------------------------------
CURVED = {
    "cyl_convex": Cylinder(np.array([0.45, 0.0, -0.25]), np.array([1.0, 0.3, 0.0]), 0.3),
    "cyl_concave": Cylinder(np.array([0.45, 0.0, 0.3]), np.array([0.0, 1.0, 0.0]), 0.3, False),
    "sph_convex": Sphere(np.array([0.45, 0.0, -0.3]), 0.35),
    "sph_concave": Sphere(np.array([0.45, 0.0, 0.35]), 0.4, convex=False),
    "heightfield": HeightField.from_function(
        lambda x, y: 0.03 * np.sin(8 * x) * np.cos(5 * y), (0.1, 0.8), (-0.3, 0.3), (81, 81)
    ),
}


def _angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b))


@pytest.mark.parametrize("name", list(CURVED))
@pytest.mark.parametrize("tilted", [False, True])
def test_curved_samples_on_surface_with_tool_z_minus_n(name, tilted):
    surf = CURVED[name]
    T = T_CAP
    if tilted:
        R = Rotation.from_euler("xy", [0.15, -0.1]).as_matrix() @ T_CAP[:3, :3]
        T = transform_from(T_CAP[:3, 3], R)
    traj = interpolate(_curvy(), T, surf)
    # independent truth: the analytic distance to the surface and the analytic normal
    assert np.abs(surf.distance(traj.positions)).max() < 1e-9
    ang = _angle_between(traj.tool_z(), -surf.normals(traj.positions))
    assert ang.max() < 1e-9
    if not isinstance(surf, HeightField):
        if isinstance(surf, Sphere):
            r = np.linalg.norm(traj.positions - surf.center, axis=1)
            assert np.abs(r - surf.radius).max() < 1e-9
    # limits hold on the surface, orientation stays continuous
    assert np.linalg.norm(traj.velocities, axis=1).max() <= ASPIConfig().v_max_mps * (1 + 1e-12)
    fd = np.linalg.norm(np.diff(traj.positions, axis=0), axis=1) / np.diff(traj.times)
    assert fd.max() <= ASPIConfig().v_max_mps * (1 + 1e-3)
    q = traj.quaternions
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0)
    rots = traj.rotations()
    assert (rots[1:] * rots[:-1].inv()).magnitude().max() < 0.05


@pytest.mark.parametrize("name", ["cyl_convex", "sph_concave"])
def test_poses_from_actions_on_quadrics(name):
    surf = CURVED[name]
    acts = _curvy().actions
    P = poses_from_actions(acts, T_CAP, surf)
    assert np.abs(surf.distance(P[:, :3, 3])).max() < 1e-12
    assert _angle_between(P[:, :3, 2], -surf.normals(P[:, :3, 3])).max() < 1e-12
    # the capture-plane position is preserved: the hit lies on the capture ray
    xy = (P[:, :3, 3] - T_CAP[:3, 3]) @ T_CAP[:3, :2]
    np.testing.assert_allclose(xy, acts[:, :2], atol=1e-12)
    # tool x is the yawed capture x projected into the tangent plane
    x_ref = np.cos(acts[:, 2:3]) * T_CAP[:3, 0] + np.sin(acts[:, 2:3]) * T_CAP[:3, 1]
    z = P[:, :3, 2]
    proj = x_ref - np.einsum("ij,ij->i", x_ref, z)[:, None] * z
    proj /= np.linalg.norm(proj, axis=1)[:, None]
    np.testing.assert_allclose(P[:, :3, 0], proj, atol=1e-12)


def test_approach_on_curved_surface_is_along_the_normal():
    surf = CURVED["sph_convex"]
    cfg = ASPIConfig(include_approach=True, approach_height_m=0.02)
    traj = interpolate(_curvy(), T_CAP, surf, cfg)
    main = interpolate(_curvy(), T_CAP, surf)
    p0, pe = main.positions[0], main.positions[-1]
    n0, ne = surf.normals(np.vstack((p0, pe)))
    np.testing.assert_allclose(traj.positions[0], p0 + 0.02 * n0, atol=1e-12)
    np.testing.assert_allclose(traj.positions[-1], pe + 0.02 * ne, atol=1e-12)
    k = int(np.argmin(np.linalg.norm(traj.positions - p0, axis=1)))
    seg = traj.positions[: k + 1] - p0
    assert np.linalg.norm(np.cross(seg, n0), axis=1).max() < 1e-12  # straight along n
    assert np.abs(surf.distance(traj.positions[k : k + len(main)])).max() < 1e-9


# -- rotation helpers against scipy ------------------------------------------------------------
def test_rotation_helpers_match_scipy():
    from scipy.spatial.transform import Slerp

    R = Rotation.random(500, random_state=3)
    q = aspi.matrix_to_quat(R.as_matrix())
    q_ref = R.as_quat()
    q_ref[q_ref[:, 3] < 0] *= -1
    np.testing.assert_allclose(q, q_ref, atol=1e-12)
    np.testing.assert_allclose(aspi.quat_x_axis(q), R.as_matrix()[:, :, 0], atol=1e-12)
    kt = np.array([0.0, 1.0, 2.5, 3.0])
    kr = Rotation.random(4, random_state=4)
    tt = np.linspace(0.0, 3.0, 97)
    a = Slerp(kt, kr)(tt).as_quat()
    b = aspi.slerp(kt, kr.as_quat(), tt)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", a, b)), 1.0, atol=1e-12)


@given(
    field=st.sampled_from(["v_max_mps", "a_max_mps2", "rate_hz", "approach_height_m"]),
    value=st.one_of(st.floats(max_value=0.0), st.just(math.nan), st.just(math.inf)),
)
def test_property_config_refuses_non_positive(field, value):
    with pytest.raises(InvalidInputError, match=field):
        ASPIConfig(**{field: value})


@given(st.integers(0, 15), st.sampled_from([math.nan, math.inf]))
def test_property_non_finite_action_is_refused(i, bad):
    a = np.array(_curvy().actions)
    a[i, i % 3] = bad
    with pytest.raises(InvalidInputError, match="finite"):
        interpolate(a, T_CAP)


# -- regressions: frames of joined parts, rotation arguments, half-turn yaw steps -----------
def _line(frame: str, x0: float = 0.0):
    from pushwiper.trajectory import PoseTrajectory

    t = np.linspace(0.0, 1.0, 5)
    p = np.column_stack((x0 + 0.1 * t, np.zeros(5), np.zeros(5)))
    return PoseTrajectory(t, p, np.tile([0.0, 0.0, 0.0, 1.0], (5, 1)), frame=frame)


def test_concatenate_keeps_the_parts_frame_and_refuses_mixed_frames():
    out = aspi.concatenate([_line("capture"), _line("capture", 0.1)])
    assert out.frame == "capture"
    with pytest.raises(InvalidInputError, match="frames 'capture' and 'base'"):
        aspi.concatenate([_line("capture"), _line("base", 0.1)])


@pytest.mark.parametrize(
    "R",
    [
        np.zeros((3, 3)),
        np.diag([1.0, 1.0, -1.0]),
        3.0 * np.eye(3),
        np.eye(3) + 1e-3 * np.ones((3, 3)),
    ],
    ids=["zeros", "reflection", "scaled", "sheared"],
)
def test_hold_and_straight_segment_refuse_non_rotations(R):
    with pytest.raises(InvalidInputError, match="rotation must be a rotation matrix"):
        aspi.hold(np.zeros(3), R, 0.1)
    with pytest.raises(InvalidInputError, match="rotation must be a rotation matrix"):
        aspi.straight_segment(np.zeros(3), np.array([0.1, 0.0, 0.0]), R)
    # a proper rotation with rounding noise is accepted as before
    R_ok = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix() + 1e-9
    aspi.hold(np.zeros(3), R_ok, 0.1)


@pytest.mark.parametrize("T_cap", [T_CAP, _tilted_capture()], ids=["default", "tilted"])
@pytest.mark.parametrize("fast", [True, False], ids=["fast", "general"])
def test_half_turn_yaw_step_is_refused_on_both_paths(T_cap, fast):
    """A yaw step of pi between consecutive actions has no shortest direction (the fast
    path and Slerp turned opposite ways): both paths refuse it, naming the actions."""
    x = np.linspace(-0.1, 0.1, 6)
    a = np.column_stack((x, 0 * x, [0.0, 0.0, math.pi, math.pi, 0.0, 0.0]))
    aspi._FAST[0] = fast
    try:
        with pytest.raises(InvalidInputError, match=r"actions\[1\] and actions\[2\]"):
            interpolate(a, T_cap)
        if fast:
            with pytest.raises(InvalidInputError, match="half turn"):
                aspi.interpolate_planar(a)
    finally:
        aspi._FAST[0] = True
    # a near-duplicate action between them is merged: the step is between kept waypoints
    b = np.column_stack((x, 0 * x, [0.0, 1.0, math.pi, math.pi, 0.0, 0.0]))
    b[1, :2] = b[0, :2]
    with pytest.raises(InvalidInputError, match=r"actions\[0\] and actions\[2\]"):
        interpolate(b, T_cap)


@given(st.floats(-math.pi + 1e-5, math.pi - 1e-5))
def test_property_large_yaw_steps_below_pi_agree_on_both_paths(step):
    """Yaw steps short of a half turn: the fast path and the general (Slerp) path turn the
    same way, to rounding."""
    x = np.linspace(-0.1, 0.1, 6)
    a = np.column_stack((x, 0 * x, step * np.array([0, 1, 0, 1, 0, 1.0])))
    tf = interpolate(a, T_CAP)
    aspi._FAST[0] = False
    try:
        tg = interpolate(a, T_CAP)
    finally:
        aspi._FAST[0] = True
    d = (Rotation.from_quat(tf.quaternions).inv() * Rotation.from_quat(tg.quaternions)).magnitude()
    assert d.max() < 1e-6


# -- the turn-rate limit (ASPIConfig.max_turn_rate_radps) ----------------------------------
def _load_sweep():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "scripts" / "aspi_limit_sweep.py"
    spec = importlib.util.spec_from_file_location("aspi_limit_sweep", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


_SWEEP = _load_sweep()  # scripts/aspi_limit_sweep.py: its stroke families and measures
# a push with uneven waypoint spacing and a wandering yaw, as the policy samples
_jittery = _SWEEP.jittery
_turn_rates = _SWEEP.turn_rates  # rotation between consecutive samples / dt [rad/s]
_peak_acceleration = _SWEEP.peak_acceleration  # largest |d^2 p / dt^2| [m/s^2]


@given(st.integers(0, 10_000), st.floats(0.2, 3.0))
def test_turn_rate_limit_bounds_every_sample_and_keeps_the_speed_limit(seed, w_max):
    acts = _jittery(seed)
    cfg = ASPIConfig(max_turn_rate_radps=w_max)
    traj = interpolate(acts, default_capture_pose(), config=cfg)
    assert _turn_rates(traj).max() <= w_max * (1.0 + 1e-6)
    speed = np.linalg.norm(np.diff(traj.positions, axis=0), axis=1) / np.diff(traj.times)
    assert speed.max() <= cfg.v_max_mps * (1.0 + 1e-9)
    # the same path and end poses as without the limit; only the timing changes
    free = interpolate(acts, default_capture_pose())
    np.testing.assert_allclose(traj.positions[[0, -1]], free.positions[[0, -1]], atol=1e-12)
    np.testing.assert_allclose(
        np.abs(np.einsum("ij,ij->i", traj.quaternions[[0, -1]], free.quaternions[[0, -1]])),
        1.0,
        atol=1e-12,
    )
    assert traj.duration >= free.duration * (1.0 - 1e-9)


def test_turn_rate_limit_slows_a_turning_stroke_that_exceeds_it():
    acts = _jittery(8)
    free = interpolate(acts, default_capture_pose())
    assert _turn_rates(free).max() > 3.0  # the stroke this limit is for
    cfg = ASPIConfig(max_turn_rate_radps=0.5)
    traj = interpolate(acts, default_capture_pose(), config=cfg)
    assert _turn_rates(traj).max() <= 0.5 * (1.0 + 1e-6)
    assert traj.duration > free.duration


def test_turn_rate_limit_keeps_the_timing_of_a_stroke_of_constant_yaw():
    acts = np.column_stack((np.linspace(-0.1, 0.1, 16), 0.02 * np.sin(np.linspace(0, 3, 16)),
                            np.full(16, 0.3)))  # fmt: skip
    free = interpolate(acts, default_capture_pose())
    limited = interpolate(acts, default_capture_pose(), config=ASPIConfig(max_turn_rate_radps=0.1))
    np.testing.assert_allclose(limited.times, free.times, atol=1e-12)
    np.testing.assert_allclose(limited.positions, free.positions, atol=1e-9)


def test_turn_rate_limit_validation_and_planar_stage():
    assert ASPIConfig().max_turn_rate_radps is None
    for bad in (0.0, -1.0, float("nan"), float("inf"), 1e4):
        with pytest.raises(InvalidInputError, match="max_turn_rate_radps"):
            ASPIConfig(max_turn_rate_radps=bad)
    with pytest.raises(InvalidInputError, match="trapezoid"):
        ASPIConfig(max_turn_rate_radps=0.5, profile="ruckig")
    # the proxy's planar stage does not apply it: it defers to the 6-D route
    cfg = ASPIConfig(max_turn_rate_radps=1.0)
    assert aspi.interpolate_planar(_jittery(1), cfg) is None
    assert aspi.interpolate_planar(_jittery(1)) is not None


# -- the curvature limit (ASPIConfig.max_centripetal_mps2) ---------------------------------
def test_limit_curve_profile_against_the_trapezoid_and_its_inverse():
    s = np.linspace(0.0, 0.3, 3001)
    prof = aspi.LimitCurveProfile(s, np.full(s.size, 0.06), 0.25)
    exact = TrapezoidProfile(0.3, 0.06, 0.25)
    assert prof.duration == pytest.approx(exact.duration, rel=1e-4)
    t = np.linspace(0.0, prof.duration, 500)
    ss, v = prof(t)
    se, _ = exact(t)
    np.testing.assert_allclose(ss, se, atol=2e-5)
    assert np.all(np.diff(ss) >= 0.0) and v.max() <= 0.06 + 1e-12
    np.testing.assert_allclose(prof.time_at(ss), t, atol=1e-9)
    # a slow stretch in the middle: the speed there is the limit, reached within a_max
    lim = np.where((s > 0.12) & (s < 0.18), 0.02, 0.06)
    slow = aspi.LimitCurveProfile(s, lim, 0.25)
    ss, v = slow(np.linspace(0.0, slow.duration, 4000))
    assert v[(ss > 0.125) & (ss < 0.175)].max() <= 0.02 + 1e-12
    acc = np.diff(v) / np.diff(np.linspace(0.0, slow.duration, 4000))
    assert np.abs(acc).max() <= 0.25 * (1.0 + 1e-6)
    assert slow.duration > prof.duration


def test_centripetal_limit_holds_an_arc_to_the_speed_its_radius_allows():
    """On a circular arc of radius R the speed is sqrt(a_c R) (analytic), not v_max."""
    R, a_c = 0.05, 0.02  # sqrt(a_c R) = 0.0316 m/s < v_max 0.06
    th = np.linspace(0.0, math.pi, 16)
    acts = np.column_stack((R * np.cos(th), R * np.sin(th), th))
    cfg = ASPIConfig(max_centripetal_mps2=a_c)
    traj = interpolate(acts, default_capture_pose(), config=cfg)
    speed = np.linalg.norm(np.diff(traj.positions, axis=0), axis=1) / np.diff(traj.times)
    mid = speed[len(speed) // 3 : 2 * len(speed) // 3]
    assert mid.max() == pytest.approx(math.sqrt(a_c * R), rel=0.03)
    free = interpolate(acts, default_capture_pose())
    assert free.duration < traj.duration
    np.testing.assert_allclose(traj.positions[[0, -1]], free.positions[[0, -1]], atol=1e-12)


def test_centripetal_limit_keeps_the_timing_of_a_straight_stroke_and_is_validated():
    acts = np.column_stack((np.linspace(-0.1, 0.1, 16), np.zeros(16), np.zeros(16)))
    free = interpolate(acts, default_capture_pose())
    cfg = ASPIConfig(max_centripetal_mps2=0.1, max_turn_rate_radps=1.0)
    limited = interpolate(acts, default_capture_pose(), config=cfg)
    np.testing.assert_allclose(limited.times, free.times, atol=1e-12)
    for bad in (0.0, -1.0, float("nan"), 1e4):
        with pytest.raises(InvalidInputError, match="max_centripetal_mps2"):
            ASPIConfig(max_centripetal_mps2=bad)
    with pytest.raises(InvalidInputError, match="trapezoid"):
        ASPIConfig(max_centripetal_mps2=0.5, profile="ruckig")
    assert aspi.interpolate_planar(acts, ASPIConfig(max_centripetal_mps2=0.5)) is None


@given(st.integers(0, 10_000))
def test_both_limits_keep_speed_and_turn_rate_on_jittery_strokes(seed):
    acts = _jittery(seed)
    cfg = ASPIConfig(max_turn_rate_radps=0.9, max_centripetal_mps2=0.25)
    traj = interpolate(acts, default_capture_pose(), config=cfg)
    assert _turn_rates(traj).max() <= 0.9 * (1.0 + 1e-6)
    speed = np.linalg.norm(np.diff(traj.positions, axis=0), axis=1) / np.diff(traj.times)
    assert speed.max() <= cfg.v_max_mps * (1.0 + 1e-9)
    assert traj.duration >= interpolate(acts, default_capture_pose()).duration * (1.0 - 1e-9)


def _sequential_passes(s, v_limit, a_max):
    """Independent truth: the forward and backward passes as plain loops on v."""
    v = np.array(v_limit, dtype=float)
    v[0] = v[-1] = 0.0
    for k in range(1, v.size):
        v[k] = min(v[k], math.sqrt(v[k - 1] ** 2 + 2 * a_max * (s[k] - s[k - 1])))
    for k in range(v.size - 2, -1, -1):
        v[k] = min(v[k], math.sqrt(v[k + 1] ** 2 + 2 * a_max * (s[k + 1] - s[k])))
    return v


def _time_optimal_on_a_line(ds: np.ndarray, v_span: np.ndarray, a_max: float) -> float:
    """Independent truth: the least time [s] to run spans ``ds`` [m] of a straight line
    from rest to rest with speed <= ``v_span`` [m/s] in each span and |accel| <= a_max,
    by the forward-backward passes on a fine grid of the exact line."""
    n = 20_000
    s = np.linspace(0.0, ds.sum(), n * ds.size + 1)
    edges = np.concatenate(([0.0], np.cumsum(ds)))
    span = np.minimum(np.searchsorted(edges, s, side="right") - 1, ds.size - 1)
    v = v_span[span].copy()
    v[np.searchsorted(edges, edges[1:-1])] = np.minimum(v_span[:-1], v_span[1:])
    v = _sequential_passes(s, v, a_max)
    return float(np.sum(2 * np.diff(s) / (v[1:] + v[:-1])))


@pytest.mark.parametrize("seed", range(4))
def test_turn_limit_on_a_straight_line_is_time_optimal_within_a_max(seed):
    """A straight push whose yaw wanders: each span is held to w ds / dtheta and the
    profile is the time-optimal one under those limits and a_max (a brute-force line
    beside it; to 1%, the cost of ramping between the table's nodes, 0.4-0.6% here),
    with every sample within a_max.  The earlier law, a profile over a
    turn-weighted length, ran these 27-52% longer and accelerated up to 0.62 m/s^2."""
    rng = np.random.default_rng(seed)
    x = np.linspace(-0.1, 0.1, 16)  # equal spans: the spline is this very line
    yaw = np.cumsum(rng.normal(0.0, 0.4, 16))
    cfg = ASPIConfig(max_turn_rate_radps=0.5)
    traj = interpolate(np.column_stack((x, np.zeros(16), yaw)), default_capture_pose(), config=cfg)
    ds = np.diff(x)
    v_span = np.minimum(cfg.v_max_mps, 0.5 * ds / np.abs(np.diff(yaw)))
    assert traj.duration == pytest.approx(_time_optimal_on_a_line(ds, v_span, 0.25), rel=1e-2)
    assert traj.duration >= np.sum(ds / v_span)  # no span faster than its limit
    assert _peak_acceleration(traj) <= 0.25 * (1.0 + 1e-6)
    assert _turn_rates(traj).max() <= 0.5 * (1.0 + 1e-6)


# a push the shipped policy sampled (closed-loop bench, block 1): its spline makes a loop
# of ~0.1 mm radius between two nodes of the arc-length table, near x = -0.112 m
MICRO_LOOP = np.array([
    [-0.13166, -0.02266, -1.5708], [-0.1252, -0.02481, -1.53626], [-0.12728, -0.0199, -1.5196],
    [-0.11189, -0.0172, -1.47811], [-0.11875, -0.01572, -1.5196], [-0.10413, -0.01118, -1.48608],
    [-0.10716, -0.01359, -1.50339], [-0.09888, -0.00968, -1.49192], [-0.09711, -0.01009, -1.50978],
    [-0.09479, -0.00815, -1.51945], [-0.09204, -0.0091, -1.51308], [-0.08838, -0.00928, -1.5293],
    [-0.08998, -0.01349, -1.52769], [-0.08325, -0.01555, -1.5], [-0.08108, -0.01673, -1.55693],
    [-0.07938, -0.01274, -1.56745],
])  # fmt: skip


def test_bend_limit_holds_between_the_tables_nodes_on_a_micro_loop():
    """With both limits (the UR7e's), every sample accelerates within
    sqrt(a_max^2 + a_c^2): along the path by the profile, across it by the bend.  With the
    curvature read at the table's nodes only, this push peaked at 0.89 m/s^2."""
    cfg = ASPIConfig(max_turn_rate_radps=0.9, max_centripetal_mps2=0.25)
    traj = interpolate(MICRO_LOOP, default_capture_pose(), config=cfg)
    assert _peak_acceleration(traj) <= math.hypot(0.25, 0.25) * 1.01
    free = interpolate(MICRO_LOOP, default_capture_pose())
    assert _peak_acceleration(free) > 3.0  # what the paper's timing asks of the arm


@given(st.integers(0, 10_000))
@example(1134)  # a node on a near-cusp: u(s) by the exact slopes ran back along the path
@example(2993)  # the same, 1.1 m/s^2
def test_both_limits_bound_the_acceleration_of_jittery_strokes(seed):
    cfg = ASPIConfig(max_turn_rate_radps=0.9, max_centripetal_mps2=0.25)
    traj = interpolate(_jittery(seed), default_capture_pose(), config=cfg)
    assert _peak_acceleration(traj) <= math.hypot(0.25, 0.25) * 1.01


@pytest.mark.parametrize("name", sorted(CURVED))
@pytest.mark.parametrize("seed", [92, 197])
def test_both_limits_bound_the_acceleration_on_curved_surfaces(name, seed):
    """Strokes whose chord table misjudges a tight loop (seeds found by a sweep of 400):
    the samples lagged the profile and caught up, 1.2-1.6 m/s^2; the table is refined
    until no sample step outruns the profile's progress."""
    cfg = ASPIConfig(max_turn_rate_radps=0.9, max_centripetal_mps2=0.25)
    traj = interpolate(_jittery(seed), default_capture_pose(), CURVED[name], cfg)
    assert _peak_acceleration(traj) <= math.hypot(0.25, 0.25) * 1.01
    speed = np.linalg.norm(np.diff(traj.positions, axis=0), axis=1) / np.diff(traj.times)
    assert speed.max() <= cfg.v_max_mps * (1.0 + 1e-3)


@pytest.mark.parametrize("tip_y", [0.0, 1e-9, 1e-4])
def test_bend_limit_slows_a_stroke_that_goes_back_on_itself(tip_y):
    """An out-and-back along a line: the curvature is 0 (the cross product of collinear
    derivatives), the tangent's turn at the cusp is pi.  It was taken at cruise speed,
    5 m/s^2 at the reversal."""
    acts = np.array([[0, 0, 0], [0.05, 0, 0], [0.1, tip_y, 0], [0.06, 0, 0], [0.02, 0, 0]])
    cfg = ASPIConfig(max_turn_rate_radps=0.9, max_centripetal_mps2=0.25)
    traj = interpolate(acts, default_capture_pose(), config=cfg)
    assert _peak_acceleration(traj) <= math.hypot(0.25, 0.25) * 1.01
    assert _peak_acceleration(interpolate(acts, default_capture_pose())) > 3.0


@given(st.integers(0, 100_000))
def test_bend_limit_bounds_strokes_with_exact_reversals(seed):
    """One to three exact reversals along a line (the sweep's ``reversal`` family): a
    cusp falls anywhere in the table's intervals, where the profile slows but does not
    stop; every sample still accelerates within sqrt(a_max^2 + a_c^2)."""
    cfg = ASPIConfig(max_turn_rate_radps=0.9, max_centripetal_mps2=0.25)
    traj = interpolate(_SWEEP.reversal(seed), default_capture_pose(), config=cfg)
    assert _peak_acceleration(traj) <= math.hypot(0.25, 0.25) * 1.01


def test_a_limit_the_stroke_never_reaches_keeps_the_papers_timing_exactly():
    """A first span that turns slowly enough (0.40 rad/s at the paper's timing, limit
    0.9), where the trapezoid is still speeding up: the timing is the trapezoid's."""
    x = np.concatenate(([0.0], np.linspace(0.005, 0.3, 15)))
    acts = np.column_stack((x, np.zeros(16), np.r_[0.0, np.full(15, 0.08)]))
    free = interpolate(acts, default_capture_pose())
    limited = interpolate(acts, default_capture_pose(), config=ASPIConfig(max_turn_rate_radps=0.9))
    np.testing.assert_allclose(limited.times, free.times, atol=1e-12)
    np.testing.assert_allclose(limited.positions, free.positions, atol=1e-9)


@given(
    st.lists(st.floats(1e-7, 1e-2), min_size=2, max_size=60),
    st.lists(st.floats(1e-4, 0.2) | st.just(math.inf), min_size=61, max_size=61),
    st.floats(1e-2, 1e3),
)
def test_limit_curve_profile_passes_match_plain_loops(steps, limits, a_max):
    s = np.concatenate(([0.0], np.cumsum(steps)))
    lim = np.array(limits[: s.size])
    prof = aspi.LimitCurveProfile(s, lim, a_max)
    exact = _sequential_passes(s, lim, a_max)
    np.testing.assert_allclose(prof._v, exact, rtol=1e-12, atol=0.0)
    assert np.isfinite(prof.duration)


def test_limit_curve_profile_keeps_a_slow_node_beside_a_long_path():
    """v^2 of a slow node far down a path with a large a_max: formed from 2 a s it
    rounded to 0 and gave an infinite duration; from the short s_k - s_j it does not."""
    s = np.concatenate((np.linspace(0.0, 1.0, 200), [1.0 + 1.5e-6, 1.0 + 3e-6]))
    lim = np.full(s.size, 0.06)
    lim[-2] = 1e-6  # [m/s]
    prof = aspi.LimitCurveProfile(s, lim, 1000.0)
    np.testing.assert_allclose(prof._v, _sequential_passes(s, lim, 1000.0), rtol=1e-12)
    assert np.isfinite(prof.duration)


def test_limit_curve_profile_validates_its_input():
    s = np.linspace(0.0, 0.1, 5)
    for bad_s in (s[:2], s + 0.01, s[::-1], np.r_[0.0, 0.05, 0.05, 0.1]):
        with pytest.raises(InvalidInputError, match="s must"):
            aspi.LimitCurveProfile(bad_s, np.full(bad_s.size, 0.06), 0.25)
    for bad_v in (np.r_[0.06, 0.0, 0.06, 0.06, 0.06], np.r_[0.06, np.nan, 0.06, 0.06, 0.06]):
        with pytest.raises(InvalidInputError, match="v_limit"):
            aspi.LimitCurveProfile(s, bad_v, 0.25)
    with pytest.raises(InvalidInputError, match="v_limit"):
        aspi.LimitCurveProfile(s, np.full(4, 0.06), 0.25)
    with pytest.raises(InvalidInputError, match="a_max"):
        aspi.LimitCurveProfile(s, np.full(5, 0.06), 0.0)


def test_limit_sweep_script_reports_its_rows():
    cfg = ASPIConfig(max_turn_rate_radps=0.9, max_centripetal_mps2=0.25)
    r = _SWEEP.sweep("jittery", "plane", 4, cfg)
    assert r["n"] == 4 and r["refused"] == 0 and r["over"] == 0
    assert r["turn"] <= 0.9 * (1 + 1e-6) and r["speed"] <= 0.06 * (1 + 1e-6)
    assert 0.2 < r["acc"] <= math.hypot(0.25, 0.25) * 1.01


_FEW_ON_SPHERE = np.array(
    [[0.0023, -0.0247, 0.0879], [0.0952, 0.0604, 0.8044], [-0.0838, -0.0651, -0.0457],
     [0.0215, 0.0743, -0.139]]
)  # fmt: skip


@pytest.mark.parametrize(
    "acts, name",
    [(_FEW_ON_SPHERE, "sph_convex"), (_SWEEP.zigzag(0), "cyl_concave")],
)
def test_bend_limit_reads_the_path_the_tool_follows_on_a_curved_surface(acts, name):
    """The re-projection onto the surface can squash a wide turn of the fitted spline
    into a near-cusp of the path (found by review): read on the spline, the bend limit
    let these peak at 0.79 and 0.50 m/s^2."""
    cfg = ASPIConfig(max_turn_rate_radps=0.9, max_centripetal_mps2=0.25)
    traj = interpolate(acts, default_capture_pose(), CURVED[name], cfg)
    assert _peak_acceleration(traj) <= math.hypot(0.25, 0.25) * 1.01


def test_refining_is_asked_only_where_a_step_outruns_the_profile(monkeypatch):
    """Fast limits (0.5 m/s, 50 m/s^2): the speed rises from 0 within the first sample, so
    the trapezoid rule of the sampled speeds underestimates the progress by a third, and
    checked against it every pass spent all four refinements (x256 the table, 0.3-0.5 s);
    against the profile's own progress none is asked."""
    refines = []
    orig = aspi._Retry.refine
    monkeypatch.setattr(aspi._Retry, "refine", lambda self: refines.append(1) or orig(self))
    cfg = ASPIConfig(
        v_max_mps=0.5, a_max_mps2=50.0, max_turn_rate_radps=5.0, max_centripetal_mps2=20.0
    )
    interpolate(_jittery(26), default_capture_pose(), config=cfg)
    assert refines == []


@given(
    st.integers(3, 11),
    st.floats(0.1, 1.0),
    st.floats(-1.0, 3.0),
    st.lists(st.floats(1e-6, 1e-1), min_size=11, max_size=11),
    st.integers(0, 2**32 - 1),
)
def test_limit_curve_profile_never_exceeds_a_limit(n, base, log_a, ties, seed):
    """Limits that nearly tie with what the acceleration from a neighbour allows, beside
    one long step (found by review: a near-tied running minimum rounded 0.9% over)."""
    rng = np.random.default_rng(seed)
    a = 10.0**log_a
    s = np.concatenate(([0.0, base], base + np.cumsum(10.0 ** rng.uniform(-15, -10, n - 2))))
    if not np.all(np.diff(s) > 0):
        return
    lim = np.sqrt(10.0 ** rng.uniform(-14, -10, n))
    lim[1] = np.inf
    for k in range(3, n - 1):
        lim[k] = math.sqrt(lim[k - 1] ** 2 + 2 * a * (s[k] - s[k - 1])) * (1 - ties[k])
    prof = aspi.LimitCurveProfile(s, lim, a)
    assert np.all(prof._v <= lim) and np.isfinite(prof.duration)


def test_limit_curve_profile_keeps_a_near_tied_limit():
    """The review's case: 0.86% over the limit at node 3 before the clamp."""
    s = np.array([0.0, 0.7230892669730298, 0.723089266973649, 0.72308926697365,
                  0.7230892669745498, 0.723089266975274, 0.7230892669753615])  # fmt: skip
    lim = np.array([1.8312642122172618e-06, np.inf, 3.0969111049818896e-07,
                    1.2642787062447474e-06, 3.7140800931497015e-05, 4.988345471389111e-05,
                    2.084540339654909e-06])  # fmt: skip
    prof = aspi.LimitCurveProfile(s, lim, 765.6486660799754)
    assert np.all(prof._v[1:-1] <= lim[1:-1])
    np.testing.assert_allclose(prof._v, _sequential_passes(s, lim, 765.6486660799754), rtol=1e-6)
