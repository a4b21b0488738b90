"""The real UR7e executor over ``ur_rtde`` (extra ``ur``: ``pip install 'pushwiper[ur]'``).

One cycle of the paper on the arm::

    observe():  moveL to the capture pose -> camera image -> detect_stain -> Observation
    execute(traj):
        refuse (TrajectoryRefused) anything outside the workspace box, above the speed
        limits, unreachable or beyond the joint limits (Pinocchio model, when ``pin`` is
        installed), or outside the controller's safety limits -- before anything moves;
        moveL to a point ``approach_clearance_m`` above the first pose (along -tool z);
        settle, zero the F/T sensor (free of contact);
        hybrid controller loop at 100 or 500 Hz:  initPeriod -> getActualTCPPose, force
        -> checks (NaN, stale, over-force) -> controller.step -> command checks
        (workspace box, jump) -> servoL -> kickWatchdog -> waitPeriod;
        servoStop.
    run_primitive(p): the same for a post-processing primitive (scrape, dab, ...).

Safety: on any fault, exception or Ctrl-C the ``finally`` path runs ``servoStop``, a
retract of ``retract_m`` along -tool z (moveL), and ``stopScript``, each attempted even if
an earlier one failed, with SIGINT held back while they run (a second Ctrl-C is taken
after ``stopScript``, never in the middle of the sequence); every loop (free moves,
settling, the contact loop) reads the controller's safety mode and stops on a protective,
safeguard or emergency stop at once.  The executor then stays latched (every motion raises
:class:`~pushwiper.errors.ExecutionFault`) until :meth:`UR7eExecutor.recover`.  With
``dry_run=True`` only the *receive* interface is opened (the control interface, which
uploads a script and takes control of the arm, is never constructed): state is read and
the planned motion printed, nothing moves.

Frames: poses are in the controller's ``base`` frame (what RTDE reports), UR poses are
``(x, y, z, rx, ry, rz)`` with a rotation vector.  The F/T reading is converted to the
tool frame (see :mod:`pushwiper.executors.ft_sensor` for the stated assumption about
``getActualTCPForce``: base axes, payload-compensated, wrench on the tool).

``ur_rtde`` is imported only when no factories are injected; tests inject the fake of
:mod:`pushwiper.executors.ur7e_fake` and a simulated clock.
"""

from __future__ import annotations

import contextlib
import logging
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from pushwiper._validate import as_array, in_range, positive
from pushwiper.errors import (
    ExecutionFault,
    InvalidInputError,
    InvalidTypeError,
    TrajectoryRefused,
)
from pushwiper.executor import ExecutionReport, Observation
from pushwiper.executors.ur7e_math import matrix_to_pose, pose_to_matrix
from pushwiper.frames import CaptureFrame, transform_to_ur_pose, ur_pose_to_transform
from pushwiper.trajectory import PoseTrajectory

if TYPE_CHECKING:  # pragma: no cover
    from pushwiper.postprocess import StationConfig

#: Controller rates the executor accepts [Hz] (UR e-series: 500 Hz RTDE, 100 Hz paper).
FREQUENCIES_HZ = (100.0, 500.0)
#: Where the F/T wrench comes from.
FT_SOURCES = ("rtde", "external")
#: ``getSafetyMode`` values in which the arm may move (NORMAL, REDUCED); any other mode
#: (protective stop 3, recovery 4, safeguard stop 5, emergency stops 6/7, violation 8,
#: fault 9, three-position-enabling stops ...) ends a motion as a fault.
SAFETY_MODES_OK = (1, 2)
#: ``getSafetyMode`` values reported as an emergency stop.
EMERGENCY_STOP_MODES = (6, 7, 15, 20)
#: ``getSafetyMode`` value of a protective stop.
PROTECTIVE_STOP_MODE = 3


def safety_mode_fault(mode: int) -> str | None:
    """Fault reason for a UR safety mode (``getSafetyMode``), None if the arm may move."""
    if mode in SAFETY_MODES_OK:
        return None
    if mode == PROTECTIVE_STOP_MODE:
        return "protective_stop"
    if mode in EMERGENCY_STOP_MODES:
        return "emergency_stop"
    return "safety_stop"


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[list[int]]:
    """Hold SIGINT back for the duration (main thread only): a Ctrl-C arriving inside is
    recorded in the yielded list instead of raising in the middle of a safety sequence."""
    pending: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield pending
        return
    try:
        previous = signal.signal(signal.SIGINT, lambda signum, _frame: pending.append(signum))
    except (ValueError, OSError):  # no signal support here (embedded interpreter)
        yield pending
        return
    try:
        yield pending
    finally:
        signal.signal(signal.SIGINT, previous)


def _tuple(value: object, name: str, n: int) -> tuple[float, ...]:
    return tuple(float(v) for v in as_array(value, name, shape=(n,)))


@dataclass(frozen=True)
class UR7eConfig:
    """Connection, limits and stations of the real UR7e (SI units, base frame).

    Attributes:
        host: robot controller IP address or host name.
        frequency_hz: RTDE and controller rate, 100 or 500 [Hz].
        servo_lookahead_s: servoL lookahead time, in [0.03, 0.2] [s] (adds lag, smooths).
        servo_gain: servoL proportional gain, in [100, 2000].
        workspace_min_m, workspace_max_m: corners of the axis-aligned box (base frame)
            that every trajectory sample and every servo command must stay in [m].
        max_tcp_speed_mps: largest linear TCP speed a trajectory may ask for [m/s].
        max_tcp_angular_speed_radps: largest TCP rotation speed [rad/s].
        move_speed_mps, move_accel_mps2: moveL speed/acceleration for free moves.
        max_force_n: abort if the contact force magnitude exceeds this [N] (independent
            of the controller's own limit; a free move aborts on this change of force).
        max_torque_nm: abort if the torque magnitude exceeds this [N m].
        max_command_step_m: abort if a servo command is farther than this from the
            measured TCP [m] (guards against a controller jump).
        capture_pose: TCP pose at which the wrist camera sees the work area (UR pose).
        camera_in_tcp: camera optical frame in the TCP frame (UR pose; z = viewing
            direction, x = image columns, y = image rows); zeros = camera at the TCP.
        stations: :class:`pushwiper.postprocess.StationConfig` (scraper edge, rinse
            basin, squeeze plate, base frame) used by :meth:`UR7eExecutor.scrape`;
            None = the postprocess defaults (measure and set them for a real cell).
        scrape_after_execute: run :meth:`UR7eExecutor.scrape` at the end of every
            :meth:`UR7eExecutor.execute` (leave False when a runner scrapes itself).
        ft_source: ``"rtde"`` (``getActualTCPForce``) or ``"external"`` (a sensor object
            passed to the executor, e.g. :class:`~pushwiper.executors.ft_sensor.SerialFTSensor`).
        rtde_force_frame: axes of ``getActualTCPForce``: ``"base"`` (assumed) or ``"tool"``.
        rtde_force_sign: +1 if ``getActualTCPForce`` is the wrench on the tool (assumed).
        approach_clearance_m: the free move ends this far above the first pose [m].
        settle_s: wait after a free move before zeroing the sensor / taking a picture [s].
        retract_m: distance of the safety retract along -tool z [m].
        retract_speed_mps: speed of the safety retract [m/s].
        stop_decel_mps2: deceleration of servoStop/stopL [m/s^2].
        stale_after_s: a measurement whose timestamp has not advanced for this long is
            stale (fault) [s].
        watchdog_min_hz: RTDE watchdog frequency (``setWatchdog``); None = no watchdog.
        move_timeout_s: a free move that has not finished after this long is a fault [s].
        loop_timeout_margin_s: the contact loop may run this much longer than the
            trajectory before it is a fault [s].
        check_ik: run the Pinocchio IK/joint-limit/speed/singularity checks before motion
            when ``pin`` is installed.
        safety_limit_stride: ask the controller ``isPoseWithinSafetyLimits`` for every
            k-th trajectory sample (first and last always); 0 = never.
        tcp_offset_pose: TCP in the flange frame (UR pose) for the kinematic model when
            the control interface cannot be asked (dry run).
        dry_run: receive-only connection; print the plan, never move.
    """

    host: str
    frequency_hz: float = 100.0
    servo_lookahead_s: float = 0.1
    servo_gain: float = 300.0
    workspace_min_m: tuple[float, float, float] = (0.15, -0.45, -0.02)
    workspace_max_m: tuple[float, float, float] = (0.80, 0.45, 0.60)
    max_tcp_speed_mps: float = 0.25
    max_tcp_angular_speed_radps: float = 1.0
    move_speed_mps: float = 0.10
    move_accel_mps2: float = 0.5
    max_force_n: float = 60.0
    max_torque_nm: float = 8.0
    max_command_step_m: float = 0.02
    capture_pose: tuple[float, ...] = (0.45, 0.0, 0.45, math.pi, 0.0, 0.0)
    camera_in_tcp: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    stations: StationConfig | None = None
    scrape_after_execute: bool = False
    ft_source: str = "rtde"
    rtde_force_frame: str = "base"
    rtde_force_sign: float = 1.0
    approach_clearance_m: float = 0.01
    settle_s: float = 0.3
    retract_m: float = 0.05
    retract_speed_mps: float = 0.05
    stop_decel_mps2: float = 2.0
    stale_after_s: float = 0.05
    watchdog_min_hz: float | None = 10.0
    move_timeout_s: float = 30.0
    loop_timeout_margin_s: float = 5.0
    check_ik: bool = True
    safety_limit_stride: int = 10
    tcp_offset_pose: tuple[float, ...] = (0.0, 0.0, 0.15, 0.0, 0.0, 0.0)
    dry_run: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.host, str) or not self.host.strip():
            raise InvalidInputError(f"host must be a non-empty string, got {self.host!r}")
        if float(self.frequency_hz) not in FREQUENCIES_HZ:
            raise InvalidInputError(
                f"frequency_hz must be one of {FREQUENCIES_HZ}, got {self.frequency_hz}"
            )
        in_range(self.servo_lookahead_s, "servo_lookahead_s", 0.03, 0.2)
        in_range(self.servo_gain, "servo_gain", 100.0, 2000.0)
        lo = _tuple(self.workspace_min_m, "workspace_min_m", 3)
        hi = _tuple(self.workspace_max_m, "workspace_max_m", 3)
        if not all(a < b for a, b in zip(lo, hi, strict=True)):
            raise InvalidInputError(
                f"workspace_min_m must be < workspace_max_m on every axis, got {lo} and {hi}"
            )
        object.__setattr__(self, "workspace_min_m", lo)
        object.__setattr__(self, "workspace_max_m", hi)
        for name in (
            "max_tcp_speed_mps",
            "max_tcp_angular_speed_radps",
            "move_speed_mps",
            "move_accel_mps2",
            "max_force_n",
            "max_torque_nm",
            "max_command_step_m",
            "approach_clearance_m",
            "retract_m",
            "retract_speed_mps",
            "stop_decel_mps2",
            "stale_after_s",
            "move_timeout_s",
            "loop_timeout_margin_s",
        ):
            positive(getattr(self, name), name)
        positive(self.settle_s, "settle_s", allow_zero=True)
        if self.move_speed_mps > self.max_tcp_speed_mps:
            raise InvalidInputError(
                f"move_speed_mps ({self.move_speed_mps}) must not exceed max_tcp_speed_mps "
                f"({self.max_tcp_speed_mps})"
            )
        for name in ("capture_pose", "camera_in_tcp", "tcp_offset_pose"):
            object.__setattr__(self, name, _tuple(getattr(self, name), name, 6))
        if self.stations is not None and type(self.stations).__name__ != "StationConfig":
            raise InvalidTypeError(
                f"stations must be a postprocess.StationConfig or None, got {type(self.stations).__name__}"
            )
        cap = np.array(self.capture_pose[:3])
        if np.any(cap < np.array(lo)) or np.any(cap > np.array(hi)):
            raise InvalidInputError(
                f"capture_pose position {cap.tolist()} must lie inside the workspace box"
            )
        if self.ft_source not in FT_SOURCES:
            raise InvalidInputError(
                f"ft_source must be one of {FT_SOURCES}, got {self.ft_source!r}"
            )
        if self.rtde_force_frame not in ("base", "tool"):
            raise InvalidInputError(
                f"rtde_force_frame must be 'base' or 'tool', got {self.rtde_force_frame!r}"
            )
        if self.rtde_force_sign not in (1.0, -1.0):
            raise InvalidInputError(f"rtde_force_sign must be +1 or -1, got {self.rtde_force_sign}")
        if self.watchdog_min_hz is not None:
            positive(self.watchdog_min_hz, "watchdog_min_hz")
            if self.watchdog_min_hz > self.frequency_hz:
                raise InvalidInputError(
                    f"watchdog_min_hz ({self.watchdog_min_hz}) must not exceed frequency_hz "
                    f"({self.frequency_hz})"
                )
        if (
            isinstance(self.safety_limit_stride, bool)
            or not isinstance(self.safety_limit_stride, int)
            or self.safety_limit_stride < 0
        ):
            raise InvalidInputError(
                f"safety_limit_stride must be an int >= 0, got {self.safety_limit_stride!r}"
            )
        for name in ("scrape_after_execute", "check_ik", "dry_run"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidTypeError(f"{name} must be a bool, got {getattr(self, name)!r}")

    @property
    def period_s(self) -> float:
        """Control period [s]."""
        return 1.0 / self.frequency_hz

    def inside_workspace(self, positions: np.ndarray) -> np.ndarray:
        """(N,) bool: positions (N, 3) [m] inside the workspace box (boundary included)."""
        p = np.asarray(positions, dtype=float).reshape(-1, 3)
        return np.all(
            (p >= np.array(self.workspace_min_m)) & (p <= np.array(self.workspace_max_m)), axis=1
        )


@dataclass
class MotionPlan:
    """What :meth:`UR7eExecutor.execute` would do, computed before any motion.

    Attributes:
        start_pose: current TCP pose (UR pose) [m, rad].
        approach_pose: where the free move ends, above the first sample (UR pose).
        first_pose, last_pose: first and last trajectory samples (UR poses).
        samples: number of trajectory samples; duration_s: their time span [s].
        servo_cycles: control cycles the loop is expected to take.
        path_length_m: TCP path length [m]; max_speed_mps, max_angular_speed_radps: peaks.
        bbox_min_m, bbox_max_m: bounding box of the samples [m].
        ik_checked: whether the Pinocchio checks ran (and passed).
        safety_limits_checked: poses the controller checked with isPoseWithinSafetyLimits.
    """

    start_pose: np.ndarray
    approach_pose: np.ndarray
    first_pose: np.ndarray
    last_pose: np.ndarray
    samples: int
    duration_s: float
    servo_cycles: int
    path_length_m: float
    max_speed_mps: float
    max_angular_speed_radps: float
    bbox_min_m: np.ndarray
    bbox_max_m: np.ndarray
    ik_checked: bool = False
    safety_limits_checked: int = 0
    notes: list[str] = field(default_factory=list)

    def describe(self) -> str:
        """Human-readable summary (what ``--dry-run`` prints)."""

        def f(v: np.ndarray) -> str:
            return "(" + ", ".join(f"{x:.4f}" for x in np.asarray(v)) + ")"

        lines = [
            f"  current TCP pose      {f(self.start_pose)}",
            f"  moveL to approach     {f(self.approach_pose)}",
            f"  first / last sample   {f(self.first_pose)} / {f(self.last_pose)}",
            f"  samples {self.samples}, duration {self.duration_s:.3f} s, "
            f"~{self.servo_cycles} servoL cycles",
            f"  path {self.path_length_m:.4f} m, peak speed {self.max_speed_mps:.4f} m/s, "
            f"peak rotation {self.max_angular_speed_radps:.4f} rad/s",
            f"  bounding box          {f(self.bbox_min_m)} .. {f(self.bbox_max_m)} m",
            f"  IK/joint checks       {'passed' if self.ik_checked else 'not run (pin missing or disabled)'}",
            f"  safety-limit queries  {self.safety_limits_checked}",
        ]
        return "\n".join(lines + [f"  note: {n}" for n in self.notes])


def _angular_speeds(traj: PoseTrajectory) -> np.ndarray:
    if len(traj) < 2:
        return np.zeros(0)
    q = traj.quaternions
    dots = np.clip(np.abs(np.einsum("ij,ij->i", q[1:], q[:-1])), 0.0, 1.0)
    return 2.0 * np.arccos(dots) / np.diff(traj.times)


def check_trajectory_limits(traj: PoseTrajectory, config: UR7eConfig) -> None:
    """Raise :class:`TrajectoryRefused` if ``traj`` leaves the workspace box or the speed limits.

    Pure check on the trajectory samples (no robot needed); the index of the first
    offending sample is in ``.index``.
    """
    if not isinstance(traj, PoseTrajectory):
        raise InvalidTypeError(f"trajectory must be a PoseTrajectory, got {type(traj).__name__}")
    if traj.frame != "base":
        raise TrajectoryRefused(
            f"trajectory is expressed in frame {traj.frame!r}; the UR7e executor needs 'base'"
        )
    inside = config.inside_workspace(traj.positions)
    if not inside.all():
        i = int(np.nonzero(~inside)[0][0])
        raise TrajectoryRefused(
            f"sample {i} at {np.round(traj.positions[i], 4).tolist()} m lies outside the "
            f"workspace box {config.workspace_min_m} .. {config.workspace_max_m} m",
            index=i,
        )
    if len(traj) > 1:
        speed = np.linalg.norm(np.diff(traj.positions, axis=0), axis=1) / np.diff(traj.times)
        vel = np.linalg.norm(traj.velocities, axis=1)
        both = np.maximum(np.concatenate(([0.0], speed)), vel)
        bad = np.nonzero(both > config.max_tcp_speed_mps)[0]
        if bad.size:
            i = int(bad[0])
            raise TrajectoryRefused(
                f"sample {i} asks for {both[i]:.4f} m/s, above max_tcp_speed_mps "
                f"{config.max_tcp_speed_mps} m/s",
                index=i,
            )
        w = _angular_speeds(traj)
        bad = np.nonzero(w > config.max_tcp_angular_speed_radps)[0]
        if bad.size:
            i = int(bad[0]) + 1
            raise TrajectoryRefused(
                f"sample {i} rotates at {w[i - 1]:.4f} rad/s, above "
                f"max_tcp_angular_speed_radps {config.max_tcp_angular_speed_radps} rad/s",
                index=i,
            )


class _PositionPlayback:
    """Controller-shaped player of a position-level trajectory (no force control).

    Same ``reset`` / ``step`` / ``command`` interface as the hybrid controller; the
    command is the trajectory sample at time ``t`` (previous sample, no interpolation:
    the trajectory is sampled at the control rate)."""

    def __init__(self) -> None:
        self.command = np.eye(4)
        self.phase = None
        self.fault_reason = None

    def reset(self, trajectory: PoseTrajectory) -> None:
        self._T = trajectory.as_matrices()
        self._t = trajectory.times
        self.command[:] = self._T[0]

    def step(self, T_base_tcp: np.ndarray, wrench_tool: np.ndarray, t: float):
        from pushwiper.control import ControlStatus

        i = int(np.searchsorted(self._t, t, side="right")) - 1
        self.command[:] = self._T[min(max(i, 0), len(self._t) - 1)]
        return ControlStatus.FINISHED if t >= self._t[-1] else ControlStatus.WORKING


def _concat_reports(reports: list[ExecutionReport]) -> ExecutionReport:
    """One report from consecutive pieces (times shifted to continue each other)."""
    if len(reports) == 1:
        return reports[0]
    times, offset = [], 0.0
    for r in reports:
        if r.times.size:
            times.append(r.times - r.times[0] + offset)
            offset = times[-1][-1] + 1e-3
    cat = {
        name: np.concatenate([getattr(r, name) for r in reports])
        for name in (
            "achieved_positions",
            "commanded_positions",
            "force_z_n",
            "tracking_error_m",
            "force_error_n",
        )
    }
    faults = [r for r in reports if r.fault is not None]
    return ExecutionReport(
        times=np.concatenate(times) if times else np.zeros(0),
        duration_s=float(sum(r.duration_s for r in reports)),
        fault=faults[0].fault if faults else None,
        message="; ".join(r.message for r in reports if r.message),
        extra={
            "pieces": len(reports),
            "phase": [ph for r in reports for ph in r.extra.get("phase", [])],
        },
        **cat,
    )


def _offset_along_tool_z(T: np.ndarray, distance_m: float) -> np.ndarray:
    """``T`` moved by ``distance_m`` along its own z axis (negative = back, away from the surface)."""
    out = T.copy()
    out[:3, 3] = T[:3, 3] + distance_m * T[:3, 2]
    return out


class UR7eExecutor:
    """Executor protocol on a real UR7e (``ur_rtde``), with a camera and an F/T source.

    Args:
        config: a :class:`UR7eConfig`, or just the host string.
        host: the host, as a keyword (``make_executor("ur7e", host="192.168.1.10")``).
        controller_config: :class:`pushwiper.control.ControllerConfig` (its ``rate_hz``
            must equal ``config.frequency_hz``; default: the controller defaults at that rate).
        camera: a :class:`pushwiper.camera.Camera` (``read() -> (image_bgr, t)``); needed
            by :meth:`observe`.
        frame: the camera's calibrated :class:`~pushwiper.frames.CaptureFrame`.
        detector: ``image_bgr -> bool mask``; default :func:`pushwiper.mask.detect_stain`.
        ft_sensor: an external :class:`~pushwiper.executors.ft_sensor.FTSensor` (with
            ``config.ft_source="external"``).
        rtde_control_factory, rtde_receive_factory: ``(host, frequency) -> interface``;
            default the ``ur_rtde`` classes.  Inject a fake for tests.
        clock, sleep: time source [s] and sleep; inject a simulated clock for tests.
        log: where progress lines go (default: this module's logger, INFO).
    """

    name = "ur7e"
    #: the stain lies on the plane facing the camera (ASPI's default surface)
    surface = None

    def __init__(
        self,
        config: UR7eConfig | str | None = None,
        *,
        host: str | None = None,
        controller_config: object | None = None,
        camera: object | None = None,
        frame: CaptureFrame | None = None,
        detector: Callable[[np.ndarray], np.ndarray] | None = None,
        ft_sensor: object | None = None,
        rtde_control_factory: Callable[[str, float], object] | None = None,
        rtde_receive_factory: Callable[[str, float], object] | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        log: Callable[[str], None] | None = None,
    ) -> None:
        if config is None and host is not None:
            config = host
        elif config is not None and host is not None:
            raise InvalidInputError("give either config or host, not both")
        if isinstance(config, str):
            config = UR7eConfig(host=config)
        if not isinstance(config, UR7eConfig):
            raise InvalidTypeError(
                f"config must be a UR7eConfig or a host string, got {type(config).__name__}"
            )
        self.config = config
        if config.ft_source == "external" and ft_sensor is None:
            raise InvalidInputError("ft_source='external' needs an ft_sensor object")
        if config.ft_source == "rtde" and ft_sensor is not None:
            raise InvalidInputError("an ft_sensor was given but config.ft_source is 'rtde'")
        rate = getattr(controller_config, "rate_hz", config.frequency_hz)
        if not math.isclose(float(rate), config.frequency_hz):
            raise InvalidInputError(
                f"controller_config.rate_hz ({rate}) must equal config.frequency_hz "
                f"({config.frequency_hz})"
            )
        if frame is not None and not isinstance(frame, CaptureFrame):
            raise InvalidTypeError(f"frame must be a CaptureFrame, got {type(frame).__name__}")
        self.camera = camera
        self.frame = frame
        self._detector = detector
        self._clock = clock
        self._sleep = sleep
        self._log = log if log is not None else logging.getLogger(__name__).info
        self._controller_config = controller_config
        self._controller = None
        self._latched: str | None = None
        self._last_T: np.ndarray | None = None
        self._t_created = clock()
        self._closed = False
        self._interrupt_pending = False

        if rtde_receive_factory is None or (rtde_control_factory is None and not config.dry_run):
            from pushwiper._deps import require

            if rtde_receive_factory is None:
                rtde_receive_factory = require("rtde_receive", extra="ur").RTDEReceiveInterface
            if rtde_control_factory is None and not config.dry_run:
                rtde_control_factory = require("rtde_control", extra="ur").RTDEControlInterface
        self.rtde_r = rtde_receive_factory(config.host, config.frequency_hz)
        self.rtde_c = None
        if not config.dry_run:
            self.rtde_c = rtde_control_factory(config.host, config.frequency_hz)
            if config.watchdog_min_hz is not None:
                self.rtde_c.setWatchdog(config.watchdog_min_hz)
        if config.ft_source == "rtde":
            from pushwiper.executors.ft_sensor import RTDEForceSource

            self.ft = RTDEForceSource(
                self.rtde_r, self.rtde_c, frame=config.rtde_force_frame, sign=config.rtde_force_sign
            )
        else:
            self.ft = ft_sensor

    # -- construction helpers ---------------------------------------------------------
    @classmethod
    def fake(
        cls, config: UR7eConfig | None = None, *, cell: object | None = None, **kwargs
    ) -> UR7eExecutor:
        """An executor wired to :class:`~pushwiper.executors.ur7e_fake.FakeUR7e` (simulated clock)."""
        from pushwiper.executors.ur7e_fake import FakeUR7e

        cell = FakeUR7e() if cell is None else cell
        kwargs.setdefault("clock", cell.clock)
        kwargs.setdefault("sleep", cell.sleep)
        kwargs.setdefault("log", lambda _msg: None)
        ex = cls(
            config or UR7eConfig(host="fake"),
            rtde_control_factory=cell.control_factory,
            rtde_receive_factory=cell.receive_factory,
            **kwargs,
        )
        ex.cell = cell  # type: ignore[attr-defined]
        return ex

    @property
    def controller(self):
        """The :class:`pushwiper.control.HybridController` (built on first use)."""
        if self._controller is None:
            from pushwiper.control import ControllerConfig, HybridController

            cc = self._controller_config
            if cc is None:
                cc = ControllerConfig(rate_hz=self.config.frequency_hz)
            elif not math.isclose(float(cc.rate_hz), self.config.frequency_hz):
                raise InvalidInputError(
                    f"controller_config.rate_hz ({cc.rate_hz}) must equal "
                    f"config.frequency_hz ({self.config.frequency_hz})"
                )
            self._controller_config = cc
            self._controller = HybridController(cc)
        return self._controller

    # -- Executor protocol ------------------------------------------------------------
    @property
    def elapsed_s(self) -> float:
        return self._clock() - self._t_created

    @property
    def stations(self):
        """The cell's :class:`~pushwiper.postprocess.StationConfig` (``config.stations``),
        for a runner building post-processing primitives for this arm (None = defaults)."""
        return self.config.stations

    @property
    def capture_transform(self) -> np.ndarray:
        """Planned ``T_base_cap``: the configured capture pose times the camera mounting."""
        return ur_pose_to_transform(np.array(self.config.capture_pose)) @ ur_pose_to_transform(
            np.array(self.config.camera_in_tcp)
        )

    def read_state(self) -> dict:
        """Receive-side state: TCP pose, force, joints, timestamp, robot/safety mode."""
        r = self.rtde_r
        return {
            "tcp_pose": np.asarray(r.getActualTCPPose(), dtype=float),
            "tcp_force": np.asarray(r.getActualTCPForce(), dtype=float),
            "q": np.asarray(r.getActualQ(), dtype=float),
            "timestamp_s": float(r.getTimestamp()),
            "robot_mode": int(r.getRobotMode()),
            "safety_mode": int(r.getSafetyMode()),
            "protective_stop": bool(r.isProtectiveStopped()),
            "emergency_stop": bool(r.isEmergencyStopped()),
        }

    def observe(self) -> Observation:
        """Move to the capture pose, take a picture, detect the stain.

        The capture frame is the camera's optical frame at the *measured* TCP pose.  In a
        dry run the arm is not moved: the picture is taken wherever it is and the
        configured capture pose is used for ``T_base_cap``.
        """
        self._check_latch()
        if self.camera is None or self.frame is None:
            raise InvalidInputError("observe() needs a camera and its calibrated CaptureFrame")
        T_cap_tcp = ur_pose_to_transform(np.array(self.config.capture_pose))
        if self.config.dry_run:
            self._log(
                f"[dry run] would moveL to the capture pose {np.round(self.config.capture_pose, 4).tolist()}"
            )
            T_tcp = T_cap_tcp
        else:
            completed = False
            reason = "observe_failed"
            self._interrupt_pending = False
            try:
                self._begin_motion()
                self._move_to(T_cap_tcp, monitor="free")
                self._wait(self.config.settle_s, monitor=True)
                T_tcp = self._read_pose_checked()
                completed = True
            except (ExecutionFault, RuntimeError) as exc:  # ur_rtde: RuntimeError = lost link
                completed = True  # the safety stop runs here, its notes join the message
                if isinstance(exc, ExecutionFault):
                    reason, message = exc.reason, str(exc)
                else:
                    reason, message = "connection_lost", f"RTDE error: {exc}"
                note = self._safe_stop(reason)
                self._raise_deferred_interrupt()
                raise ExecutionFault(message + note, reason) from exc
            finally:
                if not completed:  # Ctrl-C or an unexpected error
                    self._safe_stop(reason)
            self._raise_deferred_interrupt()
        image, _t_img = self.camera.read()
        if self.rtde_c is not None:
            self.rtde_c.kickWatchdog()
        mask = self._detect(image)
        if mask.shape != self.frame.image_shape:
            raise InvalidInputError(
                f"detected mask shape {mask.shape} does not match the camera frame "
                f"{self.frame.image_shape}; calibrate the frame at the camera resolution"
            )
        T_base_cap = T_tcp @ ur_pose_to_transform(np.array(self.config.camera_in_tcp))
        return Observation(mask, T_base_cap, self.frame, self.elapsed_s, image)

    def execute(self, trajectory: PoseTrajectory) -> ExecutionReport:
        """Run a pushing trajectory under the hybrid controller (refused before motion if unsafe)."""
        self._check_latch()
        plan = self.plan_motion(trajectory)
        if self.config.dry_run:
            self._log("[dry run] planned motion (nothing is sent):\n" + plan.describe())
            return ExecutionReport(message="dry run: nothing moved", extra={"plan": plan})
        report = self._run_contact(trajectory, plan)
        if report.ok and self.config.scrape_after_execute:
            report.extra["scrape"] = self.scrape()
        return report

    def run_primitive(self, primitive) -> ExecutionReport:
        """Run a :class:`pushwiper.postprocess.Primitive` with the same controller and checks.

        Every piece is checked before the first one moves.  The primitive's ``contact``
        trajectories run one after the other under the hybrid controller (each with its
        own free move, sensor zeroing and approach); a primitive without contact pieces
        (the rinse) plays its position-level ``trajectory`` with servoL.
        """
        traj = getattr(primitive, "trajectory", None)
        if not isinstance(traj, PoseTrajectory):
            raise InvalidTypeError("primitive must have a PoseTrajectory 'trajectory' attribute")
        self._check_latch()
        kind = getattr(primitive, "kind", "primitive")
        pieces = tuple(getattr(primitive, "contact", ()) or ())
        check_trajectory_limits(traj, self.config)
        if pieces:
            # piece k starts where the controller's retract after piece k-1 ends
            lift = float(getattr(self.controller.config, "retract_height_m", 0.0))
            plans, start = [], None
            for c in pieces:
                plans.append(self.plan_motion(c, start))
                start = transform_to_ur_pose(
                    _offset_along_tool_z(ur_pose_to_transform(plans[-1].last_pose), -lift)
                )
        else:
            plans = [self.plan_motion(traj)]
        if self.config.dry_run:
            text = "\n".join(p.describe() for p in plans)
            self._log(f"[dry run] planned {kind}, {len(plans)} piece(s) (nothing is sent):\n{text}")
            return ExecutionReport(message=f"dry run: {kind} not executed", extra={"plans": plans})
        if not pieces:
            report = self._run_contact(traj, plans[0], position_only=True)
        else:
            reports = []
            for c, plan in zip(pieces, plans, strict=True):
                reports.append(self._run_contact(c, plan))
                if not reports[-1].ok:
                    break
            report = _concat_reports(reports)
        report.extra["primitive"] = kind
        return report

    def scrape(self) -> ExecutionReport:
        """Scrape the sponge at the configured scraper edge (``config.stations``)."""
        from pushwiper import postprocess

        return self.run_primitive(postprocess.scrape(stations=self.config.stations))

    def close(self) -> None:
        """Stop the control script and disconnect both interfaces (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self.rtde_c is not None:
            for call in (self.rtde_c.stopScript, self.rtde_c.disconnect):
                try:
                    call()
                except Exception as exc:  # closing must not raise
                    self._log(f"close: {exc}")
        try:
            self.rtde_r.disconnect()
        except Exception as exc:
            self._log(f"close: {exc}")

    def __enter__(self) -> UR7eExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def recover(self) -> None:
        """After a fault: re-upload the control script, re-arm the watchdog, clear the latch."""
        if self.rtde_c is None:
            return
        try:
            ok = self.rtde_c.reuploadScript()
            if ok and self.config.watchdog_min_hz is not None:
                self.rtde_c.setWatchdog(self.config.watchdog_min_hz)
        except RuntimeError as exc:
            raise ExecutionFault(f"reuploadScript failed: {exc}", "connection_lost") from exc
        if not ok:
            raise ExecutionFault("reuploadScript failed", "connection_lost")
        self._latched = None

    # -- planning and checks (no motion) ---------------------------------------------
    def plan_motion(self, traj: PoseTrajectory, start_pose: np.ndarray | None = None) -> MotionPlan:
        """Check ``traj`` against every limit and describe the motion; raises before motion.

        Checks: frame, workspace box and speed limits of the samples
        (:func:`check_trajectory_limits`); the approach point inside the box; IK, joint
        limits, joint speeds and singularities along the free move and the trajectory
        (Pinocchio, if installed and ``check_ik``); the controller's own safety limits
        (``isPoseWithinSafetyLimits``, not in a dry run).  ``start_pose`` (UR pose): where
        the free move starts (default: the measured TCP pose).
        """
        cfg = self.config
        check_trajectory_limits(traj, cfg)
        T_all = traj.as_matrices()
        T_app = _offset_along_tool_z(T_all[0], -cfg.approach_clearance_m)
        if not cfg.inside_workspace(T_app[:3, 3])[0]:
            raise TrajectoryRefused(
                f"approach point {np.round(T_app[:3, 3], 4).tolist()} m lies outside the workspace box",
                index=0,
            )
        if start_pose is None:
            start = np.asarray(self.rtde_r.getActualTCPPose(), dtype=float)
        else:
            start = as_array(start_pose, "start_pose", shape=(6,))
        if start.shape != (6,) or not np.all(np.isfinite(start)):
            raise TrajectoryRefused(f"the measured TCP pose is invalid: {start.tolist()}")
        T_start = ur_pose_to_transform(start)
        poses = traj.as_ur_poses()
        ur_traj_len = float(np.linalg.norm(np.diff(traj.positions, axis=0), axis=1).sum())
        speeds = np.linalg.norm(traj.velocities, axis=1)
        w = _angular_speeds(traj)
        plan = MotionPlan(
            start_pose=start,
            approach_pose=transform_to_ur_pose(T_app),
            first_pose=poses[0],
            last_pose=poses[-1],
            samples=len(traj),
            duration_s=traj.duration,
            servo_cycles=math.ceil(traj.duration * cfg.frequency_hz) + 1,
            path_length_m=ur_traj_len,
            max_speed_mps=float(speeds.max()),
            max_angular_speed_radps=float(w.max()) if w.size else 0.0,
            bbox_min_m=traj.positions.min(axis=0),
            bbox_max_m=traj.positions.max(axis=0),
        )
        if not cfg.inside_workspace(start[:3])[0]:
            plan.notes.append("the arm is currently outside the workspace box")
        self._check_kinematics(T_start, T_app, traj, plan)
        if self.rtde_c is not None and cfg.safety_limit_stride > 0:
            idx = sorted({0, len(traj) - 1, *range(0, len(traj), cfg.safety_limit_stride)})
            for i in [-1, *idx]:
                pose = transform_to_ur_pose(T_app) if i < 0 else poses[i]
                if not self.rtde_c.isPoseWithinSafetyLimits(pose.tolist()):
                    raise TrajectoryRefused(
                        f"the controller reports sample {max(i, 0)} outside its safety limits "
                        f"(isPoseWithinSafetyLimits): {np.round(pose, 4).tolist()}",
                        index=max(i, 0),
                    )
                plan.safety_limits_checked += 1
        return plan

    def _check_kinematics(
        self, T_start: np.ndarray, T_app: np.ndarray, traj: PoseTrajectory, plan: MotionPlan
    ) -> None:
        from pushwiper._deps import is_available

        if not self.config.check_ik or not is_available("pinocchio"):
            return
        from pushwiper.executors.ur7e_model import UR7eConfig as ModelConfig
        from pushwiper.executors.ur7e_model import UR7eModel

        tcp = self.config.tcp_offset_pose
        if self.rtde_c is not None:
            tcp = tuple(float(v) for v in self.rtde_c.getTCPOffset())
        model = UR7eModel(ModelConfig(tcp_pose=tcp))
        # the free move, sampled along its straight line at move speed, then the trajectory
        dist = float(np.linalg.norm(T_app[:3, 3] - T_start[:3, 3]))
        n_move = max(2, math.ceil(dist / 0.01) + 1)
        s = np.linspace(0.0, 1.0, n_move)
        from scipy.spatial.transform import Rotation, Slerp

        rots = Slerp([0.0, 1.0], Rotation.from_matrix([T_start[:3, :3], T_app[:3, :3]]))(s)
        T_move = np.tile(np.eye(4), (n_move, 1, 1))
        T_move[:, :3, :3] = rots.as_matrix()
        T_move[:, :3, 3] = T_start[:3, 3] + s[:, None] * (T_app[:3, 3] - T_start[:3, 3])
        t_move = s * max(dist / self.config.move_speed_mps, 1e-3)
        # the descent from the approach point to the first sample takes at least
        # clearance / max speed
        t_traj = (
            traj.times
            - traj.times[0]
            + t_move[-1]
            + max(self.config.approach_clearance_m / self.config.max_tcp_speed_mps, 1e-3)
        )
        T_targets = np.concatenate((T_move, traj.as_matrices()))
        times = np.concatenate((t_move, t_traj))
        q_seed = np.asarray(self.rtde_r.getActualQ(), dtype=float)
        try:
            model.solve_checked(T_targets, times, q_seed)
        except TrajectoryRefused as exc:
            k = exc.index
            where = (
                "the free move to the approach point"
                if k is not None and k < n_move
                else f"trajectory sample {None if k is None else k - n_move}"
            )
            err = TrajectoryRefused(
                f"{exc} (in {where})", index=None if k is None else max(k - n_move, 0)
            )
            err.reason = getattr(exc, "reason", "kinematics")  # type: ignore[attr-defined]
            raise err from exc
        plan.ik_checked = True

    # -- motion internals ----------------------------------------------------------------
    def _check_latch(self) -> None:
        if self._latched is not None:
            raise ExecutionFault(
                f"the executor stopped after a fault ({self._latched}); call recover() first",
                self._latched,
            )

    def _begin_motion(self) -> None:
        self._check_latch()
        if self.rtde_c is None:
            raise ExecutionFault("no control interface (dry run)", "dry_run")
        try:
            if not self.rtde_c.isProgramRunning():
                # e.g. the watchdog stopped the idle script while the host was planning
                self._log("control script not running: re-uploading it")
                if not self.rtde_c.reuploadScript():
                    raise ExecutionFault(
                        "the control script is not running and could not be re-uploaded",
                        "connection_lost",
                    )
                if self.config.watchdog_min_hz is not None:
                    self.rtde_c.setWatchdog(self.config.watchdog_min_hz)
        except RuntimeError as exc:
            raise ExecutionFault(
                f"the control script could not be (re)started: {exc}", "connection_lost"
            ) from exc

    def _detect(self, image: np.ndarray) -> np.ndarray:
        if self._detector is not None:
            from pushwiper._validate import as_mask

            return as_mask(self._detector(image), "detector output")
        from pushwiper.mask import detect_stain

        return detect_stain(image)

    def _read_pose_checked(self) -> np.ndarray:
        pose = np.asarray(self.rtde_r.getActualTCPPose(), dtype=float)
        if pose.shape != (6,) or not np.all(np.isfinite(pose)):
            raise ExecutionFault(f"non-finite TCP pose {pose.tolist()}", "nan_input")
        T = ur_pose_to_transform(pose)
        self._last_T = T
        return T

    def _wait(self, seconds: float, *, monitor: bool = False) -> None:
        """Wait ``seconds``, kicking the watchdog every control period.

        ``monitor``: also check every period, as during a free move, that the data is
        fresh and finite, that the force has not changed by more than ``max_force_n``
        and that the controller is not in a safety stop (stopL + ExecutionFault)."""
        check = self._free_monitor() if monitor else None
        end = self._clock() + seconds
        while (remaining := end - self._clock()) > 1e-6:
            self.rtde_c.kickWatchdog()
            if check is not None:
                check(self._clock())
            self._sleep(min(self.config.period_s, remaining))

    def _free_monitor(self) -> Callable[[float], np.ndarray]:
        """A checker of one cycle of receive data while the arm moves freely (or rests).

        Each call reads the pose, timestamp, force and safety mode; on a safety stop,
        stale timestamps (not advancing for ``stale_after_s``), NaN, or a change of force
        above ``max_force_n`` since the monitor was made it sends stopL and raises
        ExecutionFault.  Returns the measured pose (UR pose)."""
        cfg = self.config
        c, r = self.rtde_c, self.rtde_r
        f0 = np.asarray(r.getActualTCPForce(), dtype=float)
        state = {"ts": None, "t_change": self._clock()}

        def check(now: float) -> np.ndarray:
            pose = np.asarray(r.getActualTCPPose(), dtype=float)
            ts = float(r.getTimestamp())
            df = np.asarray(r.getActualTCPForce(), dtype=float) - f0
            stop = safety_mode_fault(int(r.getSafetyMode()))
            if stop is not None:
                c.stopL(cfg.stop_decel_mps2)
                raise ExecutionFault(
                    f"the controller reports a {stop.replace('_', ' ')} during a free move", stop
                )
            if ts != state["ts"]:
                state["ts"], state["t_change"] = ts, now
            elif now - state["t_change"] > cfg.stale_after_s:
                c.stopL(cfg.stop_decel_mps2)
                raise ExecutionFault(
                    "RTDE timestamps stopped advancing during a move", "stale_measurement"
                )
            if not (
                pose.shape == (6,)
                and df.shape == (6,)
                and np.all(np.isfinite(pose))
                and np.all(np.isfinite(df))
            ):
                c.stopL(cfg.stop_decel_mps2)
                raise ExecutionFault("non-finite pose or force during a move", "nan_input")
            self._last_T = pose_to_matrix(pose)
            if np.linalg.norm(df[:3]) > cfg.max_force_n:
                c.stopL(cfg.stop_decel_mps2)
                raise ExecutionFault(
                    f"force changed by {np.linalg.norm(df[:3]):.1f} N during a free move "
                    f"(limit {cfg.max_force_n} N): unexpected contact",
                    "over_force",
                )
            return pose

        return check

    def _move_to(self, T_target: np.ndarray, *, monitor: str, speed: float | None = None) -> None:
        """Asynchronous moveL to ``T_target``, polled every control period.

        ``monitor="free"``: kicks the watchdog and aborts (stopL + ExecutionFault) on a
        stale or NaN measurement or a force change above ``max_force_n`` (unexpected
        contact).  ``monitor="retract"`` (the safety path): uses the control interface only
        (progress + watchdog), so it still works when the receive side is stale, NaN or
        lost.  Returns when the move has finished."""
        cfg = self.config
        c = self.rtde_c
        if not cfg.inside_workspace(T_target[:3, 3])[0]:
            raise ExecutionFault(
                f"move target {np.round(T_target[:3, 3], 4).tolist()} m lies outside the workspace box",
                "outside_workspace",
            )
        free = monitor == "free"
        target = transform_to_ur_pose(T_target)
        speed = cfg.move_speed_mps if speed is None else speed
        check = self._free_monitor() if free else None
        if not c.moveL(target.tolist(), speed, cfg.move_accel_mps2, True):
            raise ExecutionFault("moveL was rejected by the controller", "command_rejected")
        t0 = self._clock()
        expected_s = (
            float(np.linalg.norm(target[:3] - self._last_T[:3, 3])) / speed
            if (self._last_T is not None)
            else 0.0
        )
        started = False
        while True:
            c.kickWatchdog()
            progress = c.getAsyncOperationProgress()
            started = started or progress >= 0
            now = self._clock()
            near = False
            if check is not None:
                try:
                    pose = check(now)
                except RuntimeError:  # the receive side is lost: stop the move at once
                    c.stopL(cfg.stop_decel_mps2)
                    raise
                near = float(np.linalg.norm(pose[:3] - target[:3])) < 1e-3
            else:
                near = now - t0 > expected_s + 1.0
            if progress < 0 and (started or near):
                return
            if now - t0 > cfg.move_timeout_s:
                c.stopL(cfg.stop_decel_mps2)
                raise ExecutionFault(
                    f"moveL did not finish within {cfg.move_timeout_s} s", "timeout"
                )
            self._sleep(cfg.period_s)

    def _run_contact(
        self, traj: PoseTrajectory, plan: MotionPlan, *, position_only: bool = False
    ) -> ExecutionReport:
        """Approach, zero the sensor, run the controller loop; the safety path on any fault.

        ``position_only``: the trajectory starts in free air and is played as is (servoL
        of the samples, no admittance), e.g. the rinse.  Faults (:class:`ExecutionFault`, ``RuntimeError`` from ``ur_rtde``) end in a report
        with ``fault`` set; ``KeyboardInterrupt`` and unexpected exceptions propagate.  In
        every one of these cases the ``finally`` clause has run the safety stop first."""
        ctrl = _PositionPlayback() if position_only else self.controller
        start = plan.first_pose if position_only else plan.approach_pose
        rec: dict[str, list] = {k: [] for k in ("t", "tau", "p", "cmd", "fz", "phase")}
        fault: str | None = None
        message = ""
        completed = False
        self._interrupt_pending = False
        try:
            self._begin_motion()
            self._move_to(ur_pose_to_transform(start), monitor="free")
            self._wait(self.config.settle_s, monitor=True)
            self.ft.zero()
            ctrl.reset(traj)
            self._servo_loop(ctrl, traj, rec)
            self.rtde_c.servoStop(self.config.stop_decel_mps2)
            completed = True
        except ExecutionFault as exc:
            fault, message = exc.reason, str(exc)
        except RuntimeError as exc:  # ur_rtde raises RuntimeError on a lost connection
            fault, message = "connection_lost", f"RTDE error: {exc}"
        except BaseException as exc:  # Ctrl-C and anything unexpected: stop, then re-raise
            fault = "interrupted" if isinstance(exc, KeyboardInterrupt) else "error"
            message = repr(exc)
            raise
        finally:
            if not completed:
                message += self._safe_stop(fault or "error")
        self._raise_deferred_interrupt()
        return self._report(traj, rec, fault, message)

    def _servo_loop(self, ctrl, traj: PoseTrajectory, rec: dict[str, list]) -> None:
        """The real-time loop: one servoL per period, every check before each command.

        Per cycle: ``initPeriod``; pose + timestamp (receive); wrench + timestamp (F/T
        source); safety mode (a protective / safeguard / emergency stop ends the loop);
        stale (timestamps not advancing for ``stale_after_s``), NaN, over-force
        and over-torque checks; ``controller.step``; command checks (finite, inside the
        workspace box, within ``max_command_step_m`` of the measured TCP); ``servoL``;
        ``kickWatchdog``; ``waitPeriod``.  Any failed check raises ExecutionFault before
        the command is sent.  Scalar maths on Python floats keeps a cycle well under 1 ms.
        """
        from pushwiper.control import ControlStatus
        from pushwiper.executors.ft_sensor import wrench_to_tool

        cfg = self.config
        c, r, ft = self.rtde_c, self.rtde_r, self.ft
        dt, lookahead, gain = cfg.period_s, cfg.servo_lookahead_s, cfg.servo_gain
        (x0, y0, z0), (x1, y1, z1) = cfg.workspace_min_m, cfg.workspace_max_m
        max_f2, max_t2 = cfg.max_force_n**2, cfg.max_torque_nm**2
        max_step2 = cfg.max_command_step_m**2
        stale_s, ft_frame = cfg.stale_after_s, ft.frame
        t_end = traj.duration + cfg.loop_timeout_margin_s
        t_ref0 = float(traj.times[0])
        finished, fault_status = ControlStatus.FINISHED, ControlStatus.FAULT
        rt, rtau, rp, rcmd, rfz, rph = (rec[k] for k in ("t", "tau", "p", "cmd", "fz", "phase"))
        t0 = self._clock()
        ts_pose_prev = ts_ft_prev = None
        t_pose_change = t_ft_change = t0
        while True:
            t_cycle = c.initPeriod()
            now = self._clock()
            t = now - t0
            pose = r.getActualTCPPose()
            ts_pose = r.getTimestamp()
            wrench, ts_ft = ft.read()
            mode = r.getSafetyMode()
            if mode not in SAFETY_MODES_OK:
                stop = safety_mode_fault(int(mode))
                raise ExecutionFault(
                    f"the controller reports a {stop.replace('_', ' ')} (safety mode {mode})",
                    stop,
                )
            if ts_pose != ts_pose_prev:
                ts_pose_prev, t_pose_change = ts_pose, now
            if ts_ft != ts_ft_prev:
                ts_ft_prev, t_ft_change = ts_ft, now
            age = now - min(t_pose_change, t_ft_change)
            if age > stale_s:
                which = "pose" if t_pose_change <= t_ft_change else "force"
                raise ExecutionFault(
                    f"{which} timestamp has not advanced for {age:.3f} s (limit {stale_s} s)",
                    "stale_measurement",
                )
            pose = np.asarray(pose, dtype=float)
            wrench = np.asarray(wrench, dtype=float)
            if not math.isfinite(float(pose.sum() + wrench.sum())):
                raise ExecutionFault("non-finite pose or wrench from the robot", "nan_input")
            T = pose_to_matrix(pose)
            self._last_T = T
            w_tool = wrench_to_tool(wrench, ft_frame, T[:3, :3])
            fx, fy, fz, tx, ty, tz = w_tool.tolist()
            if fx * fx + fy * fy + fz * fz > max_f2:
                raise ExecutionFault(
                    f"contact force {math.sqrt(fx * fx + fy * fy + fz * fz):.1f} N exceeds "
                    f"max_force_n {cfg.max_force_n} N",
                    "over_force",
                )
            if tx * tx + ty * ty + tz * tz > max_t2:
                raise ExecutionFault(
                    f"torque {math.sqrt(tx * tx + ty * ty + tz * tz):.2f} N m exceeds "
                    f"max_torque_nm {cfg.max_torque_nm} N m",
                    "over_force",
                )
            status = ctrl.step(T, w_tool, t_ref0 + t)
            if status == fault_status:
                reason = getattr(ctrl, "fault_reason", None) or "controller_fault"
                raise ExecutionFault(f"controller fault: {reason}", str(reason))
            cmd_T = np.array(ctrl.command, dtype=float)
            if not math.isfinite(float(cmd_T.sum())):
                raise ExecutionFault("the controller produced a non-finite command", "nan_input")
            cx, cy, cz = cmd_T[0, 3], cmd_T[1, 3], cmd_T[2, 3]
            if not (x0 <= cx <= x1 and y0 <= cy <= y1 and z0 <= cz <= z1):
                raise ExecutionFault(
                    f"servo command ({cx:.4f}, {cy:.4f}, {cz:.4f}) m is outside the workspace "
                    "box; not sent",
                    "outside_workspace",
                )
            px, py, pz = pose[0], pose[1], pose[2]
            step2 = (cx - px) ** 2 + (cy - py) ** 2 + (cz - pz) ** 2
            if step2 > max_step2:
                raise ExecutionFault(
                    f"servo command {math.sqrt(step2) * 1e3:.1f} mm away from the measured TCP "
                    f"(limit {cfg.max_command_step_m * 1e3:.1f} mm); not sent",
                    "command_jump",
                )
            if not c.servoL(matrix_to_pose(cmd_T).tolist(), 0.0, 0.0, dt, lookahead, gain):
                raise ExecutionFault(
                    "servoL was rejected (control script not running?)", "command_rejected"
                )
            c.kickWatchdog()
            rt.append(t)
            rtau.append(getattr(ctrl, "trajectory_time_s", t))
            rp.append((px, py, pz))
            rcmd.append((cx, cy, cz))
            rfz.append(-fz)
            phase = getattr(ctrl, "phase", None)
            rph.append(getattr(phase, "name", str(phase)))
            if status == finished:
                return
            if t > t_end:
                raise ExecutionFault(
                    f"the contact loop ran {t:.2f} s, longer than the trajectory "
                    f"({traj.duration:.2f} s) + {cfg.loop_timeout_margin_s} s",
                    "timeout",
                )
            c.waitPeriod(t_cycle)

    def _safe_stop(self, reason: str) -> str:
        """servoStop, retract along -tool z, stopScript: each attempted; latch the fault.

        SIGINT is held back while the sequence runs (main thread), and any exception of a
        step, ``KeyboardInterrupt`` included, is noted and the next step attempted: a
        second Ctrl-C cannot leave the tool pressed into the surface.  An interrupt that
        arrived during the sequence is raised by :meth:`_raise_deferred_interrupt` once
        the motion call has finished its report.  Returns a note of the steps that
        failed (empty if all succeeded)."""
        self._latched = reason
        if self.rtde_c is None:
            return ""
        cfg = self.config
        notes: list[str] = []

        def attempt(name: str, fn: Callable[[], object]) -> None:
            try:
                fn()
            except KeyboardInterrupt:
                self._interrupt_pending = True
                notes.append(f"{name} interrupted (Ctrl-C); continuing the safety stop")
            except BaseException as exc:  # every step must be attempted
                notes.append(f"{name} failed: {exc!r}" if not str(exc) else f"{name} failed: {exc}")

        with _sigint_deferred() as pending:
            attempt("servoStop", lambda: self.rtde_c.servoStop(cfg.stop_decel_mps2))
            attempt("retract", self._retract)
            attempt("stopScript", self.rtde_c.stopScript)
        if pending:
            self._interrupt_pending = True
            notes.append("Ctrl-C during the safety stop was held until it finished")
        for n in notes:
            self._log(f"safety stop ({reason}): {n}")
        return "" if not notes else "; " + "; ".join(notes)

    def _raise_deferred_interrupt(self) -> None:
        """Raise the KeyboardInterrupt held back during a safety stop (if any)."""
        if getattr(self, "_interrupt_pending", False):
            self._interrupt_pending = False
            raise KeyboardInterrupt("interrupted during the safety stop (the stop completed)")

    def _retract(self) -> None:
        T = self._last_T
        try:
            pose = np.asarray(self.rtde_r.getActualTCPPose(), dtype=float)
            if np.all(np.isfinite(pose)):
                T = ur_pose_to_transform(pose)
        except Exception:  # fall back to the last good pose
            pass
        if T is None:
            raise ExecutionFault("no valid TCP pose to retract from", "nan_input")
        target = _offset_along_tool_z(T, -self.config.retract_m)
        self._move_to(target, monitor="retract", speed=self.config.retract_speed_mps)

    def _report(
        self, traj: PoseTrajectory, rec: dict[str, list], fault: str | None, message: str
    ) -> ExecutionReport:
        t = np.asarray(rec["t"], dtype=float)
        p = np.asarray(rec["p"], dtype=float).reshape(-1, 3)
        cmd = np.asarray(rec["cmd"], dtype=float).reshape(-1, 3)
        fz = np.asarray(rec["fz"], dtype=float)
        tt = np.clip(np.asarray(rec["tau"], dtype=float), 0.0, traj.duration) + traj.times[0]
        ref = np.column_stack([np.interp(tt, traj.times, traj.positions[:, k]) for k in range(3)])
        setpoint = float(getattr(self._controller_config, "force_setpoint_n", 20.0))
        return ExecutionReport(
            times=t,
            achieved_positions=p,
            commanded_positions=cmd,
            force_z_n=fz,
            tracking_error_m=np.linalg.norm(p - ref, axis=1) if t.size else np.zeros(0),
            force_error_n=fz - setpoint,
            duration_s=float(t[-1]) if t.size else 0.0,
            fault=fault,
            message=message,
            extra={"phase": list(rec["phase"]), "reference_positions": ref},
        )


__all__ = [
    "FREQUENCIES_HZ",
    "FT_SOURCES",
    "MotionPlan",
    "UR7eConfig",
    "UR7eExecutor",
    "check_trajectory_limits",
]
