"""Pre-motion checks of the real UR7e executor: everything refused before the arm moves.

:func:`check_trajectory_limits` (pure: frame, workspace box, linear and angular speed of
the samples) and :class:`PreMotionChecks`, the half of
:class:`~pushwiper.executors.ur7e.UR7eExecutor` that plans a motion and checks it
against the approach point, the Pinocchio model (IK, joint limits and speeds,
singularities) and the controller's own safety limits, returning a :class:`MotionPlan`
(what ``--dry-run`` prints) or raising :class:`~pushwiper.errors.TrajectoryRefused`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pushwiper._validate import as_array
from pushwiper.errors import InvalidInputError, InvalidTypeError, TrajectoryRefused
from pushwiper.executors.ur7e_config import UR7eConfig
from pushwiper.executors.ur7e_model import TWO_PI
from pushwiper.executors.ur7e_unwind import (
    Unwinding,
    candidate_turns,
    tcp_circle,
    tcp_radius_m,
    turn_duration,
    wrist_speed,
)
from pushwiper.frames import transform_to_ur_pose, ur_pose_to_transform
from pushwiper.trajectory import PoseTrajectory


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
        end_q_rad: (6,) joints [rad] the IK check found at the last trajectory sample
            (None when the checks did not run): the branch the arm ends the motion in,
            the seed for checking a motion that follows on from it.
        unwind: the wrist unwinding before the free move
            (:class:`~pushwiper.executors.ur7e_unwind.Unwinding`: wrist_3 a whole turn
            away, the same TCP pose; ``UR7eConfig.unwind_wrist``); None = none.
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
    end_q_rad: np.ndarray | None = None
    unwind: Unwinding | None = None
    notes: list[str] = field(default_factory=list)

    def describe(self) -> str:
        """Human-readable summary (what ``--dry-run`` prints)."""

        def f(v: np.ndarray) -> str:
            return "(" + ", ".join(f"{x:.4f}" for x in np.asarray(v)) + ")"

        lines = [f"  current TCP pose      {f(self.start_pose)}"]
        if self.unwind is not None:
            u = self.unwind
            lines.append(
                f"  moveJ unwinding wrist {f(u.to_q_rad)} rad (wrist_3 {u.turn_rad:+.4f} rad, "
                f"{u.speed_radps:.3f} rad/s, ~{u.duration_s:.1f} s; same TCP pose)"
            )
        lines += [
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
    """Raise :class:`TrajectoryRefused` if ``traj`` leaves the workspace box or the speed limits
    (InvalidInputError if it is not in the ``"base"`` frame).

    Pure check on the trajectory samples (no robot needed); the index of the first
    offending sample is in ``.index``.
    """
    if not isinstance(traj, PoseTrajectory):
        raise InvalidTypeError(f"trajectory must be a PoseTrajectory, got {type(traj).__name__}")
    if traj.frame != "base":  # bad input, as for the proxy and Pinocchio executors
        raise InvalidInputError(
            f"trajectory must be in the 'base' frame, got {traj.frame!r} (the UR7e executor "
            "reads poses as base poses)"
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


def _offset_along_tool_z(T: np.ndarray, distance_m: float) -> np.ndarray:
    """``T`` moved by ``distance_m`` along its own z axis (negative = back, away from the surface)."""
    out = T.copy()
    out[:3, 3] = T[:3, 3] + distance_m * T[:3, 2]
    return out


class PreMotionChecks:
    """Planning and checks of :class:`~pushwiper.executors.ur7e.UR7eExecutor` (no motion).

    A mixin: it reads the executor's ``config``, ``rtde_r`` (measured pose and joints)
    and ``rtde_c`` (TCP offset, safety limits; None in a dry run).
    """

    config: UR7eConfig
    rtde_r: Any
    rtde_c: Any

    def plan_motion(
        self,
        traj: PoseTrajectory,
        start_pose: np.ndarray | None = None,
        start_q: np.ndarray | None = None,
        *,
        wrist_turn: int | None = None,
    ) -> MotionPlan:
        """Check ``traj`` against every limit and describe the motion; raises before motion.

        Checks: frame, workspace box and speed limits of the samples
        (:func:`check_trajectory_limits`); the approach point inside the box; IK, joint
        limits, joint speeds and singularities along the free move and the trajectory
        (Pinocchio, if installed and ``check_ik``); the controller's own safety limits
        (``isPoseWithinSafetyLimits``, not in a dry run).  ``start_pose`` (UR pose): where
        the free move starts (default: the measured TCP pose).  ``start_q`` (6,) [rad]: the
        joints the arm will have there, the IK seed of the kinematic checks (default: the
        measured joints); pass the previous plan's ``end_q_rad`` for a motion that follows
        on from it, so that the check follows the IK branch the arm will be in.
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
        if wrist_turn not in (None, -1, 0, 1) or isinstance(wrist_turn, bool):
            raise InvalidInputError(f"wrist_turn must be None, -1, 0 or 1, got {wrist_turn!r}")
        if wrist_turn and (start_pose is not None or start_q is not None):
            raise InvalidInputError("wrist_turn needs the measured start (no start_pose/start_q)")
        if wrist_turn and not cfg.unwind_wrist:
            raise InvalidInputError("wrist_turn needs UR7eConfig.unwind_wrist=True")
        self._check_kinematics(
            T_start,
            T_app,
            traj,
            plan,
            start_q,
            allow_unwind=start_pose is None and start_q is None,
            wrist_turn=wrist_turn,
        )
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
        self,
        T_start: np.ndarray,
        T_app: np.ndarray,
        traj: PoseTrajectory,
        plan: MotionPlan,
        start_q: np.ndarray | None = None,
        *,
        allow_unwind: bool = False,
        wrist_turn: int | None = None,
    ) -> None:
        from pushwiper._deps import is_available

        if not self.config.check_ik or not is_available("pinocchio"):
            if wrist_turn:
                raise InvalidInputError(
                    "wrist_turn needs the kinematic checks (check_ik and the pin package)"
                )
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
        if start_q is None:
            q_seed = np.asarray(self.rtde_r.getActualQ(), dtype=float)
        else:
            q_seed = as_array(start_q, "start_q", shape=(6,))
        # the motion as it stands, unless the caller asks for an unwinding (wrist_turn)
        res = refused = None
        if not wrist_turn:
            try:
                res = model.solve_checked(T_targets, times, q_seed)
            except TrajectoryRefused as exc:
                refused = exc
        unwinding, why = None, ""
        if res is None:
            turns = [wrist_turn] if wrist_turn else []
            if (
                refused is not None
                and wrist_turn is None
                and allow_unwind
                and self.config.unwind_wrist
                and refused.reason == "joint_limit"
            ):
                turns = candidate_turns(q_seed[5], float(model.q_min[5]), float(model.q_max[5]))
            if turns:
                unwinding, res, why = self._unwound_solve(
                    model, T_start, T_targets, times, q_seed, turns, plan
                )
            if unwinding is None:
                if refused is None:  # the asked-for unwinding
                    raise TrajectoryRefused(
                        f"trajectory refused (joint_limit): unwinding wrist_3 by {wrist_turn:+d} "
                        f"turn first does not help: {why}",
                        reason="joint_limit",
                    )
                err = self._located(refused, n_move)
                if why:
                    err = TrajectoryRefused(
                        f"{err}; unwinding wrist_3 by a whole turn first does not help: {why}",
                        err.index,
                        "joint_limit",
                    )
                raise err from refused
        if unwinding is not None:
            plan.unwind = unwinding
            plan.notes.append(
                f"wrist_3 unwinds from {unwinding.from_q_rad[5]:.4f} to "
                f"{unwinding.to_q_rad[5]:.4f} rad before the free move"
            )
        plan.ik_checked = True
        plan.end_q_rad = res.q[-1].copy()

    @staticmethod
    def _located(exc: TrajectoryRefused, n_move: int) -> TrajectoryRefused:
        """``exc`` re-worded to say whether it is in the free move or the trajectory."""
        k = exc.index
        where = (
            "the free move to the approach point"
            if k is not None and k < n_move
            else f"trajectory sample {None if k is None else k - n_move}"
        )
        return TrajectoryRefused(
            f"{exc} (in {where})",
            None if k is None else max(k - n_move, 0),
            exc.reason,
        )

    def _unwound_solve(
        self,
        model: Any,
        T_start: np.ndarray,
        T_targets: np.ndarray,
        times: np.ndarray,
        q_seed: np.ndarray,
        turns: list[int],
        plan: MotionPlan,
    ) -> tuple[Unwinding | None, Any, str]:
        """The first of ``turns`` (whole turns of wrist_3 from ``q_seed``) whose motion
        passes every kinematic check and whose unwinding is clear: ``(Unwinding,
        IKResult, "")``, else ``(None, None, why)``.

        Clear: it lasts no longer than ``move_timeout_s``; the TCP's circle about the
        flange axis (every 5 deg) stays inside the workspace box; the controller, when it
        can be asked, has the unwound joints (``isJointsWithinSafetyLimits``) and every
        pose of the circle (``isPoseWithinSafetyLimits``) inside its safety limits.  The
        ``moveJ`` runs at the TCP's turn-rate limit, held to the joint's speed limit and
        to the TCP's speed limit on its circle."""
        cfg = self.config
        why = "no whole turn of wrist_3 keeps it inside its limits"
        T_ft = model.config.T_flange_tcp
        radius = tcp_radius_m(T_ft)
        speed = wrist_speed(
            cfg.max_tcp_angular_speed_radps, cfg.max_tcp_speed_mps, float(model.v_max[5]), radius
        )
        for k in turns:
            q = q_seed.copy()
            q[5] += k * TWO_PI
            if not float(model.q_min[5]) <= q[5] <= float(model.q_max[5]):
                why = f"wrist_3 at {q[5]:.4f} rad would leave its limits"
                continue
            try:
                res = model.solve_checked(T_targets, times, q)
            except TrajectoryRefused as exc:
                why = f"from wrist_3 = {q[5]:.4f} rad: {exc}"
                continue
            duration = turn_duration(k * TWO_PI, speed, cfg.unwind_accel_radps2)
            if duration > cfg.move_timeout_s:
                why = f"it would take {duration:.1f} s, more than move_timeout_s {cfg.move_timeout_s} s"
                continue
            circle = tcp_circle(T_start, T_ft, k * TWO_PI)
            if radius > 1e-9 and not cfg.inside_workspace(circle[:, :3, 3]).all():
                why = (
                    f"the TCP, {radius * 1e3:.1f} mm off the flange axis, would leave the "
                    "workspace box on its circle"
                )
                continue
            if self.rtde_c is not None:
                if not self.rtde_c.isJointsWithinSafetyLimits(q.tolist()):
                    why = "the controller reports the unwound joints outside its safety limits"
                    continue
                plan.safety_limits_checked += circle.shape[0]
                if not all(
                    self.rtde_c.isPoseWithinSafetyLimits(transform_to_ur_pose(T).tolist())
                    for T in circle
                ):
                    why = "the controller reports the TCP's circle outside its safety limits"
                    continue
            return Unwinding(q_seed.copy(), q, speed, duration), res, ""
        return None, None, why


__all__ = ["MotionPlan", "PreMotionChecks", "check_trajectory_limits"]
