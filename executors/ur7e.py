"""The real UR7e executor over ``ur_rtde`` (extra ``ur``: ``pip install 'pushwiper[ur]'``).

One cycle of the paper on the arm::

    observe():  moveL to the capture pose -> camera image -> detect_stain -> Observation
    execute(traj):
        refuse (TrajectoryRefused) anything outside the workspace box, above the speed
        limits, unreachable or beyond the joint limits (Pinocchio model, when ``pin`` is
        installed), or outside the controller's safety limits -- before anything moves;
        if only wrist_3's range refuses it, unwind wrist_3 by a whole turn at the
        current pose first (moveJ; ``UR7eConfig.unwind_wrist``);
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

import logging
import math
import time
from collections.abc import Callable

import numpy as np

from pushwiper.errors import (
    ExecutionFault,
    InvalidInputError,
    InvalidTypeError,
    TrajectoryRefused,
)
from pushwiper.executor import ExecutionReport, Observation, concatenate_reports
from pushwiper.executors.ur7e_checks import (
    MotionPlan,
    PreMotionChecks,
    _offset_along_tool_z,
    check_trajectory_limits,
)
from pushwiper.executors.ur7e_config import (
    FREQUENCIES_HZ,
    FT_SOURCES,
    UR7eConfig,
    arm_stroke_timing,
    safety_mode_fault,
)
from pushwiper.executors.ur7e_loop import ServoLoop
from pushwiper.frames import CaptureFrame, transform_to_ur_pose, ur_pose_to_transform
from pushwiper.trajectory import PoseTrajectory


class UR7eExecutor(PreMotionChecks, ServoLoop):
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
    #: imported only to drive a real arm (``pushwiper executors --check`` reports them)
    RUNTIME_REQUIRES = ("rtde_control", "rtde_receive")

    @property
    def aspi_config(self):
        """The ASPI settings the runner times strokes with on this arm
        (:func:`~pushwiper.executors.ur7e_config.arm_stroke_timing` of its
        ``max_tcp_angular_speed_radps``): no stroke is refused for turning too fast."""
        return arm_stroke_timing(self.config.max_tcp_angular_speed_radps)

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
        self._custom_log = log is not None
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
            plans = self._plan_pieces(pieces)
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
            report = concatenate_reports(reports)
        report.extra["primitive"] = kind
        return report

    def _plan_pieces(self, pieces: tuple) -> list:
        """Plans of a primitive's contact pieces, every one checked before any moves.

        Piece k starts where the controller's retract after piece k-1 ends, with the arm
        in the IK branch piece k-1 ended in (its check's last joints), not in the branch
        of the arm's joints now.  Only the first piece starts at the measured joints, so
        only it can unwind the wrist: when a later piece is refused at wrist_3's limit,
        the chain is planned again with the first piece unwound by a whole turn either
        way (``wrist_turn``), and the first chain that passes is kept."""
        lift = float(getattr(self.controller.config, "retract_height_m", 0.0))

        def chain(first_turn: int | None) -> list:
            plans, start, start_q = [], None, None
            for k, c in enumerate(pieces):
                turn = first_turn if k == 0 else None
                try:
                    plans.append(self.plan_motion(c, start, start_q, wrist_turn=turn))
                except TrajectoryRefused as exc:
                    exc.piece = k
                    raise
                start = transform_to_ur_pose(
                    _offset_along_tool_z(ur_pose_to_transform(plans[-1].last_pose), -lift)
                )
                start_q = plans[-1].end_q_rad
            return plans

        try:
            return chain(None)
        except TrajectoryRefused as exc:
            later_wrist = (exc.piece or 0) > 0 and exc.reason == "joint_limit"
            if not (later_wrist and self.config.unwind_wrist):
                raise
            for turn in (-1, 1):
                try:
                    return chain(turn)
                except TrajectoryRefused:
                    continue
            raise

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
                    self._warn(f"close: {call.__name__} failed: {exc}")
        try:
            self.rtde_r.disconnect()
        except Exception as exc:
            self._warn(f"close: disconnecting the receive interface failed: {exc}")

    def _warn(self, message: str) -> None:
        """A failure the run survives: a WARNING of this module's logger (and the
        ``log`` callable's line, when one was given, so the console that shows the
        progress shows it too)."""
        logging.getLogger(__name__).warning(message)
        if self._custom_log:
            self._log(message)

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

    def _detect(self, image: np.ndarray) -> np.ndarray:
        if self._detector is not None:
            from pushwiper._validate import as_mask

            return as_mask(self._detector(image), "detector output")
        from pushwiper.mask import detect_stain

        return detect_stain(image)


__all__ = [
    "FREQUENCIES_HZ",
    "FT_SOURCES",
    "MotionPlan",
    "UR7eConfig",
    "UR7eExecutor",
    "check_trajectory_limits",
    "safety_mode_fault",
]
