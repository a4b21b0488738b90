"""Every injected fault x every motion phase of the UR7e executor, against the fake arm.

Phases: the free move to the capture pose (``observe``), the approach (free move to the
point above the first sample), settling (sensor zeroing pending), tracking (the contact
loop) and a station (the second contact piece of a scrape / squeeze primitive).  Faults:
every kind the fake injects.  Truth: the fault reason the executor must name, and the
safety path the fake records (stopL for a free move, then servoStop, a retract moveL
``retract_m`` up along -tool z, stopScript), after which the executor is latched.
The phase windows are measured on a nominal run of the same (deterministic) fake.
"""

from __future__ import annotations

import math
import os
import signal

import numpy as np
import pytest
from fake_rtde import FakeUR7e, InjectedFault

from pushwiper import postprocess
from pushwiper.camera import StillCamera
from pushwiper.errors import ExecutionFault
from pushwiper.executors.ur7e import UR7eConfig, UR7eExecutor, safety_mode_fault
from pushwiper.frames import CaptureFrame
from pushwiper.trajectory import PoseTrajectory

DOWN_QUAT = (1.0, 0.0, 0.0, 0.0)
START = (0.40, 0.0, 0.05, math.pi, 0.0, 0.0)
K_TABLE = 5.0e3

#: fault kind -> (InjectedFault keyword arguments, reason the executor must report)
FAULTS = {
    "force_spike": ({}, "over_force"),
    "connection_loss": ({"interface": "receive"}, "connection_lost"),
    "nan_pose": ({}, "nan_input"),
    "stale": ({}, "stale_measurement"),
    "protective_stop": ({}, "protective_stop"),
    "emergency_stop": ({}, "emergency_stop"),
    "reject_motion": ({}, "command_rejected"),
}
#: kinds after which the controller itself refuses to move the arm (no retract possible)
ARM_HALTED = ("protective_stop", "emergency_stop", "reject_motion")
PHASES = ("free_move", "approach", "settle", "track", "station")


class TimedCell(FakeUR7e):
    """The fake arm, also logging (method, simulated time, true TCP z) of every call."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.log: list[tuple[str, float, float]] = []

    def record(self, interface, method, args, *, is_input):
        self.log.append((method, self.t, float(self.p[2])))
        super().record(interface, method, args, is_input=is_input)

    def times(self, method: str) -> list[float]:
        return [t for m, t, _ in self.log if m == method]


def push(duration_s: float = 3.0, rate_hz: float = 100.0) -> PoseTrajectory:
    t = np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
    pos = np.column_stack((0.40 + 0.15 * t / duration_s, np.zeros_like(t), np.zeros_like(t)))
    return PoseTrajectory(t, pos, np.tile(DOWN_QUAT, (t.size, 1)))


def _station_primitive(kind: str):
    return postprocess.scrape() if kind == "scrape" else postprocess.squeeze()


def _scenario(phase: str):
    """-> (table_z_m, action(executor)) for a phase."""
    if phase == "free_move":
        return 0.0, _observe
    if phase == "station":
        prim = _station_primitive("scrape")
        return float(prim.contact[0].positions[:, 2].min()), lambda ex: ex.run_primitive(prim)
    return 0.0, lambda ex: ex.execute(push())


def _observe(ex: UR7eExecutor):
    img = np.full((48, 64, 3), 230, np.uint8)
    img[10:20, 30:40] = (30, 30, 200)
    ex.camera = StillCamera(img)
    ex.frame = CaptureFrame.pinhole((48, 64), 60.0, 60.0, 31.5, 23.5, 0.45)
    ex._detector = lambda im: im[:, :, 2].astype(int) > im[:, :, 0].astype(int) + 50
    return ex.observe()


def _make(faults=(), *, table_z_m=0.0, **cfg):
    cell = TimedCell(START, stiffness_n_per_m=K_TABLE, table_z_m=table_z_m, faults=list(faults))
    return UR7eExecutor.fake(UR7eConfig(host="fake", **cfg), cell=cell), cell


_WINDOWS: dict[str, tuple[float, float]] = {}


def phase_window(phase: str) -> tuple[float, float]:
    """(start, fault time) [s] of a phase, measured on a nominal run of the fake."""
    if phase in _WINDOWS:
        return _WINDOWS[phase]
    table_z, action = _scenario(phase)
    ex, cell = _make(table_z_m=table_z)
    result = action(ex)
    assert getattr(result, "fault", None) is None
    settle = ex.config.settle_s
    zero = cell.times("zeroFtSensor")
    move = cell.times("moveL")
    if phase == "free_move":
        t0, t1 = move[0], move[0] + 2.0  # the 4 s move from START up to the capture pose
    elif phase == "approach":
        t0, t1 = move[0], 0.5 * (move[0] + zero[0] - settle)
    elif phase == "settle":
        t0, t1 = zero[0] - settle, zero[0] - settle / 2.0
    elif phase == "track":
        t0 = cell.times("servoL")[0]
        t1 = t0 + 1.5
    else:  # station: the second contact piece at the scraper edge
        t0 = zero[1]
        t1 = t0 + 0.5
    _WINDOWS[phase] = (t0, t1)
    return t0, t1


def _motion_tail(cell) -> list[str]:
    motion = [m for m, _ in cell.motion_calls()]
    i = len(motion) - 1 - motion[::-1].index("servoStop")
    return motion[i:]


@pytest.mark.parametrize("phase", PHASES)
@pytest.mark.parametrize("kind", sorted(FAULTS))
def test_fault_in_every_phase_stops_safely(kind, phase):
    kw, reason = FAULTS[kind]
    t0, t1 = phase_window(phase)
    # a rejected command shows at the first command of the phase (or the next one)
    at = t0 if kind == "reject_motion" else t1
    table_z, action = _scenario(phase)
    ex, cell = _make([InjectedFault(kind, at_s=at, **kw)], table_z_m=table_z)
    if phase == "free_move":
        with pytest.raises(ExecutionFault) as info:
            action(ex)
        got, message = info.value.reason, str(info.value)
    else:
        report = action(ex)
        got, message = report.fault, report.message
    assert got == reason, message
    # the safety path: servoStop, a retract moveL, stopScript, in that order, last
    assert _motion_tail(cell) == ["servoStop", "moveL", "stopScript"], cell.motion_calls()[-6:]
    assert not cell.script_running
    z_stop = next(z for m, _, z in reversed(cell.log) if m == "servoStop")
    if kind in ARM_HALTED:
        assert "retract failed" in message  # attempted; the controller refused to move
        assert cell.pose()[2] == pytest.approx(z_stop, abs=1e-9)
    elif kind == "stale":  # retracts from the last pose it received (a few ms old)
        assert z_stop + ex.config.retract_m - 0.01 <= cell.pose()[2]
        assert cell.pose()[2] <= z_stop + ex.config.retract_m + 0.01
    else:  # the tool ended retract_m above where it stopped (tool z points down)
        assert cell.pose()[2] == pytest.approx(z_stop + ex.config.retract_m, abs=3e-3)
    # every free-move fault was stopped with stopL before the safety path
    if phase in ("free_move", "approach") and kind not in ("reject_motion",):
        motion = [m for m, _ in cell.motion_calls()]
        assert "stopL" in motion[: motion.index("servoStop")]
    with pytest.raises(ExecutionFault, match="recover"):
        ex.execute(push())


def test_phase_windows_are_where_they_claim():
    """The fault times land inside their phase: checked on the nominal timings."""
    a0, a1 = phase_window("approach")
    s0, s1 = phase_window("settle")
    k0, k1 = phase_window("track")
    assert a0 < a1 < s0 < s1 < k0 < k1


@pytest.mark.parametrize(
    ("name", "table_z", "make_prim"),
    [
        ("dab", 0.0, lambda T: postprocess.dab((0.0, 0.0), T)),
        ("squeeze", 0.03, lambda T: postprocess.squeeze(T)),
        ("rinse", 0.0, lambda T: postprocess.rinse(T)),
        ("scrape", 0.04, lambda T: postprocess.scrape(T)),
    ],
)
def test_primitives_run_and_fault_safely(name, table_z, make_prim):
    ex, cell = _make(table_z_m=table_z)
    prim = make_prim(ex.capture_transform)
    report = ex.run_primitive(prim)
    assert report.ok, report.message
    assert report.extra["primitive"] == name
    assert cell.methods("control").count("zeroFtSensor") == max(1, len(prim.contact or ()))
    # a force spike half a second into the first servo cycle of the primitive
    t_servo = cell.times("servoL")[0]
    ex, cell = _make([InjectedFault("force_spike", at_s=t_servo + 0.5)], table_z_m=table_z)
    report = ex.run_primitive(make_prim(ex.capture_transform))
    assert report.fault == "over_force", report.message
    assert _motion_tail(cell) == ["servoStop", "moveL", "stopScript"]


class _StuckController:
    """Controller-shaped object that holds the measured pose and never finishes."""

    phase = None
    fault_reason = None
    config = None

    def __init__(self) -> None:
        self.command = np.eye(4)

    def reset(self, trajectory) -> None:
        pass

    def step(self, T, wrench, t):
        from pushwiper.control import ControlStatus

        self.command[:] = T
        return ControlStatus.WORKING


def test_loop_timeout_is_a_fault():
    ex, cell = _make()
    ex._controller = _StuckController()
    report = ex.execute(push(duration_s=1.0))
    assert report.fault == "timeout", report.message
    assert report.duration_s == pytest.approx(1.0 + ex.config.loop_timeout_margin_s, abs=0.05)
    assert _motion_tail(cell) == ["servoStop", "moveL", "stopScript"]


def test_controller_no_contact_fault():
    # the table is 3 cm lower than the trajectory: the admittance runs out of travel (2 cm)
    ex, cell = _make(table_z_m=-0.03, workspace_min_m=(0.15, -0.45, -0.05))
    report = ex.execute(push())
    assert report.fault == "no_contact", report.message
    assert _motion_tail(cell) == ["servoStop", "moveL", "stopScript"]
    assert cell.max_force_n == 0.0


def test_controller_start_too_far_fault():
    # the approach ends 8 cm above the first sample; the controller allows 5 cm
    ex, cell = _make(approach_clearance_m=0.08)
    report = ex.execute(push())
    assert report.fault == "start_too_far", report.message
    assert cell.methods("control").count("servoL") == 0  # refused on the first cycle
    assert _motion_tail(cell) == ["servoStop", "moveL", "stopScript"]


def test_moveL_rejected_is_a_fault_before_anything_else_moves():
    ex, cell = _make([InjectedFault("reject_motion", at_s=0.0)])
    report = ex.execute(push())
    assert report.fault == "command_rejected" and "moveL was rejected" in report.message
    assert cell.methods("control").count("servoL") == 0


class _FailingReupload(TimedCell):
    def control_factory(self, hostname, frequency=-1.0):
        c = super().control_factory(hostname, frequency)

        def reupload():
            raise RuntimeError("fake RTDE: reuploadScript failed")

        c.reuploadScript = reupload
        return c


def test_reupload_failure_inside_the_safety_path():
    cell = _FailingReupload(START, stiffness_n_per_m=K_TABLE)
    ex = UR7eExecutor.fake(UR7eConfig(host="fake"), cell=cell)
    cell.script_running = False  # e.g. the watchdog stopped the idle script
    report = ex.execute(push())
    assert report.fault == "connection_lost", report.message
    assert "stopScript" in cell.methods("control")
    with pytest.raises(ExecutionFault, match="reuploadScript failed"):
        ex.recover()


def test_recover_refused_during_a_protective_stop():
    ex, _cell = _make([InjectedFault("protective_stop", at_s=2.0)])
    assert ex.execute(push()).fault == "protective_stop"
    with pytest.raises(ExecutionFault, match="reuploadScript"):
        ex.recover()


@pytest.mark.parametrize(
    ("mode", "reason"),
    [(1, None), (2, None), (3, "protective_stop"), (5, "safety_stop"), (7, "emergency_stop")],
)
def test_safety_mode_classification(mode, reason):
    assert safety_mode_fault(mode) == reason


# ---------------------------------------------------------------------------------------
# a second Ctrl-C during the safety stop
# ---------------------------------------------------------------------------------------
class _InterruptingFT:
    """External F/T source (tool axes, from the fake's truth) that raises Ctrl-C."""

    frame = "tool"

    def __init__(self, cell, after: int) -> None:
        self.cell, self.left = cell, after

    def read(self):
        self.left -= 1
        if self.left < 0:
            raise KeyboardInterrupt
        f = self.cell.R.T @ self.cell.contact_force_base()
        return np.concatenate((f, np.zeros(3))), self.cell.t

    def zero(self):
        pass


class _SecondInterruptCell(TimedCell):
    """servoStop raises KeyboardInterrupt (the second Ctrl-C) or sends a real SIGINT."""

    def __init__(self, *args, how: str, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.how = how

    def control_factory(self, hostname, frequency=-1.0):
        c = super().control_factory(hostname, frequency)
        servo_stop = c.servoStop

        def interrupted_stop(a=10.0):
            servo_stop(a)
            if self.how == "raise":
                raise KeyboardInterrupt
            os.kill(os.getpid(), signal.SIGINT)  # delivered at once in the main thread
            return True

        c.servoStop = interrupted_stop
        return c


@pytest.mark.parametrize("how", ["raise", "signal"])
def test_second_ctrl_c_during_the_stop_still_retracts_and_stops_the_script(how):
    cell = _SecondInterruptCell(START, stiffness_n_per_m=K_TABLE, how=how)
    ft = _InterruptingFT(cell, after=250)
    ex = UR7eExecutor.fake(UR7eConfig(host="fake", ft_source="external"), cell=cell, ft_sensor=ft)
    with pytest.raises(KeyboardInterrupt):
        ex.execute(push())
    assert _motion_tail(cell) == ["servoStop", "moveL", "stopScript"]
    z_stop = next(z for m, _, z in reversed(cell.log) if m == "servoStop")
    assert cell.pose()[2] == pytest.approx(z_stop + ex.config.retract_m, abs=3e-3)
    assert z_stop < 0.0  # it was pressed into the table when the Ctrl-C came
    assert not cell.script_running


def test_ctrl_c_during_the_stop_of_a_fault_is_raised_after_the_stop():
    # a fault (force spike) starts the safety stop; a Ctrl-C arrives during servoStop
    before = signal.getsignal(signal.SIGINT)
    cell = _SecondInterruptCell(
        START,
        stiffness_n_per_m=K_TABLE,
        how="signal",
        faults=[InjectedFault("force_spike", at_s=3.0)],
    )
    ex = UR7eExecutor.fake(UR7eConfig(host="fake"), cell=cell)
    with pytest.raises(KeyboardInterrupt, match="safety stop"):
        ex.execute(push())
    assert _motion_tail(cell) == ["servoStop", "moveL", "stopScript"]
    # the handler is restored: a later Ctrl-C acts as it did before
    assert signal.getsignal(signal.SIGINT) is before
