"""``PlanarPath``: a sponge path in the capture plane, what the 2D proxy executes.

``times`` [s], ``xy`` (N, 2) sponge centre [m] and ``yaw`` (N,) [rad] in the capture
frame (yaw relative to p_cap's x axis, unwrapped so it is continuous).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pushwiper._validate import as_array
from pushwiper.errors import InvalidInputError


@dataclass(frozen=True, eq=False)
class PlanarPath:
    """Time-stamped planar sponge poses in the capture frame."""

    times: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray

    def __post_init__(self) -> None:
        t = as_array(self.times, "times", shape=(None,))
        if t.shape[0] < 1:
            raise InvalidInputError("times must hold at least one sample")
        if np.any(np.diff(t) <= 0):
            raise InvalidInputError("times must be strictly increasing")
        xy = as_array(self.xy, "xy", shape=(t.shape[0], 2))
        yaw = as_array(self.yaw, "yaw", shape=(t.shape[0],))
        for name, arr in (("times", t), ("xy", xy), ("yaw", np.unwrap(yaw))):
            arr = np.array(arr, dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return int(self.times.shape[0])

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])

    @classmethod
    def from_pose_trajectory(cls, traj, T_base_cap: np.ndarray) -> PlanarPath:
        """Express a base-frame ``PoseTrajectory`` in the capture plane.

        Position: the TCP expressed in the capture frame, z dropped (orthographic
        projection along the capture direction).  Yaw: direction of the tool x axis
        projected onto the capture x-y plane.
        """
        T = as_array(T_base_cap, "T_base_cap", shape=(4, 4))
        R, p = T[:3, :3], T[:3, 3]
        pos_cap = (traj.positions - p) @ R  # R^T (p_base - p)
        x_tool_cap = traj.rotation_matrices()[:, :, 0] @ R  # rows: R^T x_tool
        yaw = np.arctan2(x_tool_cap[:, 1], x_tool_cap[:, 0])
        return cls(traj.times - traj.times[0], pos_cap[:, :2], yaw)

    @classmethod
    def from_stroke(cls, stroke, config=None) -> PlanarPath:
        """Interpolate a ``Stroke`` (or (n, 3) actions, capture frame) with ASPI's planar
        stage (:func:`pushwiper.aspi.interpolate_planar`): the path ASPI would give on a
        plane facing the camera, computed in the capture plane without the 6-D lift.
        Strokes that stage does not cover (fewer than 4 distinct waypoints,
        ``config.include_approach``) go through :func:`pushwiper.aspi.interpolate` on
        the default capture pose and back (:meth:`from_pose_trajectory`)."""
        from pushwiper import aspi
        from pushwiper.frames import default_capture_pose

        planar = aspi.interpolate_planar(stroke, config)
        if planar is not None:
            return cls(*planar)
        T = default_capture_pose()
        return cls.from_pose_trajectory(aspi.interpolate(stroke, T, None, config), T)
