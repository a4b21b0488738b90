"""Shared validators: every public function checks its inputs with these.

Each raises :class:`~pushwiper.errors.InvalidInputError` (a ``ValueError``) or
:class:`~pushwiper.errors.InvalidTypeError` (a ``TypeError``) whose message names the
argument and what was expected.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from pushwiper.errors import InvalidInputError, InvalidTypeError


def as_mask(mask: object, name: str = "mask", *, allow_empty: bool = True) -> np.ndarray:
    """Validate a binary stain mask: a 2-D ``bool`` array, ``True`` = stain.

    ``uint8`` arrays holding only 0/1 or 0/255 are accepted and converted (a PNG read
    with OpenCV is such an array); anything else is refused, never thresholded silently.
    """
    if not isinstance(mask, np.ndarray):
        raise InvalidTypeError(f"{name} must be a numpy array, got {type(mask).__name__}")
    if mask.ndim != 2:
        raise InvalidInputError(f"{name} must be 2-D (H, W), got shape {mask.shape}")
    if mask.shape[0] < 1 or mask.shape[1] < 1:
        raise InvalidInputError(f"{name} must be non-empty, got shape {mask.shape}")
    if max(mask.shape) > MAX_SIDE_PX or mask.size > MAX_SHAPE_PX:
        raise InvalidInputError(
            f"{name} of shape {mask.shape} is too large: at most {MAX_SIDE_PX} px a side and "
            f"{MAX_SHAPE_PX} px in all"
        )
    if mask.dtype == np.bool_:
        out = mask
    elif mask.dtype == np.uint8:
        hi = int(mask.max())
        # O(n) check (no sort): every value is 0 or the maximum, which is 1 or 255
        if hi not in (0, 1, 255) or np.count_nonzero((mask != 0) & (mask != hi)):
            values = np.unique(mask)
            raise InvalidInputError(
                f"{name} of dtype uint8 must hold only 0/1 or 0/255, got values {values[:6]}"
            )
        out = mask > 0
    else:
        raise InvalidTypeError(f"{name} must have dtype bool (True = stain), got {mask.dtype}")
    if not allow_empty and not out.any():
        raise InvalidInputError(f"{name} holds no stain pixel")
    return out


def as_array(
    value: object,
    name: str,
    *,
    shape: Sequence[int | None] | None = None,
    dtype: type = np.float64,
    finite: bool = True,
) -> np.ndarray:
    """Convert to a float array of the given shape (None = any size) and check finiteness."""
    if isinstance(value, np.ndarray) and value.dtype == np.bool_:
        raise InvalidTypeError(f"{name} must be numeric, got dtype bool")
    try:
        is_complex = np.iscomplexobj(value)
    except (TypeError, ValueError):  # ragged: refused by the conversion below
        is_complex = False
    if is_complex:  # casting would drop the imaginary part silently
        raise InvalidTypeError(f"{name} must be real, got complex values")
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise InvalidTypeError(f"{name} must be numeric array-like: {exc}") from exc
    except OverflowError as exc:  # a Python int beyond the float range (e.g. 10**400)
        raise InvalidInputError(f"{name} must be finite, got a number too large: {exc}") from exc
    if shape is not None:
        if arr.ndim != len(shape) or any(
            s is not None and a != s for a, s in zip(arr.shape, shape, strict=True)
        ):
            dims = ["N" if s is None else str(s) for s in shape]
            want = "(" + ", ".join(dims) + ("," if len(dims) == 1 else "") + ")"
            raise InvalidInputError(f"{name} must have shape {want}, got {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name} must be finite, got NaN or inf")
    return arr


def as_rotation(value: object, name: str = "rotation") -> np.ndarray:
    """Validate a (3, 3) rotation matrix: orthonormal with determinant +1.

    The tolerances of :func:`pushwiper.frames.as_transform` (|column norm^2 - 1| <= 1.1e-5,
    |column dot| <= 1e-6); a reflection (det -1), a scaled or singular matrix is refused.
    Returns the float array unchanged (not re-orthonormalised).
    """
    R = as_array(value, name, shape=(3, 3))
    gram = R.T @ R
    det = float(np.linalg.det(R))
    diag_err = float(np.max(np.abs(np.diag(gram) - 1.0)))
    off_err = float(np.max(np.abs(gram[np.triu_indices(3, 1)])))
    if diag_err > 1.1e-5 or off_err > 1e-6 or not det > 0:
        raise InvalidInputError(
            f"{name} must be a rotation matrix (orthonormal, det +1), got "
            f"|R^T R - I| = {max(diag_err, off_err):.3g}, det = {det:.3g}"
        )
    return R


def _as_float(value: float, name: str) -> float:
    """``float(value)``; a Python int beyond the float range is an InvalidInputError."""
    try:
        return float(value)
    except OverflowError as exc:
        raise InvalidInputError(f"{name} must be finite, got a number too large: {exc}") from exc


def _number(value: object, name: str) -> float:
    """``value`` as a float: a real number (not a bool), or InvalidTypeError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidTypeError(f"{name} must be a number, got {type(value).__name__}")
    return _as_float(value, name)


def positive(value: float, name: str, *, allow_zero: bool = False) -> float:
    """Check a positive finite scalar (or non-negative with ``allow_zero``)."""
    v = _number(value, name)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        want = ">= 0" if allow_zero else "> 0"
        raise InvalidInputError(f"{name} must be finite and {want}, got {value}")
    return v


def finite(value: float, name: str) -> float:
    """Check a finite scalar (any sign)."""
    v = _number(value, name)
    if not math.isfinite(v):
        raise InvalidInputError(f"{name} must be finite, got {value}")
    return v


def in_range(value: float, name: str, lo: float, hi: float) -> float:
    """Check a finite scalar in the closed interval [lo, hi]."""
    v = _number(value, name)
    if not math.isfinite(v) or not lo <= v <= hi:
        raise InvalidInputError(f"{name} must be in [{lo}, {hi}], got {value}")
    return v


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles [rad] to the half-open interval [-pi, pi)."""
    return (
        (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi
        if isinstance(angle, np.ndarray)
        else (float(angle) + math.pi) % (2.0 * math.pi) - math.pi
    )


#: Largest seed accepted (numpy's ``default_rng`` takes any non-negative int; torch 64 bits).
MAX_SEED = 2**63 - 1


def seed_value(seed: object, name: str = "seed", *, allow_none: bool = True) -> int | None:
    """Check an RNG seed: None (when allowed) or an integer in [0, 2**63 - 1]."""
    if seed is None and allow_none:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise InvalidTypeError(f"{name} must be an integer >= 0 or None, got {seed!r}")
    if not 0 <= int(seed) <= MAX_SEED:
        raise InvalidInputError(f"{name} must be in [0, 2**63 - 1], got {seed}")
    return int(seed)


def count(value: object, name: str, lo: int, hi: int) -> int:
    """Check an integer count in the closed interval [lo, hi] (bools refused)."""
    if isinstance(value, (float, np.floating)):  # a number, but not a count
        raise InvalidInputError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InvalidTypeError(f"{name} must be an integer, got {value!r}")
    if not lo <= int(value) <= hi:
        raise InvalidInputError(f"{name} must be an integer in [{lo}, {hi}], got {value}")
    return int(value)


#: Largest side [px] and number of pixels an image shape may ask for (2**26: a 8192 x
#: 8192 map; one float32 copy of it is 256 MiB, where 100000 x 100000 asked for 37 GiB).
MAX_SIDE_PX = 16384
MAX_SHAPE_PX = 2**26


def hw_shape(value: object, name: str = "shape", *, allow_none: bool = False):
    """Check an image shape ``(H, W)``: two integers in [1, MAX_SIDE_PX] [px], at most
    MAX_SHAPE_PX pixels in all (or None when allowed).

    Returns ``(int(H), int(W))`` or None."""
    if value is None and allow_none:
        return None
    want = "None or two integers >= 1 (H, W)" if allow_none else "two integers >= 1 (H, W)"
    try:
        h, w = value  # type: ignore[misc]
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be {want}, got {value!r}") from None
    for v in (h, w):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise InvalidInputError(f"{name} must be {want}, got {value!r}")
    if max(h, w) > MAX_SIDE_PX or int(h) * int(w) > MAX_SHAPE_PX:
        raise InvalidInputError(
            f"{name} {value!r} is too large: at most {MAX_SIDE_PX} px a side and "
            f"{MAX_SHAPE_PX} px in all"
        )
    return (int(h), int(w))


def require_observation(obs: object, planner: str) -> None:
    """Raise :class:`~pushwiper.errors.InvalidTypeError` unless ``obs`` has a
    :class:`~pushwiper.executor.Observation`'s ``mask``, ``T_base_cap`` and ``frame``;
    ``planner`` names the caller.  A bare mask gets a pointer to the mask-level entry
    points."""
    if all(hasattr(obs, a) for a in ("mask", "T_base_cap", "frame")):
        return
    hint = ""
    if isinstance(obs, np.ndarray):
        hint = (
            "; for a bare mask use plan_mask(mask, ...) where the planner has it, or "
            "pushwiper.plan_stroke(mask)"
        )
    raise InvalidTypeError(
        f"{planner}.plan(obs): obs must be an Observation (mask, T_base_cap, frame), got "
        f"{type(obs).__name__}{hint}"
    )
