"""Capture frame: mask pixels <-> planar metres, and rigid-pose helpers.

The *capture frame* is the frame of the capture pose ``p_cap`` (``T_base_cap``, a 4x4
homogeneous transform, capture -> robot base).  Its z axis is the viewing direction
(towards the surface), x points along image columns (right) and y along image rows
(down), as in the OpenCV camera convention.  An action ``(x, y, dtheta)`` is a planar
position in that frame's x-y plane [m] and a yaw [rad] about its z axis.

Pixel coordinates are ``(u, v)`` = (column, row) with pixel centres at integer values.
The mapping is affine: ``x = (u - cx) * sx``, ``y = (v - cy) * sy`` with ``sx, sy``
metres per pixel (orthographic proxy camera, or ``working_distance / f`` for a pinhole
camera looking at a plane at that distance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pushwiper._validate import as_array, as_mask, positive
from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.rotations import quat_of_axes

#: Default proxy work area: 0.50 m (x, image width) by 0.40 m (y, image height).
DEFAULT_WORK_AREA_M: tuple[float, float] = (0.50, 0.40)
#: Default scoring image size (H, W) in pixels.
DEFAULT_IMAGE_SHAPE: tuple[int, int] = (480, 640)
#: Policy input size (H, W) in pixels.
POLICY_IMAGE_SHAPE: tuple[int, int] = (96, 96)


#: Largest image side a CaptureFrame takes [px].
MAX_IMAGE_SIDE_PX = 100_000
#: Largest pixel size / work-area side a CaptureFrame takes [m].
MAX_EXTENT_M = 1000.0


def as_image_shape(value: object, name: str = "image_shape") -> tuple[int, int]:
    """Validate an image size ``(H, W)``: two integers in [1, MAX_IMAGE_SIDE_PX] [px]."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise InvalidTypeError(f"{name} must be a pair of integers (H, W), got {value!r}")
    if len(value) != 2:  # type: ignore[arg-type]
        raise InvalidInputError(f"{name} must be two positive integers (H, W), got {value!r}")
    out = []
    for v in value:  # type: ignore[union-attr]
        if isinstance(v, bool) or not isinstance(v, (int, np.integer, float, np.floating)):
            raise InvalidTypeError(f"{name} must hold integers (H, W), got {value!r}")
        if not np.isfinite(v) or int(v) != v or not 1 <= v <= MAX_IMAGE_SIDE_PX:
            raise InvalidInputError(
                f"{name} must be two integers in [1, {MAX_IMAGE_SIDE_PX}] (H, W), got {value!r}"
            )
        out.append(int(v))
    return out[0], out[1]


def _pair(value: object, name: str) -> tuple[object, object]:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:  # type: ignore[arg-type]
        raise InvalidInputError(f"{name} must be a pair of numbers, got {value!r}")
    return value[0], value[1]  # type: ignore[index]


@dataclass(frozen=True)
class CaptureFrame:
    """Affine map between mask pixels and capture-frame metres.

    Attributes:
        image_shape: (H, W) of the mask in pixels.
        sx: metres per pixel along x (image columns).
        sy: metres per pixel along y (image rows).
        cx: column of the capture-frame origin [px] (principal point).
        cy: row of the capture-frame origin [px].
    """

    image_shape: tuple[int, int]
    sx: float
    sy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "image_shape", as_image_shape(self.image_shape))
        for name in ("sx", "sy"):
            v = positive(getattr(self, name), name)
            if v > MAX_EXTENT_M:
                raise InvalidInputError(f"{name} must be <= {MAX_EXTENT_M} m per px, got {v}")
            object.__setattr__(self, name, v)
        for name in ("cx", "cy"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise InvalidTypeError(f"{name} must be a number, got {type(v).__name__}")
            if not np.isfinite(v):
                raise InvalidInputError(f"{name} must be finite, got {v}")
            object.__setattr__(self, name, float(v))

    # -- constructors -------------------------------------------------------------------
    @classmethod
    def orthographic(
        cls,
        image_shape: tuple[int, int] = DEFAULT_IMAGE_SHAPE,
        work_area_m: tuple[float, float] = DEFAULT_WORK_AREA_M,
    ) -> CaptureFrame:
        """Proxy camera: the image covers ``work_area_m = (width_x, height_y)`` metres,
        centred on the capture-frame origin."""
        h, w = as_image_shape(image_shape)
        wx, wy = _pair(work_area_m, "work_area_m")
        width, height = positive(wx, "work_area_m[0]"), positive(wy, "work_area_m[1]")
        if max(width, height) > MAX_EXTENT_M:
            raise InvalidInputError(
                f"work_area_m must be at most {MAX_EXTENT_M} m a side, got {tuple(work_area_m)}"
            )
        return cls((h, w), width / w, height / h, (w - 1) / 2.0, (h - 1) / 2.0)

    @classmethod
    def pinhole(
        cls,
        image_shape: tuple[int, int],
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        working_distance_m: float,
    ) -> CaptureFrame:
        """Real camera looking straight at a plane ``working_distance_m`` away.

        ``fx, fy`` are focal lengths [px], ``cx, cy`` the principal point [px]."""
        d = positive(working_distance_m, "working_distance_m")
        return cls(image_shape, d / positive(fx, "fx"), d / positive(fy, "fy"), cx, cy)

    def resized(self, image_shape: tuple[int, int]) -> CaptureFrame:
        """The frame of the same field of view resampled to ``image_shape`` (H, W)."""
        h, w = self.image_shape
        nh, nw = as_image_shape(image_shape)
        kx, ky = w / nw, h / nh
        # pixel edges stay fixed: u_new + 0.5 = (u_old + 0.5) / kx
        return CaptureFrame(
            (nh, nw),
            self.sx * kx,
            self.sy * ky,
            (self.cx + 0.5) / kx - 0.5,
            (self.cy + 0.5) / ky - 0.5,
        )

    # -- mappings -----------------------------------------------------------------------
    def pixels_to_metres(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) pixel coordinates (u = column, v = row) -> (N, 2) metres (x, y)."""
        uv = as_array(uv, "uv", shape=(None, 2))
        return np.column_stack(((uv[:, 0] - self.cx) * self.sx, (uv[:, 1] - self.cy) * self.sy))

    def metres_to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) metres (x, y) -> (N, 2) continuous pixel coordinates (u, v)."""
        xy = as_array(xy, "xy", shape=(None, 2))
        return np.column_stack((xy[:, 0] / self.sx + self.cx, xy[:, 1] / self.sy + self.cy))

    def mask_points_m(self, mask: np.ndarray) -> np.ndarray:
        """(N, 2) metric centres [m] of the stain pixels of a mask of this frame's shape
        (bool, or uint8 0/1 or 0/255 as :func:`~pushwiper._validate.as_mask` takes it)."""
        mask = as_mask(mask)
        if mask.shape != self.image_shape:
            raise InvalidInputError(
                f"mask shape {mask.shape} does not match frame image_shape {self.image_shape}"
            )
        return self._mask_points_m(mask)

    def _mask_points_m(self, mask: np.ndarray) -> np.ndarray:
        """:meth:`mask_points_m` of a validated bool mask of this frame's shape."""
        rows, cols = np.nonzero(mask)
        return np.column_stack(((cols - self.cx) * self.sx, (rows - self.cy) * self.sy))

    @property
    def bounds_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) [m] of the image footprint (outer pixel edges)."""
        h, w = self.image_shape
        return (
            (-0.5 - self.cx) * self.sx,
            (w - 0.5 - self.cx) * self.sx,
            (-0.5 - self.cy) * self.sy,
            (h - 0.5 - self.cy) * self.sy,
        )

    @property
    def pixel_area_m2(self) -> float:
        """Area of one pixel [m^2]."""
        return self.sx * self.sy

    def contains(self, xy: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """(N,) bool: points (N, 2) [m] inside the image footprint shrunk by ``margin_m``."""
        xy = as_array(xy, "xy", shape=(None, 2))
        positive(margin_m, "margin_m", allow_zero=True)
        x0, x1, y0, y1 = self.bounds_m
        return (
            (xy[:, 0] >= x0 + margin_m)
            & (xy[:, 0] <= x1 - margin_m)
            & (xy[:, 1] >= y0 + margin_m)
            & (xy[:, 1] <= y1 - margin_m)
        )

    def to_dict(self) -> dict:
        return {
            "image_shape": list(self.image_shape),
            "sx": self.sx,
            "sy": self.sy,
            "cx": self.cx,
            "cy": self.cy,
        }

    @classmethod
    def from_dict(cls, d: dict) -> CaptureFrame:
        """Inverse of :meth:`to_dict`; raises InvalidInputError naming a missing key."""
        if not isinstance(d, dict):
            raise InvalidTypeError(f"capture frame must be a dict, got {type(d).__name__}")
        missing = [k for k in ("image_shape", "sx", "sy", "cx", "cy") if k not in d]
        if missing:
            raise InvalidInputError(f"capture frame dict lacks {missing}")
        return cls(as_image_shape(d["image_shape"]), d["sx"], d["sy"], d["cx"], d["cy"])


# ---------------------------------------------------------------------------------------
# Rigid poses. Quaternions are scalar-last (x, y, z, w), as in scipy.
# ---------------------------------------------------------------------------------------
def as_transform(T: object, name: str = "T") -> np.ndarray:
    """Validate a 4x4 homogeneous transform (orthonormal rotation, last row 0 0 0 1)."""
    T = as_array(T, name, shape=(4, 4))
    # scalar maths (a hot path of ASPI); the tolerances of np.allclose(atol=...), rtol 1e-5
    (a, b, c, _), (d, e, f, _), (g, h, i, _), (w0, w1, w2, w3) = T.tolist()
    if not (abs(w0) <= 1e-9 and abs(w1) <= 1e-9 and abs(w2) <= 1e-9 and abs(w3 - 1) <= 1.001e-5):
        raise InvalidInputError(f"{name} must have last row (0, 0, 0, 1), got {T[3]}")
    diag = (a * a + d * d + g * g, b * b + e * e + h * h, c * c + f * f + i * i)
    off = (a * b + d * e + g * h, a * c + d * f + g * i, b * c + e * f + h * i)
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if any(abs(x - 1.0) > 1.1e-5 for x in diag) or any(abs(x) > 1e-6 for x in off) or not det > 0:
        raise InvalidInputError(f"{name}[:3, :3] must be a rotation matrix")
    return T


def transform_from(position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """4x4 transform from a (3,) position [m] and a (3, 3) rotation matrix."""
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = position
    return T


#: Quaternion (x, y, z, w) of :func:`default_capture_pose` (a half turn about base x):
#: :func:`capture_state` takes every capture pose's quaternion in its hemisphere.
CAPTURE_QUAT_REF: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


def pose_to_vector(T: np.ndarray, *, near: object = None, name: str = "T") -> np.ndarray:
    """4x4 transform -> (7,) ``(x, y, z, qx, qy, qz, qw)`` (scalar-last unit quaternion).

    q and -q are the same rotation.  By default the sign gives w >= 0.  With ``near``
    (a (4,) quaternion x, y, z, w) it gives ``q . near >= 0`` instead (w >= 0 on a tie),
    which is continuous for every rotation less than a half turn from ``near``.  The
    w >= 0 rule is not continuous near w = 0, which is where a camera looking straight
    down sits (a half turn about a horizontal axis): there a 1e-9 rad tilt flips the
    sign of all four components.
    """
    T = as_transform(T, name)
    q = np.array(quat_of_axes(T[:3, 0], T[:3, 1], T[:3, 2]))
    if near is not None:
        ref = as_array(near, "near", shape=(4,))
        d = float(q @ ref)
        if d < 0.0 or (d == 0.0 and q[3] < 0.0):
            q = -q
    return np.concatenate((T[:3, 3], q))


def capture_state(p_cap: object, name: str = "p_cap") -> np.ndarray:
    """The policy's low-dim condition: (7,) ``(x, y, z, qx, qy, qz, qw)`` of a capture
    pose ``T_base_cap`` [m, unit quaternion], its sign in the hemisphere of
    :data:`CAPTURE_QUAT_REF` (see :func:`pose_to_vector`), so that q and -q, or a pose
    tilted by rounding, give the same condition.

    ``p_cap``: a rigid 4x4 transform, or its (7,) vector (the quaternion's norm within
    1e-3 of 1, as :func:`vector_to_pose` takes it; it is normalised).
    """
    arr = as_array(p_cap, name)
    if arr.shape == (7,):
        arr = vector_to_pose(arr, name)
    elif arr.shape != (4, 4):
        raise InvalidInputError(
            f"{name} must be a 4x4 transform or a (7,) (x, y, z, qx, qy, qz, qw) vector, "
            f"got shape {arr.shape}"
        )
    return pose_to_vector(arr, near=CAPTURE_QUAT_REF, name=name)


def vector_to_pose(v: np.ndarray, name: str = "v") -> np.ndarray:
    """(7,) ``(x, y, z, qx, qy, qz, qw)`` -> 4x4 transform (the quaternion's norm must be
    within 1e-3 of 1; it is normalised)."""
    from scipy.spatial.transform import Rotation  # faster here than rotations.quat_to_matrix

    v = as_array(v, name, shape=(7,))
    norm = float(np.linalg.norm(v[3:]))
    if abs(norm - 1.0) > 1e-3:
        raise InvalidInputError(
            f"{name}[3:] must be a unit quaternion (x, y, z, w), got norm {norm:.6g}"
        )
    return transform_from(v[:3], Rotation.from_quat(v[3:]).as_matrix())


def ur_pose_to_transform(pose: np.ndarray) -> np.ndarray:
    """UR pose ``(x, y, z, rx, ry, rz)`` (rotation vector [rad]) -> 4x4 transform."""
    from scipy.spatial.transform import Rotation

    pose = as_array(pose, "pose", shape=(6,))
    return transform_from(pose[:3], Rotation.from_rotvec(pose[3:]).as_matrix())


def transform_to_ur_pose(T: np.ndarray) -> np.ndarray:
    """4x4 transform -> UR pose ``(x, y, z, rx, ry, rz)`` (rotation vector [rad])."""
    from scipy.spatial.transform import Rotation

    T = as_transform(T)
    return np.concatenate((T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_rotvec()))


#: Height [m] above the table of the default capture pose; the proxy's ``work_area_m``
#: is the view from this height.
DEFAULT_CAPTURE_HEIGHT_M = 0.45


def default_capture_pose(height_m: float = DEFAULT_CAPTURE_HEIGHT_M) -> np.ndarray:
    """``T_base_cap`` of a camera ``height_m`` above a table plane z = 0, looking down.

    Capture z = base -z (towards the table), capture x = base x, capture y = base -y.
    """
    return capture_pose(height_m=height_m)


def capture_pose(
    x_m: float = 0.45,
    y_m: float = 0.0,
    height_m: float = DEFAULT_CAPTURE_HEIGHT_M,
    yaw_rad: float = 0.0,
) -> np.ndarray:
    """``T_base_cap`` of a camera at base ``(x_m, y_m, height_m)`` looking straight down
    at the table plane z = 0, its x axis turned by ``yaw_rad`` about base z.

    ``yaw_rad = 0`` is :func:`default_capture_pose`'s orientation (capture x = base x,
    capture y = base -y, capture z = base -z).
    """
    for v, name in ((x_m, "x_m"), (y_m, "y_m"), (yaw_rad, "yaw_rad")):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise InvalidTypeError(f"{name} must be a number, got {type(v).__name__}")
        if not np.isfinite(v):
            raise InvalidInputError(f"{name} must be finite, got {v}")
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    R = Rz @ np.diag([1.0, -1.0, -1.0])
    return transform_from(np.array([float(x_m), float(y_m), positive(height_m, "height_m")]), R)


def capture_height(T_base_cap: np.ndarray, name: str = "T_base_cap") -> float:
    """Height [m] above the table plane z = 0 of a capture pose that looks straight down.

    Raises InvalidInputError when the camera's z axis is not base -z (within 1e-6) or
    the camera is not above the table."""
    T = as_transform(T_base_cap, name)
    z_axis = T[:3, 2]
    if abs(z_axis[0]) > 1e-6 or abs(z_axis[1]) > 1e-6 or z_axis[2] > -1.0 + 1e-6:
        raise InvalidInputError(
            f"{name} must look straight down at the table (its z axis = base -z), "
            f"got z axis {np.round(z_axis, 6).tolist()}"
        )
    h = float(T[2, 3])
    if not h > 0.0:
        raise InvalidInputError(f"{name} must be above the table plane z = 0, got z = {h} m")
    return h


def view_from_height(frame: CaptureFrame, height_m: float) -> CaptureFrame:
    """``frame`` (the view from :data:`DEFAULT_CAPTURE_HEIGHT_M`) seen from ``height_m``.

    A camera looking straight down sees a footprint proportional to its height (pinhole):
    metres per pixel scale by ``height_m / DEFAULT_CAPTURE_HEIGHT_M``, the principal
    point stays.  The stain proxy's view of a capture pose (``StainEnv.reset``)."""
    k = positive(height_m, "height_m") / DEFAULT_CAPTURE_HEIGHT_M
    if k == 1.0:
        return frame
    return CaptureFrame(frame.image_shape, frame.sx * k, frame.sy * k, frame.cx, frame.cy)


def map_actions(actions: np.ndarray, src: CaptureFrame, dst: CaptureFrame) -> np.ndarray:
    """Actions ``(..., 3)`` = (x [m], y [m], yaw [rad]) in ``src`` -> the same pixels in ``dst``.

    Positions keep their pixel coordinates; a yaw keeps its direction in pixels (it
    changes only when the two frames scale x and y differently).  Both frames must have
    the same ``image_shape`` (resize one with :meth:`CaptureFrame.resized` first).
    """
    if not isinstance(src, CaptureFrame) or not isinstance(dst, CaptureFrame):
        raise InvalidTypeError("src and dst must be CaptureFrames")
    if src.image_shape != dst.image_shape:
        raise InvalidInputError(
            f"src and dst must share image_shape, got {src.image_shape} and {dst.image_shape}"
        )
    a = np.asarray(actions, dtype=float)
    if a.ndim < 1 or a.shape[-1] != 3:
        raise InvalidInputError(f"actions must have shape (..., 3), got {a.shape}")
    if src == dst:
        return a.copy()
    kx, ky = dst.sx / src.sx, dst.sy / src.sy
    out = np.empty_like(a)
    out[..., 0] = (a[..., 0] / src.sx + src.cx - dst.cx) * dst.sx
    out[..., 1] = (a[..., 1] / src.sy + src.cy - dst.cy) * dst.sy
    out[..., 2] = a[..., 2]
    if kx != ky:  # turn each yaw by its change in direction, keeping it unwrapped
        turned = np.arctan2(np.sin(a[..., 2]) * ky, np.cos(a[..., 2]) * kx)
        out[..., 2] += (turned - a[..., 2] + np.pi) % (2.0 * np.pi) - np.pi
    return out
