"""Rigid data augmentation applied consistently to masks and strokes.

A transform is a rigid motion of the capture plane (metres, about the frame origin =
the work-area centre): an optional mirror ``x -> -x``, a rotation by ``k * 90 deg`` plus
a small angle, and a small translation.  It is applied *exactly* to the actions
(positions and yaw: the sponge long axis is transformed as a vector) and to the mask by
the pixel affine it induces through the frame (the 96 x 96 policy frame has non-square
pixels, 5.2 x 4.2 mm, so a quarter turn is a rotation in metres, not of the image).
A transform is valid only if every stain pixel and every sponge footprint stays inside
the work area; :func:`augment` draws valid ones and keeps the original, giving the
paper's 6x (448 -> 2,688 pushes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pushwiper.errors import InvalidInputError
from pushwiper.frames import CaptureFrame
from pushwiper.stroke import SPONGE, SpongeSize, canonical_yaw, sponge_corners


@dataclass(frozen=True)
class RigidTransform:
    """``p' = R(angle) @ F @ p + shift`` in metres; ``F = diag(-1, 1)`` if ``mirror``."""

    angle: float = 0.0
    shift_m: tuple[float, float] = (0.0, 0.0)
    mirror: bool = False

    @property
    def matrix(self) -> np.ndarray:
        """(2, 2) linear part."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        R = np.array([[c, -s], [s, c]])
        return R @ np.diag([-1.0, 1.0]) if self.mirror else R

    def apply_points(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) metres -> (N, 2) metres."""
        return np.asarray(xy, dtype=float) @ self.matrix.T + np.asarray(self.shift_m)

    def apply_actions(self, actions: np.ndarray) -> np.ndarray:
        """(n, 3) actions -> (n, 3); yaw kept continuous, the first one in [-pi/2, pi/2)."""
        a = np.asarray(actions, dtype=float)
        xy = self.apply_points(a[:, :2])
        axis = np.column_stack((np.cos(a[:, 2]), np.sin(a[:, 2]))) @ self.matrix.T
        yaw = np.unwrap(np.arctan2(axis[:, 1], axis[:, 0]))
        yaw += canonical_yaw(yaw[0]) - yaw[0]
        return np.column_stack((xy, yaw))

    def pixel_affine(self, frame: CaptureFrame) -> np.ndarray:
        """(2, 3) forward affine on pixel coordinates (u, v) of ``frame``."""
        S = np.diag([frame.sx, frame.sy])
        c = np.array([frame.cx, frame.cy])
        Sinv = np.diag([1.0 / frame.sx, 1.0 / frame.sy])
        A = Sinv @ self.matrix @ S
        b = Sinv @ (np.asarray(self.shift_m) - self.matrix @ S @ c) + c
        return np.column_stack((A, b))

    def apply_mask(self, mask: np.ndarray, frame: CaptureFrame) -> np.ndarray:
        """bool mask of ``frame`` -> transformed bool mask (linear resampling, > 0.5)."""
        import cv2

        h, w = mask.shape
        out = cv2.warpAffine(
            mask.astype(np.float32),
            self.pixel_affine(frame),
            (w, h),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0.0,
        )
        return out > 0.5


def is_valid(
    t: RigidTransform,
    mask: np.ndarray,
    actions: np.ndarray,
    frame: CaptureFrame,
    *,
    margin_m: float = 0.005,
    sponge: SpongeSize = SPONGE,
) -> bool:
    """True if the transformed stain and every transformed sponge face stay inside."""
    x0, x1, y0, y1 = frame.bounds_m
    pts = t.apply_points(frame.mask_points_m(mask))
    if pts.size and not (
        pts[:, 0].min() >= x0
        and pts[:, 0].max() <= x1
        and pts[:, 1].min() >= y0
        and pts[:, 1].max() <= y1
    ):
        return False
    a = t.apply_actions(actions)
    corners = np.vstack([sponge_corners(x, y, th, sponge) for x, y, th in a])
    return bool(
        corners[:, 0].min() >= x0 + margin_m
        and corners[:, 0].max() <= x1 - margin_m
        and corners[:, 1].min() >= y0 + margin_m
        and corners[:, 1].max() <= y1 - margin_m
    )


def random_transform(
    rng: np.random.Generator, *, max_angle_rad: float = math.radians(15), max_shift_m: float = 0.03
) -> RigidTransform:
    """Quarter turns and mirror drawn uniformly, plus a small angle and shift."""
    k = int(rng.integers(4))
    angle = k * math.pi / 2 + float(rng.uniform(-max_angle_rad, max_angle_rad))
    shift = tuple(float(v) for v in rng.uniform(-max_shift_m, max_shift_m, 2))
    return RigidTransform(angle, shift, bool(rng.integers(2)))


def augment(
    masks: np.ndarray,
    actions: np.ndarray,
    frame: CaptureFrame,
    factor: int,
    rng: np.random.Generator,
    *,
    tries: int = 20,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each sample once as is plus ``factor - 1`` valid random transforms of it.

    Args:
        masks: (N, H, W) bool masks of ``frame``, or (N, C, H, W) for a stack of C masks
            per sample (an observation history): each stack moves as one, and a
            transform is valid only if it keeps every mask of the stack inside.
        actions: (N, n, 3) strokes in metres of ``frame``.
        frame: the masks' capture frame.
        factor: copies per sample, including the original (6 in the paper).
        rng: randomness.
        tries: random draws per copy before giving up on that copy.

    Returns ``(masks (M, H, W) or (M, C, H, W), actions (M, n, 3), source (M,))`` with
    ``source`` the index of the original sample; M <= N * factor (a copy with no valid
    draw is skipped).
    """
    if factor < 1:
        raise InvalidInputError(f"factor must be >= 1, got {factor}")
    masks = np.asarray(masks, dtype=bool)
    actions = np.asarray(actions, dtype=float)
    if masks.ndim not in (3, 4) or actions.ndim != 3 or masks.shape[0] != actions.shape[0]:
        raise InvalidInputError(
            "masks (N, H, W) or (N, C, H, W) and actions (N, n, 3) must match, got "
            f"{masks.shape}, {actions.shape}"
        )
    stacked = masks.ndim == 4
    out_m, out_a, src = [masks], [actions], [np.arange(len(masks))]
    for i in range(len(masks)):
        union = masks[i].any(axis=0) if stacked else masks[i]
        for _ in range(factor - 1):
            for _ in range(tries):
                t = random_transform(rng)
                if is_valid(t, union, actions[i], frame):
                    moved = (
                        np.stack([t.apply_mask(c, frame) for c in masks[i]])
                        if stacked
                        else t.apply_mask(masks[i], frame)
                    )
                    out_m.append(moved[None])
                    out_a.append(t.apply_actions(actions[i])[None])
                    src.append(np.array([i]))
                    break
    return np.concatenate(out_m), np.concatenate(out_a), np.concatenate(src)
