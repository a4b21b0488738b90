"""The aggregation objective of the paper: ``J(S) = D(S) + lambda * K(S)``.

``S`` is the set of stain pixels of a bool mask (``True`` = stain).

* ``D(S)`` (:func:`diameter`) is the maximum spatial diameter: the largest Euclidean
  distance between two stain pixel *centres*.  It is computed exactly from the convex
  hull of the pixel centres (the farthest pair of a point set is a pair of hull
  vertices).  Only the leftmost and rightmost stain pixel of every image row can be a
  hull vertex, so at most ``2 H`` points enter the hull: ``O(H W)`` to scan the mask,
  ``O(H log H)`` for the hull and ``O(h^2)`` over its ``h`` vertices (``h`` is tiny for
  lattice points: ``O((H W)^(1/3))``).
* ``K(S)`` (:func:`components`) is the number of connected stain regions
  (8-connectivity by default), optionally counting only regions of at least
  ``min_area`` pixels.
* ``J`` (:func:`aggregation_cost`) adds them with the weight ``lam``.

Units: with a :class:`~pushwiper.frames.CaptureFrame` the diameter is in metres of the
capture plane (the hull vertices are mapped through the frame, which may have different
scales along x and y, before distances are measured); without one it is in pixels.
``lam`` is in the unit of ``D`` per component.

Validation: the public functions check the mask (and frame, options) once and call the
private kernels ``_hull``, ``_diameter``, ``_components`` and ``_cost``, which trust a
validated bool mask; core modules that hold a validated mask (the planners, the proxy)
call the kernels directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pushwiper._validate import as_mask, positive
from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.frames import DEFAULT_WORK_AREA_M, CaptureFrame

#: Default lambda [m per component].  Merging two regions lowers J when the merged stain
#: spreads at most 5 cm more than before.  5 cm is below the sponge's short side (7 cm,
#: the width a broadside push sweeps), so pushing a stray region into a pile a sponge
#: width away is always worth it, while ``D`` (up to 0.64 m over the proxy work area)
#: still dominates for scattered stains and drives the policy towards ``D < epsilon``.
DEFAULT_LAMBDA_M = 0.05


@dataclass(frozen=True)
class Diameter:
    """Maximum spatial diameter ``D(S)`` of a stain mask.

    Attributes:
        pixels: largest distance between two stain pixel centres [px] (0 for 0 or 1 pixel).
        metres: the same in the capture plane [m] (None if no frame was given).  With an
            anisotropic frame the farthest pair in metres can differ from the one in pixels.
        endpoints_uv: (2, 2) pixel coordinates ``(u = column, v = row)`` of the farthest
            pair in pixels (None for an empty mask).
    """

    pixels: float
    metres: float | None = None
    endpoints_uv: np.ndarray | None = None


def _check_int(value: object, name: str, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InvalidTypeError(f"{name} must be an integer, got {type(value).__name__}")
    if value < lo:
        raise InvalidInputError(f"{name} must be >= {lo}, got {value}")
    return int(value)


def _check_connectivity(connectivity: object) -> int:
    if isinstance(connectivity, bool) or connectivity not in (4, 8):
        raise InvalidInputError(f"connectivity must be 4 or 8, got {connectivity!r}")
    return int(connectivity)


def _check_frame(frame: object, shape: tuple[int, int]) -> CaptureFrame | None:
    if frame is None:
        return None
    if not isinstance(frame, CaptureFrame):
        raise InvalidTypeError(f"frame must be a CaptureFrame or None, got {type(frame).__name__}")
    if frame.image_shape != shape:
        raise InvalidInputError(
            f"frame.image_shape {frame.image_shape} does not match mask shape {shape}"
        )
    return frame


def hull_points(mask: np.ndarray) -> np.ndarray:
    """(h, 2) int vertices ``(u, v)`` of the convex hull of the stain pixel centres.

    Collinear points are dropped; a single pixel gives one vertex, an empty mask none.
    """
    return _hull(as_mask(mask))


def _hull(m: np.ndarray) -> np.ndarray:
    """:func:`hull_points` of a validated bool mask."""
    import cv2

    rows = np.flatnonzero(m.any(axis=1))
    if rows.size == 0:
        return np.zeros((0, 2), dtype=np.int32)
    sub = m[rows]
    left = sub.argmax(axis=1)
    right = m.shape[1] - 1 - sub[:, ::-1].argmax(axis=1)
    pts = np.empty((2 * rows.size, 2), dtype=np.int32)
    pts[: rows.size, 0], pts[: rows.size, 1] = left, rows
    pts[rows.size :, 0], pts[rows.size :, 1] = right, rows
    return cv2.convexHull(pts).reshape(-1, 2)


def _farthest_pair(points: np.ndarray) -> tuple[float, int, int]:
    """Largest distance between two of ``points`` (h, 2) and the indices of that pair."""
    n = points.shape[0]
    if n < 2:
        return 0.0, 0, 0
    best, bi, bj = -1.0, 0, 0
    step = max(1, 4_000_000 // n)  # bound the (step, n) temporary
    for start in range(0, n, step):
        d = points[start : start + step, None, :] - points[None, :, :]
        d2 = np.einsum("ijk,ijk->ij", d, d)
        k = int(np.argmax(d2))
        i, j = divmod(k, n)
        if d2[i, j] > best:
            best, bi, bj = float(d2[i, j]), start + i, j
    return float(np.sqrt(best)), bi, bj


def diameter(mask: np.ndarray, frame: CaptureFrame | None = None) -> Diameter:
    """Maximum spatial diameter ``D(S)``: the largest distance between two stain pixel centres.

    Args:
        mask: (H, W) bool, True = stain (uint8 0/1 or 0/255 accepted).
        frame: optional capture frame of the mask's shape; if given, ``metres`` holds the
            diameter in the capture plane [m].

    Returns:
        :class:`Diameter`; an empty mask or a single pixel has diameter 0.
    """
    m = as_mask(mask)
    return _diameter(m, _check_frame(frame, m.shape))


def _diameter(m: np.ndarray, frame: CaptureFrame | None = None) -> Diameter:
    """:func:`diameter` of a validated bool mask and frame."""
    hull = _hull(m)
    if hull.shape[0] == 0:
        return Diameter(0.0, 0.0 if frame is not None else None, None)
    hull_f = hull.astype(np.float64)
    d_px, i, j = _farthest_pair(hull_f)
    endpoints = hull_f[[i, j]]
    endpoints.setflags(write=False)
    d_m = None
    if frame is not None:
        # an affine map sends hull vertices to hull vertices, so the farthest metric pair
        # is among the mapped vertices (it may differ from the pixel pair if sx != sy)
        d_m = _farthest_pair(frame.pixels_to_metres(hull_f))[0]
    return Diameter(d_px, d_m, endpoints)


def _labels(m: np.ndarray, connectivity: int) -> tuple[int, np.ndarray]:
    import cv2

    return cv2.connectedComponents(m.view(np.uint8), connectivity=connectivity, ltype=cv2.CV_32S)


def component_areas(mask: np.ndarray, *, connectivity: int = 8) -> np.ndarray:
    """(K,) pixel areas of the connected stain regions, in label order."""
    m = as_mask(mask)
    n, labels = _labels(m, _check_connectivity(connectivity))
    return np.bincount(labels[m], minlength=n)[1:]


def components(mask: np.ndarray, *, min_area: int = 1, connectivity: int = 8) -> int:
    """``K(S)``: number of connected stain regions with at least ``min_area`` pixels.

    Args:
        mask: (H, W) bool, True = stain.
        min_area: smallest region counted [px], >= 1.
        connectivity: 8 (default, diagonal neighbours connect) or 4.
    """
    return _components(as_mask(mask), min_area=min_area, connectivity=connectivity)


def _components(m: np.ndarray, *, min_area: int = 1, connectivity: int = 8) -> int:
    """:func:`components` of a validated bool mask (the scalar options are checked)."""
    min_area = _check_int(min_area, "min_area", 1)
    connectivity = _check_connectivity(connectivity)
    n, labels = _labels(m, connectivity)
    if min_area == 1 or n <= 1:
        return n - 1
    areas = np.bincount(labels[m], minlength=n)[1:]
    return int(np.count_nonzero(areas >= min_area))


def default_lambda(mask_shape: tuple[int, int], frame: CaptureFrame | None) -> float:
    """Default ``lam`` in the unit of ``D``: :data:`DEFAULT_LAMBDA_M` [m per component]
    with a frame; without one, the same length in pixels assuming the image width spans
    the default proxy work area (0.50 m), e.g. 64 px for a 640-px-wide mask."""
    if frame is not None:
        return DEFAULT_LAMBDA_M
    return DEFAULT_LAMBDA_M / DEFAULT_WORK_AREA_M[0] * mask_shape[1]


def aggregation_cost(
    mask: np.ndarray,
    *,
    lam: float | None = None,
    frame: CaptureFrame | None = None,
    min_area: int = 1,
    connectivity: int = 8,
) -> float:
    """``J = D(S) + lam * K(S)`` of the paper's aggregation objective (lower = more gathered).

    Args:
        mask: (H, W) bool, True = stain.
        lam: weight per component in the unit of ``D``: metres per component when
            ``frame`` is given, else pixels per component.  None: :func:`default_lambda`.
        frame: capture frame of the mask; if given ``D`` is in metres, else in pixels.
        min_area: smallest region counted in ``K`` [px].
        connectivity: 8 or 4 for ``K``.

    Returns:
        J in metres (with frame) or pixels; 0 for an empty mask.
    """
    m = as_mask(mask)
    return _cost(m, lam, _check_frame(frame, m.shape), min_area, connectivity)


def _cost(
    m: np.ndarray, lam: float | None, frame: CaptureFrame | None, min_area: int, connectivity: int
) -> float:
    """:func:`aggregation_cost` of a validated bool mask and frame (the scalar options
    are checked)."""
    lam_v = default_lambda(m.shape, frame) if lam is None else positive(lam, "lam", allow_zero=True)
    k = _components(m, min_area=min_area, connectivity=connectivity)
    if k == 0 and min_area == 1:
        return 0.0
    d = _diameter(m, frame)
    return float((d.metres if frame is not None else d.pixels) + lam_v * k)
