"""The real camera path: a ``Camera`` protocol, OpenCV / RealSense cameras, calibration.

A camera returns ``read() -> (image_bgr, timestamp_s)``: an (H, W, 3) ``uint8`` BGR
image (OpenCV order) and the time it was taken [s, the camera's clock].  Implementations:

- :class:`OpenCVCamera` over ``cv2.VideoCapture`` (USB/UVC webcams, also a RealSense's
  colour stream as a UVC device);
- :class:`RealSenseCamera` over ``pyrealsense2`` (extra ``realsense``, imported lazily),
  which also reports the factory colour intrinsics;
- :class:`StillCamera`: a fixed image (offline runs, tests, the fake robot).

**Capture-frame calibration.**  A wrist camera looking straight down at the work surface
from the capture pose sees the plane at distance ``d`` (the capture height along the
optical axis).  The pinhole model maps a plane point ``(x, y)`` [m] in the optical frame to
the pixel ``u = fx x / d + cx``, ``v = fy y / d + cy``, which is exactly
:class:`~pushwiper.frames.CaptureFrame` with ``sx = d / fx``, ``sy = d / fy`` and principal
point ``(cx, cy)``: :func:`calibrate_capture_frame` builds it from intrinsics and ``d``.

One-time procedure when the intrinsics or ``d`` are not known (documented in
docs/ur7e.md): move the arm to the capture pose, lay a printed checkerboard flat on the
work surface, take one picture, and call :func:`calibrate_from_checkerboard` with the
number of *inner* corners and the square size.  ``cv2.findChessboardCorners`` +
``cornerSubPix`` locate the corners; a homography fit from board metres to pixels gives
the metres-per-pixel scale along both image axes.  With ``fx, fy`` known (RealSense
intrinsics, or a prior ``cv2.calibrateCamera``), the scale also gives the plane distance
``d = fx sx``.  The principal point is taken from the intrinsics (or the image centre if
they are unknown).  The board must be roughly parallel to the image plane: the residual
of the affine fit is returned so a tilted board is noticed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from pushwiper._validate import as_array, positive
from pushwiper.errors import InvalidInputError, InvalidTypeError, PushWiperError
from pushwiper.frames import CaptureFrame


class CameraError(PushWiperError):
    """A camera could not be opened or returned no frame."""


@runtime_checkable
class Camera(Protocol):
    """A source of BGR images: ``read() -> (image_bgr (H, W, 3) uint8, timestamp [s])``."""

    def read(self) -> tuple[np.ndarray, float]: ...

    def close(self) -> None: ...


def _as_bgr(image: object, name: str = "image_bgr") -> np.ndarray:
    if not isinstance(image, np.ndarray):
        raise InvalidTypeError(f"{name} must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise InvalidInputError(
            f"{name} must be a uint8 (H, W, 3) BGR image, got {image.dtype} {image.shape}"
        )
    return image


class StillCamera:
    """A camera that always returns the same image (offline runs, tests, the fake arm)."""

    def __init__(self, image_bgr: np.ndarray, clock: Callable[[], float] = time.monotonic) -> None:
        self.image_bgr = _as_bgr(image_bgr)
        self._clock = clock

    def read(self) -> tuple[np.ndarray, float]:
        return self.image_bgr.copy(), self._clock()

    def close(self) -> None:
        pass


class OpenCVCamera:
    """``cv2.VideoCapture`` as a :class:`Camera`.

    Args:
        index: device index or a path/URL understood by OpenCV.
        width, height: requested resolution [px] (None = device default); the delivered
            size is checked on every read when given.
        warmup_frames: frames grabbed and dropped on open (auto-exposure settling).
        flush_frames: frames dropped before each read, so the image is fresh rather than
            an old one buffered while the arm moved.
        capture: an already opened ``cv2.VideoCapture``-like object (tests).
    """

    def __init__(
        self,
        index: int | str = 0,
        *,
        width: int | None = None,
        height: int | None = None,
        warmup_frames: int = 5,
        flush_frames: int = 2,
        clock: Callable[[], float] = time.monotonic,
        capture: object | None = None,
    ) -> None:
        import cv2

        self._cap = cv2.VideoCapture(index) if capture is None else capture
        if not self._cap.isOpened():
            raise CameraError(f"could not open camera {index!r} with cv2.VideoCapture")
        if width is not None:
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, int(width))
        if height is not None:
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, int(height))
        self._shape = None if width is None or height is None else (int(height), int(width))
        self._flush = int(flush_frames)
        self._clock = clock
        for _ in range(int(warmup_frames)):
            self._cap.grab()

    def read(self) -> tuple[np.ndarray, float]:
        for _ in range(self._flush):
            self._cap.grab()
        ok, image = self._cap.read()
        t = self._clock()
        if not ok or image is None:
            raise CameraError("the camera returned no frame")
        image = _as_bgr(np.ascontiguousarray(image), "camera frame")
        if self._shape is not None and image.shape[:2] != self._shape:
            raise CameraError(
                f"the camera delivers {image.shape[:2]} images, not the requested {self._shape}"
            )
        return image, t

    def close(self) -> None:
        self._cap.release()


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a colour stream: focal lengths and principal point [px]."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InvalidInputError(f"{name} must be a positive int, got {v!r}")
        positive(self.fx, "fx")
        positive(self.fy, "fy")
        for name in ("cx", "cy"):
            if not np.isfinite(getattr(self, name)):
                raise InvalidInputError(f"{name} must be finite, got {getattr(self, name)}")


class RealSenseCamera:
    """Colour stream of an Intel RealSense (e.g. the paper's D435) via ``pyrealsense2``.

    ``pip install 'pushwiper[realsense]'``.  ``intrinsics`` holds the factory colour
    intrinsics (for :func:`calibrate_capture_frame`).  Timestamps are the device's
    [s]; frames older than the last read are dropped (the pipeline's queue is drained).
    """

    def __init__(
        self, width: int = 640, height: int = 480, fps: int = 30, serial: str | None = None
    ) -> None:
        from pushwiper._deps import require

        rs = require("pyrealsense2", extra="realsense")
        self._pipe = rs.pipeline()
        cfg = rs.config()
        if serial is not None:
            cfg.enable_device(serial)
        cfg.enable_stream(rs.stream.color, int(width), int(height), rs.format.bgr8, int(fps))
        profile = self._pipe.start(cfg)
        intr = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self.intrinsics = Intrinsics(intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy)

    def read(self) -> tuple[np.ndarray, float]:
        frames = self._pipe.wait_for_frames()
        while True:  # drain queued frames: keep the newest
            newer = self._pipe.poll_for_frames()
            if not newer:
                break
            frames = newer
        color = frames.get_color_frame()
        if not color:
            raise CameraError("the RealSense returned no colour frame")
        return np.asanyarray(color.get_data()).copy(), color.get_timestamp() / 1000.0

    def close(self) -> None:
        self._pipe.stop()


# ---------------------------------------------------------------------------------------
# calibration
# ---------------------------------------------------------------------------------------
def calibrate_capture_frame(
    intrinsics: Intrinsics, capture_height_m: float, image_shape: tuple[int, int] | None = None
) -> CaptureFrame:
    """The :class:`CaptureFrame` of a camera looking straight at a plane ``capture_height_m`` away.

    ``image_shape`` (H, W): the mask resolution if it differs from the stream's (the frame
    is resampled with :meth:`CaptureFrame.resized`, pixel edges kept).
    """
    if not isinstance(intrinsics, Intrinsics):
        raise InvalidTypeError(f"intrinsics must be an Intrinsics, got {type(intrinsics).__name__}")
    frame = CaptureFrame.pinhole(
        (intrinsics.height, intrinsics.width),
        intrinsics.fx,
        intrinsics.fy,
        intrinsics.cx,
        intrinsics.cy,
        capture_height_m,
    )
    return frame if image_shape is None else frame.resized(tuple(image_shape))


@dataclass(frozen=True)
class CheckerboardCalibration:
    """Result of :func:`calibrate_from_checkerboard`.

    Attributes:
        frame: the capture frame (metres per pixel, principal point).
        sx_m_per_px, sy_m_per_px: scale along image columns / rows [m/px].
        plane_distance_m: distance of the board plane along the optical axis [m]
            (None without focal lengths).
        residual_px: RMS distance of the detected corners from the fitted affine map [px]
            (large = board tilted or lens distortion).
        corners_px: (N, 2) detected inner corners (u, v).
    """

    frame: CaptureFrame
    sx_m_per_px: float
    sy_m_per_px: float
    plane_distance_m: float | None
    residual_px: float
    corners_px: np.ndarray


def find_checkerboard(image: np.ndarray, pattern: tuple[int, int]) -> np.ndarray:
    """(N, 2) sub-pixel inner corners (u, v) of a checkerboard with ``pattern`` = (cols, rows)
    inner corners, in OpenCV's order (row by row).  Raises CameraError if not found."""
    import cv2

    img = np.asarray(image)
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
    if gray.dtype != np.uint8:
        raise InvalidTypeError(f"image must be uint8, got {gray.dtype}")
    cols, rows = (int(pattern[0]), int(pattern[1]))
    if cols < 2 or rows < 2:
        raise InvalidInputError(f"pattern must have >= 2 inner corners per side, got {pattern}")
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, corners = cv2.findChessboardCorners(gray, (cols, rows), flags=flags)
    if not ok:
        raise CameraError(f"no {cols}x{rows} checkerboard found in the image")
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), crit)
    return corners.reshape(-1, 2).astype(float)


def calibrate_from_checkerboard(
    image: np.ndarray,
    pattern: tuple[int, int],
    square_m: float,
    *,
    intrinsics: Intrinsics | None = None,
) -> CheckerboardCalibration:
    """One-time capture-frame calibration from a picture of a checkerboard on the work surface.

    Args:
        image: BGR (or gray) uint8 picture taken at the capture pose.
        pattern: inner corners (columns, rows) of the board.
        square_m: side of one square [m].
        intrinsics: focal lengths and principal point, if known; then the plane distance
            is ``fx * sx`` and the principal point is used as the frame origin.  Without
            them the origin is the image centre and no distance is given.

    The board may lie at any in-plane rotation: the affine fit pixel = A board + b gives
    the scale along each image axis as the length of the rows of ``A^-1`` (metres per
    pixel).  Returns a :class:`CheckerboardCalibration`.
    """
    positive(square_m, "square_m")
    uv = find_checkerboard(image, pattern)
    cols, rows = int(pattern[0]), int(pattern[1])
    gx, gy = np.meshgrid(np.arange(cols), np.arange(rows))
    board = np.column_stack((gx.ravel(), gy.ravel())) * float(square_m)  # (N, 2) metres
    # affine least squares: [u v] = [X Y 1] M, M (3, 2)
    X = np.column_stack((board, np.ones(board.shape[0])))
    M, *_ = np.linalg.lstsq(X, uv, rcond=None)
    residual = float(np.sqrt(np.mean(np.sum((X @ M - uv) ** 2, axis=1))))
    A = M[:2].T  # pixel = A @ metres + b  (2, 2)
    A_inv = np.linalg.inv(A)  # metres = A_inv @ (pixel - b)
    sx = float(np.linalg.norm(A_inv[:, 0]))  # metres per pixel step along u
    sy = float(np.linalg.norm(A_inv[:, 1]))
    h, w = np.asarray(image).shape[:2]
    if intrinsics is not None:
        if (intrinsics.height, intrinsics.width) != (h, w):
            raise InvalidInputError(
                f"intrinsics are for {intrinsics.width}x{intrinsics.height}, the image is {w}x{h}"
            )
        cx, cy = intrinsics.cx, intrinsics.cy
        distance = float(np.mean([intrinsics.fx * sx, intrinsics.fy * sy]))
    else:
        cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
        distance = None
    frame = CaptureFrame((h, w), sx, sy, cx, cy)
    return CheckerboardCalibration(frame, sx, sy, distance, residual, uv)


def render_checkerboard(
    image_shape: tuple[int, int],
    pattern: tuple[int, int],
    square_m: float,
    intrinsics: Intrinsics,
    distance_m: float,
    *,
    centre_m: tuple[float, float] = (0.0, 0.0),
    yaw_rad: float = 0.0,
) -> np.ndarray:
    """A synthetic BGR picture of a checkerboard on a plane ``distance_m`` in front of a
    pinhole camera (optical axis perpendicular to the plane), for tests and for checking
    a calibration set-up.

    The board has ``pattern + 1`` squares per side on a white background, centred at
    ``centre_m`` (plane coordinates along image x, y) and rotated by ``yaw_rad`` in the
    plane.  Edges are anti-aliased with a one-pixel linear ramp centred on the true edge
    (exactly the pixel-area coverage of an axis-aligned edge), so corner positions are not
    quantised to the pixel grid.
    """
    h, w = int(image_shape[0]), int(image_shape[1])
    positive(distance_m, "distance_m")
    positive(square_m, "square_m")
    v, u = np.mgrid[0:h, 0:w].astype(float)
    x = (u - intrinsics.cx) * distance_m / intrinsics.fx - centre_m[0]
    y = (v - intrinsics.cy) * distance_m / intrinsics.fy - centre_m[1]
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    bx, by = c * x + s * y, -s * x + c * y  # board axes
    px_m = distance_m / math.sqrt(intrinsics.fx * intrinsics.fy)  # pixel size on the plane
    nx, ny = int(pattern[0]) + 1, int(pattern[1]) + 1

    def wave(coord: np.ndarray, n: int) -> np.ndarray:
        """+-1 square wave along one board axis with 1-px ramps; 0..1 coverage inside."""
        a = coord / square_m + n / 2.0  # square index coordinate, board from 0 to n
        k = np.round(a)
        ramp = np.clip(np.abs(a - k) * square_m / px_m * 2.0, 0.0, 1.0)  # 0 on an edge
        sign = np.where(np.floor(a) % 2 == 0, 1.0, -1.0)
        inside = np.clip(np.minimum(a, n - a) * square_m / px_m + 0.5, 0.0, 1.0)
        return sign * ramp, inside

    wx, ix = wave(bx, nx)
    wy, iy = wave(by, ny)
    dark = 0.5 * (1.0 + wx * wy) * ix * iy  # 1 on dark squares (index parity even)
    val = 235.0 - (235.0 - 20.0) * dark
    g = np.clip(np.round(val), 0, 255).astype(np.uint8)
    return np.repeat(g[:, :, None], 3, axis=2)


def capture_frame_from_points(
    uv_px: np.ndarray, xy_m: np.ndarray, image_shape: tuple[int, int]
) -> CaptureFrame:
    """Fit ``x = (u - cx) sx``, ``y = (v - cy) sy`` to known marker points (least squares).

    ``uv_px`` (N, 2) pixel positions of markers whose capture-frame positions ``xy_m``
    (N, 2) [m] are known (e.g. touched with the TCP and expressed in the capture frame);
    N >= 2 with distinct u and v.
    """
    uv = as_array(uv_px, "uv_px", shape=(None, 2))
    xy = as_array(xy_m, "xy_m", shape=(uv.shape[0], 2))
    if uv.shape[0] < 2:
        raise InvalidInputError("need at least 2 marker points")
    out = []
    for k in range(2):
        A = np.column_stack((uv[:, k], np.ones(uv.shape[0])))
        if np.ptp(uv[:, k]) <= 0:
            raise InvalidInputError("marker points must differ along both image axes")
        (s, b), *_ = np.linalg.lstsq(A, xy[:, k], rcond=None)
        if s <= 0:
            raise InvalidInputError(
                "markers imply a mirrored axis: check that x follows columns and y rows"
            )
        out.append((float(s), float(-b / s)))
    (sx, cx), (sy, cy) = out
    return CaptureFrame(tuple(image_shape), sx, sy, cx, cy)


__all__ = [
    "Camera",
    "CameraError",
    "CheckerboardCalibration",
    "Intrinsics",
    "OpenCVCamera",
    "RealSenseCamera",
    "StillCamera",
    "calibrate_capture_frame",
    "calibrate_from_checkerboard",
    "capture_frame_from_points",
    "find_checkerboard",
    "render_checkerboard",
]
