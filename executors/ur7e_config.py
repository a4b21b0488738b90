"""Configuration and limits of the real UR7e executor (no robot, no ur_rtde).

:class:`UR7eConfig` holds the connection, the workspace box, speed, force and torque
limits, the servo parameters and the stations, validated in ``__post_init__``; the UR
safety-mode codes and :func:`safety_mode_fault` name the controller's stops.  Used by
the pre-motion checks (:mod:`pushwiper.executors.ur7e_checks`), the servo loop
(:mod:`pushwiper.executors.ur7e_loop`) and the executor (:mod:`pushwiper.executors.ur7e`,
which re-exports these names).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pushwiper._validate import as_array, in_range, positive
from pushwiper.errors import InvalidInputError, InvalidTypeError

if TYPE_CHECKING:  # pragma: no cover
    from pushwiper.postprocess import StationConfig

#: Controller rates the executor accepts [Hz] (UR e-series: 500 Hz RTDE, 100 Hz paper).
FREQUENCIES_HZ = (100.0, 500.0)
#: Where the F/T wrench comes from.
FT_SOURCES = ("rtde", "external")

#: Sanity maxima of the limits (SI units): the widest a UR e-series safety configuration
#: allows for the tool (5 m/s, 250 N) and far above any cleaning setting, so a mistyped
#: exponent is refused instead of silently lifting a limit.
LIMIT_MAX = {
    "max_tcp_speed_mps": 5.0,
    "max_tcp_angular_speed_radps": 2 * math.pi,
    "move_speed_mps": 5.0,
    "move_accel_mps2": 15.0,
    "max_force_n": 250.0,
    "max_torque_nm": 50.0,
    "max_command_step_m": 0.1,
    "max_zero_offset_n": 250.0,
    "approach_clearance_m": 1.0,
    "retract_m": 1.0,
    "retract_speed_mps": 1.0,
    "stop_decel_mps2": 15.0,
    "unwind_accel_radps2": 40.0,
    "stop_joint_decel_radps2": 40.0,
}
#: ``getSafetyMode`` values in which the arm may move (NORMAL, REDUCED); any other mode
#: (protective stop 3, recovery 4, safeguard stop 5, emergency stops 6/7, violation 8,
#: fault 9, three-position-enabling stops ...) ends a motion as a fault.
SAFETY_MODES_OK = (1, 2)
#: ``getSafetyMode`` values reported as an emergency stop.
EMERGENCY_STOP_MODES = (6, 7, 15, 20)
#: ``getSafetyMode`` value of a protective stop.
PROTECTIVE_STOP_MODE = 3


#: The turn rate strokes are timed for on an arm, as a fraction of its TCP angular-speed
#: check (:func:`arm_stroke_timing`).
TURN_RATE_MARGIN = 0.9


def arm_stroke_timing(max_tcp_angular_speed_radps: float = 1.0):
    """The :class:`~pushwiper.aspi.ASPIConfig` strokes are timed with on a UR7e.

    ASPI's default times a stroke by its arc length alone: a yaw step between close
    waypoints turns faster than the arm's angular-speed check allows (12 % of the shipped
    policy's strokes at 1 rad/s, which the UR7e executor then refuses), and a sharp bend
    between them is taken at cruise speed (up to 6 m/s^2 across the path, against the
    0.25 m/s^2 along it; docs/execution.md).  Here the turn rate is held to
    :data:`TURN_RATE_MARGIN` x ``max_tcp_angular_speed_radps`` [rad/s] and the
    acceleration across the path to ASPI's ``a_max_mps2``; only strokes that ask for
    more are slowed.
    """
    from pushwiper.aspi import ASPIConfig

    positive(max_tcp_angular_speed_radps, "max_tcp_angular_speed_radps")
    return ASPIConfig(
        max_turn_rate_radps=TURN_RATE_MARGIN * max_tcp_angular_speed_radps,
        max_centripetal_mps2=ASPIConfig.a_max_mps2,  # the dataclass default, 0.25 m/s^2
    )


def safety_mode_fault(mode: int) -> str | None:
    """Fault reason for a UR safety mode (``getSafetyMode``), None if the arm may move."""
    if mode in SAFETY_MODES_OK:
        return None
    if mode == PROTECTIVE_STOP_MODE:
        return "protective_stop"
    if mode in EMERGENCY_STOP_MODES:
        return "emergency_stop"
    return "safety_stop"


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
        max_zero_offset_n: abort (``unexpected_contact``) before zeroing the F/T sensor if
            the force at the settled approach point differs from the free-air reading
            taken before the approach by more than this [N]: a contact already present
            would otherwise be zeroed away and hidden from every force limit.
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
        unwind_wrist: when those checks refuse a motion only because wrist_3 would leave
            its +-2 pi range (a wrist wound up by earlier strokes and scrapes), turn
            wrist_3 by a whole turn at the arm's current pose first (``moveJ`` at
            ``max_tcp_angular_speed_radps``, slower if the TCP's speed on its circle
            about the flange axis would exceed ``max_tcp_speed_mps``), if that makes the
            motion pass, lasts at most ``move_timeout_s``, and the circle stays inside the
            workspace box and the controller's safety limits.  A whole turn of
            wrist_3 leaves the flange in place and ends at the same TCP pose.  False:
            such a motion is refused.
        unwind_accel_radps2: joint acceleration of that ``moveJ`` [rad/s^2].
        stop_joint_decel_radps2: deceleration of ``stopJ`` (a stop of that ``moveJ``)
            [rad/s^2].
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
    max_zero_offset_n: float = 5.0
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
    unwind_wrist: bool = True
    unwind_accel_radps2: float = 1.0
    stop_joint_decel_radps2: float = 4.0
    safety_limit_stride: int = 10
    tcp_offset_pose: tuple[float, ...] = (0.0, 0.0, 0.15, 0.0, 0.0, 0.0)
    dry_run: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.host, str) or not self.host.strip():
            raise InvalidInputError(f"host must be a non-empty string, got {self.host!r}")
        if (
            isinstance(self.frequency_hz, bool)
            or not isinstance(self.frequency_hz, (int, float, np.integer, np.floating))
            or float(self.frequency_hz) not in FREQUENCIES_HZ
        ):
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
            "max_zero_offset_n",
            "approach_clearance_m",
            "retract_m",
            "retract_speed_mps",
            "stop_decel_mps2",
            "stale_after_s",
            "move_timeout_s",
            "loop_timeout_margin_s",
            "unwind_accel_radps2",
            "stop_joint_decel_radps2",
        ):
            positive(getattr(self, name), name)
        for name, top in LIMIT_MAX.items():
            if getattr(self, name) > top:
                raise InvalidInputError(f"{name} must be <= {top}, got {getattr(self, name)}")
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
        for name in ("scrape_after_execute", "check_ik", "unwind_wrist", "dry_run"):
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


__all__ = [
    "EMERGENCY_STOP_MODES",
    "FREQUENCIES_HZ",
    "FT_SOURCES",
    "PROTECTIVE_STOP_MODE",
    "SAFETY_MODES_OK",
    "UR7eConfig",
    "safety_mode_fault",
]
