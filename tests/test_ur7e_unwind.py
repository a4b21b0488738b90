"""The real-UR7e executor unwinds a wound wrist before a motion (against the fake arm).

Strokes and scrapes that turn the tool the same way wind wrist_3 toward its +-2 pi
limit, and the free moves (Cartesian ``moveL``) keep the winding.  Truths used: a whole
turn of wrist_3 leaves the flange and the TCP pose where they are; the Pinocchio model's
joint limits (a motion the unwinding makes pass is refused without it); the exact
``ur_rtde`` call sequence.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from fake_rtde import FakeUR7e, InjectedFault, ur_rtde_arities
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pushwiper.errors import InvalidInputError, TrajectoryRefused
from pushwiper.executors import ur7e_unwind
from pushwiper.executors.ur7e import UR7eConfig, UR7eExecutor
from pushwiper.frames import ur_pose_to_transform
from pushwiper.trajectory import PoseTrajectory

START = (0.40, 0.0, 0.05, math.pi, 0.0, 0.0)  # 5 cm above the table, tool down


def wind(yaw0: float, yaw1: float, duration_s: float = 8.0) -> PoseTrajectory:
    """A 5 cm push on the table along base +x turning the tool about its z from ``yaw0``
    to ``yaw1`` [rad]."""
    t = np.arange(0.0, duration_s + 1e-9, 0.01)
    yaw = yaw0 + (yaw1 - yaw0) * t / duration_s
    R = Rotation.from_euler("x", math.pi) * Rotation.from_euler("z", yaw[:, None])
    pos = np.column_stack((0.40 + 0.05 * t / duration_s, np.zeros_like(t), np.zeros_like(t)))
    return PoseTrajectory(t, pos, R.as_quat())


def make(faults=(), tcp_offset=(0.0, 0.0, 0.15, 0.0, 0.0, 0.0), **cfg):
    """The fake cell starting at START with the joints the model's IK gives there."""
    pytest.importorskip("pinocchio")
    from pushwiper.executors.ur7e_fake import FAKE_Q
    from pushwiper.executors.ur7e_model import UR7eConfig as ModelConfig
    from pushwiper.executors.ur7e_model import UR7eModel

    model = UR7eModel(ModelConfig(tcp_pose=tuple(tcp_offset)))
    q0 = model.ik_trajectory(ur_pose_to_transform(np.array(START))[None], np.array(FAKE_Q)).q[0]
    cell = FakeUR7e(
        START, stiffness_n_per_m=5.0e3, faults=list(faults), tcp_offset=tcp_offset, initial_q=q0
    )
    ex = UR7eExecutor.fake(UR7eConfig(host="fake", **cfg), cell=cell)
    return ex, cell


def wound(**cfg):
    """An executor whose first push wound wrist_3 by +6 rad (to about 4.09 rad with the
    TCP on the flange axis)."""
    ex, cell = make(**cfg)
    assert ex.execute(wind(0.0, 6.0)).ok
    assert 3.5 < cell.q[5] < 4.5  # 3 rad more cross 2 pi
    return ex, cell


def test_a_wound_wrist_is_refused_without_unwinding_and_nothing_moves():
    ex, cell = wound(unwind_wrist=False)
    n_calls = len(cell.motion_calls())
    with pytest.raises(TrajectoryRefused, match="wrist_3") as info:
        ex.execute(wind(6.0, 9.0))
    assert info.value.reason == "joint_limit"
    assert len(cell.motion_calls()) == n_calls


def test_a_wound_wrist_unwinds_by_a_turn_at_its_pose_then_pushes(monkeypatch):
    ex, cell = wound()
    q_before, pose_before = cell.q.copy(), cell.pose()
    n_calls = len(cell.motion_calls())
    plan = ex.plan_motion(wind(6.0, 9.0))
    assert plan.unwind is not None
    assert "moveJ unwinding" in plan.describe()
    np.testing.assert_allclose(plan.unwind.to_q_rad - q_before, [0, 0, 0, 0, 0, -2 * math.pi])
    at_free_move = []  # where the arm is when the free move is sent
    move_l = ex.rtde_c.moveL

    def spy(*args):
        at_free_move.append((cell.pose(), cell.q.copy()))
        return move_l(*args)

    monkeypatch.setattr(ex.rtde_c, "moveL", spy)
    report = ex.execute(wind(6.0, 9.0))
    assert report.ok, report.message
    motion = cell.motion_calls()[n_calls:]
    assert [m for m, _ in motion][:2] == ["moveJ", "moveL"]  # the unwinding, the free move
    q_cmd, speed, _accel, asynchronous = motion[0][1]
    np.testing.assert_allclose(q_cmd, plan.unwind.to_q_rad)
    assert speed == ex.config.max_tcp_angular_speed_radps and asynchronous
    pose_then, q_then = at_free_move[0]
    np.testing.assert_allclose(q_then, plan.unwind.to_q_rad, atol=1e-9)
    np.testing.assert_allclose(pose_then[:3], pose_before[:3], atol=1e-9)  # same TCP pose
    R_then, R_before = (ur_pose_to_transform(np.array(p))[:3, :3] for p in (pose_then, pose_before))
    np.testing.assert_allclose(R_then, R_before, atol=1e-9)
    # the push then turned the unwound wrist by its 3 rad, inside the limits
    assert cell.q[5] == pytest.approx(q_before[5] - 2 * math.pi + 3.0, abs=1e-6)
    assert np.median(report.force_z_n[report.force_z_n > 1.0]) == pytest.approx(20.0, abs=2.0)


def test_the_unwinding_keeps_the_tcp_pose():
    """A whole turn of wrist_3 at the fake's pose: the TCP ends where it started and,
    with a TCP off the flange axis, circles it on the way (radius = the offset)."""
    ex, cell = make(tcp_offset=(0.03, 0.0, 0.15, 0.0, 0.0, 0.0))
    p0, R0 = cell.p.copy(), cell.R.copy()
    q = cell.q.copy()
    q[5] -= 2 * math.pi
    ex.rtde_c.moveJ(q.tolist(), 1.0, 1.0, True)
    axis_point = p0 - R0 @ np.array([0.03, 0.0, 0.0])  # the flange axis through the TCP plane
    radii = []
    for _ in range(700):
        ex.rtde_c.kickWatchdog()
        cell.advance(0.01)
        radii.append(np.linalg.norm(cell.p - axis_point))
    np.testing.assert_allclose(radii, 0.03, atol=1e-9)
    np.testing.assert_allclose(cell.p, p0, atol=1e-9)
    np.testing.assert_allclose(cell.R, R0, atol=1e-9)
    assert cell.q[5] == pytest.approx(q[5], abs=1e-9)


def test_no_unwinding_where_the_tcp_would_leave_the_box():
    """With the TCP 3 cm off the flange axis and the box's y edge 2 cm beside the
    pushes, the unwinding's circle leaves the box: the motion is refused as without it."""
    ex, _ = make(tcp_offset=(0.03, 0.0, 0.15, 0.0, 0.0, 0.0), workspace_min_m=(0.15, -0.02, -0.02))
    assert ex.execute(wind(0.0, 6.0)).ok
    with pytest.raises(TrajectoryRefused, match="wrist_3"):
        ex.plan_motion(wind(6.0, 9.0))
    ex2, _ = make(tcp_offset=(0.03, 0.0, 0.15, 0.0, 0.0, 0.0))
    assert ex2.execute(wind(0.0, 6.0)).ok
    assert ex2.plan_motion(wind(6.0, 9.0)).unwind is not None


def test_no_unwinding_for_a_motion_no_turn_makes_pass():
    """Winding 12.5 rad in one motion exceeds wrist_3's whole 4 pi range at any turn."""
    ex, _ = make()
    with pytest.raises(TrajectoryRefused, match="wrist_3"):
        ex.plan_motion(wind(0.0, 12.6, 14.0))


def test_a_fault_during_the_unwinding_runs_the_safety_path():
    ex, cell = wound()
    spike = InjectedFault("force_spike", at_s=cell.t + 2.0, duration_s=0.05)
    cell.faults.append(spike)
    n_calls = len(cell.motion_calls())
    report = ex.execute(wind(6.0, 9.0))
    assert report.fault == "over_force"
    names = [m for m, _ in cell.motion_calls()[n_calls:]]
    assert names == ["moveJ", "stopL", "servoStop", "moveL", "stopScript"]
    assert report.times.size == 0


def test_the_unwinding_is_refused_if_the_arm_moved_since_the_plan():
    """Joints 1 mrad or more from the plan's: refused, nothing sent (not even the retract)."""
    ex, cell = wound()
    traj = wind(6.0, 9.0)
    plan = ex.plan_motion(traj)
    cell.q[0] += 0.05  # e.g. someone jogged the base
    n_calls = len(cell.motion_calls())
    with pytest.raises(TrajectoryRefused, match="planned from") as info:
        ex._run_contact(traj, plan)
    assert info.value.reason == "unexpected_state"
    assert cell.motion_calls()[n_calls:] == []
    cell.q[0] -= 0.05
    assert ex._run_contact(traj, plan).ok  # the same plan runs from the planned joints


def test_the_movej_turns_wrist_3_alone_from_the_measured_joints():
    """Within the 1 mrad tolerance the measured joints are sent, wrist_3 turned: the
    moveJ moves no other joint (the fake refuses a moveJ that would)."""
    ex, cell = wound()
    traj = wind(6.0, 9.0)
    plan = ex.plan_motion(traj)
    cell.q[0] += 5e-4
    n_calls = len(cell.motion_calls())
    report = ex._run_contact(traj, plan)
    assert report.ok, report.message
    q_cmd = np.array(cell.motion_calls()[n_calls][1][0])
    np.testing.assert_array_equal(q_cmd[:5], cell.q[:5])
    assert q_cmd[5] - plan.unwind.from_q_rad[5] == pytest.approx(-2 * math.pi, abs=1e-12)


def test_an_unwinding_longer_than_the_move_timeout_is_refused_before_motion():
    ex, _ = wound(move_timeout_s=5.0)  # the turn takes 2 pi / 1 rad/s + 1 s = 7.3 s
    with pytest.raises(TrajectoryRefused, match="move_timeout_s"):
        ex.plan_motion(wind(6.0, 9.0))
    ex, _ = wound()
    assert ex.plan_motion(wind(6.0, 9.0)).unwind.duration_s == pytest.approx(
        2 * math.pi + 1.0, abs=1e-9
    )


def test_the_unwinding_holds_the_tcp_to_its_speed_limit_on_the_circle():
    """A TCP 15 cm off the flange axis under a 2 rad/s turn-rate limit: the moveJ runs at
    0.25 m/s / 0.15 m = 1.67 rad/s, and the fake's TCP never moves faster than 0.25 m/s."""
    ex, cell = wound(
        tcp_offset=(0.15, 0.0, 0.15, 0.0, 0.0, 0.0),
        max_tcp_angular_speed_radps=2.0,
        workspace_min_m=(0.15, -0.45, -0.02),
    )
    plan = ex.plan_motion(wind(6.0, 9.0))
    assert plan.unwind.speed_radps == pytest.approx(0.25 / 0.15)
    n_calls = len(cell.motion_calls())
    p = []
    advance = cell.advance

    def sampled(dt):
        advance(dt)
        p.append((cell.t, cell.p.copy(), cell.mode))

    cell.advance = sampled
    assert ex.execute(wind(6.0, 9.0)).ok
    assert cell.motion_calls()[n_calls][1][1] == pytest.approx(0.25 / 0.15)
    t = np.array([x[0] for x in p if x[2] == "joint"])
    pos = np.array([x[1] for x in p if x[2] == "joint"])
    speed = np.linalg.norm(np.diff(pos, axis=0), axis=1) / np.diff(t)
    assert 0.24 < speed.max() <= 0.25 * (1 + 1e-6)


@pytest.mark.parametrize("refuse", ["joints", "pose"])
def test_the_controllers_safety_limits_can_veto_the_unwinding(refuse):
    """The fake's controller refuses the unwound joints, or the circle's far side."""

    def limits(kind, value):
        if kind != refuse:
            return True
        if kind == "joints":
            return value[5] >= 0.0  # no wrist_3 below 0 (the unwound wrist is at -2.2 rad)
        return value[1] > -0.02  # no TCP at y < -2 cm

    ex, _ = wound(tcp_offset=(0.03, 0.0, 0.15, 0.0, 0.0, 0.0))
    ex.cell.safety_limits = limits
    with pytest.raises(TrajectoryRefused, match="safety limits"):
        ex.plan_motion(wind(6.0, 9.0))
    ex.cell.safety_limits = None
    plan = ex.plan_motion(wind(6.0, 9.0))
    assert plan.unwind is not None
    assert plan.safety_limits_checked >= 2 * math.pi / math.radians(5.0)  # the circle


def test_a_receive_loss_during_the_unwinding_stops_the_joint_move():
    ex, cell = wound()
    cell.faults.append(InjectedFault("connection_loss", at_s=cell.t + 2.0, interface="receive"))
    n_calls = len(cell.motion_calls())
    report = ex.execute(wind(6.0, 9.0))
    assert report.fault == "connection_lost"
    names = [m for m, _ in cell.motion_calls()[n_calls:]]
    assert names[:2] == ["moveJ", "stopJ"]
    assert cell.motion_calls()[n_calls + 1][1][0] == ex.config.stop_joint_decel_radps2
    assert names[-1] == "stopScript"


def test_an_unwinding_that_stops_short_or_runs_long_faults(monkeypatch):
    ex, cell = wound()
    move_j = ex.rtde_c.moveJ

    def short(q, speed, accel, asynchronous):  # the controller stops 0.1 rad early
        q = list(q)
        q[5] += 0.1
        return move_j(q, speed, accel, asynchronous)

    monkeypatch.setattr(ex.rtde_c, "moveJ", short)
    report = ex.execute(wind(6.0, 9.0))
    assert report.fault == "unwind_failed"
    assert [m for m, _ in cell.motion_calls()][-3:] == ["servoStop", "moveL", "stopScript"]

    ex, cell = wound(move_timeout_s=8.0)
    move_j = ex.rtde_c.moveJ
    monkeypatch.setattr(
        ex.rtde_c, "moveJ", lambda q, speed, accel, asyn: move_j(q, speed / 2, accel, asyn)
    )
    n_calls = len(cell.motion_calls())
    report = ex.execute(wind(6.0, 9.0))
    assert report.fault == "timeout"
    names = [m for m, _ in cell.motion_calls()[n_calls:]]
    assert names[:2] == ["moveJ", "stopJ"] and names[-1] == "stopScript"


def test_a_primitive_whose_later_piece_needs_it_unwinds_before_the_first():
    """Two pieces winding 6 -> 7 -> 9 rad from a wound wrist (4.09 rad): the second
    crosses +2 pi; planned again with the first piece unwound by -2 pi, both pass."""
    from types import SimpleNamespace

    def prim(a: PoseTrajectory, b: PoseTrajectory) -> SimpleNamespace:
        return SimpleNamespace(kind="wind", trajectory=a.then(b, gap_s=1.0), contact=(a, b))

    ex, cell = wound(unwind_wrist=False)
    with pytest.raises(TrajectoryRefused, match="wrist_3"):
        ex.run_primitive(prim(wind(6.0, 7.0, 3.0), wind(7.0, 9.0, 4.0)))
    ex, cell = wound()
    n_calls = len(cell.motion_calls())
    report = ex.run_primitive(prim(wind(6.0, 7.0, 3.0), wind(7.0, 9.0, 4.0)))
    assert report.ok, report.message
    names = [m for m, _ in cell.motion_calls()[n_calls:]]
    assert names[:2] == ["moveJ", "moveL"] and names.count("moveJ") == 1
    lo, hi = cell.wrist_range_rad
    assert -2 * math.pi <= lo and hi <= 2 * math.pi


def test_the_unwinding_calls_match_ur_rtde_signatures():
    """moveJ, stopJ, getActualQ and isJointsWithinSafetyLimits as the unwinding calls
    them exist in ur_rtde with
    those positional arities (runs when ur-rtde is installed)."""
    rtde_control = pytest.importorskip("rtde_control")
    rtde_receive = pytest.importorskip("rtde_receive")
    ex, cell = wound()
    ex.execute(wind(6.0, 9.0))
    ex.rtde_c.stopJ(1.0)  # as the unwinding's stop sends it
    real = {
        "control": rtde_control.RTDEControlInterface,
        "receive": rtde_receive.RTDEReceiveInterface,
    }
    seen = set()
    for iface, method, args in cell.calls:
        if method in ("moveJ", "stopJ", "getActualQ", "isJointsWithinSafetyLimits"):
            arities = ur_rtde_arities(getattr(real[iface], method), method)
            assert any(lo <= len(args) <= hi for lo, hi in arities), (method, args, arities)
            seen.add(method)
    assert seen == {"moveJ", "stopJ", "getActualQ", "isJointsWithinSafetyLimits"}


@settings(max_examples=12)
@given(st.lists(st.integers(-36, 36).map(lambda k: k / 4), min_size=3, max_size=5))
def test_strokes_winding_either_way_run_or_are_refused_as_the_limits_say(turns):
    """Brute force over chains of pushes turning the tool by ``turns`` [rad] each, up
    to 9 (the free moves between them do not turn it; the 12 chains of the ci profile
    make 23 plain pushes, 14 unwound and 4 refused): a push runs iff wrist_3 fits its
    range from where it is, or from a whole turn either way of it (the unwinding, whose
    own turn must fit too); otherwise it is refused before anything moves.  The fake's
    wrist never leaves +-2 pi."""
    two_pi = 2 * math.pi
    ex, cell = make()
    yaw = 0.0
    for d in turns:
        q5 = float(cell.q[5])
        fits = [k for k in (0, -1, 1) if all(abs(q5 + k * two_pi + x) <= two_pi for x in (0, d))]
        margins = [abs(abs(q5 + k * two_pi + x) - two_pi) for k in (0, -1, 1) for x in (0, d)]
        assume(min(margins) > 0.05)  # the model's wrist differs from the fake's by ~1e-3
        n_calls = len(cell.motion_calls())
        traj = wind(yaw, yaw + d, duration_s=max(2.0, abs(d) / 0.8))
        if not fits:
            with pytest.raises(TrajectoryRefused, match="wrist_3"):
                ex.execute(traj)
            assert len(cell.motion_calls()) == n_calls
            continue
        report = ex.execute(traj)
        assert report.ok, report.message
        unwound = [m for m, _ in cell.motion_calls()[n_calls:]].count("moveJ")
        assert unwound == (fits[0] != 0)
        # the arm ends a few mrad short of the last sample (the servo's lag)
        assert float(cell.q[5]) == pytest.approx(q5 + fits[0] * two_pi + d, abs=0.02)
        yaw += d
    lo, hi = cell.wrist_range_rad
    assert -two_pi <= lo and hi <= two_pi


# -- the plan's arithmetic (no kinematic model) ----------------------------------------
@given(st.floats(-7.0, 7.0), st.floats(-7.0, -0.5), st.floats(0.5, 7.0))
def test_candidate_turns_are_the_in_range_turns_nearest_the_middle_first(q5, lo, hi):
    turns = ur7e_unwind.candidate_turns(q5, lo, hi)
    brute = [k for k in (-1, 1) if lo <= q5 + k * 2 * math.pi <= hi]
    assert sorted(turns) == brute
    mid = 0.5 * (lo + hi)
    dist = [abs(q5 + k * 2 * math.pi - mid) for k in turns]
    assert dist == sorted(dist)


@given(st.floats(0.05, 10.0), st.floats(0.05, 5.0), st.floats(0.05, 5.0))
def test_turn_duration_is_the_time_a_trapezoid_covers_the_turn_in(turn, speed, accel):
    """The rest-to-rest profile of that duration, ramps at ``accel`` to the lower of
    ``speed`` and the triangle's peak, covers exactly the turn (its area)."""
    for d in (turn, -turn):
        T = ur7e_unwind.turn_duration(d, speed, accel)
        v_peak = min(speed, math.sqrt(turn * accel))
        area = v_peak * (T - v_peak / accel)  # two ramps + the cruise between them
        assert area == pytest.approx(turn, rel=1e-9)
        assert T >= turn / speed


@given(
    st.floats(-0.2, 0.2),
    st.floats(-0.2, 0.2),
    st.floats(0.0, 0.3),
    st.sampled_from([-2 * math.pi, 2 * math.pi, 1.0]),
)
def test_the_tcp_circle_keeps_its_radius_and_ends_where_it_starts(x, y, z, turn):
    from pushwiper.frames import ur_pose_to_transform as to_T

    T_ft = to_T(np.array([x, y, z, 0.1, -0.2, 0.3]))
    T_start = to_T(np.array([0.45, 0.05, 0.3, math.pi, 0.1, 0.0]))
    circle = ur7e_unwind.tcp_circle(T_start, T_ft, turn)
    np.testing.assert_allclose(circle[0], T_start, atol=1e-12)
    T_flange = T_start @ np.linalg.inv(T_ft)
    axis, origin = T_flange[:3, 2], T_flange[:3, 3]
    rel = circle[:, :3, 3] - origin
    radial = rel - np.outer(rel @ axis, axis)
    r = ur7e_unwind.tcp_radius_m(T_ft)
    np.testing.assert_allclose(np.linalg.norm(radial, axis=1), r, atol=1e-12)
    np.testing.assert_allclose(rel @ axis, z if abs(z) > 0 else 0.0, atol=1e-12)
    if abs(turn) == 2 * math.pi:
        np.testing.assert_allclose(circle[-1], T_start, atol=1e-12)
    step = np.linalg.norm(np.diff(circle[:, :3, 3], axis=0), axis=1)
    assert np.all(step <= r * ur7e_unwind.CIRCLE_STEP_RAD + 1e-12)


def test_plan_motion_checks_its_wrist_turn_argument():
    ex, _ = make()
    for bad in (2, True, 0.5):
        with pytest.raises(InvalidInputError, match="wrist_turn"):
            ex.plan_motion(wind(0.0, 1.0), wrist_turn=bad)
    with pytest.raises(InvalidInputError, match="measured start"):
        ex.plan_motion(wind(0.0, 1.0), start_q=np.zeros(6), wrist_turn=1)
    ex_off, _ = make(unwind_wrist=False)
    with pytest.raises(InvalidInputError, match="unwind_wrist"):
        ex_off.plan_motion(wind(0.0, 1.0), wrist_turn=1)
    plan = ex.plan_motion(wind(0.0, 1.0), wrist_turn=1)  # -1.91 rad + 2 pi: allowed
    assert plan.unwind.turn_rad == pytest.approx(2 * math.pi)
    assert ex.plan_motion(wind(0.0, 1.0), wrist_turn=0).unwind is None


@pytest.mark.parametrize("kind", ["nan_pose", "stale"])
def test_corrupt_or_frozen_receive_data_during_the_unwinding_stops_it(kind):
    """NaN or frozen receive data (pose and joints alike) during the moveJ: the free
    monitor stops it and the safety path runs."""
    ex, cell = wound()
    cell.faults.append(InjectedFault(kind, at_s=cell.t + 2.0))
    q5_before = float(cell.q[5])
    n_calls = len(cell.motion_calls())
    report = ex.execute(wind(6.0, 9.0))
    assert report.fault == {"nan_pose": "nan_input", "stale": "stale_measurement"}[kind]
    names = [m for m, _ in cell.motion_calls()[n_calls:]]
    assert names[0] == "moveJ" and names[1] in ("stopL", "stopJ")
    assert names[-1] == "stopScript"
    turned = q5_before - float(cell.q[5])  # the unwinding turns wrist_3 by -2 pi
    assert 0.3 < turned < 2 * math.pi - 1.0  # stopped a fraction of the way
