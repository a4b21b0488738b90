"""UR7e kinematics built in code with Pinocchio from DH parameters, and pre-motion checks.

The UR7e has the UR5e geometry.  The model follows the standard (distal) DH convention
of Universal Robots: ``T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``, from the controller's
``base`` frame (the frame RTDE poses are expressed in; ROS ``base_link`` is this frame
rotated by pi about z) to the tool flange (``tool0``).  A configurable TCP offset (the
sponge adapter) is appended to the flange, and a mounting pose places the robot base in
the world frame the trajectories are expressed in (identity by default, so world = base).

Everything here is kinematics only and independent of any contact simulation, so the
real-robot executor reuses it for its checks before motion:

- :meth:`UR7eModel.fk` / :meth:`UR7eModel.jacobian`: TCP pose (4x4, tcp -> world) and the
  6x6 frame Jacobian (rows: linear [m/rad], angular [rad/rad], world-aligned axes);
- :meth:`UR7eModel.ik`: damped-least-squares IK;
- :meth:`UR7eModel.ik_trajectory`: IK along a sampled trajectory, warm-started from the
  previous sample;
- :meth:`UR7eModel.solve_checked`: IK plus joint-limit, joint-speed, singularity and
  reachability checks, raising :class:`~pushwiper.errors.TrajectoryRefused` naming the
  first bad sample *before* anything moves.

Pinocchio (``pip install 'pushwiper[robot]'``, PyPI name ``pin``) is imported when a model
is built, never at import time of this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pushwiper._deps import require
from pushwiper._validate import as_array, positive
from pushwiper.errors import InvalidInputError, TrajectoryRefused
from pushwiper.frames import as_transform, transform_to_ur_pose, ur_pose_to_transform

TWO_PI = 2.0 * math.pi

#: Joint names in kinematic order.
JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan",
    "shoulder_lift",
    "elbow",
    "wrist_1",
    "wrist_2",
    "wrist_3",
)

#: "Elbow up, tool pointing down" over the +x work area (UR base x; the zero pan angle
#: points the arm along -x) [rad]; the default IK seed.
Q_HOME: tuple[float, ...] = (math.pi, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)


def _tuple6(value: object, name: str) -> tuple[float, ...]:
    arr = as_array(value, name, shape=(6,))
    return tuple(float(v) for v in arr)


#: Whole turns [rad] a revolute joint may be moved by without changing the pose.
_TURNS = 2.0 * np.pi * np.arange(-3, 4)


@dataclass(frozen=True)
class DHParameters:
    """Standard DH parameters of a 6-joint arm: lengths [m], twists [rad].

    ``d`` offsets along the previous z, ``a`` lengths along the new x, ``alpha`` twists
    about the new x, one entry per joint.
    """

    d: tuple[float, ...]
    a: tuple[float, ...]
    alpha: tuple[float, ...]

    def __post_init__(self) -> None:
        for name in ("d", "a", "alpha"):
            object.__setattr__(self, name, _tuple6(getattr(self, name), name))

    def link_transform(self, i: int, q: float = 0.0) -> np.ndarray:
        """4x4 ``Rz(q) Tz(d_i) Tx(a_i) Rx(alpha_i)`` of joint ``i`` (0-based)."""
        ct, st = math.cos(q), math.sin(q)
        ca, sa = math.cos(self.alpha[i]), math.sin(self.alpha[i])
        return np.array(
            [
                [ct, -st * ca, st * sa, self.a[i] * ct],
                [st, ct * ca, -ct * sa, self.a[i] * st],
                [0.0, sa, ca, self.d[i]],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )


#: UR7e = UR5e geometry (Universal Robots' published DH table).
UR7E_DH = DHParameters(
    d=(0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996),
    a=(0.0, -0.425, -0.3922, 0.0, 0.0, 0.0),
    alpha=(math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0),
)


@dataclass(frozen=True)
class UR7eConfig:
    """Kinematic model, limits and IK settings of a UR7e.

    Attributes:
        dh: DH parameters (UR5e geometry by default).
        q_min_rad, q_max_rad: joint position limits [rad] (+-2 pi, elbow +-pi).
        v_max_radps: joint speed limits [rad/s] (180 deg/s on every joint).
        tcp_pose: TCP in the flange frame as a UR pose ``(x, y, z, rx, ry, rz)`` [m, rad]
            (rotation vector), like the teach pendant's TCP setting; the default is a
            sponge adapter 0.15 m along the flange z axis (sensor + adapter + sponge).
        mount_pose: robot ``base`` in the world frame, UR pose ``(x, y, z, rx, ry, rz)``;
            zeros = trajectories are expressed in the robot base.
        q_home_rad: default IK seed [rad].
        ik_damping: damping lambda of the DLS step ``dq = J^T (J J^T + lambda^2 I)^-1 e``.
        ik_tol_m, ik_tol_rad: convergence tolerance on position [m] and orientation [rad].
        ik_max_iter_warm: iterations per sample when warm-started along a trajectory.
        ik_max_iter_cold: iterations for a cold solve (first sample, retries).
        ik_max_step_rad: largest joint step of one IK iteration [rad] (keeps cold solves stable).
        min_singular_value: smallest allowed singular value of the 6x6 Jacobian (mixed
            units, linear rows in metres); below it a sample counts as singular.
        speed_margin: fraction of ``v_max_radps`` a trajectory may use (<= 1).
    """

    dh: DHParameters = UR7E_DH
    q_min_rad: tuple[float, ...] = (-TWO_PI, -TWO_PI, -math.pi, -TWO_PI, -TWO_PI, -TWO_PI)
    q_max_rad: tuple[float, ...] = (TWO_PI, TWO_PI, math.pi, TWO_PI, TWO_PI, TWO_PI)
    v_max_radps: tuple[float, ...] = (math.pi,) * 6
    tcp_pose: tuple[float, ...] = (0.0, 0.0, 0.15, 0.0, 0.0, 0.0)
    mount_pose: tuple[float, ...] = (0.0,) * 6
    q_home_rad: tuple[float, ...] = Q_HOME
    ik_damping: float = 1e-3
    ik_tol_m: float = 1e-6
    ik_tol_rad: float = 1e-6
    ik_max_iter_warm: int = 20
    ik_max_iter_cold: int = 300
    ik_max_step_rad: float = 0.5
    min_singular_value: float = 0.01
    speed_margin: float = 1.0
    joint_names: tuple[str, ...] = field(default=JOINT_NAMES)

    def __post_init__(self) -> None:
        for name in ("q_min_rad", "q_max_rad", "v_max_radps", "tcp_pose", "mount_pose"):
            object.__setattr__(self, name, _tuple6(getattr(self, name), name))
        object.__setattr__(self, "q_home_rad", _tuple6(self.q_home_rad, "q_home_rad"))
        lo, hi = np.array(self.q_min_rad), np.array(self.q_max_rad)
        if np.any(lo >= hi):
            i = int(np.nonzero(lo >= hi)[0][0])
            raise InvalidInputError(
                f"q_min_rad[{i}] must be < q_max_rad[{i}], got {lo[i]} >= {hi[i]}"
            )
        q_home = np.array(self.q_home_rad)
        if np.any(q_home < lo) or np.any(q_home > hi):
            raise InvalidInputError(f"q_home_rad must lie within the joint limits, got {q_home}")
        if any(v <= 0 for v in self.v_max_radps):
            raise InvalidInputError(
                f"v_max_radps must be > 0 on every joint, got {self.v_max_radps}"
            )
        positive(self.ik_damping, "ik_damping", allow_zero=True)
        positive(self.ik_tol_m, "ik_tol_m")
        positive(self.ik_tol_rad, "ik_tol_rad")
        positive(self.ik_max_step_rad, "ik_max_step_rad")
        positive(self.min_singular_value, "min_singular_value", allow_zero=True)
        for name in ("ik_max_iter_warm", "ik_max_iter_cold"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise InvalidInputError(f"{name} must be an integer >= 1, got {v!r}")
        if not 0 < self.speed_margin <= 1:
            raise InvalidInputError(f"speed_margin must be in (0, 1], got {self.speed_margin}")
        if len(self.joint_names) != 6:
            raise InvalidInputError(f"joint_names must name 6 joints, got {self.joint_names}")

    @property
    def T_flange_tcp(self) -> np.ndarray:
        """4x4 TCP pose in the flange frame."""
        return ur_pose_to_transform(np.array(self.tcp_pose))

    @property
    def T_world_base(self) -> np.ndarray:
        """4x4 robot base pose in the world frame."""
        return ur_pose_to_transform(np.array(self.mount_pose))

    def with_tcp(self, T_flange_tcp: np.ndarray) -> UR7eConfig:
        """A copy with the TCP offset given as a 4x4 transform."""
        from dataclasses import replace

        return replace(self, tcp_pose=tuple(transform_to_ur_pose(T_flange_tcp)))


@dataclass(frozen=True, eq=False)
class IKResult:
    """Joint solutions along a trajectory.

    Attributes:
        q: (N, 6) joint positions [rad].
        position_error_m: (N,) |p_target - p_fk| [m].
        rotation_error_rad: (N,) angle of R_fk^T R_target [rad].
        converged: (N,) bool, both errors within tolerance.
        iterations: (N,) DLS iterations used per sample.
        jacobians: (N, 6, 6) TCP Jacobians at ``q`` (world-aligned, linear rows first).
    """

    q: np.ndarray
    position_error_m: np.ndarray
    rotation_error_rad: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    jacobians: np.ndarray


class UR7eModel:
    """Pinocchio model of a UR7e with a TCP frame; FK, Jacobian, DLS IK and checks.

    Poses are 4x4 transforms ``tcp -> world`` (world = robot base unless a mounting pose
    is configured).  Joint vectors are (6,) radians in :data:`JOINT_NAMES` order.
    """

    def __init__(self, config: UR7eConfig | None = None) -> None:
        self.config = config or UR7eConfig()
        pin = require("pinocchio", extra="robot")
        self._pin = pin
        cfg = self.config
        model = pin.Model()
        model.name = "ur7e"
        parent = 0
        placement = pin.SE3(cfg.T_world_base)
        for i, name in enumerate(cfg.joint_names):
            parent = model.addJoint(parent, pin.JointModelRZ(), placement, name)
            placement = pin.SE3(cfg.dh.link_transform(i, 0.0))
        self.flange_frame_id = model.addFrame(
            pin.Frame("flange", parent, placement, pin.FrameType.OP_FRAME)
        )
        self.tcp_frame_id = model.addFrame(
            pin.Frame("tcp", parent, placement * pin.SE3(cfg.T_flange_tcp), pin.FrameType.OP_FRAME)
        )
        model.lowerPositionLimit = np.array(cfg.q_min_rad)
        model.upperPositionLimit = np.array(cfg.q_max_rad)
        model.velocityLimit = np.array(cfg.v_max_radps)
        self.model = model
        self.data = model.createData()
        self.q_min = np.array(cfg.q_min_rad)
        self.q_max = np.array(cfg.q_max_rad)
        self.v_max = np.array(cfg.v_max_radps)
        self.q_home = np.array(cfg.q_home_rad)
        self._lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        self._eye6 = np.eye(6) * cfg.ik_damping**2
        self._err = np.zeros(6)
        from scipy.linalg import lapack

        self._posv = lapack.dposv  # 6x6 SPD solve without numpy.linalg's per-call overhead

    # -- kinematics ---------------------------------------------------------------------
    def _check_q(self, q: object) -> np.ndarray:
        return as_array(q, "q", shape=(6,))

    def fk(self, q: np.ndarray, frame: str = "tcp") -> np.ndarray:
        """4x4 pose (``frame`` -> world) of ``"tcp"`` or ``"flange"`` at joints ``q`` [rad]."""
        q = self._check_q(q)
        if frame not in ("tcp", "flange"):
            raise InvalidInputError(f"frame must be 'tcp' or 'flange', got {frame!r}")
        fid = self.tcp_frame_id if frame == "tcp" else self.flange_frame_id
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, fid).homogeneous.copy()

    def fk_many(self, q: np.ndarray) -> np.ndarray:
        """(N, 4, 4) TCP poses of (N, 6) joint vectors."""
        q = as_array(q, "q", shape=(None, 6))
        pin, model, data, fid = self._pin, self.model, self.data, self.tcp_frame_id
        out = np.empty((q.shape[0], 4, 4))
        for k in range(q.shape[0]):
            pin.forwardKinematics(model, data, q[k])
            out[k] = pin.updateFramePlacement(model, data, fid).homogeneous
        return out

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """6x6 TCP Jacobian at ``q``: rows (vx, vy, vz, wx, wy, wz) in world-aligned axes."""
        q = self._check_q(q)
        return self._pin.computeFrameJacobian(
            self.model, self.data, q, self.tcp_frame_id, self._lwa
        ).copy()

    def singular_values(self, q: np.ndarray) -> np.ndarray:
        """(6,) singular values of :meth:`jacobian`, descending."""
        return np.linalg.svd(self.jacobian(q), compute_uv=False)

    def manipulability(self, q: np.ndarray) -> float:
        """Yoshikawa manipulability ``sqrt(det(J J^T))`` at ``q``."""
        return float(np.prod(self.singular_values(q)))

    # -- inverse kinematics -------------------------------------------------------------
    def _solve(
        self, R_des: np.ndarray, p_des: np.ndarray, q: np.ndarray, max_iter: int
    ) -> tuple[np.ndarray, float, float, int, np.ndarray]:
        """DLS iterations from ``q``.

        Returns (q, position error [m], rotation error [rad], iterations, Jacobian at q).
        Hot path: no validation; ``R_des`` (3, 3) and ``p_des`` (3,) in world."""
        pin, model, data, fid, lwa = self._pin, self.model, self.data, self.tcp_frame_id, self._lwa
        tol_m, tol_rad = self.config.ik_tol_m, self.config.ik_tol_rad
        max_step = self.config.ik_max_step_rad
        damp, err, posv = self._eye6, self._err, self._posv
        q = q.copy()
        it = 0
        while True:
            J = pin.computeFrameJacobian(model, data, q, fid, lwa)
            oMf = data.oMf[fid]
            err[:3] = p_des - oMf.translation
            err[3:] = pin.log3(R_des.dot(oMf.rotation.T))
            ep = math.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2)
            er = math.sqrt(err[3] ** 2 + err[4] ** 2 + err[5] ** 2)
            if (ep <= tol_m and er <= tol_rad) or it >= max_iter:
                return q, ep, er, it, J
            _, x, info = posv(J.dot(J.T) + damp, err)
            if info != 0:  # singular without damping: least-squares step instead
                x = np.linalg.lstsq(J.dot(J.T), err, rcond=None)[0]
            dq = J.T.dot(x)
            step = np.abs(dq).max()
            if step > max_step:
                dq *= max_step / step
            q += dq
            it += 1

    def newton_step(
        self, R_des: np.ndarray, p_des: np.ndarray, q: np.ndarray
    ) -> tuple[np.ndarray, float, float]:
        """One DLS step towards ``(R_des, p_des)`` from ``q`` (real-time servo use).

        Returns (new q, position error [m] and rotation error [rad] *before* the step).
        From a start within a few millimetres the step leaves a residual of second
        order (~1e-7 m for 1 mm); no validation, no iteration.
        """
        pin = self._pin
        J = pin.computeFrameJacobian(self.model, self.data, q, self.tcp_frame_id, self._lwa)
        oMf = self.data.oMf[self.tcp_frame_id]
        err = self._err
        err[:3] = p_des - oMf.translation
        err[3:] = pin.log3(R_des.dot(oMf.rotation.T))
        _, x, info = self._posv(J.dot(J.T) + self._eye6, err)
        if info != 0:
            x = np.linalg.lstsq(J.dot(J.T), err, rcond=None)[0]
        ep = math.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2)
        er = math.sqrt(err[3] ** 2 + err[4] ** 2 + err[5] ** 2)
        return q + J.T.dot(x), ep, er

    def ik(
        self, T_target: np.ndarray, q_seed: np.ndarray | None = None, max_iter: int | None = None
    ) -> tuple[np.ndarray, bool]:
        """Joints reaching the TCP pose ``T_target`` (4x4, tcp -> world).

        Returns ``(q, converged)``; ``q_seed`` defaults to the home configuration.  The
        result is not range-checked (see :meth:`solve_checked`).
        """
        T = as_transform(T_target, "T_target")
        q0 = self.q_home if q_seed is None else self._check_q(q_seed)
        q, ep, er, _, _ = self._solve(
            T[:3, :3], T[:3, 3], q0, max_iter or self.config.ik_max_iter_cold
        )
        return self._nearest_turn(q, q0), bool(
            ep <= self.config.ik_tol_m and er <= self.config.ik_tol_rad
        )

    def _nearest_turn(self, q: np.ndarray, seed: np.ndarray) -> np.ndarray:
        """``q`` with each joint moved by whole turns (2 pi: the same pose, the same
        Jacobian) to the value inside its limits nearest ``seed``; a joint with no such
        value keeps the turn nearest ``seed``.

        A cold solve far from its seed (a free move to a station, a wrist half a turn
        away) can converge a turn away from the arm's branch: the iterations follow the
        rotation error, not the shortest joint move, and may leave a wrist past its limit
        with its in-limit equivalent beside it."""
        cand = q[:, None] + _TURNS[None, :]  # (6, 7)
        dist = np.abs(cand - seed[:, None])
        inside = (cand >= self.q_min[:, None]) & (cand <= self.q_max[:, None])
        best = np.where(
            inside.any(axis=1), np.where(inside, dist, np.inf).argmin(axis=1), dist.argmin(axis=1)
        )
        return cand[np.arange(q.size), best]

    def path_turns(self, q: np.ndarray, seed: np.ndarray) -> np.ndarray:
        """``q`` (N, 6) with each joint's whole path moved by the whole turns (2 pi) that
        keep it inside the joint's limits, the first sample nearest ``seed`` (6,) [rad];
        a joint whose path fits no turn is left as it is (the limit check refuses it).

        For a path the arm reaches by a joint-space move (the simulated executor's
        transfer): a uniform shift of whole turns changes neither a pose, nor a Jacobian,
        nor a joint speed, only the turn the transfer unwinds to.  A path already inside
        its limits is returned unchanged whenever its first sample is the in-limit turn
        nearest ``seed`` (what the cold solve of :meth:`ik_trajectory` gives)."""
        q = as_array(q, "q", shape=(None, 6))
        seed = self._check_q(seed)
        if q.shape[0] == 0:
            return q.copy()
        lo = q.min(axis=0)[:, None] + _TURNS[None, :]  # (6, 7)
        hi = q.max(axis=0)[:, None] + _TURNS[None, :]
        fits = (lo >= self.q_min[:, None]) & (hi <= self.q_max[:, None])
        dist = np.where(fits, np.abs(q[0][:, None] + _TURNS[None, :] - seed[:, None]), np.inf)
        k = np.where(fits.any(axis=1), dist.argmin(axis=1), _TURNS.size // 2)
        return q + _TURNS[k][None, :]

    def ik_trajectory(self, T_targets: np.ndarray, q_seed: np.ndarray | None = None) -> IKResult:
        """IK of (N, 4, 4) TCP poses, each warm-started along the trajectory.

        The first sample is solved cold from ``q_seed`` (home if None), each joint then
        taken at its whole turn inside the limits nearest the seed.  Later samples
        start from a linear extrapolation of the two previous solutions (the joint path
        of a smooth trajectory is smooth, so this start is usually already within
        tolerance).  A warm solve that does not converge within ``ik_max_iter_warm`` is
        continued up to ``ik_max_iter_cold`` iterations before the sample is declared
        unconverged.  The result carries the Jacobian at every solution.
        """
        T = as_array(T_targets, "T_targets", shape=(None, 4, 4))
        n = T.shape[0]
        cfg = self.config
        tol_m, tol_rad = cfg.ik_tol_m, cfg.ik_tol_rad
        q = np.empty((n, 6))
        jac = np.empty((n, 6, 6))
        ep = np.empty(n)
        er = np.empty(n)
        iters = np.empty(n, dtype=int)
        start = self.q_home if q_seed is None else self._check_q(q_seed)
        for k in range(n):
            if k >= 2:
                start = 2.0 * q[k - 1] - q[k - 2]
            elif k == 1:
                start = q[0]
            budget = cfg.ik_max_iter_cold if k == 0 else cfg.ik_max_iter_warm
            qk, ek, rk, it, J = self._solve(T[k, :3, :3], T[k, :3, 3], start, budget)
            if k == 0:  # the cold solve: the turn of each joint nearest the seed
                qk = self._nearest_turn(qk, start)
            elif not (ek <= tol_m and rk <= tol_rad):
                qk, ek, rk, it2, J = self._solve(
                    T[k, :3, :3], T[k, :3, 3], qk, cfg.ik_max_iter_cold
                )
                it += it2
            q[k], jac[k], ep[k], er[k], iters[k] = qk, J, ek, rk, it
        conv = (ep <= tol_m) & (er <= tol_rad)
        return IKResult(q, ep, er, conv, iters, jac)

    # -- checks before motion ----------------------------------------------------------
    def jacobians(self, q: np.ndarray) -> np.ndarray:
        """(N, 6, 6) TCP Jacobians of (N, 6) joint vectors (see :meth:`jacobian`)."""
        q = as_array(q, "q", shape=(None, 6))
        pin, model, data, fid, lwa = self._pin, self.model, self.data, self.tcp_frame_id, self._lwa
        out = np.empty((q.shape[0], 6, 6))
        for k in range(q.shape[0]):
            out[k] = pin.computeFrameJacobian(model, data, q[k], fid, lwa)
        return out

    def check_joint_path(
        self,
        q: np.ndarray,
        times: np.ndarray | None = None,
        jacobians: np.ndarray | None = None,
    ) -> None:
        """Raise :class:`TrajectoryRefused` at the first sample that breaks a joint limit,
        the joint speed limit (from consecutive samples and their ``times`` [s]) or the
        singularity margin (smallest singular value of the Jacobian).

        Args:
            q: (N, 6) joint path [rad].
            times: (N,) sample times [s]; without them joint speed is not checked.
            jacobians: (N, 6, 6) Jacobians at ``q`` if already known (e.g. from IK).

        The index named is the first bad sample whatever the reason; at one sample the
        reasons are tried in the order joint limit, joint speed, singularity.
        """
        q = as_array(q, "q", shape=(None, 6))
        n = q.shape[0]
        if n == 0:
            return
        speed = np.zeros((n, 6))
        if times is not None:
            times = as_array(times, "times", shape=(n,))
            if n > 1 and np.any(np.diff(times) <= 0):
                raise InvalidInputError("times must be strictly increasing")
            if n > 1:
                speed[1:] = np.abs(np.diff(q, axis=0)) / np.diff(times)[:, None]
        jac = (
            self.jacobians(q)
            if jacobians is None
            else as_array(jacobians, "jacobians", shape=(n, 6, 6))
        )
        sigma_min = np.linalg.svd(jac, compute_uv=False)[:, -1]  # (N,)
        v_allowed = self.v_max * self.config.speed_margin
        lim_bad = ((q < self.q_min) | (q > self.q_max)).any(axis=1)
        spd_bad = (speed > v_allowed).any(axis=1)
        sing_bad = sigma_min < self.config.min_singular_value
        any_bad = lim_bad | spd_bad | sing_bad
        if not any_bad.any():
            return
        k = int(np.argmax(any_bad))
        names = self.config.joint_names
        if lim_bad[k]:
            j = int(np.argmax((q[k] < self.q_min) | (q[k] > self.q_max)))
            _refuse(
                "joint_limit",
                k,
                f"sample {k}: joint {names[j]} = {q[k, j]:.4f} rad is outside its limits "
                f"[{self.q_min[j]:.4f}, {self.q_max[j]:.4f}] rad",
            )
        if spd_bad[k]:
            j = int(np.argmax(speed[k] / v_allowed))
            _refuse(
                "joint_speed",
                k,
                f"sample {k}: joint {names[j]} would move at {speed[k, j]:.3f} rad/s "
                f"({math.degrees(speed[k, j]):.1f} deg/s), above the limit "
                f"{v_allowed[j]:.3f} rad/s",
            )
        _refuse(
            "singularity",
            k,
            f"sample {k}: the arm is too close to a singularity (smallest Jacobian singular "
            f"value {sigma_min[k]:.2e} < {self.config.min_singular_value:.2e})",
        )

    def solve_checked(
        self,
        T_targets: np.ndarray,
        times: np.ndarray,
        q_seed: np.ndarray | None = None,
        *,
        joint_move_start: bool = False,
    ) -> IKResult:
        """IK along a trajectory plus every pre-motion check.

        Args:
            T_targets: (N, 4, 4) TCP poses (tcp -> world).
            times: (N,) sample times [s], strictly increasing.
            q_seed: (6,) configuration the arm starts from (home if None); outside the
                joint limits it is refused before any IK.
            joint_move_start: True where the arm reaches the first sample by a
                joint-space move of its own (the simulated executor's transfer): each
                joint's path is then taken at the whole turn that keeps it inside the
                limits, nearest ``q_seed`` (:meth:`path_turns`), so a wrist wound near
                its limit by earlier strokes unwinds in the transfer instead of being
                refused.  False (the default) where the path itself starts at the arm's
                joints (the real executor's Cartesian free move is part of the path).

        Returns:
            The :class:`IKResult` when every sample is reachable, inside the joint limits,
            within the joint speed limit and away from singularities.

        Raises:
            TrajectoryRefused: naming the first offending sample (``.index``) and the
            reason (``.reason``: ``"unreachable"``, ``"joint_limit"``, ``"joint_speed"``,
            ``"singularity"``).  Nothing has been executed when it is raised.
        """
        T = as_array(T_targets, "T_targets", shape=(None, 4, 4))
        times = as_array(times, "times", shape=(T.shape[0],))
        if q_seed is not None:  # the arm's joints now: a path cannot start legally from
            # outside the limits (and the cold solve's nearest in-limit turn would hide it)
            q0 = self._check_q(q_seed)
            out = (q0 < self.q_min) | (q0 > self.q_max)
            if out.any():
                j = int(np.argmax(out))
                _refuse(
                    "joint_limit",
                    0,
                    f"the arm starts with joint {self.config.joint_names[j]} = {q0[j]:.4f} rad, "
                    f"outside its limits [{self.q_min[j]:.4f}, {self.q_max[j]:.4f}] rad",
                )
        res = self.ik_trajectory(T, q_seed)
        bad = np.nonzero(~res.converged)[0]
        first_unreach = int(bad[0]) if bad.size else T.shape[0]
        if joint_move_start and first_unreach > 0:  # turns chosen on the reachable samples
            reach = res.q[:first_unreach]
            res.q[:] += (
                self.path_turns(reach, self.q_home if q_seed is None else q_seed)[0] - reach[0]
            )
        self.check_joint_path(
            res.q[:first_unreach], times[:first_unreach], res.jacobians[:first_unreach]
        )
        if bad.size:
            k = first_unreach
            _refuse(
                "unreachable",
                k,
                f"sample {k}: TCP pose at {np.round(T[k, :3, 3], 4).tolist()} m is not reachable "
                f"(IK residual {res.position_error_m[k] * 1e3:.3f} mm, "
                f"{math.degrees(res.rotation_error_rad[k]):.3f} deg)",
            )
        return res


def _refuse(reason: str, index: int, message: str) -> None:
    raise TrajectoryRefused(f"trajectory refused ({reason}): {message}", index=index, reason=reason)
