"""The stain on a curved surface: the proxy lives in the surface's own (u, v) chart.

The 2D stain proxy is flat.  On a curved surface it simulates the stain in the
surface's intrinsic arc-length chart (``Surface.surface_coords``), and this module maps
between that chart and the two things the robot deals with:

- the **camera view**: every capture-image pixel casts a ray along the capture z axis;
  where it hits the surface, the chart coordinates tell which proxy pixel it sees.  The
  lookup is precomputed once, so :meth:`SurfaceView.camera_mask` is one ``cv2.remap``;
- the **executed tool path**: TCP positions (base frame) map to chart coordinates, and
  the tool x axis to a yaw in the chart, giving the :class:`~pushwiper.planar.PlanarPath`
  the proxy executes.

Proxy ("env") coordinates are the chart coordinates shifted so the optical axis hits
``(0, 0)`` and rotated so that, at that point, they run along the capture x and y axes
(for ``default_capture_pose()`` over a cylinder the rotation is the identity).  On a
plane facing the camera the whole map is the identity.
"""

from __future__ import annotations

import numpy as np

from pushwiper.errors import SurfaceMissError
from pushwiper.frames import CaptureFrame, as_transform
from pushwiper.planar import PlanarPath

#: Finite-difference step for chart derivatives [m].
_H = 1e-4


class SurfaceView:
    """Chart <-> camera mapping of one surface seen from one capture pose.

    Args:
        surface: a :class:`pushwiper.surfaces.Surface`.
        T_base_cap: (4, 4) capture pose.
        camera_frame: the capture image's pixel <-> capture-plane metre map.
    """

    def __init__(self, surface, T_base_cap: np.ndarray, camera_frame: CaptureFrame) -> None:
        self.surface = surface
        self.T_base_cap = as_transform(T_base_cap, "T_base_cap").copy()
        self.camera_frame = camera_frame
        T = self.T_base_cap
        p0, _ = surface.ray_intersect(T[:3, 3][None, :], T[:3, 2])
        self.origin_uv = surface.surface_coords(p0)[0]
        # d(uv)/d(x, y) at the optical axis: its rotation part aligns env axes with capture axes
        J = np.empty((2, 2))
        for k in range(2):
            o = T[:3, 3] + np.array([[_H], [-_H]]) * T[:3, k]
            p, _ = surface.ray_intersect(o, T[:3, 2])
            uv = surface.surface_coords(p)
            J[:, k] = (uv[0] - uv[1]) / (2 * _H)
        U, _, Vt = np.linalg.svd(J)
        R = U @ Vt
        if np.linalg.det(R) < 0:
            raise SurfaceMissError(
                "the surface chart is mirrored relative to the capture frame; (u, v, -n) must be "
                "right-handed as seen from the capture pose"
            )
        self.R_chart_env = R  # env = R^T (uv - origin)
        self._maps: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self._camera_env_xy: np.ndarray | None = None

    # -- chart <-> env coordinates -------------------------------------------------------
    def chart_to_env(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) chart coordinates [m] -> (N, 2) proxy coordinates [m]."""
        return (np.asarray(uv) - self.origin_uv) @ self.R_chart_env

    def points_to_env(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) base-frame points on (or just under) the surface -> (N, 2) proxy metres."""
        return self.chart_to_env(self.surface.surface_coords(np.asarray(points, dtype=float)))

    def camera_env_xy(self) -> np.ndarray:
        """(H, W, 2) proxy coordinates [m] seen by every camera pixel (NaN where the ray misses)."""
        if self._camera_env_xy is None:
            f = self.camera_frame
            h, w = f.image_shape
            uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
            xy = f.pixels_to_metres(np.column_stack((uu.ravel(), vv.ravel())))
            T = self.T_base_cap
            origins = T[:3, 3] + xy[:, :1] * T[:3, 0] + xy[:, 1:] * T[:3, 1]
            out = np.full((h * w, 2), np.nan)
            hit = self._hits(origins, T[:3, 2])
            if hit.any():
                p, _ = self.surface.ray_intersect(origins[hit], T[:3, 2])
                out[hit] = self.points_to_env(p)
            self._camera_env_xy = out.reshape(h, w, 2)
        return self._camera_env_xy

    def _hits(self, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """(N,) bool: rays that hit the surface (bisects on misses, which raise in bulk)."""
        try:
            self.surface.ray_intersect(origins, direction)
            return np.ones(origins.shape[0], dtype=bool)
        except SurfaceMissError:
            if origins.shape[0] == 1:
                return np.zeros(1, dtype=bool)
        mid = origins.shape[0] // 2
        return np.concatenate(
            (self._hits(origins[:mid], direction), self._hits(origins[mid:], direction))
        )

    # -- masks ---------------------------------------------------------------------------
    def camera_mask(self, env_mask: np.ndarray, env_frame: CaptureFrame) -> np.ndarray:
        """The proxy's stain (bool, ``env_frame`` pixels) as the capture camera sees it.

        Camera pixels whose ray misses the surface or lands outside the proxy area are
        clean.  Nearest-neighbour lookup, so a mask stays binary.
        """
        import cv2

        key = (env_frame.image_shape, env_frame.sx, env_frame.sy, env_frame.cx, env_frame.cy)
        if key not in self._maps:
            xy = self.camera_env_xy()
            h, w = xy.shape[:2]
            flat = xy.reshape(-1, 2)
            ok = np.isfinite(flat).all(axis=1)
            uv = np.full((h * w, 2), -1e6)
            uv[ok] = env_frame.metres_to_pixels(flat[ok])
            self._maps[key] = (
                uv[:, 0].reshape(h, w).astype(np.float32),
                uv[:, 1].reshape(h, w).astype(np.float32),
            )
        mx, my = self._maps[key]
        src = env_mask.astype(np.uint8)
        out = cv2.remap(
            src, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0
        )
        return out > 0

    # -- paths ---------------------------------------------------------------------------
    def env_path(self, times: np.ndarray, positions: np.ndarray, x_axes: np.ndarray) -> PlanarPath:
        """Executed TCP samples -> the proxy's :class:`PlanarPath`.

        Args:
            times: (N,) seconds, strictly increasing.
            positions: (N, 3) TCP positions, base frame [m].
            x_axes: (N, 3) tool x axes (sponge long side), base frame.
        """
        p = np.asarray(positions, dtype=float)
        x = np.asarray(x_axes, dtype=float)
        xy = self.points_to_env(p)
        d = (self.points_to_env(p + _H * x) - self.points_to_env(p - _H * x)) / (2 * _H)
        yaw = np.arctan2(d[:, 1], d[:, 0])
        return PlanarPath(np.asarray(times, dtype=float) - float(times[0]), xy, yaw)


def is_identity_view(surface, T_base_cap: np.ndarray) -> bool:
    """True when the surface is a plane facing the camera whose chart is the capture plane
    (the proxy then executes :meth:`PlanarPath.from_pose_trajectory` directly)."""
    if surface is None:
        return True
    if not getattr(surface, "is_planar", False):
        return False
    T = as_transform(T_base_cap, "T_base_cap")
    n = getattr(surface, "normal", None)
    return n is not None and abs(float(np.dot(n, -T[:3, 2])) - 1.0) < 1e-9


def chart_sim_config(view: SurfaceView, **overrides):
    """A :class:`pushwiper.sim.SimConfig` whose work area covers the part of the surface
    chart ``view``'s camera sees, at the camera's metres per pixel (sides in multiples of
    8 px).  ``overrides`` are further SimConfig fields."""
    import math

    from pushwiper.sim import SimConfig

    xy = view.camera_env_xy().reshape(-1, 2)
    xy = xy[np.isfinite(xy).all(axis=1)]
    if xy.size == 0:
        raise SurfaceMissError("the capture camera does not see the surface at all")
    sx, sy = view.camera_frame.sx, view.camera_frame.sy
    half = np.abs(xy).max(axis=0) + np.array([sx, sy])
    w = 8 * math.ceil(2 * half[0] / sx / 8)
    h = 8 * math.ceil(2 * half[1] / sy / 8)
    return SimConfig(image_shape=(h, w), work_area_m=(w * sx, h * sy), **overrides)


def chart_env(
    surface,
    *,
    seed: int | None = 0,
    layout: object = "complex",
    material: object = "ketchup",
    camera_frame: CaptureFrame | None = None,
    T_base_cap: np.ndarray | None = None,
    **overrides,
):
    """A reset :class:`pushwiper.sim.StainEnv` living in ``surface``'s chart.

    Returns ``(env, camera_frame, view)``: the camera defaults to the proxy's
    orthographic 0.50 x 0.40 m view at 480 x 640 px, the capture pose to
    ``default_capture_pose()``; ``view`` is the :class:`SurfaceView` between them.
    """
    from pushwiper.frames import default_capture_pose
    from pushwiper.sim import StainEnv

    cam = camera_frame or CaptureFrame.orthographic()
    T = default_capture_pose() if T_base_cap is None else np.asarray(T_base_cap, dtype=float)
    view = SurfaceView(surface, T, cam)
    env = StainEnv(chart_sim_config(view, **overrides))
    env.T_base_cap = T.copy()
    env.reset(seed=seed, options={"layout": layout, "material": material})
    return env, cam, view


__all__ = ["SurfaceView", "chart_env", "chart_sim_config", "is_identity_view"]
