"""``SimExecutor``: the 2D stain proxy behind the executor protocol.

``clean(SimExecutor(...), planner)`` is the demo: the same runner that drives a UR7e
drives the pymunk proxy (:class:`pushwiper.sim.StainEnv`).

- A :class:`~pushwiper.trajectory.PoseTrajectory` that ASPI made on the plane facing
  the camera is pressed along the planar stage it was lifted from
  (:func:`pushwiper.aspi.planar_source`: one interpolation, nothing projected back); any
  other is mapped to the capture plane with :meth:`PlanarPath.from_pose_trajectory`;
  it is pressed along (the proxy assumes ideal
  force regulation: the report's force is the set-point, its errors zero).  On a curved
  surface the TCP path is mapped to the surface's own (u, v) chart, where the proxy's
  stain lives, and :meth:`observe` shows the stain as the capture camera sees it
  (:mod:`pushwiper.executors.surface_view`).
- Trajectories leaving the work area or faster than ``max_speed_mps`` are refused before
  anything moves (:class:`~pushwiper.errors.TrajectoryRefused`).
- Primitives are dispatched by kind: ``scrape``/``rinse``/``squeeze`` call the proxy's
  sponge actions, ``dab`` presses at the primitive's pile point, ``final_wipe`` scrapes
  the sponge clean and presses along the wipe path.

Time is the proxy's simulated clock (``env.sim_time_s``): each executed stroke costs its
path duration, the approach/retract time and the capture + planning overhead.
"""

from __future__ import annotations

import math

import numpy as np

from pushwiper._validate import positive
from pushwiper.errors import (
    InvalidInputError,
    InvalidTypeError,
    TrajectoryRefused,
    UnknownNameError,
)
from pushwiper.executor import ExecutionReport, Observation
from pushwiper.executors.surface_view import SurfaceView, chart_env, is_identity_view
from pushwiper.frames import CaptureFrame
from pushwiper.planar import PlanarPath
from pushwiper.trajectory import PoseTrajectory

#: Primitive kinds the proxy understands.
PRIMITIVE_KINDS = ("dab", "scrape", "rinse", "squeeze", "final_wipe")


def _scalars(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, (bool, int, float, str)) or v is None:
            out[k] = v
        elif isinstance(v, np.generic):
            out[k] = v.item()
        elif isinstance(v, np.ndarray) and v.size <= 6:
            out[k] = v.tolist()
    return out


class SimExecutor:
    """The stain proxy as an executor.

    Args:
        env: a reset :class:`pushwiper.sim.StainEnv`; None builds one from ``config`` and
            resets it with ``seed``, ``layout`` and ``material``.
        config: :class:`pushwiper.sim.SimConfig` for a new env.
        seed, layout, material: reset options for a new env.
        surface: the surface the stain lies on; None (or a plane facing the camera) =
            the capture plane itself.  On other surfaces the env's work area is the
            surface's (u, v) chart around the optical axis.
        camera_frame: the capture camera's pixel <-> metre map on a curved surface
            (default: the env's frame).  Unused on the capture plane.
        force_setpoint_n: the force reported while pressing [N] (ideal regulation).
        max_speed_mps: sponge speed above which a trajectory is refused [m/s].
        surface_view: a precomputed :class:`SurfaceView` (saves the camera lookup).
    """

    name = "sim"
    #: the proxy's primitives happen in the env (no stations): the default layout
    stations = None

    def __init__(
        self,
        env=None,
        *,
        config=None,
        seed: int | None = 0,
        layout: object = "simple",
        material: object = "ketchup",
        surface=None,
        camera_frame: CaptureFrame | None = None,
        force_setpoint_n: float = 20.0,
        max_speed_mps: float = 0.5,
        surface_view: SurfaceView | None = None,
    ) -> None:
        from pushwiper.sim import StainEnv

        if env is None:
            env = StainEnv(config)
            env.reset(seed=seed, options={"layout": layout, "material": material})
        elif not isinstance(env, StainEnv):
            raise InvalidTypeError(f"env must be a StainEnv, got {type(env).__name__}")
        self.env = env
        self.surface = surface
        self.force_setpoint_n = positive(force_setpoint_n, "force_setpoint_n")
        if not (math.isfinite(max_speed_mps) and max_speed_mps > 0):
            raise InvalidInputError(f"max_speed_mps must be finite and > 0, got {max_speed_mps}")
        self.max_speed_mps = float(max_speed_mps)
        self.view: SurfaceView | None = None
        self.camera_frame = env.frame
        if not is_identity_view(surface, env.T_base_cap):
            self.camera_frame = camera_frame or env.frame
            self.view = surface_view or SurfaceView(surface, env.T_base_cap, self.camera_frame)

    @classmethod
    def on_surface(
        cls,
        surface,
        *,
        seed: int | None = 0,
        layout: object = "complex",
        material: object = "ketchup",
        camera_frame: CaptureFrame | None = None,
        sim_overrides: dict | None = None,
        **kwargs,
    ) -> SimExecutor:
        """The proxy on ``surface``: its stain lives in the surface's (u, v) chart
        (:func:`~pushwiper.executors.surface_view.chart_env`)."""
        env, cam, view = chart_env(
            surface,
            seed=seed,
            layout=layout,
            material=material,
            camera_frame=camera_frame,
            **(sim_overrides or {}),
        )
        return cls(env, surface=surface, camera_frame=cam, surface_view=view, **kwargs)

    # -- protocol -----------------------------------------------------------------------
    @property
    def elapsed_s(self) -> float:
        """The proxy's simulated clock [s]."""
        return float(self.env.sim_time_s)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Observation:
        """Lay a new stain (``StainEnv.reset``) and return the first observation."""
        self.env.reset(seed=seed, options=options)
        return self.observe()

    def observe(self) -> Observation:
        """The stain mask as the capture camera sees it, at the proxy's current time."""
        env = self.env
        m = env.mask()
        if self.view is not None:
            m = self.view.camera_mask(m, env.frame)
        return Observation(m, env.T_base_cap.copy(), self.camera_frame, float(env.sim_time_s))

    def to_path(self, trajectory: PoseTrajectory) -> PlanarPath:
        """The proxy path of a base-frame trajectory (capture plane or surface chart).

        Raises InvalidInputError for a trajectory in any frame other than ``"base"`` (as
        the Pinocchio and UR7e executors): its poses would be read as base poses.
        """
        if not isinstance(trajectory, PoseTrajectory):
            raise InvalidTypeError(
                f"trajectory must be a PoseTrajectory, got {type(trajectory).__name__}"
            )
        if trajectory.frame != "base":
            raise InvalidInputError(
                f"trajectory must be in the 'base' frame, got {trajectory.frame!r}"
            )
        if self.view is None:
            from pushwiper.aspi import planar_source

            src = planar_source(trajectory, self.env.T_base_cap)  # ASPI's planar stage
            if src is not None:
                return PlanarPath(*src)
            return PlanarPath.from_pose_trajectory(trajectory, self.env.T_base_cap)
        return self.view.env_path(
            trajectory.times, trajectory.positions, trajectory.rotation_matrices()[:, :, 0]
        )

    def _check_speed(self, path: PlanarPath) -> None:
        if len(path) < 2:
            return
        v = np.linalg.norm(np.diff(path.xy, axis=0), axis=1) / np.diff(path.times)
        bad = np.nonzero(v > self.max_speed_mps)[0]
        if bad.size:
            i = int(bad[0]) + 1
            raise TrajectoryRefused(
                f"trajectory refused (speed): sample {i} moves the sponge at {v[i - 1]:.3f} m/s, "
                f"above the proxy's limit {self.max_speed_mps:.3f} m/s",
                index=i,
                reason="speed",
            )

    def _press(self, trajectory: PoseTrajectory, path: PlanarPath) -> ExecutionReport:
        self._check_speed(path)
        rep = self.env.execute_path(path, pressed=True)  # refuses before moving
        n = len(trajectory)
        return ExecutionReport(
            times=trajectory.times - trajectory.times[0],
            achieved_positions=np.array(trajectory.positions),
            commanded_positions=np.array(trajectory.positions),
            force_z_n=np.full(n, self.force_setpoint_n),
            tracking_error_m=np.zeros(n),
            force_error_n=np.zeros(n),
            duration_s=float(path.duration),
            extra={"env": _scalars(rep), "force_model": "ideal"},
        )

    def execute(self, trajectory: PoseTrajectory) -> ExecutionReport:
        """Press the sponge along ``trajectory``; refuses (before moving) paths that leave
        the work area or exceed ``max_speed_mps``."""
        path = self.to_path(trajectory)
        report = self._press(trajectory, path)
        self.env.add_time(self.env.config.capture_plan_time_s, "capture_plan")
        return report

    def run_primitive(self, primitive) -> ExecutionReport:
        """Run a :class:`pushwiper.postprocess.Primitive` with the proxy's sponge actions."""
        kind = getattr(primitive, "kind", None)
        if kind not in PRIMITIVE_KINDS:
            raise UnknownNameError(
                f"unknown primitive kind {kind!r}; known: {', '.join(PRIMITIVE_KINDS)}"
            )
        env = self.env
        t0 = env.sim_time_s
        traj = primitive.trajectory
        extra: dict = {"kind": kind}
        if kind == "final_wipe":
            env.scrape()  # the wipe starts with a clean sponge
            report = self._press(traj, self.to_path(traj))
            report.extra["kind"] = kind
            report.duration_s = float(env.sim_time_s - t0)
            return report
        if kind == "scrape":
            extra["removed_m3"] = env.scrape()
        elif kind == "rinse":
            extra["removed_m3"] = env.rinse()
        elif kind == "squeeze":
            extra["removed_m3"] = env.squeeze()
        else:  # dab: one proxy dab per press of the primitive
            x, y, yaw = self._dab_pose(primitive)
            presses = max(1, len(getattr(primitive, "contact", ())))
            extra["lifted_m3"] = [env.dab(x, y, yaw) for _ in range(presses)]
        n = len(traj)
        return ExecutionReport(
            times=traj.times - traj.times[0],
            achieved_positions=np.array(traj.positions),
            commanded_positions=np.array(traj.positions),
            force_z_n=np.zeros(n),
            tracking_error_m=np.zeros(n),
            force_error_n=np.zeros(n),
            duration_s=float(env.sim_time_s - t0),
            extra=extra,
        )

    def _dab_pose(self, primitive) -> tuple[float, float, float]:
        """Proxy (x, y, yaw) of a dab: the trajectory sample closest to the surface."""
        traj = primitive.trajectory
        T = self.env.T_base_cap
        depth = (traj.positions - T[:3, 3]) @ T[:3, 2]  # along the viewing direction
        k = int(np.argmax(depth))
        sub = PoseTrajectory(
            np.array([0.0]),
            traj.positions[k : k + 1],
            traj.quaternions[k : k + 1],
            frame=traj.frame,
        )
        path = self.to_path(sub)
        return float(path.xy[0, 0]), float(path.xy[0, 1]), float(path.yaw[0])

    def close(self) -> None:
        """Nothing to release."""


__all__ = ["PRIMITIVE_KINDS", "SimExecutor"]
