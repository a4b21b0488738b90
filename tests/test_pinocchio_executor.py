"""Pinocchio UR7e executor: tracking and force under the hybrid controller, refusals before
motion, curved surfaces, and the chart mapping that drives the stain proxy."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from pushwiper import aspi
from pushwiper.errors import TrajectoryRefused
from pushwiper.executors.pinocchio import (
    PinocchioExecutor,
    cell_capture_pose,
    trapezoid_joint_move,
)
from pushwiper.executors.surface_view import SurfaceView, is_identity_view
from pushwiper.frames import CaptureFrame
from pushwiper.stroke import Stroke
from pushwiper.surfaces import Cylinder, Plane
from pushwiper.trajectory import PoseTrajectory

T_CAP = cell_capture_pose()  # the executor's default capture pose


def _stroke(kind="straight"):
    s = np.linspace(0.0, 1.0, 16)
    if kind == "straight":
        return Stroke(np.column_stack((np.zeros(16), -0.1 + 0.2 * s, np.zeros(16))))
    # a curved, turning stroke (yaw sweeps 0.8 rad)
    return Stroke(np.column_stack((-0.1 + 0.2 * s, 0.05 * np.sin(np.pi * s), 0.8 * s - 0.4)))


def _cylinder(convex, R=0.5):
    return Cylinder(
        np.array([T_CAP[0, 3], 0.0, -R if convex else R]), T_CAP[:3, 1], R, convex=convex
    )


def _settled(rep):
    m = np.asarray(rep.extra["settled"])
    assert m.sum() > 150, "too few settled samples to judge"
    return m


@pytest.fixture(scope="module")
def planar_runs():
    out = {}
    for kind in ("straight", "curved"):
        ex = PinocchioExecutor(stain=False, seed=1)
        traj = aspi.interpolate(_stroke(kind), T_CAP)
        out[kind] = (ex, traj, ex.execute(traj))
    return out


@pytest.mark.parametrize("kind", ["straight", "curved"])
def test_planar_stroke_tracks_aspi_within_1mm_and_holds_20n(planar_runs, kind):
    ex, traj, rep = planar_runs[kind]
    assert rep.ok, rep.message
    m = _settled(rep)
    # tangential (tool x-y) tracking of the reference the controller played
    assert rep.tracking_error_m[m].max() < 1e-3
    true_f = np.asarray(rep.extra["true_force_n"])[m]
    assert np.abs(true_f - 20.0).max() <= 2.0
    assert np.abs(rep.force_z_n[m] - 20.0).max() <= 2.0  # the noisy, lagged sensor too
    # the sponge pressed along the whole planned path: the reference reached its end
    d = np.asarray(rep.extra["desired_positions"])
    np.testing.assert_allclose(d[m][-1], traj.positions[-1], atol=2e-3)
    # joints and poses agree: FK of the logged joints is the logged TCP
    q = np.asarray(rep.extra["q"])
    np.testing.assert_allclose(
        ex.model.fk_many(q[::50])[:, :3, 3], rep.achieved_positions[::50], atol=1e-9
    )
    # joint speeds stayed within the limit
    assert (np.abs(np.diff(q, axis=0)) / ex.dt).max() < math.pi


def test_penetration_matches_force_over_stiffness(planar_runs):
    _, _, rep = planar_runs["straight"]
    m = _settled(rep)
    depth = -rep.achieved_positions[m, 2]  # the table is z = 0, tool z points down
    np.testing.assert_allclose(np.asarray(rep.extra["true_force_n"])[m], 4000.0 * depth, atol=0.35)


@pytest.mark.parametrize("convex", [True, False])
def test_curved_stroke_keeps_normal_alignment_and_force(convex):
    surf = _cylinder(convex)
    ex = PinocchioExecutor(stain=False, surface=surf, seed=2)
    traj = aspi.interpolate(_stroke("curved"), T_CAP, surf)
    rep = ex.execute(traj)
    assert rep.ok, rep.message
    m = _settled(rep)
    # tool z follows -n up to the servo's lag: the normal turns at v / R rad/s and the arm
    # is (servo_tau + one cycle) behind the command
    lag_s = ex.config.servo_tau_s + ex.dt
    bound = aspi.ASPIConfig().v_max_mps / surf.radius * lag_s
    assert np.asarray(rep.extra["normal_alignment_rad"])[m].max() < bound
    assert np.abs(np.asarray(rep.extra["true_force_n"])[m] - 20.0).max() <= 2.0
    assert rep.tracking_error_m[m].max() < 1e-3
    # the contact points lie on the cylinder: radius of (TCP + depth * n) equals R
    p = rep.achieved_positions[m]
    rad = p - surf.axis_point
    rad -= (rad @ surf.axis)[:, None] * surf.axis
    depth = np.asarray(rep.extra["true_force_n"])[m] / 4000.0
    r = np.linalg.norm(rad, axis=1)
    np.testing.assert_allclose(r + (depth if convex else -depth), surf.radius, atol=2e-4)


def _unchanged_after(ex, traj, reason):
    m0 = ex.observe().mask.copy()  # (observing moves the arm to the capture pose)
    q0, t0 = ex.q.copy(), ex.elapsed_s
    with pytest.raises(TrajectoryRefused) as exc:
        ex.execute(traj)
    assert getattr(exc.value, "reason", None) == reason
    np.testing.assert_array_equal(ex.q, q0)  # the arm did not move
    assert ex.elapsed_s == t0
    np.testing.assert_array_equal(ex.observe().mask, m0)  # nor did the stain
    return exc.value


def test_unreachable_and_too_fast_trajectories_are_refused_before_motion():
    ex = PinocchioExecutor(seed=0, layout="simple", material="ketchup")
    traj = aspi.interpolate(_stroke(), T_CAP)
    far = PoseTrajectory(traj.times, traj.positions + np.array([0.6, 0.0, 0.0]), traj.quaternions)
    err = _unchanged_after(ex, far, "unreachable")
    assert err.index is not None and f"sample {err.index}" in str(err)
    # the same path in 1/50 of the time: 3 m/s of sponge speed -> joint speed limit
    fast = PoseTrajectory(traj.times / 50.0, traj.positions, traj.quaternions)
    _unchanged_after(ex, fast, "joint_speed")
    # a path inside the arm's reach but outside the stain proxy's work area
    off = PoseTrajectory(traj.times, traj.positions + np.array([0.0, 0.3, 0.0]), traj.quaternions)
    with pytest.raises(TrajectoryRefused, match="work area"):
        ex.execute(off)


def test_no_contact_is_a_reported_fault_not_an_exception():
    ex = PinocchioExecutor(stain=False, seed=0)
    traj = aspi.interpolate(_stroke(), T_CAP)
    high = PoseTrajectory(traj.times, traj.positions + np.array([0.0, 0.0, 0.04]), traj.quaternions)
    rep = ex.execute(high)
    assert rep.fault == "no_contact" and not rep.ok
    assert rep.extra["contact_samples"] == 0


def test_executing_a_stroke_drives_the_stain_along_the_pressed_path():
    ex = PinocchioExecutor(seed=3, layout="simple", material="ketchup")
    before = ex.observe()
    ys, xs = np.nonzero(before.mask)
    c = before.frame.pixels_to_metres(np.array([[xs.mean(), ys.mean()]]))[0]
    s = np.linspace(-0.08, 0.08, 16)
    stroke = Stroke(
        np.column_stack((np.full(16, c[0]), np.clip(c[1] + s, -0.15, 0.15), np.zeros(16)))
    )
    rep = ex.execute(aspi.interpolate(stroke, before.T_base_cap))
    assert rep.ok and rep.extra["proxy_pressed"]
    after = ex.observe()
    assert not np.array_equal(after.mask, before.mask)
    back = after.time_s - (before.time_s + rep.extra["transfer_s"] + rep.duration_s + 1.0)
    assert 0.0 < back < 5.0  # the joint-space move back to the capture pose
    np.testing.assert_allclose(ex.q, ex.q_capture)


def test_surface_view_is_the_identity_on_the_facing_plane_and_arcsine_on_a_cylinder():
    cam = CaptureFrame.orthographic()
    assert is_identity_view(None, T_CAP) and is_identity_view(Plane.facing(T_CAP, 0.45), T_CAP)
    R = 0.5
    cyl = _cylinder(True, R)
    assert not is_identity_view(cyl, T_CAP)
    view = SurfaceView(cyl, T_CAP, cam)
    xy = view.camera_env_xy()
    # a camera pixel at capture x sees the arc length R asin(x / R) across the axis, and
    # the axial coordinate equals capture y
    cx = cam.pixels_to_metres(np.column_stack((np.arange(640.0), np.full(640, 239.5))))[:, 0]
    np.testing.assert_allclose(xy[240, :, 0], R * np.arcsin(cx / R), atol=1e-9)
    cy = cam.pixels_to_metres(np.column_stack((np.full(480, 100.0), np.arange(480.0))))[:, 1]
    np.testing.assert_allclose(xy[:, 100, 1], cy, atol=1e-9)
    # a stain line at arc length s appears at the camera column of x = R sin(s / R)
    env_frame = CaptureFrame.orthographic((480, 704), (0.55, 0.40))
    env_mask = np.zeros((480, 704), dtype=bool)
    s_arc = 0.2
    col = round(float(env_frame.metres_to_pixels(np.array([[s_arc, 0.0]]))[0, 0]))
    env_mask[:, col] = True
    seen = view.camera_mask(env_mask, env_frame)
    cols = np.nonzero(seen[240])[0]
    x_expected = R * math.sin(env_frame.pixels_to_metres(np.array([[col, 0.0]]))[0, 0] / R)
    u_expected = cam.metres_to_pixels(np.array([[x_expected, 0.0]]))[0, 0]
    assert cols.size >= 1 and abs(cols.mean() - u_expected) <= 1.0


def test_chart_path_of_an_aspi_trajectory_on_a_cylinder():
    R = 0.5
    cyl = _cylinder(False, R)
    view = SurfaceView(cyl, T_CAP, CaptureFrame.orthographic())
    xs = np.linspace(-0.2, 0.2, 16)
    stroke = Stroke(np.column_stack((xs, np.full(16, 0.05), np.zeros(16))))
    traj = aspi.interpolate(stroke, T_CAP, cyl)
    path = view.env_path(traj.times, traj.positions, traj.rotation_matrices()[:, :, 0])
    # a capture-x line maps to arc lengths R asin(x / R) at fixed axial coordinate 0.05
    np.testing.assert_allclose(path.xy[[0, -1], 0], R * np.arcsin(xs[[0, -1]] / R), atol=1e-6)
    np.testing.assert_allclose(path.xy[:, 1], 0.05, atol=1e-6)
    np.testing.assert_allclose(path.yaw, 0.0, atol=1e-6)  # the sponge stays along the arc


def test_transfer_move_is_a_synchronised_trapezoid():
    q0 = np.zeros(6)
    q1 = np.array([1.0, -0.5, 0.25, 0.0, 0.0, 2.0])
    t, q = trapezoid_joint_move(q0, q1, 1.0, 2.0, 0.01)
    np.testing.assert_allclose(q[-1], q1)
    v = np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None]
    assert v.max() <= 1.0 + 1e-9
    # all joints move in proportion (straight line in joint space)
    np.testing.assert_allclose(q[:, 0] / q1[0], q[:, 5] / q1[5], atol=1e-12)
    assert t[-1] == pytest.approx(2.0 / 1.0 + 1.0 / 2.0)  # L / v + v / a


def test_pinocchio_executor_passes_the_conformance_suite():
    from pushwiper.check_executor import CHECKS, check_executor

    assert tuple(check_executor(PinocchioExecutor(seed=3))) == CHECKS
    cyl = _cylinder(True)
    assert (
        tuple(check_executor(PinocchioExecutor.on_surface(cyl, seed=3, T_base_cap=T_CAP))) == CHECKS
    )


# a PO sweep (po_synth, the first stroke of example 02 on the convex cylinder): the tool
# turns half a turn, back and half a turn again, so the wrist ends pi from where it began
_HALF_TURN_SWEEP = np.array([
    [-0.1267, -0.16, 0.0], [-0.1267, -0.0718, 0.0], [-0.1267, 0.0164, 0.0],
    [-0.1267, 0.1046, -0.3096], [-0.0824, 0.155, -1.587], [-0.0512, 0.1034, -2.9221],
    [-0.0512, 0.0152, -3.1416], [-0.0512, -0.073, -3.138], [-0.0506, -0.1589, -1.7832],
    [-0.0061, -0.0827, -0.4472], [0.0243, -0.0028, -0.1794], [0.0243, 0.0854, -0.0063],
    [0.0253, 0.1464, -2.8892], [0.0313, 0.0584, -3.0922], [0.034, -0.0297, -3.1265],
    [0.034, -0.1179, -3.1416],
])  # fmt: skip


def test_the_scrape_after_a_half_turn_sweep_is_reachable():
    """The station is a free move away: its joints are solved cold from the wound wrist
    and taken at the turn inside the limits nearest it.  Before, the solve landed wrist_3
    at -9.03 rad and the scrape was refused (joint_limit), ending the run."""
    from pushwiper import postprocess
    from pushwiper.curved_eval import curved_surface

    T = PinocchioExecutor.default_capture_pose()
    surface = curved_surface("convex", 0.5, T)
    ex = PinocchioExecutor.on_surface(
        surface, seed=0, camera_frame=CaptureFrame.orthographic(), T_base_cap=T
    )
    traj = aspi.interpolate(Stroke(_HALF_TURN_SWEEP), T, surface, ex.aspi_config)
    assert ex.execute(traj).fault is None
    rep = ex.run_primitive(postprocess.scrape(T, surface))
    q = rep.extra["q"]
    assert np.all((q >= ex.model.q_min) & (q <= ex.model.q_max))
    assert rep.extra["removed_m3"] >= 0.0


def test_a_wrist_wound_a_turn_up_unwinds_in_the_transfer():
    """The arm at the capture pose with wrist_3 a whole turn up (4.47 rad, the same pose)
    and a stroke that turns the tool by +3 rad: continuing from the arm's turn, wrist_3
    would pass +2 pi (refused); the executor's transfer is a joint move, so it plans the
    same poses a turn down, and the stroke runs."""
    ex = PinocchioExecutor(seed=0)
    q_wound = ex.q.copy()
    q_wound[5] += 2.0 * math.pi
    ex = PinocchioExecutor(seed=0, q_start=q_wound)
    acts = np.column_stack((np.linspace(-0.08, 0.08, 16), np.zeros(16), np.linspace(0, 3, 16)))
    traj = aspi.interpolate(Stroke(acts), T_CAP, None, ex.aspi_config)
    with pytest.raises(TrajectoryRefused, match="wrist_3") as err:  # the premise
        ex.model.solve_checked(traj.as_matrices(), traj.times, q_seed=ex.q)
    assert err.value.reason == "joint_limit"
    q_plan = ex.plan_joints(traj)
    assert np.all((q_plan >= ex.model.q_min) & (q_plan <= ex.model.q_max))
    assert q_plan[0, 5] < q_wound[5] - 5.0  # a turn down
    np.testing.assert_allclose(ex.model.fk_many(q_plan)[:, :3, 3], traj.positions, atol=1e-4)
    rep = ex.execute(traj)
    assert rep.fault is None
    q_run = np.asarray(rep.extra["q"])
    assert np.all((q_run >= ex.model.q_min) & (q_run <= ex.model.q_max))
