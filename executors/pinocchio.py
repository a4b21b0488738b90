"""``PinocchioExecutor``: a simulated UR7e pressing a sponge on any surface.

Length (~790 lines), one module: one executor.  Its checks before motion, the transfer
move, the closed loop and the primitives share the arm's state, the contact model and
the report they fill, so they stay together (the arm model itself is
:mod:`~pushwiper.executors.ur7e_model`).

The executor the paper's curved-surface experiments need without an arm:

1. **Checks before motion** (:class:`~pushwiper.executors.ur7e_model.UR7eModel`): IK of
   every trajectory sample, warm-started along the trajectory, then joint limits, joint
   speed and singularity margin; the first bad sample raises
   :class:`~pushwiper.errors.TrajectoryRefused` and nothing moves.  On a stain proxy the
   sponge path is also checked against the proxy's work area.
2. **Transfer**: a joint-space rest-to-rest move from the current configuration to the
   first sample's (no contact model involvement; trapezoidal at ``transfer_speed_radps``).
3. **Closed loop at the controller rate** (100 Hz by default): the hybrid controller
   (:class:`pushwiper.control.HybridController`) reads the measured TCP pose (joint
   encoders through FK) and the simulated F/T sensor
   (:class:`~pushwiper.executors.contact.ContactModel`: spring-damper penetration along the
   normal, sensor lag, delay and noise), and commands a pose; the pose is turned into
   joints by IK warm-started from the last command, and a position-servo model of the arm
   tracks those joints with a first-order lag, in ``substeps`` physics steps per cycle.
   Commands that break a joint limit or the joint speed limit stop the arm (fault
   ``"joint_limit"`` / ``"joint_speed"``, like a protective stop).
4. **The stain**: with a stain proxy, the part of the executed TCP path where the sponge
   actually pressed (true normal force above ``contact_threshold_n``) is mapped to the
   proxy's coordinates (the surface's (u, v) chart on a curved surface) and executed
   there, so curved-surface cleaning runs end to end.

The report holds the achieved, commanded and desired TCP positions, the measured and
true forces, the joint trajectories (measured and commanded), the normal alignment
(angle between tool z and -n) and summary statistics after contact has settled.

Simulated time is this executor's own clock: transfers, trajectories, primitives and a
capture + planning overhead per executed stroke.

Length (~790 lines): the four stages above share the executor's state (joints, clock,
contact model, proxy) within one cycle; the kinematics and the contact law already live
in ``ur7e_model`` and ``contact``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from pushwiper._validate import positive
from pushwiper.errors import (
    InvalidInputError,
    InvalidTypeError,
    TrajectoryRefused,
    UnknownNameError,
)
from pushwiper.executor import ExecutionReport, Observation, concatenate_reports
from pushwiper.executors.contact import ContactConfig, ContactModel
from pushwiper.executors.surface_view import SurfaceView, chart_env, is_identity_view
from pushwiper.executors.ur7e_model import UR7eConfig, UR7eModel
from pushwiper.frames import CaptureFrame, as_transform, default_capture_pose
from pushwiper.planar import PlanarPath
from pushwiper.trajectory import PoseTrajectory

#: Primitive kinds; ``dab`` and ``final_wipe`` touch the work surface (force loop),
#: the others happen at stations (position-controlled, kinematic).
SURFACE_PRIMITIVES = ("dab", "final_wipe")
STATION_PRIMITIVES = ("scrape", "rinse", "squeeze")


@dataclass(frozen=True)
class PinocchioConfig:
    """Simulation settings of :class:`PinocchioExecutor` (SI units).

    Attributes:
        substeps: physics (servo + contact + sensor) steps per control cycle.
        servo_tau_s: time constant of the arm's joint position servo [s].
        transfer_speed_radps: peak joint speed of the transfer move to a trajectory start.
        transfer_accel_radps2: joint acceleration of the transfer move.
        contact_threshold_n: the sponge counts as pressing above this true force [N].
        settle_s: force statistics start this long after the first contact [s].
        timeout_extra_s: the loop stops with fault ``"timeout"`` this long after the
            trajectory's end if the controller has not finished [s].
        capture_plan_time_s: overhead per executed stroke for capturing and planning [s]
            (the move to the capture pose is simulated by :meth:`PinocchioExecutor.observe`).
        station_time_s: duration of a station primitive if its trajectory is shorter [s].
        lift_m: the transfer ends this far behind the first sample, along -tool z [m],
            so the controller approaches the surface itself.
    """

    substeps: int = 2
    servo_tau_s: float = 0.004
    transfer_speed_radps: float = 1.0
    transfer_accel_radps2: float = 2.0
    contact_threshold_n: float = 2.0
    settle_s: float = 0.5
    timeout_extra_s: float = 5.0
    capture_plan_time_s: float = 1.0
    station_time_s: float = 0.0
    lift_m: float = 0.005

    def __post_init__(self) -> None:
        if (
            isinstance(self.substeps, bool)
            or not isinstance(self.substeps, int)
            or self.substeps < 1
        ):
            raise InvalidInputError(f"substeps must be an integer >= 1, got {self.substeps!r}")
        positive(self.servo_tau_s, "servo_tau_s", allow_zero=True)
        positive(self.transfer_speed_radps, "transfer_speed_radps")
        positive(self.transfer_accel_radps2, "transfer_accel_radps2")
        positive(self.contact_threshold_n, "contact_threshold_n")
        positive(self.settle_s, "settle_s", allow_zero=True)
        positive(self.timeout_extra_s, "timeout_extra_s")
        positive(self.capture_plan_time_s, "capture_plan_time_s", allow_zero=True)
        positive(self.station_time_s, "station_time_s", allow_zero=True)
        positive(self.lift_m, "lift_m", allow_zero=True)


#: Capture-pose x [m] of the simulated cell (see :func:`cell_capture_pose`).
CELL_CAPTURE_X_M = 0.55


def cell_capture_pose(height_m: float = 0.45) -> np.ndarray:
    """The Pinocchio executor's default capture pose: ``default_capture_pose()`` moved to
    x = 0.55 m, so the 0.50 x 0.40 m work area spans x in [0.30, 0.80] m of the base.

    Why: with the sponge TCP 0.15 m below the flange, sponge centres at the near edge of
    the proxy's default area (x = 0.25 m) on a convex surface tilted towards the base fold
    the elbow to ~172 deg (smallest Jacobian singular value < 0.01: refused as singular).
    A reach study over sponge centres |x| <= 0.2 m, |y| <= 0.165 m, yaws in [-90, 90] deg on
    the plane and on convex/concave cylinders of R = 0.5/0.6 m gives, at x = 0.55 m, an
    elbow of at most 164 deg and singular values >= 0.076 everywhere.
    """
    T = default_capture_pose(height_m)
    T[0, 3] = CELL_CAPTURE_X_M
    return T


@dataclass
class _Trace:
    """Per-cycle log, preallocated."""

    n: int
    t: np.ndarray = field(init=False)
    p_meas: np.ndarray = field(init=False)
    p_cmd: np.ndarray = field(init=False)
    z_tool: np.ndarray = field(init=False)
    x_tool: np.ndarray = field(init=False)
    q: np.ndarray = field(init=False)
    q_cmd: np.ndarray = field(init=False)
    f_meas: np.ndarray = field(init=False)
    f_true: np.ndarray = field(init=False)
    normal: np.ndarray = field(init=False)
    tau: np.ndarray = field(init=False)
    phase: list = field(init=False)

    def __post_init__(self) -> None:
        n = self.n
        self.t = np.zeros(n)
        self.p_meas = np.zeros((n, 3))
        self.p_cmd = np.zeros((n, 3))
        self.z_tool = np.zeros((n, 3))
        self.x_tool = np.zeros((n, 3))
        self.q = np.zeros((n, 6))
        self.q_cmd = np.zeros((n, 6))
        self.f_meas = np.zeros(n)
        self.f_true = np.zeros(n)
        self.normal = np.full((n, 3), np.nan)
        self.tau = np.zeros(n)
        self.phase = []


def trapezoid_joint_move(
    q0: np.ndarray, q1: np.ndarray, v_max: float, a_max: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Synchronised rest-to-rest joint move: (times (K,), joints (K, 6)), trapezoidal in the
    largest joint displacement (all joints share the profile, so the path is a straight
    line in joint space and stays inside any box of joint limits holding both ends)."""
    d = np.asarray(q1, dtype=float) - np.asarray(q0, dtype=float)
    L = float(np.abs(d).max())
    if L < 1e-12:
        return np.zeros(1), np.asarray(q0, dtype=float)[None, :].copy()
    ta = min(v_max / a_max, math.sqrt(L / a_max))
    vp = a_max * ta
    T = 2 * ta + (L - vp * ta) / vp
    t = np.append(np.arange(0.0, T, dt), T)
    td = T - t
    s = np.where(
        t < ta,
        0.5 * a_max * t * t,
        np.where(td < ta, L - 0.5 * a_max * td * td, 0.5 * a_max * ta * ta + vp * (t - ta)),
    )
    return t, q0 + np.outer(s / L, d)


class PinocchioExecutor:
    """Simulated UR7e (Pinocchio kinematics) with sponge contact on a surface.

    Args:
        env: a reset :class:`pushwiper.sim.StainEnv` driving the stain; None builds one
            (if ``stain`` is True) from ``sim_config``, ``seed``, ``layout``, ``material``.
        stain: build a stain proxy when ``env`` is None (False: no stain, empty masks).
        surface: the work surface (any :class:`pushwiper.surfaces.Surface`); None = the
            plane facing the camera through base z = 0.
        T_base_cap: capture pose; default :func:`cell_capture_pose` (the work area
            0.10 m farther from the base than the proxy's default, see there).  A stain
            proxy's ``T_base_cap`` is set to it (the proxy is laid under the camera).
        camera_frame: capture image frame on a curved surface (default the env's frame).
        robot: :class:`UR7eConfig` (limits, TCP offset, mounting, IK settings).
        contact: :class:`ContactConfig` (sponge stiffness, sensor noise and lag).
        controller: :class:`pushwiper.control.ControllerConfig` (default: its defaults).
        config: :class:`PinocchioConfig`.
        q_start: initial joints [rad]; default: IK of the capture pose from home.
        surface_view: a precomputed :class:`SurfaceView` of ``surface`` seen from
            ``T_base_cap`` by ``camera_frame`` (saves recomputing the camera lookup).
    """

    name = "pinocchio"
    #: the default station layout (:class:`~pushwiper.postprocess.StationConfig`)
    stations = None

    @property
    def aspi_config(self):
        """The stroke timing of the real UR7e executor at its default 1 rad/s TCP
        angular-speed check (:func:`~pushwiper.executors.ur7e_config.arm_stroke_timing`),
        so this simulated arm runs strokes as the real one would."""
        from pushwiper.executors.ur7e_config import arm_stroke_timing

        return arm_stroke_timing()

    def __init__(
        self,
        env=None,
        *,
        stain: bool = True,
        sim_config=None,
        seed: int | None = 0,
        layout: object = "simple",
        material: object = "ketchup",
        surface=None,
        T_base_cap: np.ndarray | None = None,
        camera_frame: CaptureFrame | None = None,
        robot: UR7eConfig | None = None,
        contact: ContactConfig | None = None,
        controller=None,
        config: PinocchioConfig | None = None,
        q_start: np.ndarray | None = None,
        surface_view: SurfaceView | None = None,
    ) -> None:
        from pushwiper.control import ControllerConfig, HybridController
        from pushwiper.surfaces import default_surface

        if env is None and stain:
            from pushwiper.sim import StainEnv

            env = StainEnv(sim_config)
            env.reset(seed=seed, options={"layout": layout, "material": material})
        self.env = env
        self.config = config or PinocchioConfig()
        if T_base_cap is None:
            T_base_cap = cell_capture_pose()
        self.T_base_cap = as_transform(T_base_cap, "T_base_cap").copy()
        if env is not None:
            env.T_base_cap = self.T_base_cap.copy()
        self.surface = surface if surface is not None else default_surface(self.T_base_cap)
        if env is not None:
            self.camera_frame = env.frame
        else:
            self.camera_frame = camera_frame or CaptureFrame.orthographic()
        self.view: SurfaceView | None = None
        if env is not None and not is_identity_view(self.surface, self.T_base_cap):
            self.camera_frame = camera_frame or env.frame
            self.view = surface_view or SurfaceView(
                self.surface, self.T_base_cap, self.camera_frame
            )
        self.model = UR7eModel(robot)
        self.contact = ContactModel(self.surface, contact, seed=seed)
        self.controller_config = controller or ControllerConfig()
        if not isinstance(self.controller_config, ControllerConfig):
            raise InvalidTypeError(
                f"controller must be a ControllerConfig, got {type(self.controller_config).__name__}"
            )
        self.controller = HybridController(self.controller_config)
        self.rate_hz = float(self.controller_config.rate_hz)
        self.dt = 1.0 / self.rate_hz
        self._clock = 0.0
        self.wall_time_in_loops_s = 0.0
        self.sim_time_in_loops_s = 0.0
        if q_start is None:
            q_start, ok = self.model.ik(self.T_base_cap)
            if not ok:
                raise InvalidInputError(
                    "the capture pose is not reachable by the arm; pass q_start or move T_base_cap"
                )
        self.q = np.asarray(q_start, dtype=float).copy()
        self.model.check_joint_path(self.q[None, :])
        #: joints at the capture pose: every observation is taken from there
        self.q_capture = self.q.copy()

    @staticmethod
    def default_capture_pose() -> np.ndarray:
        """:func:`cell_capture_pose`: where this executor's camera looks from by default."""
        return cell_capture_pose()

    @classmethod
    def on_surface(
        cls,
        surface,
        *,
        seed: int | None = 0,
        layout: object = "complex",
        material: object = "ketchup",
        camera_frame: CaptureFrame | None = None,
        T_base_cap: np.ndarray | None = None,
        sim_overrides: dict | None = None,
        **kwargs,
    ) -> PinocchioExecutor:
        """The executor on ``surface`` with a stain proxy living in the surface's (u, v)
        chart (:func:`~pushwiper.executors.surface_view.chart_env`); ``kwargs`` go to
        the constructor."""
        T_base_cap = cell_capture_pose() if T_base_cap is None else T_base_cap
        env, cam, view = chart_env(
            surface,
            seed=seed,
            layout=layout,
            material=material,
            camera_frame=camera_frame,
            T_base_cap=T_base_cap,
            **(sim_overrides or {}),
        )
        return cls(
            env,
            surface=surface,
            camera_frame=cam,
            seed=seed,
            surface_view=view,
            T_base_cap=T_base_cap,
            **kwargs,
        )

    # -- protocol -----------------------------------------------------------------------
    @property
    def elapsed_s(self) -> float:
        """Simulated seconds of robot time so far."""
        return self._clock

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Observation:
        """New stain (``StainEnv.reset``), clock to zero, sensor reseeded."""
        if self.env is not None:
            self.env.reset(seed=seed, options=options)
        self.contact.reset(seed=seed)
        self._clock = 0.0
        return self.observe()

    def observe(self) -> Observation:
        """Move to the capture pose (joint-space transfer, simulated time) and return the
        stain mask seen from there (empty without a stain proxy)."""
        if np.abs(self.q - self.q_capture).max() > 1e-9:
            self._clock += self._transfer(self.q_capture)
        if self.env is None:
            m = np.zeros(self.camera_frame.image_shape, dtype=bool)
        else:
            m = self.env.mask()
            if self.view is not None:
                m = self.view.camera_mask(m, self.env.frame)
        return Observation(m, self.T_base_cap.copy(), self.camera_frame, self._clock)

    def close(self) -> None:
        """Nothing to release."""

    # -- proxy mapping --------------------------------------------------------------------
    def _env_path(self, times: np.ndarray, positions: np.ndarray, x_axes: np.ndarray) -> PlanarPath:
        if self.view is not None:
            return self.view.env_path(times, positions, x_axes)
        T = self.env.T_base_cap
        R, p = T[:3, :3], T[:3, 3]
        xy = ((positions - p) @ R)[:, :2]
        xc = x_axes @ R
        return PlanarPath(times - times[0], xy, np.arctan2(xc[:, 1], xc[:, 0]))

    def _pressed_path(self, tr: _Trace, k_end: int) -> PlanarPath | None:
        pressed = np.nonzero(tr.f_true[:k_end] > self.config.contact_threshold_n)[0]
        if pressed.size < 2:
            return None
        a, b = int(pressed[0]), int(pressed[-1]) + 1
        return self._env_path(tr.t[a:b], tr.p_meas[a:b], tr.x_tool[a:b])

    # -- motion -------------------------------------------------------------------------
    def plan_joints(self, trajectory: PoseTrajectory) -> np.ndarray:
        """IK + every pre-motion check of ``trajectory``; returns (N, 6) joints [rad].

        Raises:
            TrajectoryRefused: first bad sample and reason; nothing has moved.
        """
        if not isinstance(trajectory, PoseTrajectory):
            raise InvalidTypeError(
                f"trajectory must be a PoseTrajectory, got {type(trajectory).__name__}"
            )
        if trajectory.frame != "base":
            raise InvalidInputError(
                f"trajectory must be in the 'base' frame, got {trajectory.frame!r}"
            )
        res = self.model.solve_checked(
            trajectory.as_matrices(), trajectory.times, q_seed=self.q, joint_move_start=True
        )
        if self.env is not None:
            path = self._env_path(
                trajectory.times, trajectory.positions, trajectory.rotation_matrices()[:, :, 0]
            )
            self.env.check_path(path)
        return res.q

    def _start_joints(
        self, trajectory: PoseTrajectory, q_first: np.ndarray, lift: bool
    ) -> np.ndarray:
        """Joints of the first pose, lifted by ``lift_m`` along -tool z if ``lift``."""
        if not lift or self.config.lift_m == 0.0:
            return q_first
        T0 = trajectory.as_matrices()[0]
        T0[:3, 3] -= self.config.lift_m * T0[:3, 2]
        q, ok = self.model.ik(T0, q_first, max_iter=self.model.config.ik_max_iter_cold)
        if not ok or np.abs(q - q_first).max() > 0.5:
            _refuse_start(
                f"the lifted start pose {np.round(T0[:3, 3], 4).tolist()} m has no IK solution near the first sample's"
            )
        self.model.check_joint_path(q[None, :])
        return q

    def _transfer(self, q_target: np.ndarray) -> float:
        """Joint-space move to ``q_target`` (no contact); returns its duration [s]."""
        t, _ = trapezoid_joint_move(
            self.q,
            q_target,
            self.config.transfer_speed_radps,
            self.config.transfer_accel_radps2,
            self.dt,
        )
        self.q = np.asarray(q_target, dtype=float).copy()
        return float(t[-1])

    def _servo_loop(self, trajectory: PoseTrajectory) -> tuple[_Trace, int, str | None, str]:
        """Run the hybrid controller over ``trajectory``.

        Returns (trace, cycles run, fault reason or None, message)."""
        from pushwiper.control import ControlStatus

        cfg = self.config
        model, contact = self.model, self.contact
        pin, mdl, data, fid = model._pin, model.model, model.data, model.tcp_frame_id
        dt, nsub = self.dt, cfg.substeps
        h = dt / nsub
        alpha = 1.0 - math.exp(-h / cfg.servo_tau_s) if cfg.servo_tau_s > 0 else 1.0
        t_end = trajectory.duration + cfg.timeout_extra_s
        n_max = math.ceil(t_end / dt) + 2
        tr = _Trace(n_max)
        ctrl = self.controller
        ctrl.reset(trajectory.shifted(-float(trajectory.times[0])))
        q = self.q.copy()
        q_cmd = q.copy()
        pin.forwardKinematics(mdl, data, q)
        T_meas = pin.updateFramePlacement(mdl, data, fid).homogeneous.copy()
        p_prev = T_meas[:3, 3].copy()
        contact.advance(h, T_meas, np.zeros(3))
        dq_lim = model.v_max * model.config.speed_margin * dt
        q_lo, q_hi = model.q_min, model.q_max
        fault: str | None = None
        message = ""
        k = 0
        t = 0.0
        R_cmd = np.empty((3, 3))
        p_cmd = np.empty(3)
        while k < n_max:
            wrench = contact.measured_wrench()
            status = ctrl.step(T_meas, wrench, t)
            if status is ControlStatus.FAULT:
                fault = ctrl.fault_reason or "controller_fault"
                message = f"controller fault at t = {t:.3f} s: {fault}"
                break
            cmd = ctrl.command
            R_cmd[:] = cmd[:3, :3]
            p_cmd[:] = cmd[:3, 3]
            phase = ctrl.phase.name
            tau = ctrl.trajectory_time_s
            finished = status is ControlStatus.FINISHED
            q_new, ep, er = model.newton_step(R_cmd, p_cmd, q_cmd)
            if ep > 0.005 or er > 0.05:  # a jump (e.g. first cycle): solve properly
                q_new, ep, er, _, _ = model._solve(
                    R_cmd, p_cmd, q_cmd, model.config.ik_max_iter_cold
                )
                if not (ep <= 1e-4 and er <= 1e-3):
                    fault = "unreachable"
                    message = f"commanded pose at t = {t:.3f} s has no IK solution"
                    break
            if (q_new < q_lo).any() or (q_new > q_hi).any():
                fault, message = "joint_limit", f"command at t = {t:.3f} s leaves the joint limits"
                break
            if (np.abs(q_new - q_cmd) > dq_lim).any():
                fault, message = (
                    "joint_speed",
                    f"command at t = {t:.3f} s exceeds the joint speed limit",
                )
                break
            q_cmd = q_new
            tr.t[k] = t
            tr.q[k] = q
            tr.q_cmd[k] = q_cmd
            tr.p_meas[k] = T_meas[:3, 3]
            tr.z_tool[k] = T_meas[:3, 2]
            tr.x_tool[k] = T_meas[:3, 0]
            tr.p_cmd[k] = p_cmd
            tr.f_meas[k] = -wrench[2]
            st = contact.state
            tr.f_true[k] = st.normal_force_n
            tr.normal[k] = st.normal
            tr.tau[k] = tau
            tr.phase.append(phase)
            k += 1
            if finished:
                break
            for _ in range(nsub):
                q += alpha * (q_cmd - q)
                pin.forwardKinematics(mdl, data, q)
                T_meas = pin.updateFramePlacement(mdl, data, fid).homogeneous
                p = T_meas[:3, 3]
                contact.advance(h, T_meas, (p - p_prev) / h)
                p_prev = p.copy()
            t += dt
        else:
            fault, message = "timeout", f"the controller did not finish within {t_end:.2f} s"
        self.q = q
        return tr, k, fault, message

    def _report(
        self, trajectory: PoseTrajectory, tr: _Trace, k: int, fault: str | None, message: str
    ) -> ExecutionReport:
        cfg = self.config
        t = tr.t[:k]
        # the reference the controller used at each cycle (trajectory time it was playing)
        p_des = trajectory.sample(tr.tau[:k] + trajectory.times[0])[0] if k else np.zeros((0, 3))
        p_des = np.atleast_2d(p_des)
        err = tr.p_meas[:k] - p_des
        z = tr.z_tool[:k]
        tangential = err - np.einsum("ij,ij->i", err, z)[:, None] * z  # tool x-y components
        f_set = float(self.controller_config.force_setpoint_n)
        nrm = tr.normal[:k].copy()
        exact = getattr(self.surface, "normals", None)
        hit = np.isfinite(nrm).all(axis=1)
        if callable(exact) and hit.any():
            # the exact normal at the contact point (the contact model may have used the
            # tangent plane of a nearby ray cast)
            depth = tr.f_true[:k][hit] / self.contact.config.stiffness_npm
            nrm[hit] = exact(tr.p_meas[:k][hit] + depth[:, None] * nrm[hit])
        cosang = np.clip(-np.einsum("ij,ij->i", z, np.nan_to_num(nrm)), -1.0, 1.0)
        align = np.where(np.isfinite(nrm).all(axis=1), np.arccos(cosang), np.nan)
        contact_idx = np.nonzero(tr.f_true[:k] > cfg.contact_threshold_n)[0]
        settled = np.zeros(k, dtype=bool)
        if contact_idx.size:
            t_c = t[contact_idx[0]]
            in_track = (
                np.array([ph == "TRACK" for ph in tr.phase[:k]]) if tr.phase else np.zeros(k, bool)
            )
            settled = (t >= t_c + cfg.settle_s) & (tr.f_true[:k] > cfg.contact_threshold_n)
            if in_track.any():
                settled &= in_track
        f_meas = tr.f_meas[:k]
        stats = {
            "contact_samples": int(contact_idx.size),
            "settled_samples": int(settled.sum()),
        }
        if settled.any():
            fe = tr.f_true[:k][settled] - f_set
            stats.update(
                force_rms_error_n=float(np.sqrt(np.mean(fe**2))),
                force_max_abs_error_n=float(np.abs(fe).max()),
                force_mean_n=float(tr.f_true[:k][settled].mean()),
                measured_force_rms_error_n=float(np.sqrt(np.mean((f_meas[settled] - f_set) ** 2))),
                tracking_max_m=float(np.linalg.norm(tangential[settled], axis=1).max()),
                tracking_rms_m=float(np.sqrt(np.mean(np.sum(tangential[settled] ** 2, axis=1)))),
                normal_alignment_mean_rad=float(np.nanmean(align[settled])),
                normal_alignment_max_rad=float(np.nanmax(align[settled])),
            )
        return ExecutionReport(
            times=t.copy(),
            achieved_positions=tr.p_meas[:k].copy(),
            commanded_positions=tr.p_cmd[:k].copy(),
            force_z_n=f_meas.copy(),
            tracking_error_m=np.linalg.norm(tangential, axis=1),
            force_error_n=f_meas - f_set,
            duration_s=float(t[-1] + self.dt) if k else 0.0,
            fault=fault,
            message=message,
            extra={
                "q": tr.q[:k].copy(),
                "q_cmd": tr.q_cmd[:k].copy(),
                "desired_positions": p_des.copy(),
                "true_force_n": tr.f_true[:k].copy(),
                "normal_alignment_rad": align,
                "settled": settled,
                "tracking_error_full_m": np.linalg.norm(err, axis=1),
                "phase": list(tr.phase[:k]),
                **stats,
            },
        )

    def execute(self, trajectory: PoseTrajectory) -> ExecutionReport:
        """Check, transfer, run the hybrid controller over ``trajectory`` and drive the stain.

        Raises:
            TrajectoryRefused: before anything moves (unreachable, joint limit, joint speed,
            singularity, or outside the stain proxy's work area).
        """
        q_plan = self.plan_joints(trajectory)
        q_start = self._start_joints(trajectory, q_plan[0], lift=True)
        wall0 = time.perf_counter()
        t_transfer = self._transfer(q_start)
        tr, k, fault, message = self._servo_loop(trajectory)
        report = self._report(trajectory, tr, k, fault, message)
        loop_s = report.duration_s
        self.wall_time_in_loops_s += time.perf_counter() - wall0
        self.sim_time_in_loops_s += loop_s
        report.extra["transfer_s"] = t_transfer
        if self.env is not None:
            path = self._pressed_path(tr, k)
            report.extra["proxy_pressed"] = path is not None
            if path is not None:
                try:
                    self.env.check_path(path)
                except TrajectoryRefused as exc:
                    # the executed path grazed the proxy's border (sub-mm off the plan):
                    # say so in the report, do not move the stain outside its world
                    report.extra["proxy_refused"] = str(exc)
                else:
                    env_rep = self.env.execute_path(path, pressed=True)
                    report.extra["proxy_path_s"] = float(path.duration)
                    report.extra["proxy_picked_m3"] = float(env_rep.get("picked_m3", 0.0))
        self._clock += t_transfer + loop_s + self.config.capture_plan_time_s
        return report

    def run_primitive(self, primitive) -> ExecutionReport:
        """Run a :class:`pushwiper.postprocess.Primitive`.

        ``dab`` and ``final_wipe`` touch the work surface and run under the hybrid
        controller: every contact piece of a dab (``primitive.contact``, one hold per
        press) is pressed in turn and the proxy dabs where the sponge pressed hardest; a
        final wipe starts with a scraped sponge and drives the proxy like a stroke.
        ``scrape``, ``rinse`` and ``squeeze`` happen at their stations, which have no contact model: the arm follows the primitive's
        position-level motion (``primitive.motion``) kinematically along its checked
        joint path and the proxy's sponge action is applied.  All pieces pass the pre-motion
        checks before the first one moves.
        """
        kind = getattr(primitive, "kind", None)
        known = SURFACE_PRIMITIVES + STATION_PRIMITIVES
        if kind not in known:
            raise UnknownNameError(f"unknown primitive kind {kind!r}; known: {', '.join(known)}")
        env = self.env
        if kind == "final_wipe":
            if env is not None:
                env.scrape()  # the wipe starts with a clean sponge
            report = self.execute(primitive.trajectory)
            self._clock -= self.config.capture_plan_time_s
            report.extra["kind"] = kind
            return report
        if kind == "dab":
            pieces = tuple(primitive.contact) or (primitive.trajectory,)
            for piece in pieces:  # refuse before the first press moves
                self.plan_joints(piece)
            reports = []
            for piece in pieces:
                q_plan = self.plan_joints(piece)
                t_transfer = self._transfer(self._start_joints(piece, q_plan[0], lift=True))
                tr, k, fault, message = self._servo_loop(piece)
                rep = self._report(piece, tr, k, fault, message)
                rep.extra["transfer_s"] = t_transfer
                pressed = np.nonzero(tr.f_true[:k] > self.config.contact_threshold_n)[0]
                if env is not None and fault is None and pressed.size:
                    j = int(pressed[np.argmax(tr.f_true[:k][pressed])])
                    path = self._env_path(
                        tr.t[j : j + 1], tr.p_meas[j : j + 1], tr.x_tool[j : j + 1]
                    )
                    rep.extra["lifted_m3"] = env.dab(
                        float(path.xy[0, 0]), float(path.xy[0, 1]), float(path.yaw[0])
                    )
                self._clock += t_transfer + rep.duration_s
                reports.append(rep)
                if fault is not None:
                    break
            report = concatenate_reports(reports)
            report.extra["kind"] = kind
            report.extra["presses"] = len(reports)
            return report
        motion = (
            primitive.motion
            if getattr(primitive, "motion", None) is not None
            else primitive.trajectory
        )
        q_plan = self._plan_station(motion)
        t_transfer = self._transfer(q_plan[0])
        # stations are modelled kinematically: the arm follows the checked joint path
        # (there is no contact model at the stations, so no closed loop to simulate)
        achieved = self.model.fk_many(q_plan)[:, :3, 3]
        n = len(motion)
        report = ExecutionReport(
            times=motion.times - motion.times[0],
            achieved_positions=achieved,
            commanded_positions=np.array(motion.positions),
            force_z_n=np.zeros(n),
            tracking_error_m=np.linalg.norm(achieved - motion.positions, axis=1),
            force_error_n=np.zeros(n),
            duration_s=float(motion.duration),
            extra={"kind": kind, "transfer_s": t_transfer, "q": q_plan, "model": "kinematic"},
        )
        self.q = q_plan[-1].copy()
        if env is not None:
            action = {"scrape": env.scrape, "rinse": env.rinse, "squeeze": env.squeeze}[kind]
            report.extra["removed_m3"] = action()
        self._clock += t_transfer + max(report.duration_s, self.config.station_time_s)
        return report

    def _plan_station(self, traj: PoseTrajectory) -> np.ndarray:
        """Pre-motion checks of a station trajectory (no work-area check: stations lie
        outside the stain area)."""
        if not isinstance(traj, PoseTrajectory):
            raise InvalidTypeError(
                f"trajectory must be a PoseTrajectory, got {type(traj).__name__}"
            )
        return self.model.solve_checked(
            traj.as_matrices(), traj.times, q_seed=self.q, joint_move_start=True
        ).q

    # -- statistics ---------------------------------------------------------------------
    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second spent in control loops so far."""
        return (
            self.sim_time_in_loops_s / self.wall_time_in_loops_s
            if self.wall_time_in_loops_s
            else math.nan
        )


def _refuse_start(message: str) -> None:
    raise TrajectoryRefused(
        f"trajectory refused (unreachable): {message}", index=0, reason="unreachable"
    )


__all__ = [
    "CELL_CAPTURE_X_M",
    "PinocchioConfig",
    "PinocchioExecutor",
    "cell_capture_pose",
    "concatenate_reports",
    "trapezoid_joint_move",
]
