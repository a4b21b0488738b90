"""Regression tests (fake arm) for faults found by fault injection on the UR7e path.

Position-only playback speed (interpolation + the per-cycle ``command_speed`` guard), a
preload hidden by zeroing (``unexpected_contact``), the safety retract surviving a
transient control-link loss, and malformed / NaN-timestamp receive data.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from fake_rtde import FakeUR7e, InjectedFault

from pushwiper import postprocess
from pushwiper.control import ControllerConfig, ControlStatus
from pushwiper.errors import InvalidInputError
from pushwiper.executors.ur7e import UR7eConfig, UR7eExecutor
from pushwiper.trajectory import PoseTrajectory

DOWN_QUAT = (1.0, 0.0, 0.0, 0.0)
START = (0.40, 0.0, 0.05, math.pi, 0.0, 0.0)


def push(duration_s: float = 1.0) -> PoseTrajectory:
    t = np.arange(0.0, duration_s + 1e-9, 0.01)
    pos = np.column_stack((0.40 + 0.05 * t, 0 * t, 0 * t))
    return PoseTrajectory(t, pos, np.tile(DOWN_QUAT, (t.size, 1)))


def servo_speeds(cell: FakeUR7e) -> np.ndarray:
    calls = [a for m, a in cell.motion_calls() if m == "servoL"]
    p = np.array([a[0][:3] for a in calls])
    return np.linalg.norm(np.diff(p, axis=0), axis=1) / calls[0][3]


# -- D1: position-only playback ----------------------------------------------------------
@pytest.mark.parametrize("hz", [100.0, 500.0])
def test_rinse_servo_stream_runs_at_the_planned_speed(hz):
    prim = postprocess.rinse()
    cell = FakeUR7e(prim.trajectory.as_ur_poses()[0] + np.array([0, 0, 0.05, 0, 0, 0]))
    ex = UR7eExecutor.fake(
        UR7eConfig(host="fake", frequency_hz=hz),
        cell=cell,
        controller_config=ControllerConfig(rate_hz=hz),
    )
    report = ex.run_primitive(prim)
    assert report.fault is None
    planned = float(np.linalg.norm(prim.trajectory.velocities, axis=1).max())
    assert servo_speeds(cell).max() <= 1.05 * planned + 1e-9  # was 0.50 m/s at 500 Hz


def test_sparse_position_only_trajectory_is_interpolated():
    t = np.arange(0.0, 1.0 + 1e-9, 0.1)  # 10 Hz samples, 1.5 cm apart: 0.15 m/s
    pos = np.column_stack((0.40 + 0.15 * t, 0 * t, np.full_like(t, 0.05)))
    traj = PoseTrajectory(t, pos, np.tile(DOWN_QUAT, (t.size, 1)))
    cell = FakeUR7e((0.40, 0.0, 0.10, math.pi, 0.0, 0.0))
    ex = UR7eExecutor.fake(UR7eConfig(host="fake"), cell=cell)
    report = ex.run_primitive(SimpleNamespace(trajectory=traj, contact=(), kind="rinse"))
    assert report.fault is None
    assert servo_speeds(cell).max() <= 0.15 * 1.01  # was 1.5 m/s
    # the end point is still reached
    last = [a for m, a in cell.motion_calls() if m == "servoL"][-1][0]
    np.testing.assert_allclose(last[:3], pos[-1], atol=1e-9)


class _JumpingController:
    """Commands the measured pose, then one 5 mm jump (0.5 m/s at 100 Hz)."""

    phase = None
    fault_reason = None

    def __init__(self) -> None:
        self.command = np.eye(4)
        self.n = 0

    def reset(self, trajectory: PoseTrajectory) -> None:
        self.n = 0

    def step(self, T, wrench, t):
        self.command = np.array(T, dtype=float)
        if self.n >= 1:
            self.command[0, 3] += 0.005
        self.n += 1
        return ControlStatus.WORKING


def test_servo_command_faster_than_the_limit_is_never_sent():
    cell = FakeUR7e(START)
    ex = UR7eExecutor.fake(UR7eConfig(host="fake"), cell=cell)
    ex._controller = _JumpingController()  # a faulty controller, injected
    report = ex.execute(push())
    assert report.fault == "command_speed"
    servo = [a for m, a in cell.motion_calls() if m == "servoL"]
    assert len(servo) == 1  # the fast command was not sent
    tail = [m for m, _ in cell.motion_calls()][-3:]
    assert tail == ["servoStop", "moveL", "stopScript"]


# -- D2: a preload at the approach point ---------------------------------------------------
@pytest.mark.parametrize("table_z", [0.018, 0.0205])
def test_preload_at_the_approach_point_faults_before_zeroing(table_z):
    cell = FakeUR7e(START, table_z_m=table_z)
    ex = UR7eExecutor.fake(UR7eConfig(host="fake"), cell=cell)
    report = ex.execute(push())
    assert report.fault == "unexpected_contact"
    assert "zeroFtSensor" not in cell.methods()
    assert "servoL" not in cell.methods()
    assert cell.max_force_n < ex.config.max_force_n  # was 62.6 / 75.7 N
    assert cell.contact_force_base()[2] == pytest.approx(0.0)  # retracted


def test_no_preload_does_not_trip():
    cell = FakeUR7e(START)
    ex = UR7eExecutor.fake(UR7eConfig(host="fake"), cell=cell)
    assert ex.execute(push()).fault is None


@pytest.mark.parametrize("value", [0.0, -1.0, math.nan])
def test_max_zero_offset_is_validated(value):
    with pytest.raises(InvalidInputError):
        UR7eConfig(host="fake", max_zero_offset_n=value)


# -- D3: the safety retract under a transient control-link loss ----------------------------
@pytest.mark.parametrize("calls", [1, 3, 4, 5])
def test_retract_survives_a_short_control_link_loss(calls):
    fault = InjectedFault("connection_loss", at_s=2.5, interface="control", calls=calls)
    cell = FakeUR7e(START, faults=[fault])
    ex = UR7eExecutor.fake(UR7eConfig(host="fake"), cell=cell)
    report = ex.execute(push(3.0))
    assert report.fault == "connection_lost"
    motion = [m for m, _ in cell.motion_calls()]
    tail = motion[len(motion) - 1 - motion[::-1].index("servoStop") :]
    assert tail[0] == "servoStop" and tail[-1] == "stopScript"
    assert set(tail[1:-1]) == {"moveL"} and 1 <= len(tail) - 2 <= 4
    assert cell.pose()[2] > 0.03  # retracted (target ~ +46 mm), not pressed at -4 mm
    assert cell.contact_force_base()[2] == pytest.approx(0.0)


def test_retract_keeps_waiting_through_failed_polls():
    fault = InjectedFault("connection_loss", at_s=2.5, interface="control", calls=1)
    cell = FakeUR7e(START, faults=[fault])
    ex = UR7eExecutor.fake(UR7eConfig(host="fake"), cell=cell)
    c = ex.rtde_c
    real_moveL, real_progress = c.moveL, c.getAsyncOperationProgress
    state = {"moves": 0, "fail": 0}

    def moveL(*args, **kw):
        ok = real_moveL(*args, **kw)
        state["moves"] += 1
        if state["moves"] == 2:  # the safety retract was accepted: 5 polls now fail
            state["fail"] = 5
        return ok

    def progress():
        if state["fail"] > 0:
            state["fail"] -= 1
            raise RuntimeError("fake: control link lost")
        return real_progress()

    c.moveL, c.getAsyncOperationProgress = moveL, progress
    report = ex.execute(push(3.0))
    assert report.fault == "connection_lost"
    assert [m for m, _ in cell.motion_calls()][-3:] == ["servoStop", "moveL", "stopScript"]
    assert cell.pose()[2] > 0.03
    assert cell.contact_force_base()[2] == pytest.approx(0.0)


# -- minor: malformed data, NaN timestamps -------------------------------------------------
def _patch_after(ex, cell, name, value, at_s=2.0):
    real = getattr(ex.rtde_r, name)
    setattr(ex.rtde_r, name, lambda *a: value if cell.t >= at_s else real(*a))


@pytest.mark.parametrize("name", ["getActualTCPPose", "getActualTCPForce"])
def test_malformed_pose_or_wrench_is_a_nan_input_fault(name):
    cell = FakeUR7e(START)
    ex = UR7eExecutor.fake(UR7eConfig(host="fake"), cell=cell)
    _patch_after(ex, cell, name, [0.4, 0.0, 0.0, 0.0, 0.0])
    report = ex.execute(push(3.0))
    assert report.fault == "nan_input"
    assert "servoStop" in cell.methods()


def test_permanently_nan_timestamp_is_stale():
    cell = FakeUR7e(START)
    ex = UR7eExecutor.fake(UR7eConfig(host="fake"), cell=cell)
    _patch_after(ex, cell, "getTimestamp", math.nan)
    report = ex.execute(push(3.0))
    assert report.fault == "stale_measurement"
