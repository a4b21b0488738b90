"""Recording human demonstrations on the real robot (the paper's SpaceMouse data collection).

One demonstration *episode* is one cleaning task; each *push* in it is recorded as the
policy's training sample:

1. the executor moves to ``p_cap`` and takes the **before-mask** (``executor.observe()``);
2. the F/T source is zeroed (tool in free air) and the operator pushes once, either
   hand-guiding the arm in **freedrive** (``teachMode``) or with a **SpaceMouse**
   (``pyspacemouse``, imported lazily; its motion is sent as ``speedL`` tool velocities);
3. the TCP path during the push is sampled every control period and segmented: the push
   is the contact part (force along tool z above ``contact_threshold_n``, with
   hysteresis) or, with a SpaceMouse, the part recorded while button 0 is held;
4. the path is expressed in the capture frame (TCP orthographically projected on the
   capture plane, yaw of the tool x axis about the capture z axis) and resampled to 16
   actions evenly spaced in arc length (:func:`pushwiper.stroke.resample_polyline`);
5. the push is stored at once with :class:`pushwiper.policy.dataset.DemoWriter`
   (``add(mask, p_cap, actions)``), the same LeRobotDataset v3.0 layout as the proxy demos,
   so ``pushwiper train --dataset.root ROOT`` trains on real data unchanged.

Crash safety: ``DemoWriter.add`` puts every push on disk before it returns; an
interrupted session (exception, Ctrl-C) ends the episode as ``interrupted`` in a
``finally``, and a killed process leaves a staged episode that reopening the dataset
keeps (``on_partial="keep"``).  Either way every finished push survives.

Safety while recording: motion commands are the operator's (freedrive) or bounded
``speedL`` velocities (SpaceMouse: speed limits, the workspace box, over-force and stale
checks stop the arm with ``speedStop``); the watchdog is kicked every period;
``endTeachMode`` / ``speedStop`` run in a ``finally``.  With freedrive, hold the arm
*above* the wrist F/T sensor: a hand on the sponge adapter is measured as contact.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pushwiper._validate import as_array, positive
from pushwiper.errors import ExecutionFault, InvalidInputError
from pushwiper.stroke import N_ACTIONS, ROTATION_ARM_M, Stroke, resample_polyline


@dataclass(frozen=True)
class TeleopConfig:
    """Settings of the demonstration recorder (SI units).

    Attributes:
        contact_threshold_n: contact force along tool z that starts a push [N]; the push
            ends when the force stays below half of it for ``release_s``.
        release_s: time below the release level that ends a push [s].
        min_push_length_m: a contact segment shorter than this (a touch, not a push) is
            ignored and recording goes on [m].
        max_push_s: give up a push after this long [s].
        max_speed_mps: SpaceMouse: linear speed at full deflection [m/s].
        max_yaw_rate_radps: SpaceMouse: yaw rate at full deflection [rad/s].
        deadband: SpaceMouse: deflections (normalised to [-1, 1]) below this are zero.
        speed_accel_mps2: acceleration passed to ``speedL`` [m/s^2].
        max_force_n: stop the push (fault) above this contact force [N].
        n_actions: actions per stored stroke (the policy's 16).
    """

    contact_threshold_n: float = 5.0
    release_s: float = 0.2
    min_push_length_m: float = 0.01
    max_push_s: float = 30.0
    max_speed_mps: float = 0.05
    max_yaw_rate_radps: float = 0.5
    deadband: float = 0.1
    speed_accel_mps2: float = 0.5
    max_force_n: float = 60.0
    n_actions: int = N_ACTIONS

    def __post_init__(self) -> None:
        for name in (
            "contact_threshold_n",
            "release_s",
            "min_push_length_m",
            "max_push_s",
            "max_speed_mps",
            "max_yaw_rate_radps",
            "speed_accel_mps2",
            "max_force_n",
        ):
            positive(getattr(self, name), name)
        if not 0.0 <= self.deadband < 1.0:
            raise InvalidInputError(f"deadband must be in [0, 1), got {self.deadband}")
        if self.contact_threshold_n >= self.max_force_n:
            raise InvalidInputError(
                f"contact_threshold_n ({self.contact_threshold_n}) must be below max_force_n "
                f"({self.max_force_n})"
            )
        if (
            isinstance(self.n_actions, bool)
            or not isinstance(self.n_actions, int)
            or self.n_actions < 2
        ):
            raise InvalidInputError(f"n_actions must be an int >= 2, got {self.n_actions!r}")


# ---------------------------------------------------------------------------------------
# pure functions: segmentation and conversion (tested against known paths)
# ---------------------------------------------------------------------------------------
def segment_contacts(
    force_z_n: np.ndarray, times_s: np.ndarray, threshold_n: float, release_s: float
) -> list[tuple[int, int]]:
    """Contact segments ``[start, stop)`` of a force trace, with hysteresis.

    A segment starts at the first sample above ``threshold_n`` and ends at the first
    sample after which the force stays below ``threshold_n / 2`` for ``release_s``
    (``stop`` = index of that first low sample).  A trace that ends in contact closes its
    last segment at the end.
    """
    f = as_array(force_z_n, "force_z_n", shape=(None,))
    t = as_array(times_s, "times_s", shape=(f.shape[0],))
    positive(threshold_n, "threshold_n")
    positive(release_s, "release_s", allow_zero=True)
    out: list[tuple[int, int]] = []
    start, low_since = None, None
    for i in range(f.shape[0]):
        if start is None:
            if f[i] > threshold_n:
                start, low_since = i, None
            continue
        if f[i] < threshold_n / 2.0:
            if low_since is None:
                low_since = i
            if t[i] - t[low_since] >= release_s:
                out.append((start, low_since))
                start, low_since = None, None
        else:
            low_since = None
    if start is not None:
        out.append((start, f.shape[0] if low_since is None else low_since))
    return out


def path_in_capture_frame(
    T_base_tcp: np.ndarray, T_base_cap: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4, 4) TCP poses -> ``(xy (N, 2) [m], yaw (N,) [rad])`` in the capture frame.

    Position: the TCP expressed in the capture frame, z dropped (orthographic projection
    along the viewing direction).  Yaw: angle of the tool x axis projected onto the
    capture x-y plane, from capture x (the action's ``dtheta``), unwrapped.
    """
    T = as_array(T_base_tcp, "T_base_tcp", shape=(None, 4, 4))
    C = as_array(T_base_cap, "T_base_cap", shape=(4, 4))
    R, p = C[:3, :3], C[:3, 3]
    pos = (T[:, :3, 3] - p) @ R
    x_tool = T[:, :3, 0] @ R
    return pos[:, :2], np.unwrap(np.arctan2(x_tool[:, 1], x_tool[:, 0]))


def stroke_from_path(
    xy_m: np.ndarray,
    yaw_rad: np.ndarray,
    *,
    n: int = N_ACTIONS,
    bounds_m: tuple[float, float, float, float] | None = None,
) -> Stroke:
    """A recorded sponge path -> a ``Stroke`` of ``n`` actions evenly spaced in arc length.

    A rotation in place (the centre still, or almost) keeps its share of the actions:
    yaw changes count as path length over the lever :data:`~pushwiper.stroke.ROTATION_ARM_M`
    (see :func:`~pushwiper.stroke.resample_polyline`)."""
    return resample_polyline(xy_m, yaw_rad, n=n, bounds_m=bounds_m, rotation_arm_m=ROTATION_ARM_M)


# ---------------------------------------------------------------------------------------
# input devices
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DeviceCommand:
    """What an input device asks for in one period.

    Attributes:
        twist: (6,) base-frame tool velocity ``(vx, vy, vz, wx, wy, wz)`` [m/s, rad/s] to
            send with ``speedL``, or None (freedrive: the operator moves the arm).
        recording: True while the operator marks the push (None = segment by contact).
        done: the operator ends the push.
    """

    twist: np.ndarray | None = None
    recording: bool | None = None
    done: bool = False


class FreedriveInput:
    """Hand guiding: ``teachMode`` for the push, segmentation by contact force."""

    name = "freedrive"

    def begin(self, rtde_c: object) -> None:
        if rtde_c.teachMode() is False:
            raise ExecutionFault("teachMode was rejected by the controller", "command_rejected")

    def poll(self) -> DeviceCommand:
        return DeviceCommand()

    def end(self, rtde_c: object) -> None:
        rtde_c.endTeachMode()


class SpaceMouseInput:
    """A 3Dconnexion SpaceMouse through ``pyspacemouse`` (imported lazily; written against
    its 1.x module-level ``open()`` / ``read()`` API, not checked with a device here).

    Axis mapping (base frame, the operator standing in front of the robot; flip signs
    with ``axis_signs``): x, y, z translations -> base x, y, z velocity; yaw -> rotation
    about base z (the sponge yaw).  Roll and pitch are ignored: the tool stays vertical.
    Button 0 held = recording the push; button 1 = push done.

    Args:
        device: an object with ``read()`` returning a state with attributes ``x, y, z,
            yaw`` in [-1, 1] and ``buttons`` (a list of 0/1); default: ``pyspacemouse.open()``.
        config: speed limits and deadband.
        axis_signs: multipliers of (x, y, z, yaw).
    """

    name = "spacemouse"

    def __init__(
        self,
        device: object | None = None,
        config: TeleopConfig | None = None,
        axis_signs: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0),
    ) -> None:
        self.config = config or TeleopConfig()
        if device is None:
            from pushwiper._deps import require

            psm = require("pyspacemouse", extra="teleop")
            if not psm.open():
                raise ExecutionFault("no SpaceMouse found (pyspacemouse.open() failed)", "device")
            device = psm
        self._dev = device
        self._signs = tuple(float(s) for s in axis_signs)

    def _axis(self, v: float) -> float:
        db = self.config.deadband
        if abs(v) <= db:
            return 0.0
        return math.copysign((min(abs(v), 1.0) - db) / (1.0 - db), v)

    def begin(self, rtde_c: object) -> None:
        pass

    def poll(self) -> DeviceCommand:
        s = self._dev.read()
        sx, sy, sz, syaw = self._signs
        v = self.config.max_speed_mps
        w = self.config.max_yaw_rate_radps
        twist = np.array(
            [
                sx * v * self._axis(s.x),
                sy * v * self._axis(s.y),
                sz * v * self._axis(s.z),
                0.0,
                0.0,
                syaw * w * self._axis(s.yaw),
            ]
        )
        buttons = list(getattr(s, "buttons", None) or getattr(s, "button", None) or [])
        rec = bool(buttons[0]) if buttons else False
        done = bool(buttons[1]) if len(buttons) > 1 else False
        return DeviceCommand(twist, rec, done)

    def end(self, rtde_c: object) -> None:
        rtde_c.speedStop()


# ---------------------------------------------------------------------------------------
# the recorder
# ---------------------------------------------------------------------------------------
@dataclass
class PushRecord:
    """One recorded push: the raw samples and the stored stroke."""

    times_s: np.ndarray
    T_base_tcp: np.ndarray
    force_z_n: np.ndarray
    segment: tuple[int, int]
    stroke: Stroke
    frame_index: int


class DemoRecorder:
    """Record segmented pushes on the real UR7e into a demonstration dataset.

    Args:
        executor: a connected :class:`pushwiper.executors.ur7e.UR7eExecutor` (live, not a
            dry run) with its camera and capture frame.
        writer: a :class:`pushwiper.policy.dataset.DemoWriter` opened with the
            executor's capture frame and ``robot_type="ur7e"``.
        device: :class:`FreedriveInput` (default) or :class:`SpaceMouseInput`.
        config: :class:`TeleopConfig`.
        log: progress lines (default: this module's logger, INFO).
    """

    def __init__(
        self,
        executor: object,
        writer: object,
        device: object | None = None,
        config: TeleopConfig | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        if getattr(executor, "rtde_c", None) is None:
            raise InvalidInputError("the recorder needs a live executor (not a dry run)")
        self.executor = executor
        self.writer = writer
        self.device = device or FreedriveInput()
        self.config = config or TeleopConfig()
        self._log = log if log is not None else logging.getLogger(__name__).info

    def record_push(self) -> PushRecord | None:
        """Observe, record one push, store it.  Returns None if the mask holds no stain.

        Raises :class:`~pushwiper.errors.ExecutionFault` (``reason`` ``"outside_work_area"``)
        and stores nothing if the sponge centre left the capture frame's work area
        (``obs.frame.bounds_m``) during the push."""
        ex, cfg = self.executor, self.config
        obs = ex.observe()
        if not obs.mask.any():
            return None
        ex.ft.zero()
        times, poses, forces, recording = self._sample()
        seg = self._segment(times, poses, forces, recording)
        xy, yaw = path_in_capture_frame(poses[seg[0] : seg[1]], obs.T_base_cap)
        bounds = obs.frame.bounds_m
        x0, x1, y0, y1 = bounds
        out = np.nonzero((xy[:, 0] < x0) | (xy[:, 0] > x1) | (xy[:, 1] < y0) | (xy[:, 1] > y1))[0]
        if out.size:  # every recorded sample, not only the resampled actions
            i = int(out[0])
            raise ExecutionFault(
                f"the push left the camera's work area bounds_m "
                f"{tuple(round(float(b), 4) for b in bounds)} at sample {i} "
                f"(x, y) = ({xy[i, 0]:.4f}, {xy[i, 1]:.4f}) m in the capture frame; "
                "it was not stored",
                "outside_work_area",
            )
        stroke = stroke_from_path(xy, yaw, n=cfg.n_actions, bounds_m=bounds)
        fi = self.writer.add(obs.mask, obs.T_base_cap, stroke.actions)
        self._log(
            f"push {fi}: {seg[1] - seg[0]} samples, {stroke.length_m:.3f} m, "
            f"peak {forces[seg[0] : seg[1]].max():.1f} N"
        )
        return PushRecord(times, poses, forces, seg, stroke, fi)

    def record_episode(
        self,
        key: str,
        *,
        material: str = "",
        layout: str = "",
        max_pushes: int = 50,
        should_stop: Callable[[], bool] | None = None,
    ) -> list[PushRecord]:
        """Record pushes until the stain is gone, ``max_pushes`` or ``should_stop()``.

        The episode is always ended (as ``interrupted`` if an exception or Ctrl-C
        stopped it), so every finished push is kept."""
        self.writer.begin_episode(key, material=material, layout=layout)
        pushes: list[PushRecord] = []
        completed = False
        try:
            while len(pushes) < max_pushes and not (should_stop is not None and should_stop()):
                rec = self.record_push()
                if rec is None:
                    break
                pushes.append(rec)
            completed = True
        finally:
            self.writer.end_episode(interrupted=not completed, pushes=len(pushes), robot="ur7e")
        return pushes

    # -- internals -------------------------------------------------------------------
    def _sample(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Run the device until the push is over; returns times, (N,4,4) poses, forces, flags."""
        from pushwiper.executors.ft_sensor import wrench_to_tool
        from pushwiper.executors.ur7e_math import pose_to_matrix

        ex, cfg = self.executor, self.config
        c, r, ft = ex.rtde_c, ex.rtde_r, ex.ft
        lo, hi = np.array(ex.config.workspace_min_m), np.array(ex.config.workspace_max_m)
        stale_s = ex.config.stale_after_s
        times: list[float] = []
        poses: list[np.ndarray] = []
        forces: list[float] = []
        flags: list[bool] = []
        t0 = ex._clock()
        ts_prev, t_change = None, t0
        in_contact, low_since, contact_start = False, None, None
        self.device.begin(c)
        try:
            while True:
                t_cycle = c.initPeriod()
                now = ex._clock()
                pose = np.asarray(r.getActualTCPPose(), dtype=float)
                ts = r.getTimestamp()
                wrench, _ = ft.read()
                if ts != ts_prev:
                    ts_prev, t_change = ts, now
                elif now - t_change > stale_s:
                    raise ExecutionFault(
                        "RTDE data stopped updating while recording", "stale_measurement"
                    )
                if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(wrench))):
                    raise ExecutionFault("non-finite pose or wrench while recording", "nan_input")
                T = pose_to_matrix(pose)
                fz = -float(wrench_to_tool(np.asarray(wrench, float), ft.frame, T[:3, :3])[2])
                if fz > cfg.max_force_n:
                    raise ExecutionFault(
                        f"contact force {fz:.1f} N > {cfg.max_force_n} N", "over_force"
                    )
                cmd = self.device.poll()
                if cmd.twist is not None:
                    twist = np.asarray(cmd.twist, dtype=float)
                    nxt = pose[:3] + twist[:3] * ex.config.period_s * 5.0
                    if np.any(nxt < lo) or np.any(nxt > hi):
                        raise ExecutionFault(
                            "the teleoperated motion would leave the workspace box",
                            "outside_workspace",
                        )
                    c.speedL(twist.tolist(), cfg.speed_accel_mps2, 0.0)
                c.kickWatchdog()
                t = now - t0
                times.append(t)
                poses.append(T)
                forces.append(fz)
                flags.append(bool(cmd.recording))
                # end of push: device says so, or a contact segment was released
                if cmd.done:
                    break
                if cmd.recording is None or isinstance(self.device, FreedriveInput):
                    if not in_contact and fz > cfg.contact_threshold_n:
                        in_contact, low_since, contact_start = True, None, len(times) - 1
                    elif in_contact and fz < cfg.contact_threshold_n / 2.0:
                        low_since = t if low_since is None else low_since
                        if t - low_since >= cfg.release_s:
                            seg = np.array([p[:3, 3] for p in poses[contact_start:]])
                            if (
                                np.linalg.norm(np.diff(seg[:, :2], axis=0), axis=1).sum()
                                >= cfg.min_push_length_m
                            ):
                                break
                            in_contact = False  # a touch, not a push: keep recording
                    elif in_contact:
                        low_since = None
                if t > cfg.max_push_s:
                    raise ExecutionFault(f"no complete push within {cfg.max_push_s} s", "timeout")
                c.waitPeriod(t_cycle)
        finally:
            self.device.end(c)
        return np.array(times), np.array(poses), np.array(forces), np.array(flags)

    def _segment(
        self, times: np.ndarray, poses: np.ndarray, forces: np.ndarray, recording: np.ndarray
    ) -> tuple[int, int]:
        cfg = self.config
        if isinstance(self.device, FreedriveInput) or not recording.any():
            segs = segment_contacts(forces, times, cfg.contact_threshold_n, cfg.release_s)
        else:
            idx = np.nonzero(recording)[0]
            segs = [(int(idx[0]), int(idx[-1]) + 1)]
        for a, b in reversed(segs):
            xy = poses[a:b, :2, 3]
            if (
                b - a >= 2
                and np.linalg.norm(np.diff(xy, axis=0), axis=1).sum() >= cfg.min_push_length_m
            ):
                return a, b
        raise ExecutionFault("no push found in the recording (no long enough contact)", "no_push")


__all__ = [
    "DemoRecorder",
    "DeviceCommand",
    "FreedriveInput",
    "PushRecord",
    "SpaceMouseInput",
    "TeleopConfig",
    "path_in_capture_frame",
    "segment_contacts",
    "stroke_from_path",
]
