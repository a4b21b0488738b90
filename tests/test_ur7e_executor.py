"""The real-UR7e executor against the fake RTDE interfaces (no robot, no URSim).

Truths used: the spring law of the fake contact (F = k d), the configured limits, and
the exact ur_rtde call sequence the executor is meant to produce.
"""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest
from fake_rtde import MOTION_METHODS, FakeUR7e, InjectedFault, ur_rtde_arities
from hypothesis import given
from hypothesis import strategies as st

from pushwiper.errors import ExecutionFault, InvalidInputError, TrajectoryRefused
from pushwiper.executors.ur7e import UR7eConfig, UR7eExecutor, check_trajectory_limits
from pushwiper.trajectory import PoseTrajectory

DOWN_QUAT = (1.0, 0.0, 0.0, 0.0)  # tool z = base -z, tool x = base x (x, y, z, w)
START = (0.40, 0.0, 0.05, math.pi, 0.0, 0.0)  # 5 cm above the first contact point
K_TABLE = 5.0e3


def push(duration_s: float = 3.0, rate_hz: float = 100.0, length_m: float = 0.15, z: float = 0.0):
    """A straight push on the table plane z = 0 along base +x, tool pointing down."""
    t = np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
    x = 0.40 + length_m * t / duration_s
    pos = np.column_stack((x, np.zeros_like(t), np.full_like(t, z)))
    return PoseTrajectory(t, pos, np.tile(DOWN_QUAT, (t.size, 1)))


def make(faults=(), *, cell_kw=None, **cfg):
    cell = FakeUR7e(START, stiffness_n_per_m=K_TABLE, faults=list(faults), **(cell_kw or {}))
    cfg.setdefault("host", "fake")
    ex = UR7eExecutor.fake(UR7eConfig(**cfg), cell=cell)
    return ex, cell


def servo_poses(cell) -> np.ndarray:
    return np.array([a[0] for m, a in cell.motion_calls() if m == "servoL"]).reshape(-1, 6)


def assert_inside_box(poses: np.ndarray, cfg: UR7eConfig) -> None:
    assert poses.shape[0] > 0
    assert np.all(cfg.inside_workspace(poses[:, :3]))


# ---------------------------------------------------------------------------------------
# nominal run
# ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def nominal():
    make()[0].execute(push(duration_s=0.3, length_m=0.01))  # first-use imports, model build
    ex, cell = make()
    traj = push()
    w0 = time.perf_counter()
    report = ex.execute(traj)
    wall = time.perf_counter() - w0
    return ex, cell, traj, report, wall


def test_nominal_run_holds_20_n_and_tracks(nominal):
    _, cell, traj, report, _ = nominal
    assert report.ok, report.message
    phase = np.array(report.extra["phase"])
    track = np.nonzero(phase == "TRACK")[0]
    assert track.size > 0.9 * traj.duration * 100  # the whole trajectory was tracked
    settled = track[30:]  # 0.3 s after tracking starts
    fz = report.force_z_n[settled]
    assert np.all(np.abs(fz - 20.0) <= 2.0), (fz.min(), fz.max())
    # spring law of the fake: F = k d with d = penetration below the table
    pen = -report.achieved_positions[settled, 2]
    np.testing.assert_allclose(fz, K_TABLE * pen, atol=0.5)
    # x-y tracking against the reference sample the controller was following
    ref = report.extra["reference_positions"]
    err_xy = np.linalg.norm(report.achieved_positions[settled, :2] - ref[settled, :2], axis=1)
    assert err_xy.max() < 2e-3
    # the push covered the trajectory: ends at its last x within 2 mm
    assert abs(report.achieved_positions[track[-1], 0] - traj.positions[-1, 0]) < 2e-3
    assert not cell.watchdog_tripped
    assert cell.max_force_n < 25.0


def test_nominal_never_commands_outside_the_workspace(nominal):
    ex, cell, *_ = nominal
    assert_inside_box(servo_poses(cell), ex.config)
    moves = np.array([a[0] for m, a in cell.motion_calls() if m == "moveL"])
    assert np.all(ex.config.inside_workspace(moves[:, :3]))


def test_nominal_exact_call_sequence(nominal):
    _, cell, _, report, _ = nominal
    seq = " ".join(cell.methods()) + " "
    state = "getActualTCPPose getTimestamp getActualTCPForce getSafetyMode "
    poll = f"kickWatchdog getAsyncOperationProgress {state}"
    cycle = (
        "initPeriod getActualTCPPose getTimestamp getActualTCPForce getTimestamp getSafetyMode "
        "servoL kickWatchdog "
    )
    pattern = (
        "RTDEReceiveInterface RTDEControlInterface setWatchdog "  # connect
        "getActualTCPPose getTCPOffset getActualQ (isPoseWithinSafetyLimits )+"  # plan
        "isProgramRunning getActualTCPForce moveL "  # free move to the approach point
        f"({poll})+"
        f"getActualTCPForce (kickWatchdog {state})+"  # settle, monitored
        "getActualTCPForce zeroFtSensor "  # preload check against free air, then zero
        f"({cycle}waitPeriod )+{cycle}"  # the controller loop, last cycle ends FINISHED
        "servoStop $"
    )
    assert re.fullmatch(pattern, seq), seq[:400]
    calls = [(m, a) for i, m, a in cell.calls]
    assert calls[0] == ("RTDEReceiveInterface", ("fake", 100.0))
    assert calls[1] == ("RTDEControlInterface", ("fake", 100.0))
    assert calls[2] == ("setWatchdog", (10.0,))
    # moveL to the approach point: 1 cm above the first sample along -tool z, async
    (pose, speed, accel, asynchronous) = next(a for m, a in calls if m == "moveL")
    np.testing.assert_allclose(pose[:3], [0.40, 0.0, 0.01], atol=1e-12)
    assert (speed, accel, asynchronous) == (0.1, 0.5, True)
    servo = [a for m, a in calls if m == "servoL"]
    assert all(a[1:] == (0.0, 0.0, 0.01, 0.1, 300.0) for a in servo)
    assert len(servo) == len(report.times)
    # one servoL per 10 ms of simulated time
    np.testing.assert_allclose(np.diff(report.times), 0.01, atol=1e-9)


def test_nominal_loop_is_fast(nominal):
    *_, report, wall = nominal
    # > 5 s of simulated contact loop (approach, 3 s push, retract) in well under the
    # simulated time; the budget is generous for a loaded 2-core CI box
    assert report.duration_s > 5.0
    assert wall < report.duration_s / 2.0


# ---------------------------------------------------------------------------------------
# dry run
# ---------------------------------------------------------------------------------------
def test_dry_run_reads_state_and_never_moves():
    lines: list[str] = []
    cell = FakeUR7e(START)
    ex = UR7eExecutor.fake(UR7eConfig(host="fake", dry_run=True), cell=cell, log=lines.append)
    state = ex.read_state()
    np.testing.assert_allclose(state["tcp_pose"], START, atol=1e-12)
    report = ex.execute(push())
    assert report.ok and report.times.size == 0
    assert "servoL cycles" in lines[-1] and "moveL to approach" in lines[-1]
    plan = report.extra["plan"]
    assert plan.samples == 301 and plan.ik_checked
    np.testing.assert_allclose(plan.approach_pose[:3], [0.40, 0.0, 0.01], atol=1e-12)
    ex.close()
    # receive side only: the control interface (which takes control of the arm) is never built
    assert {i for i, _, _ in cell.calls} == {"receive"}
    assert cell.methods() == [
        "RTDEReceiveInterface",
        "getActualTCPPose",
        "getActualTCPForce",
        "getActualQ",
        "getTimestamp",
        "getRobotMode",
        "getSafetyMode",
        "isProtectiveStopped",
        "isEmergencyStopped",
        "getActualTCPPose",
        "getActualQ",
        "disconnect",
    ]
    assert cell.motion_calls() == []
    np.testing.assert_allclose(cell.pose(), START, atol=1e-12)


def test_dry_run_refuses_like_a_live_run():
    ex, cell = make(dry_run=True)
    good = push()
    bad = PoseTrajectory(good.times, good.positions + np.array([0.0, 0.0, 1.0]), good.quaternions)
    with pytest.raises(TrajectoryRefused, match="outside the workspace box"):
        ex.execute(bad)
    assert cell.motion_calls() == []


# ---------------------------------------------------------------------------------------
# refusals before motion
# ---------------------------------------------------------------------------------------
def test_refuses_outside_workspace_before_moving():
    ex, cell = make()
    traj = push()
    pos = traj.positions.copy()
    pos[150:, 1] = 0.6  # leaves the box (y_max 0.45) half way
    with pytest.raises(TrajectoryRefused) as info:
        ex.execute(PoseTrajectory(traj.times, pos, traj.quaternions))
    assert info.value.index == 150
    assert cell.motion_calls() == []


def test_refuses_too_fast_before_moving():
    ex, cell = make(max_tcp_speed_mps=0.2)
    with pytest.raises(TrajectoryRefused, match="max_tcp_speed_mps") as info:
        ex.execute(push(duration_s=0.5, length_m=0.15))  # 0.3 m/s
    assert info.value.index is not None
    assert cell.motion_calls() == []


def test_refuses_fast_rotation_before_moving():
    from scipy.spatial.transform import Rotation

    t = np.arange(0.0, 1.0 + 1e-9, 0.01)
    rot = Rotation.from_quat(DOWN_QUAT) * Rotation.from_rotvec(np.outer(3.0 * t, [0, 0, 1]))
    traj = PoseTrajectory(t, np.tile([0.45, 0.0, 0.0], (t.size, 1)), rot.as_quat())
    ex, cell = make()
    with pytest.raises(TrajectoryRefused, match="rad/s"):
        ex.execute(traj)
    assert cell.motion_calls() == []


def test_refuses_unreachable_with_the_kinematic_model():
    pytest.importorskip("pinocchio")
    # inside a (deliberately huge) box but 1.5 m from the base: beyond the arm's reach
    ex, cell = make(workspace_min_m=(-2.0, -2.0, -0.1), workspace_max_m=(2.0, 2.0, 1.0))
    traj = push(duration_s=0.05, length_m=0.002)
    far = PoseTrajectory(traj.times, traj.positions + np.array([1.1, 0.0, 0.0]), traj.quaternions)
    with pytest.raises(TrajectoryRefused, match=r"unreachable|joint"):
        ex.execute(far)
    assert cell.motion_calls() == []


def test_check_trajectory_limits_names_the_frame():
    """A trajectory in another frame is bad input (InvalidInputError), as it is for the
    proxy and Pinocchio executors, not a limit to replan around."""
    traj = push()
    cap = PoseTrajectory(traj.times, traj.positions, traj.quaternions, frame="capture")
    with pytest.raises(InvalidInputError, match="'capture'"):
        check_trajectory_limits(cap, UR7eConfig(host="x"))


# ---------------------------------------------------------------------------------------
# faults: servoStop, retract along -tool z, stopScript, in that order
# ---------------------------------------------------------------------------------------
FAULTS = {
    "force_spike": (
        InjectedFault("force_spike", at_s=3.0, magnitude_n=150.0, duration_s=0.05),
        "over_force",
    ),
    "connection_loss": (InjectedFault("connection_loss", at_s=3.0, calls=2), "connection_lost"),
    "nan_pose": (InjectedFault("nan_pose", at_s=3.0), "nan_input"),
    "stale": (InjectedFault("stale", at_s=3.0), "stale_measurement"),
}


def _safety_tail(cell) -> list[str]:
    motion = [m for m, _ in cell.motion_calls()]
    i = len(motion) - 1 - motion[::-1].index("servoStop")
    return motion[i:]


@pytest.mark.parametrize("kind", sorted(FAULTS))
def test_fault_runs_the_safety_path(kind):
    fault, reason = FAULTS[kind]
    ex, cell = make([fault])
    report = ex.execute(push())
    assert report.fault == reason, report.message
    assert report.extra["phase"][-1] == "TRACK"  # the fault hit during the push
    # after the last servoL: exactly servoStop, the retract moveL, stopScript
    assert _safety_tail(cell) == ["servoStop", "moveL", "stopScript"]
    methods = [m for m, _ in cell.motion_calls()]
    assert methods.index("servoStop") > max(i for i, m in enumerate(methods) if m == "servoL")
    # the retract target is retract_m above the last valid pose (tool z points down)
    last_servo_z = report.achieved_positions[-1, 2] if report.times.size else 0.0
    retract = [a for m, a in cell.motion_calls() if m == "moveL"][-1]
    assert retract[0][2] == pytest.approx(last_servo_z + ex.config.retract_m, abs=5e-3)
    assert retract[1] == ex.config.retract_speed_mps
    assert_inside_box(servo_poses(cell), ex.config)
    if kind != "stale":  # with frozen data the arm still moves, the fake's truth says so
        assert cell.pose()[2] > 0.04
    assert cell.pose()[2] > 0.04 and not cell.script_running
    # latched until recover()
    with pytest.raises(ExecutionFault, match="recover"):
        ex.execute(push())
    assert cell.max_force_n < 200.0


def test_permanent_connection_loss_attempts_every_safety_step():
    ex, cell = make([InjectedFault("connection_loss", at_s=3.0, interface="both")])
    report = ex.execute(push())
    assert report.fault == "connection_lost"
    tail = _safety_tail(cell)
    # each attempted although each raised; the retract's moveL is retried 3 times
    assert tail == ["servoStop", "moveL", "moveL", "moveL", "moveL", "stopScript"]
    assert "servoStop failed" in report.message and "stopScript failed" in report.message


def test_fault_during_free_move_stops_and_retracts():
    # the table is higher than the trajectory thinks: contact during the free move
    ex, cell = make(cell_kw={"table_z_m": 0.03})
    report = ex.execute(push())
    assert report.fault == "over_force"
    assert report.times.size == 0  # never reached the controller loop
    motion = [m for m, _ in cell.motion_calls()]
    assert motion == ["moveL", "stopL", "servoStop", "moveL", "stopScript"]


def test_command_outside_the_box_is_never_sent():
    # box floor 2 mm below the table: holding 20 N needs 4 mm of sponge compression
    ex, cell = make(workspace_min_m=(0.15, -0.45, -0.002))
    report = ex.execute(push())
    assert report.fault == "outside_workspace"
    assert_inside_box(servo_poses(cell), ex.config)
    assert _safety_tail(cell) == ["servoStop", "moveL", "stopScript"]


def test_recover_after_a_fault():
    ex, cell = make([InjectedFault("force_spike", at_s=3.0, duration_s=0.05)])
    assert ex.execute(push()).fault == "over_force"
    ex.recover()
    assert cell.script_running
    report = ex.execute(push())
    assert report.ok, report.message


class _InterruptingFT:
    """External F/T source (tool axes, from the fake's truth) that raises Ctrl-C."""

    frame = "tool"

    def __init__(self, cell, after: int) -> None:
        self.cell, self.left, self.zeroed = cell, after, 0

    def read(self):
        self.left -= 1
        if self.left < 0:
            raise KeyboardInterrupt
        f = self.cell.R.T @ self.cell.contact_force_base()
        return np.concatenate((f, np.zeros(3))), self.cell.t

    def zero(self):
        self.zeroed += 1


def test_ctrl_c_stops_retracts_and_propagates():
    cell = FakeUR7e(START, stiffness_n_per_m=K_TABLE)
    ft = _InterruptingFT(cell, after=250)
    ex = UR7eExecutor.fake(UR7eConfig(host="fake", ft_source="external"), cell=cell, ft_sensor=ft)
    with pytest.raises(KeyboardInterrupt):
        ex.execute(push())
    assert ft.zeroed == 1
    assert _safety_tail(cell) == ["servoStop", "moveL", "stopScript"]
    assert cell.pose()[2] > 0.04


def test_external_sensor_holds_20_n():
    cell = FakeUR7e(START, stiffness_n_per_m=K_TABLE)
    ft = _InterruptingFT(cell, after=10**9)
    ex = UR7eExecutor.fake(UR7eConfig(host="fake", ft_source="external"), cell=cell, ft_sensor=ft)
    report = ex.execute(push(duration_s=1.0, length_m=0.05))
    assert report.ok
    track = np.array(report.extra["phase"]) == "TRACK"
    assert np.all(np.abs(report.force_z_n[track][30:] - 20.0) <= 2.0)
    assert "zeroFtSensor" not in cell.methods()


def test_tool_frame_force_reading_is_configurable():
    ex, _ = make(rtde_force_frame="tool", cell_kw={"ft_frame": "tool", "force_noise_n": 0.3})
    report = ex.execute(push(duration_s=1.0, length_m=0.05))
    assert report.ok
    track = np.array(report.extra["phase"]) == "TRACK"
    assert np.all(np.abs(report.force_z_n[track][30:] - 20.0) <= 2.0)


def test_500_hz_holds_20_n():
    from pushwiper.control import ControllerConfig

    cell = FakeUR7e(START, stiffness_n_per_m=K_TABLE)
    ex = UR7eExecutor.fake(
        UR7eConfig(host="fake", frequency_hz=500.0),
        cell=cell,
        controller_config=ControllerConfig(rate_hz=500.0),
    )
    report = ex.execute(push(duration_s=1.0, rate_hz=500.0, length_m=0.05))
    assert report.ok, report.message
    np.testing.assert_allclose(np.diff(report.times), 0.002, atol=1e-9)
    track = np.array(report.extra["phase"]) == "TRACK"
    assert np.all(np.abs(report.force_z_n[track][150:] - 20.0) <= 2.0)
    assert all(a[3] == 0.002 for m, a in cell.motion_calls() if m == "servoL")


def test_watchdog_trip_while_idle_is_recovered_by_reupload():
    ex, cell = make()
    cell.sleep(1.0)  # the host "plans" for 1 s without talking to the arm
    assert cell.watchdog_tripped and not cell.script_running
    report = ex.execute(push(duration_s=1.0, length_m=0.05))
    assert report.ok
    m = cell.methods("control")
    assert m.index("reuploadScript") < m.index("moveL")
    assert m[m.index("reuploadScript") + 1] == "setWatchdog"


# ---------------------------------------------------------------------------------------
# primitives, observation, configuration
# ---------------------------------------------------------------------------------------
def test_scrape_primitive_runs_every_contact_piece():
    from pushwiper import postprocess

    prim = postprocess.scrape()
    # the fake's contact plane at the scraper edge's top
    ex, cell = make(cell_kw={"table_z_m": float(prim.params["edge_m"][2])})
    report = ex.run_primitive(prim)
    assert report.ok, report.message
    assert report.extra["pieces"] == len(prim.contact)
    assert cell.methods("control").count("zeroFtSensor") == len(prim.contact)
    assert_inside_box(servo_poses(cell), ex.config)


def test_observe_moves_to_the_capture_pose_and_detects():
    from pushwiper.camera import StillCamera
    from pushwiper.frames import CaptureFrame

    img = np.full((48, 64, 3), 230, np.uint8)
    img[10:20, 30:40] = (30, 30, 200)  # a red (BGR) blob
    frame = CaptureFrame.pinhole((48, 64), 60.0, 60.0, 31.5, 23.5, 0.45)
    ex, cell = make()
    ex.camera, ex.frame = StillCamera(img), frame
    ex._detector = lambda im: im[:, :, 2].astype(int) > im[:, :, 0].astype(int) + 50
    obs = ex.observe()
    assert obs.mask.sum() == 100 and obs.mask[15, 35]
    np.testing.assert_allclose(obs.T_base_cap[:3, 3], ex.config.capture_pose[:3], atol=1e-3)
    np.testing.assert_allclose(obs.T_base_cap[:3, 2], [0, 0, -1], atol=1e-6)  # looking down
    assert [m for m, _ in cell.motion_calls()] == ["moveL"]


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("frequency_hz", 250.0, "frequency_hz"),
        ("servo_lookahead_s", 0.5, "servo_lookahead_s"),
        ("servo_gain", 50.0, "servo_gain"),
        ("workspace_min_m", (1.0, 0.0, 0.0), "workspace_min_m"),
        ("capture_pose", (2.0, 0.0, 0.4, 0, 0, 0), "capture_pose"),
        ("ft_source", "magic", "ft_source"),
        ("rtde_force_sign", 0.5, "rtde_force_sign"),
        ("watchdog_min_hz", 1000.0, "watchdog_min_hz"),
        ("max_force_n", -1.0, "max_force_n"),
        ("move_speed_mps", 1.0, "move_speed_mps"),
    ],
)
def test_config_validation_names_the_field(field, value, match):
    with pytest.raises(InvalidInputError, match=match):
        UR7eConfig(host="x", **{field: value})


def test_constructor_checks_before_connecting():
    from pushwiper.control import ControllerConfig

    cell = FakeUR7e()
    with pytest.raises(InvalidInputError, match="rate_hz"):
        UR7eExecutor.fake(
            UR7eConfig(host="fake"), cell=cell, controller_config=ControllerConfig(rate_hz=500.0)
        )
    with pytest.raises(InvalidInputError, match="either config or host"):
        UR7eExecutor(UR7eConfig(host="a"), host="b")
    assert cell.calls == []  # nothing was connected
    ex = UR7eExecutor(
        host="10.0.0.2",
        rtde_control_factory=cell.control_factory,
        rtde_receive_factory=cell.receive_factory,
    )
    assert ex.config.host == "10.0.0.2" and cell.calls[0][2] == ("10.0.0.2", 100.0)


def test_external_source_needs_a_sensor():
    cell = FakeUR7e()
    with pytest.raises(InvalidInputError, match="ft_sensor"):
        UR7eExecutor.fake(UR7eConfig(host="fake", ft_source="external"), cell=cell)


def test_fake_calls_match_ur_rtde_signatures():
    """Import-compat check against the real bindings (runs when ur-rtde is installed):
    every method the executor calls on the fake exists in ur_rtde and accepts the number
    of positional arguments it was called with."""
    rtde_control = pytest.importorskip("rtde_control")
    rtde_receive = pytest.importorskip("rtde_receive")
    ex, cell = make([InjectedFault("force_spike", at_s=2.6, duration_s=0.05)])
    ex.execute(push(duration_s=0.5, length_m=0.02))  # nominal calls + the safety path
    ex.recover()
    ex.close()
    real = {
        "control": rtde_control.RTDEControlInterface,
        "receive": rtde_receive.RTDEReceiveInterface,
    }
    checked = set()
    for iface, method, args in cell.calls:
        if method in ("RTDEControlInterface", "RTDEReceiveInterface"):
            method = "__init__"
        assert hasattr(real[iface], method), f"{iface}.{method} is not in ur_rtde"
        arities = ur_rtde_arities(getattr(real[iface], method), method)
        assert arities, f"no signature parsed for {iface}.{method}"
        assert any(lo <= len(args) <= hi for lo, hi in arities), (iface, method, args, arities)
        checked.add(method)
    assert {"servoL", "moveL", "servoStop", "stopScript", "setWatchdog", "__init__"} <= checked
    assert MOTION_METHODS <= set(dir(rtde_control.RTDEControlInterface))


def test_conformance_suite_on_the_fake_arm():
    """The library's check_executor over the UR7e executor wired to the fake."""
    from pushwiper.camera import StillCamera
    from pushwiper.check_executor import check_executor
    from pushwiper.frames import CaptureFrame

    img = np.full((48, 64, 3), 200, np.uint8)
    img[20:30, 20:40] = (30, 30, 200)
    frame = CaptureFrame.pinhole((48, 64), 60.0, 60.0, 31.5, 23.5, 0.45)
    ex, _ = make()
    ex.camera, ex.frame = StillCamera(img, clock=ex.cell.clock), frame
    ex._detector = lambda im: im[:, :, 2].astype(int) > im[:, :, 0].astype(int) + 50
    assert check_executor(ex) == ["protocol", "observe", "execute", "refuse", "primitive"]


@given(
    pts=st.lists(
        st.tuples(st.floats(0.0, 1.0), st.floats(-0.6, 0.6), st.floats(-0.1, 0.7)),
        min_size=2,
        max_size=30,
    )
)
def test_workspace_refusal_names_the_first_sample_outside(pts):
    """Brute force: the refusal index is the first sample outside the box, or none."""
    cfg = UR7eConfig(host="x")
    p = np.array(pts)
    # 100 s between samples: at most 1.8 m / 100 s, far below the speed limits, so only
    # the workspace box can refuse (the limits themselves are capped, LIMIT_MAX)
    traj = PoseTrajectory(np.arange(len(p)) * 100.0, p, np.tile(DOWN_QUAT, (len(p), 1)))
    lo, hi = np.array(cfg.workspace_min_m), np.array(cfg.workspace_max_m)
    outside = [i for i, q in enumerate(p) if np.any(q < lo) or np.any(q > hi)]
    if outside:
        with pytest.raises(TrajectoryRefused) as info:
            check_trajectory_limits(traj, cfg)
        assert info.value.index == outside[0]
    else:
        check_trajectory_limits(traj, cfg)


def test_primitive_pieces_are_checked_in_the_ik_branch_the_arm_follows():
    """A piece after the first starts where the arm ends the previous one, in that piece's
    IK branch.  Two pieces winding the wrist 0 -> 6 -> 9 rad about tool z take wrist_3
    past +2 pi, as one piece 0 -> 9 does, and must be refused; seeded from the arm's joints
    *now*, the second piece's check used to solve the other wrist turn (2 pi lower) and
    pass."""
    pytest.importorskip("pinocchio")
    from types import SimpleNamespace

    from scipy.spatial.transform import Rotation

    def wind(yaw0: float, yaw1: float, duration_s: float = 8.0) -> PoseTrajectory:
        t = np.arange(0.0, duration_s + 1e-9, 0.01)
        yaw = yaw0 + (yaw1 - yaw0) * t / duration_s
        R = Rotation.from_euler("x", math.pi) * Rotation.from_euler("z", yaw[:, None])
        pos = np.column_stack((np.full_like(t, 0.45), np.zeros_like(t), np.zeros_like(t)))
        return PoseTrajectory(t, pos, R.as_quat())

    ex, _ = make(dry_run=True)
    with pytest.raises(TrajectoryRefused, match="wrist_3") as one:
        ex.plan_motion(wind(0.0, 9.0, 12.0))
    assert one.value.reason == "joint_limit"

    def prim(a: PoseTrajectory, b: PoseTrajectory) -> SimpleNamespace:
        return SimpleNamespace(kind="wind", trajectory=a.then(b, gap_s=1.0), contact=(a, b))

    with pytest.raises(TrajectoryRefused, match="wrist_3") as two:
        ex.run_primitive(prim(wind(0.0, 6.0), wind(6.0, 9.0)))
    assert two.value.reason == "joint_limit"
    # unwinding back is fine, and the plans carry the joints each piece ends at
    report = ex.run_primitive(prim(wind(0.0, 6.0), wind(6.0, 3.0)))
    plans = report.extra["plans"]
    assert all(p.ik_checked for p in plans)
    q6 = [float(p.end_q_rad[5]) for p in plans]
    assert q6[1] - q6[0] == pytest.approx(-3.0, abs=1e-6)  # continuous wrist, no 2 pi jump


def test_the_runner_times_strokes_below_the_executors_angular_speed_check():
    """A push whose yaw wanders between close waypoints (as policy samples do) turns
    faster than max_tcp_angular_speed_radps under ASPI's default timing and is refused;
    timed with the executor's aspi_config (what the runner uses) it passes, on the same
    path."""
    from pushwiper import aspi
    from pushwiper.frames import default_capture_pose

    rng = np.random.default_rng(8)
    steps = rng.uniform(0.0015, 0.014, 15)
    xy = np.vstack(([0.0, 0.0], np.cumsum(np.column_stack((steps, 0.0 * steps)), axis=0)))
    acts = np.column_stack(
        (xy - xy.mean(axis=0), -math.pi / 2 + np.cumsum(rng.normal(0, 0.08, 16)))
    )
    from pushwiper.executors.ur7e_fake import FakeUR7e as SimulatedCell

    cfg = UR7eConfig(host="fake")
    ex = UR7eExecutor.fake(cfg, cell=SimulatedCell((0.40, 0.0, 0.05, math.pi, 0.0, 0.0)))
    assert ex.aspi_config.max_turn_rate_radps < cfg.max_tcp_angular_speed_radps
    T = default_capture_pose()
    with pytest.raises(TrajectoryRefused, match="max_tcp_angular_speed_radps"):
        check_trajectory_limits(aspi.interpolate(acts, T), cfg)
    timed = aspi.interpolate(acts, T, config=ex.aspi_config)
    check_trajectory_limits(timed, cfg)  # does not raise
    np.testing.assert_allclose(
        timed.positions[[0, -1]], aspi.interpolate(acts, T).positions[[0, -1]]
    )


def test_arm_stroke_timing_follows_the_executors_angular_speed_check():
    from pushwiper.executors.ur7e_config import TURN_RATE_MARGIN, arm_stroke_timing
    from pushwiper.executors.ur7e_fake import FakeUR7e as SimulatedCell

    cfg = UR7eConfig(host="fake", max_tcp_angular_speed_radps=0.5)
    ex = UR7eExecutor.fake(cfg, cell=SimulatedCell((0.40, 0.0, 0.05, math.pi, 0.0, 0.0)))
    assert ex.aspi_config.max_turn_rate_radps == pytest.approx(TURN_RATE_MARGIN * 0.5)
    assert ex.aspi_config.max_centripetal_mps2 == ex.aspi_config.a_max_mps2
    assert arm_stroke_timing().max_turn_rate_radps == pytest.approx(TURN_RATE_MARGIN)
    with pytest.raises(InvalidInputError, match="max_tcp_angular_speed_radps"):
        arm_stroke_timing(0.0)
