"""Camera path: calibration against a synthetic checkerboard rendered with a known pinhole."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pushwiper.camera import (
    Camera,
    CameraError,
    Intrinsics,
    OpenCVCamera,
    StillCamera,
    calibrate_capture_frame,
    calibrate_from_checkerboard,
    capture_frame_from_points,
    render_checkerboard,
)
from pushwiper.errors import InvalidInputError

INTR = Intrinsics(640, 480, fx=615.0, fy=612.0, cx=322.5, cy=241.0)  # D435-like colour


def test_calibrate_capture_frame_is_the_pinhole_projection():
    d = 0.45
    frame = calibrate_capture_frame(INTR, d)
    # a plane point (x, y) at distance d projects to u = fx x / d + cx, v = fy y / d + cy
    xy = np.array([[0.0, 0.0], [0.1, -0.05], [-0.2, 0.15]])
    uv = np.column_stack((INTR.fx * xy[:, 0] / d + INTR.cx, INTR.fy * xy[:, 1] / d + INTR.cy))
    np.testing.assert_allclose(frame.pixels_to_metres(uv), xy, atol=1e-12)
    small = calibrate_capture_frame(INTR, d, image_shape=(96, 128))
    # the same outer edges: the footprint of the field of view is unchanged
    np.testing.assert_allclose(small.bounds_m, frame.bounds_m, atol=1e-12)


@pytest.mark.parametrize(
    ("d", "yaw", "centre"), [(0.45, 0.0, (0.0, 0.0)), (0.40, 0.35, (0.02, -0.015))]
)
def test_checkerboard_calibration_recovers_scale_and_distance(d, yaw, centre):
    square = 0.02
    img = render_checkerboard((480, 640), (7, 5), square, INTR, d, centre_m=centre, yaw_rad=yaw)
    cal = calibrate_from_checkerboard(img, (7, 5), square, intrinsics=INTR)
    assert cal.sx_m_per_px == pytest.approx(d / INTR.fx, rel=2e-3)
    assert cal.sy_m_per_px == pytest.approx(d / INTR.fy, rel=2e-3)
    assert cal.plane_distance_m == pytest.approx(d, rel=2e-3)
    assert cal.residual_px < 0.2
    assert (cal.frame.cx, cal.frame.cy) == (INTR.cx, INTR.cy)
    # the board centre maps to its true plane position
    mid = cal.corners_px.mean(axis=0)
    np.testing.assert_allclose(cal.frame.pixels_to_metres(mid[None])[0], centre, atol=5e-4)


def test_checkerboard_without_intrinsics_uses_the_image_centre():
    img = render_checkerboard((480, 640), (6, 4), 0.025, INTR, 0.5)
    cal = calibrate_from_checkerboard(img, (6, 4), 0.025)
    assert cal.plane_distance_m is None
    assert (cal.frame.cx, cal.frame.cy) == (319.5, 239.5)
    assert cal.sx_m_per_px == pytest.approx(0.5 / INTR.fx, rel=2e-3)


def test_checkerboard_missing_raises():
    with pytest.raises(CameraError, match="checkerboard"):
        calibrate_from_checkerboard(np.full((120, 160, 3), 200, np.uint8), (7, 5), 0.02)


def test_frame_from_marker_points():
    truth = calibrate_capture_frame(INTR, 0.45)
    xy = np.array([[-0.1, -0.08], [0.12, 0.05], [0.0, 0.1]])
    uv = truth.metres_to_pixels(xy)
    fit = capture_frame_from_points(uv, xy, (480, 640))
    for a in ("sx", "sy", "cx", "cy"):
        assert getattr(fit, a) == pytest.approx(getattr(truth, a), rel=1e-9)
    with pytest.raises(InvalidInputError, match="mirrored"):
        capture_frame_from_points(uv, xy * [1, -1], (480, 640))


class _Capture:
    def __init__(self, frames):
        self.frames, self.grabs, self.props = list(frames), 0, {}

    def isOpened(self):
        return True

    def set(self, prop, value):
        self.props[prop] = value

    def grab(self):
        self.grabs += 1
        return True

    def read(self):
        return (True, self.frames.pop(0)) if self.frames else (False, None)

    def release(self):
        pass


def test_opencv_camera_flushes_and_checks_frames():
    img = np.zeros((48, 64, 3), np.uint8)
    cap = _Capture([img, img[:, :, 0]])
    cam = OpenCVCamera(
        capture=cap, width=64, height=48, warmup_frames=3, flush_frames=2, clock=lambda: 1.5
    )
    assert isinstance(cam, Camera)
    out, t = cam.read()
    assert out.shape == (48, 64, 3) and t == 1.5
    assert cap.grabs == 3 + 2
    with pytest.raises(InvalidInputError, match="BGR"):
        cam.read()  # a gray frame is refused, not converted silently
    with pytest.raises(CameraError, match="no frame"):
        cam.read()


def test_still_camera_returns_copies():
    img = np.full((4, 5, 3), 7, np.uint8)
    cam = StillCamera(img, clock=lambda: 0.0)
    a, _ = cam.read()
    a[:] = 0
    assert cam.read()[0].max() == 7
    with pytest.raises(InvalidInputError, match="uint8"):
        StillCamera(np.zeros((4, 5, 3)))


def test_intrinsics_validation():
    with pytest.raises(InvalidInputError, match="fx"):
        Intrinsics(640, 480, -1.0, 600.0, 320.0, 240.0)
    with pytest.raises(InvalidInputError, match="width"):
        Intrinsics(0, 480, 600.0, 600.0, 320.0, 240.0)
    assert math.isfinite(calibrate_capture_frame(INTR, 0.3).sx)
