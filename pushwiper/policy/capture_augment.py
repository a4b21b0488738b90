"""Capture-pose augmentation: each demonstration's p_cap moved where a plane cannot tell.

A camera looking straight down at a plane (every demonstration of the stain proxy, and
of a flat table) sees the same mask, and the same stroke is right in its frame, wherever
it is moved parallel to the plane and however it is turned about its optical axis.  Only
its height changes what it sees (the view's metres per pixel, which the policy needs to
know).  So a demonstrated push is as valid from any capture position and yaw of the
cell, and training draws those afresh for every sample of every batch, uniformly in
:data:`CAPTURE_AUGMENT_RANGES`; the height stays the demonstrated one.

Without it the policy learns whatever the 150 drawn capture positions happen to
correlate with: trained on x in 0.40-0.50 m, its strokes for one mask and seed moved by
a mean 13 mm between x = 0.45 and 0.50 m, and by 27 mm at the Pinocchio cell's 0.55 m,
outside the demonstrations (docs/policy.md, "The capture pose").

A capture pose looking straight down is a half turn about a horizontal axis: as
:func:`pushwiper.frames.capture_state` writes it, ``(x, y, h, cos(yaw/2), sin(yaw/2), 0, 0)``
(base frame, metres; yaw about base z, :func:`pushwiper.frames.capture_pose`).
Demonstrations from a tilted camera cannot be augmented this way and are refused.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from pushwiper._validate import as_array
from pushwiper.errors import InvalidInputError

#: Ranges the training draws the capture pose from: base x [m], base y [m], yaw about
#: base z [rad].  x and y cover the UR7e's table cell around the default pose (0.45, 0)
#: with the Pinocchio executor's 0.55 m well inside; any yaw is reachable (wrist_3).
CAPTURE_AUGMENT_RANGES: dict[str, tuple[float, float]] = {
    "x_m": (0.30, 0.70),
    "y_m": (-0.20, 0.20),
    "yaw_rad": (-math.pi, math.pi),
}

#: Largest |qz| or |qw| of a p_cap taken as looking straight down (about 0.1 deg of tilt).
STRAIGHT_DOWN_TOL = 1e-3


def straight_down_heights(
    states: object, name: str = "states", row_name: Callable[[int], str] | None = None
) -> np.ndarray:
    """(N,) heights [m] of ``states`` (N, 7) p_cap vectors, each checked to look straight
    down (|qz|, |qw| <= :data:`STRAIGHT_DOWN_TOL`) from above the plane (z > 0).
    ``row_name(i)`` names row i in the error (default: "row i")."""
    s = as_array(states, name, shape=(None, 7))
    label = row_name or (lambda i: f"row {i}")
    tilted = np.flatnonzero(np.abs(s[:, 5:7]).max(axis=1) > STRAIGHT_DOWN_TOL)
    if tilted.size:
        i = int(tilted[0])
        raise InvalidInputError(
            f"{name}: {tilted.size} of {len(s)} capture poses do not look straight down "
            f"(first: {label(i)}, qz, qw = {s[i, 5]:.4g}, {s[i, 6]:.4g}); "
            "capture-pose augmentation assumes a camera looking down at a plane: train "
            "with capture_augment off (--train.capture_augment false)"
        )
    low = np.flatnonzero(s[:, 2] <= 0.0)
    if low.size:
        i = int(low[0])
        raise InvalidInputError(
            f"{name}: capture height must be > 0 m, got {s[i, 2]:.4g} in {label(i)}"
        )
    return s[:, 2].copy()


def capture_states(x_m: object, y_m: object, height_m: object, yaw_rad: object) -> np.ndarray:
    """(N, 7) p_cap vectors of cameras looking straight down from ``(x_m, y_m, height_m)``
    turned by ``yaw_rad`` about base z (broadcast arrays): the vectorised
    ``capture_state(capture_pose(x, y, h, yaw))``."""
    x, y, h, yaw = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (x_m, y_m, height_m, yaw_rad))
    )
    zero = np.zeros_like(x)
    return np.stack((x, y, h, np.cos(yaw / 2), np.sin(yaw / 2), zero, zero), axis=-1).reshape(-1, 7)


def range_states(heights: object) -> np.ndarray:
    """p_cap vectors spanning the augmentation's ranges at the ``heights`` given (their
    min and max): the rows the normaliser is fitted on, alone, so that every drawn p_cap
    lies inside its range and qz = qw = 0 stay constant dimensions (a demonstration
    tilted by up to :data:`STRAIGHT_DOWN_TOL` then maps to the same condition).  The yaw
    is sampled every 0.5 deg with both ends, and 0 where qx peaks (the extremes of
    cos(yaw / 2) and sin(yaw / 2) on any range within [-pi, pi])."""
    h = as_array(heights, "heights", shape=(None,))
    if h.size == 0:
        raise InvalidInputError("heights must not be empty")
    (x0, x1), (y0, y1), (a0, a1) = CAPTURE_AUGMENT_RANGES.values()
    yaw = np.linspace(a0, a1, 721)
    if a0 <= 0.0 <= a1:
        yaw = np.append(yaw, 0.0)
    X, Y, H, A = np.meshgrid([x0, x1], [y0, y1], [h.min(), h.max()], yaw, indexing="ij")
    return capture_states(X, Y, H, A)


def torch_normalize(normalizer, device):
    """Torch version of ``normalizer.normalize`` (a :class:`MinMaxNormalizer`), on
    ``device``, for states drawn in the training loop: float32, constant dimensions 0."""
    import torch

    lo = torch.as_tensor(np.array(normalizer.min), dtype=torch.float32, device=device)
    const = torch.as_tensor(np.array(normalizer.constant), device=device)
    scale = torch.as_tensor(
        np.where(normalizer.constant, 1.0, normalizer.max - normalizer.min),
        dtype=torch.float32,
        device=device,
    )

    def normalize(s):
        return torch.where(const, 0.0, 2.0 * (s - lo) / scale - 1.0)

    return normalize


def draw_states(heights, generator):
    """Torch: (B, 7) p_cap vectors at ``heights`` (B,) tensor [m], their x, y and yaw
    drawn uniformly in :data:`CAPTURE_AUGMENT_RANGES` from ``generator``."""
    import torch

    lo = torch.tensor([r[0] for r in CAPTURE_AUGMENT_RANGES.values()], dtype=heights.dtype)
    hi = torch.tensor([r[1] for r in CAPTURE_AUGMENT_RANGES.values()], dtype=heights.dtype)
    lo, hi = lo.to(heights.device), hi.to(heights.device)
    u = torch.rand(
        (heights.shape[0], 3), generator=generator, device=heights.device, dtype=heights.dtype
    )
    x, y, yaw = (lo + (hi - lo) * u).unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack((x, y, heights, torch.cos(yaw / 2), torch.sin(yaw / 2), zero, zero), -1)
