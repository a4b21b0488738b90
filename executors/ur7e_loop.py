"""The real-time half of the real UR7e executor: free moves, the servo loop, the safety stop.

:class:`ServoLoop` is the part of :class:`~pushwiper.executors.ur7e.UR7eExecutor` that
moves the arm: the monitored free moves (``moveL``, polled every control period), the
contact run (approach, sensor zeroing, the hybrid controller at 100 or 500 Hz with
``servoL``, every check before each command) and the safety path (``servoStop``, retract,
``stopScript``, each attempted, SIGINT held back) that latches the executor on a fault.

Length (~720 lines), one module: the free moves, the servo loop and the safety stop share
one set of checks (stale and non-finite data, safety modes, force and command-speed
limits) and the retract that every fault path ends in; split, each half would have to
re-import the other's private state, and a reader of the safety path would lose the one
place where every command to the arm is sent.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from pushwiper.errors import ExecutionFault, TrajectoryRefused
from pushwiper.executor import ExecutionReport
from pushwiper.executors.ur7e_checks import MotionPlan, _offset_along_tool_z
from pushwiper.executors.ur7e_config import SAFETY_MODES_OK, UR7eConfig, safety_mode_fault
from pushwiper.executors.ur7e_math import matrix_to_pose, pose_to_matrix
from pushwiper.executors.ur7e_unwind import Unwinding
from pushwiper.frames import transform_to_ur_pose, ur_pose_to_transform
from pushwiper.rotations import quat_to_matrix, slerp
from pushwiper.trajectory import PoseTrajectory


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


_RETRACT_RETRIES = 3
"""Extra attempts of the safety retract's moveL when it raises ``RuntimeError``."""
_RETRACT_RETRY_SLEEP_S = 0.02
"""Pause between those attempts [s] (well inside the 0.1 s watchdog at 10 Hz)."""
_RETRACT_MARGIN_S = 1.0
"""Time over the expected retract duration the safety path waits before stopScript [s]."""

_COMMAND_SPEED_MARGIN = 1.1
"""Factor over ``max_tcp_speed_mps`` allowed for the speed of one servo command to the next."""


class _PositionPlayback:
    """Controller-shaped player of a position-level trajectory (no force control).

    Same ``reset`` / ``step`` / ``command`` interface as the hybrid controller; the
    command is the trajectory interpolated at time ``t`` (linear position, slerp of the
    rotation between the two neighbouring samples, clamped to the span), so the servoL
    stream moves at the planned speed whatever the ratio of sample and control rates."""

    def __init__(self) -> None:
        self.command = np.eye(4)
        self.phase = None
        self.fault_reason = None

    def reset(self, trajectory: PoseTrajectory) -> None:
        self._t = np.asarray(trajectory.times, dtype=float)
        self._p = np.asarray(trajectory.positions, dtype=float)
        self._q = np.asarray(trajectory.quaternions, dtype=float)  # slerp takes the short arc
        self.command[:] = trajectory.as_matrices()[0]

    def step(self, T_base_tcp: np.ndarray, wrench_tool: np.ndarray, t: float):
        from pushwiper.control import ControlStatus

        times = self._t
        n = times.size
        i = min(max(int(np.searchsorted(times, t, side="right")) - 1, 0), max(n - 2, 0))
        if n == 1:
            self.command[:3, 3] = self._p[0]
            q = self._q[:1]
        else:
            h = min(max((t - times[i]) / (times[i + 1] - times[i]), 0.0), 1.0)
            self.command[:3, 3] = self._p[i] + h * (self._p[i + 1] - self._p[i])
            q = slerp(times[i : i + 2], self._q[i : i + 2], np.array([float(t)]))
        self.command[:3, :3] = quat_to_matrix(q)[0]
        return ControlStatus.FINISHED if t >= times[-1] else ControlStatus.WORKING


class ServoLoop:
    """Motion internals of :class:`~pushwiper.executors.ur7e.UR7eExecutor`.

    A mixin over the executor's state: ``config``, the RTDE interfaces ``rtde_c`` /
    ``rtde_r``, the F/T source ``ft``, the ``controller``, the injected ``_clock`` /
    ``_sleep`` / ``_log`` (progress) / ``_warn`` (a failure the run survives), and the
    fault latch ``_latched`` with the last good pose ``_last_T``.
    """

    config: UR7eConfig
    rtde_c: Any
    rtde_r: Any
    ft: Any
    _clock: Callable[[], float]
    _sleep: Callable[[float], None]
    _log: Callable[[str], None]
    _warn: Callable[[str], None]
    _controller_config: object | None
    _latched: str | None
    _last_T: np.ndarray | None
    _interrupt_pending: bool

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

    def _read_pose_checked(self) -> np.ndarray:
        pose = np.asarray(self.rtde_r.getActualTCPPose(), dtype=float)
        if pose.shape != (6,) or not np.all(np.isfinite(pose)):
            raise ExecutionFault(f"non-finite TCP pose {pose.tolist()}", "nan_input")
        T = ur_pose_to_transform(pose)
        self._last_T = T
        return T

    def _read_force_checked(self) -> np.ndarray:
        f = np.asarray(self.rtde_r.getActualTCPForce(), dtype=float)
        if f.shape != (6,) or not np.all(np.isfinite(f)):
            raise ExecutionFault(f"non-finite TCP force {f.tolist()}", "nan_input")
        return f

    def _check_no_preload(self, f_free: np.ndarray) -> None:
        """Fault (``unexpected_contact``) if the force at the settled approach point differs
        from the free-air reading ``f_free`` by more than ``max_zero_offset_n``: zeroing
        the sensor there would hide that contact from every force limit."""
        offset = float(np.linalg.norm((self._read_force_checked() - f_free)[:3]))
        if offset > self.config.max_zero_offset_n:
            raise ExecutionFault(
                f"force at the approach point differs by {offset:.1f} N from free air "
                f"(limit max_zero_offset_n {self.config.max_zero_offset_n} N): the tool is "
                "already in contact; the sensor was not zeroed",
                "unexpected_contact",
            )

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

    def _free_monitor(self, f0: np.ndarray | None = None) -> Callable[[float], np.ndarray]:
        """A checker of one cycle of receive data while the arm moves freely (or rests).

        Each call reads the pose, timestamp, force and safety mode; on a safety stop,
        stale timestamps (not advancing for ``stale_after_s``), NaN, or a change of force
        above ``max_force_n`` since the monitor was made (or since ``f0``, a reference
        reading given by the caller) it sends stopL and raises ExecutionFault.  Returns
        the measured pose (UR pose)."""
        cfg = self.config
        c, r = self.rtde_c, self.rtde_r
        if f0 is None:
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
            if ts != state["ts"] and math.isfinite(ts):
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

    def _move_to(
        self,
        T_target: np.ndarray,
        *,
        monitor: str,
        speed: float | None = None,
        f0: np.ndarray | None = None,
    ) -> None:
        """Asynchronous moveL to ``T_target``, polled every control period.

        ``monitor="free"``: kicks the watchdog and aborts (stopL + ExecutionFault) on a
        stale or NaN measurement or a force change above ``max_force_n`` (unexpected
        contact).  ``monitor="retract"`` (the safety path): uses the control interface only
        (progress + watchdog), so it still works when the receive side is stale, NaN or
        lost.  ``f0``: the free monitor's reference force (default: read at the start).
        Returns when the move has finished."""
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
        check = self._free_monitor(f0) if free else None
        if free:
            accepted = c.moveL(target.tolist(), speed, cfg.move_accel_mps2, True)
        else:
            accepted = self._retract_moveL(target, speed)
        if not accepted:
            raise ExecutionFault("moveL was rejected by the controller", "command_rejected")
        t0 = self._clock()
        expected_s = (
            float(np.linalg.norm(target[:3] - self._last_T[:3, 3])) / speed
            if (self._last_T is not None)
            else 0.0
        )
        started = False
        poll_errors = 0
        while True:
            if free:
                c.kickWatchdog()
                progress = c.getAsyncOperationProgress()
            else:  # the safety path: a transient control-link error must not end the wait
                try:
                    c.kickWatchdog()
                    progress = c.getAsyncOperationProgress()
                except RuntimeError as exc:
                    poll_errors += 1
                    self._warn(f"retract: poll failed ({exc}); still waiting for the retract")
                    progress = None
            started = started or (progress is not None and progress >= 0)
            now = self._clock()
            near = False
            if progress is None:
                if now - t0 > expected_s + _RETRACT_MARGIN_S:
                    raise ExecutionFault(
                        f"retract not confirmed: {poll_errors} progress poll(s) failed; "
                        f"waited {now - t0:.2f} s (expected {expected_s:.2f} s + "
                        f"{_RETRACT_MARGIN_S} s)",
                        "connection_lost",
                    )
            elif check is not None:
                try:
                    pose = check(now)
                except RuntimeError:  # the receive side is lost: stop the move at once
                    c.stopL(cfg.stop_decel_mps2)
                    raise
                near = float(np.linalg.norm(pose[:3] - target[:3])) < 1e-3
            else:
                near = now - t0 > expected_s + _RETRACT_MARGIN_S
            if progress is not None and progress < 0 and (started or near):
                return
            if now - t0 > cfg.move_timeout_s:
                c.stopL(cfg.stop_decel_mps2)
                raise ExecutionFault(
                    f"moveL did not finish within {cfg.move_timeout_s} s", "timeout"
                )
            self._sleep(cfg.period_s)

    def _check_unwind_start(self, unwinding: Unwinding) -> np.ndarray:
        """The joints to send the unwinding's ``moveJ`` to: the measured joints with
        wrist_3 turned by the planned turn.  Refuses (``TrajectoryRefused``, reason
        ``unexpected_state``; nothing has moved) if the measured joints are not the ones
        the plan was made from (the arm moved since).  Like the plan's own reads, it
        lets a ``RuntimeError`` of a lost connection propagate: nothing has moved."""
        q_now = np.asarray(self.rtde_r.getActualQ(), dtype=float)
        if (
            q_now.shape != (6,)
            or not np.all(np.isfinite(q_now))
            or np.any(np.abs(q_now - unwinding.from_q_rad) > 1e-3)
        ):
            raise TrajectoryRefused(
                f"the arm's joints {np.round(q_now, 4).tolist()} rad are not the "
                f"{np.round(unwinding.from_q_rad, 4).tolist()} rad the wrist unwinding was "
                "planned from: plan the motion again",
                reason="unexpected_state",
            )
        q_cmd = q_now.copy()
        q_cmd[5] += unwinding.turn_rad
        return q_cmd

    def _unwind(self, q_cmd: np.ndarray, unwinding: Unwinding, f0: np.ndarray) -> None:
        """The plan's wrist unwinding: an asynchronous ``moveJ`` to ``q_cmd`` (the arm's
        joints with wrist_3 a whole turn away) at the plan's speed, polled with the free
        monitor (``f0``: its reference force) and ``move_timeout_s``; a stop is a
        ``stopJ`` at ``stop_joint_decel_radps2`` (``stopL`` from the monitor).  Faults
        (``ExecutionFault``) after it if wrist_3 did not arrive within 0.01 rad
        (``unwind_failed``)."""
        cfg, c = self.config, self.rtde_c
        self._log(
            f"unwinding wrist_3 from {q_cmd[5] - unwinding.turn_rad:.4f} to {q_cmd[5]:.4f} rad"
        )
        check = self._free_monitor(f0)
        if not c.moveJ(q_cmd.tolist(), unwinding.speed_radps, cfg.unwind_accel_radps2, True):
            raise ExecutionFault(
                "moveJ (wrist unwinding) was rejected by the controller", "command_rejected"
            )
        t0 = self._clock()
        started = False
        while True:
            c.kickWatchdog()
            progress = c.getAsyncOperationProgress()
            try:
                check(self._clock())
                q = np.asarray(self.rtde_r.getActualQ(), dtype=float)
            except RuntimeError:  # the receive side is lost: stop the move at once
                c.stopJ(cfg.stop_joint_decel_radps2)
                raise
            started = started or progress >= 0
            near = q.shape == (6,) and abs(float(q[5] - q_cmd[5])) < 0.01
            if progress < 0 and (started or near):
                break
            if self._clock() - t0 > cfg.move_timeout_s:
                c.stopJ(cfg.stop_joint_decel_radps2)
                raise ExecutionFault(
                    f"moveJ (wrist unwinding) did not finish within {cfg.move_timeout_s} s",
                    "timeout",
                )
            self._sleep(cfg.period_s)
        if not near:
            raise ExecutionFault(
                f"wrist_3 ended at {float(q[5]):.4f} rad, not the planned {q_cmd[5]:.4f} rad",
                "unwind_failed",
            )

    def _retract_moveL(self, target: np.ndarray, speed: float) -> bool:
        """The safety retract's asynchronous moveL, retried up to ``_RETRACT_RETRIES`` times
        (``_RETRACT_RETRY_SLEEP_S`` apart, kicking the watchdog in between) when the call
        raises ``RuntimeError`` (a transient loss of the control link).  Returns what
        moveL returned; re-raises the last error if every attempt raised."""
        c, cfg = self.rtde_c, self.config
        for attempt in range(_RETRACT_RETRIES + 1):
            try:
                return bool(c.moveL(target.tolist(), speed, cfg.move_accel_mps2, True))
            except RuntimeError as exc:
                if attempt == _RETRACT_RETRIES:
                    raise
                self._warn(f"retract: moveL failed ({exc}); retrying")
                self._sleep(_RETRACT_RETRY_SLEEP_S)
                with contextlib.suppress(RuntimeError):
                    c.kickWatchdog()
        return False  # not reached

    def _run_contact(
        self, traj: PoseTrajectory, plan: MotionPlan, *, position_only: bool = False
    ) -> ExecutionReport:
        """Approach, zero the sensor, run the controller loop; the safety path on any fault.

        Before zeroing, the force at the settled approach point is compared with the
        free-air reading taken before the approach (``max_zero_offset_n``,
        ``unexpected_contact``).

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
        q_unwind = None if plan.unwind is None else self._check_unwind_start(plan.unwind)
        self._interrupt_pending = False
        try:
            self._begin_motion()
            f_free = self._read_force_checked()  # free air, before the approach
            if q_unwind is not None:
                self._unwind(q_unwind, plan.unwind, f_free)
            self._move_to(ur_pose_to_transform(start), monitor="free", f0=f_free)
            self._wait(self.config.settle_s, monitor=True)
            self._check_no_preload(f_free)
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
        workspace box, within ``max_command_step_m`` of the measured TCP, at most 1.1 x
        ``max_tcp_speed_mps`` from the previous command: ``command_speed``); ``servoL``;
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
        # servoL reaches each command within one period: |cmd - previous cmd| / dt is the
        # commanded TCP speed, held to max_tcp_speed_mps (with a 10 % margin)
        max_cmd_speed = _COMMAND_SPEED_MARGIN * cfg.max_tcp_speed_mps
        max_cmd_step2 = (max_cmd_speed * dt) ** 2
        prev_cmd: tuple[float, float, float] | None = None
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
            # a non-finite timestamp never counts as advancing (NaN != NaN is always True)
            if ts_pose != ts_pose_prev and math.isfinite(ts_pose):
                ts_pose_prev, t_pose_change = ts_pose, now
            if ts_ft != ts_ft_prev and math.isfinite(ts_ft):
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
            if pose.shape != (6,) or wrench.shape != (6,):
                raise ExecutionFault(
                    f"malformed pose {pose.shape} or wrench {wrench.shape} from the robot "
                    "(expected 6 values each)",
                    "nan_input",
                )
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
            if prev_cmd is not None:
                d2 = (cx - prev_cmd[0]) ** 2 + (cy - prev_cmd[1]) ** 2 + (cz - prev_cmd[2]) ** 2
                if d2 > max_cmd_step2:
                    raise ExecutionFault(
                        f"servo command moves {math.sqrt(d2) / dt:.3f} m/s from the previous "
                        f"one (limit {max_cmd_speed:.3f} m/s = {_COMMAND_SPEED_MARGIN} x "
                        "max_tcp_speed_mps); not sent",
                        "command_speed",
                    )
            if not c.servoL(matrix_to_pose(cmd_T).tolist(), 0.0, 0.0, dt, lookahead, gain):
                raise ExecutionFault(
                    "servoL was rejected (control script not running?)", "command_rejected"
                )
            c.kickWatchdog()
            prev_cmd = (cx, cy, cz)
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

        The order is always ``servoStop`` -> ``moveL`` (the retract) -> ``stopScript``,
        each called exactly once, except the retract's ``moveL``, retried up to
        ``_RETRACT_RETRIES`` times when it raises ``RuntimeError``.  A failed progress or
        watchdog poll does not end the retract: ``stopScript`` is sent only once the
        retract has finished or its expected time plus ``_RETRACT_MARGIN_S`` has passed.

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
            self._warn(f"safety stop ({reason}): {n}")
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
        except Exception as exc:  # fall back to the last good pose
            self._warn(
                f"retract: reading the TCP pose failed ({exc}); retracting from the last good pose"
            )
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


__all__ = ["ServoLoop"]
