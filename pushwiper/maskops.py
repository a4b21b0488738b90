"""Mask geometry: resampling, sponge footprints and the mask-space push model.

One home for the pixel-level geometry the policy, the demonstrator, the teacher, the
stop rule and the proxy share.  Masks are ``bool`` (H, W), ``True`` = stain; actions are
(n, 3) ``(x [m], y [m], yaw [rad])`` in the capture frame of the
:class:`~pushwiper.frames.CaptureFrame` given with them.

**The resampling rule** (one for the whole library, :func:`resize_mask`): the mask is
area-averaged to the target shape (``cv2.INTER_AREA``: each target cell gets the
fraction of its area that is stain) and a target cell is stain when *more than*
``threshold`` of it is: ``fraction > threshold``.  The default
:data:`RESIZE_THRESHOLD` = 0.5 keeps a cell that is more than half stain, so a cell
exactly half covered is clean; ``threshold=0`` keeps any coverage.  The policy's
96 x 96 observation, the stop rule's count, the demonstration dataset, the expert's
planning map and the proxy's resampled observations (``StainEnv.mask(shape)``, the
Gymnasium env) all use it.

Validation: the public functions check and convert their inputs
(:mod:`pushwiper._validate`; errors name the argument) and then call the private
kernels ``_resize``, ``_rasterize``, ``_predict`` and ``_start_overlap``, which trust
theirs.  Core modules that have validated a mask themselves call the kernels directly,
so an array is validated once, at the public boundary.
"""

from __future__ import annotations

import math

import numpy as np

from pushwiper._validate import as_array, as_mask, hw_shape, in_range
from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.frames import CaptureFrame
from pushwiper.stroke import SPONGE, SpongeSize

#: Default threshold of :func:`resize_mask`: a cell is stain when more than half of it is.
RESIZE_THRESHOLD = 0.5
#: Sub-pixel bits of ``cv2.fillConvexPoly`` (footprints are rasterised at 1/16 px).
_SHIFT = 4
#: Largest pixel coordinate a face corner may have (int32 with _SHIFT fraction bits).
_MAX_PX = 2**27


# ---------------------------------------------------------------------------------------
# Public: validate, then call the kernels
# ---------------------------------------------------------------------------------------
def resize_mask(
    mask: np.ndarray, shape: tuple[int, int], *, threshold: float = RESIZE_THRESHOLD
) -> np.ndarray:
    """Resample a bool mask to ``shape`` (H, W): area average, then ``> threshold``.

    Args:
        mask: (H, W) bool, True = stain (uint8 0/1 or 0/255 accepted).
        shape: target (H, W) [px], two integers >= 1.
        threshold: a target cell is stain when more than this fraction of its area is
            stain, in [0, 1] (0: any coverage; 1: never).  The shares are float32 area
            averages, exact to about 1e-7: a threshold that close to a share's exact
            value (above 1 - 1e-6 for an all-stain cell) may fall on either side.

    Returns:
        A new bool array of ``shape`` (a copy when the shape is unchanged).
    """
    return _resize(as_mask(mask), hw_shape(shape), in_range(threshold, "threshold", 0.0, 1.0))


def rasterize_footprints(
    actions: np.ndarray,
    frame: CaptureFrame,
    *,
    swept: bool = True,
    sponge: SpongeSize = SPONGE,
) -> np.ndarray:
    """bool (H, W) of ``frame``: pixels under the sponge face at the actions.

    Args:
        actions: (n, 3) x [m], y [m], yaw [rad] in the capture frame of ``frame``.
        frame: the pixel grid (its ``image_shape``) and the pixel <-> metre map.
        swept: also fill the convex hull of consecutive faces (the area the face sweeps).
        sponge: the sponge face.
    """
    a = _check_actions(actions, 1)
    _check_geometry(frame, sponge)
    return _rasterize(a, frame, bool(swept), sponge)


def predict_push(
    mask: np.ndarray, actions: np.ndarray, frame: CaptureFrame, *, sponge: SpongeSize = SPONGE
) -> np.ndarray:
    """Cheap mask-space prediction of the mask after one push (no physics).

    Stain under the swept sponge face is collected and laid, area conserved, as a band
    as wide as the final face directly in front of it (along the last direction of
    travel).  Used to score candidate strokes by ``J``; the proxy
    (:mod:`pushwiper.sim`) is the physical model.

    Args:
        mask: (H, W) bool of ``frame``'s image shape, True = stain.
        actions: (n >= 2, 3) the push, x [m], y [m], yaw [rad] in the capture frame.
        frame: capture frame of ``mask``.
        sponge: the sponge face.
    """
    m = _check_mask_of(mask, frame)
    _check_geometry(frame, sponge)
    return _predict(m, _check_actions(actions, 2), frame, sponge)


def start_overlap(
    mask: np.ndarray, actions: np.ndarray, frame: CaptureFrame, *, sponge: SpongeSize = SPONGE
) -> float:
    """Fraction [0, 1] of the first sponge face (``actions[0]``) that covers stain.

    A push that starts outside the stain has ~0; one whose first face lands on the
    material (e.g. stain against the border) has a large overlap.
    """
    m = _check_mask_of(mask, frame)
    _check_geometry(frame, sponge)
    return _start_overlap(m, _check_actions(actions, 1), frame, sponge)


# ---------------------------------------------------------------------------------------
# Kernels: trust their inputs (validated bool mask, float (n, 3) actions)
# ---------------------------------------------------------------------------------------
#: Largest opening / closing kernel [px] (a closing of 3001 px runs for about a minute
#: inside OpenCV and cannot be interrupted); the detector's limit too.
MAX_KERNEL_PX = 255


def close_gaps(mask: np.ndarray, kernel_px: int, *, name: str = "kernel_px") -> np.ndarray:
    """Morphological closing of ``mask`` (bool (H, W)) with an elliptic kernel of
    ``kernel_px`` px, as :func:`pushwiper.mask.detect_stain` closes its mask: gaps
    narrower than about the kernel between two regions are bridged.  A true closing for
    every kernel size (extensive and idempotent; for odd sizes it equals OpenCV's
    ``MORPH_CLOSE``).  ``kernel_px`` <= 1: the mask unchanged (a copy).  Returns a new
    bool (H, W) mask.  ``name``: the argument named in an error (the caller's own).
    """
    return _morphology(as_mask(mask), kernel_px, close=True, name=name)


def open_specks(mask: np.ndarray, kernel_px: int, *, name: str = "kernel_px") -> np.ndarray:
    """Morphological opening of ``mask`` (bool (H, W)) with an elliptic kernel of
    ``kernel_px`` px, as :func:`pushwiper.mask.detect_stain` opens its mask: specks and
    threads thinner than about the kernel are removed.  A true opening for every kernel
    size (anti-extensive and idempotent; for odd sizes it equals OpenCV's
    ``MORPH_OPEN``).  ``kernel_px`` <= 1: the mask unchanged (a copy); at most
    :data:`MAX_KERNEL_PX`."""
    return _morphology(as_mask(mask), kernel_px, close=False, name=name)


def _morphology(m: np.ndarray, kernel_px: object, *, close: bool, name: str) -> np.ndarray:
    if isinstance(kernel_px, bool) or not isinstance(kernel_px, int | np.integer):
        raise InvalidTypeError(f"{name} must be an integer, got {type(kernel_px).__name__}")
    if not 0 <= kernel_px <= MAX_KERNEL_PX:
        raise InvalidInputError(f"{name} must be in [0, {MAX_KERNEL_PX}] px, got {kernel_px}")
    if kernel_px <= 1:
        return m.copy()
    import cv2

    k = int(kernel_px)
    se = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    # the second operation must use the offsets of the first.  cv2.dilate with kernel K
    # anchored at a adds the offsets a - b (b in K), cv2.erode tests b - a: so the second
    # takes K flipped, anchored at the mirrored cell.  For odd sizes that is OpenCV's
    # MORPH_CLOSE / MORPH_OPEN; OpenCV's even ellipses are not symmetric, and those would
    # drop (closing) or add (opening) stain pixels.
    a, b = k // 2, k - 1 - k // 2
    flipped = np.ascontiguousarray(se[::-1, ::-1])
    u8 = m.view(np.uint8)
    if close:
        out = cv2.erode(cv2.dilate(u8, se, anchor=(a, a)), flipped, anchor=(b, b))
    else:
        out = cv2.dilate(cv2.erode(u8, se, anchor=(a, a)), flipped, anchor=(b, b))
    return out.view(np.bool_)


def _resize(m: np.ndarray, shape: tuple[int, int], threshold: float = RESIZE_THRESHOLD):
    """:func:`resize_mask` of a validated bool mask."""
    import cv2

    if m.shape == tuple(shape):
        return m.copy()
    src = m.astype(np.float32)
    # cv2.INTER_AREA averages over each target cell's area only along axes that shrink;
    # along an axis that grows it interpolates.  Repeating the pixels of such an axis
    # (which keeps every area share) until it shrinks gives the area rule on both axes.
    for axis in (0, 1):
        if shape[axis] > src.shape[axis]:
            src = np.repeat(src, -(-shape[axis] // src.shape[axis]), axis=axis)
    area = cv2.resize(src, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
    # compared in float64: against a Python float numpy would round the threshold to
    # float32 (0.9999999999999999 -> 1.0, and an all-stain mask came out clean)
    return area > np.float64(threshold)


def _face_pixels(a: np.ndarray, frame: CaptureFrame, sponge: SpongeSize) -> np.ndarray:
    """(n, 4, 2) int32 face corners in fixed-point pixels (``_SHIFT`` fraction bits)."""
    hl, hw = sponge.length_m / 2.0, sponge.width_m / 2.0
    local = np.array([[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]])  # (4, 2)
    c, s = np.cos(a[:, 2])[:, None], np.sin(a[:, 2])[:, None]
    wx = a[:, None, 0] + c * local[:, 0] - s * local[:, 1]  # (n, 4) metres
    wy = a[:, None, 1] + s * local[:, 0] + c * local[:, 1]
    px = np.stack(((wx / frame.sx + frame.cx), (wy / frame.sy + frame.cy)), axis=-1)
    if not np.abs(px).max() < _MAX_PX:  # beyond it the fixed-point int32 wraps around
        raise InvalidInputError(
            f"actions put the sponge {np.abs(px).max():.3g} px from the image; "
            f"at most {_MAX_PX} px can be drawn"
        )
    return np.round(px * (1 << _SHIFT)).astype(np.int32)


def _rasterize(
    a: np.ndarray, frame: CaptureFrame, swept: bool = True, sponge: SpongeSize = SPONGE
) -> np.ndarray:
    """:func:`rasterize_footprints` of validated actions."""
    import cv2

    img = np.zeros(frame.image_shape, dtype=np.uint8)
    px = _face_pixels(a, frame, sponge)
    if swept and len(a) > 1:
        pairs = np.concatenate((px[:-1], px[1:]), axis=1)  # (n-1, 8, 2): faces i and i+1
        polys = [cv2.convexHull(p)[:, 0, :] for p in pairs]
    else:
        polys = list(px)
    for p in polys:
        cv2.fillConvexPoly(img, p, 1, lineType=cv2.LINE_8, shift=_SHIFT)
    return img.astype(bool)


def _start_overlap(
    m: np.ndarray, a: np.ndarray, frame: CaptureFrame, sponge: SpongeSize = SPONGE
) -> float:
    """:func:`start_overlap` of a validated mask and actions."""
    first = _rasterize(a[:1], frame, False, sponge)
    return float((first & m).sum() / max(1, first.sum()))


def _predict(
    m: np.ndarray, a: np.ndarray, frame: CaptureFrame, sponge: SpongeSize = SPONGE
) -> np.ndarray:
    """:func:`predict_push` of a validated mask and actions."""
    import cv2

    swept = _rasterize(a, frame, True, sponge)
    collected = int(np.count_nonzero(m & swept))
    out = m & ~swept
    if collected == 0:
        return out
    d = a[-1, :2] - a[-2, :2]
    n = float(np.hypot(*d))
    if n < 1e-9:
        d = a[-1, :2] - a[0, :2]
        n = float(np.hypot(*d))
    if n < 1e-9:
        return m.copy()
    d /= n
    yaw = float(a[-1, 2])
    # extent of the final face along d
    hl, hw = sponge.length_m / 2.0, sponge.width_m / 2.0
    local = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])
    reach = abs(hl * float(local[0] @ d)) + abs(hw * float(local[1] @ d))
    side = np.array([-d[1], d[0]])
    width = abs(hl * float(local[0] @ side)) + abs(hw * float(local[1] @ side))
    depth = collected * frame.pixel_area_m2 / max(2.0 * width, 1e-6)
    c = a[-1, :2] + d * reach
    quad = np.array(
        [
            c + side * width,
            c - side * width,
            c - side * width + d * depth,
            c + side * width + d * depth,
        ]
    )
    img = np.zeros(frame.image_shape, dtype=np.uint8)
    pts = np.round(frame.metres_to_pixels(quad) * (1 << _SHIFT)).astype(np.int32)
    cv2.fillConvexPoly(img, pts, 1, lineType=cv2.LINE_8, shift=_SHIFT)
    return out | img.astype(bool)


# ---------------------------------------------------------------------------------------
# Argument checks
# ---------------------------------------------------------------------------------------
def _check_actions(actions: object, min_rows: int) -> np.ndarray:
    a = as_array(actions, "actions", shape=(None, 3))
    if a.shape[0] < min_rows:
        raise InvalidInputError(f"actions must hold at least {min_rows} rows, got {a.shape[0]}")
    return a


def _check_geometry(frame: object, sponge: object) -> None:
    if not isinstance(frame, CaptureFrame):
        raise InvalidTypeError(f"frame must be a CaptureFrame, got {type(frame).__name__}")
    if not isinstance(sponge, SpongeSize):
        raise InvalidTypeError(f"sponge must be a SpongeSize, got {type(sponge).__name__}")


def _check_mask_of(mask: object, frame: object) -> np.ndarray:
    m = as_mask(mask)
    if isinstance(frame, CaptureFrame) and frame.image_shape != m.shape:
        raise InvalidInputError(
            f"mask shape {m.shape} does not match frame.image_shape {frame.image_shape}"
        )
    return m
