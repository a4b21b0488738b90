"""pygame trajectory synthesis on a binary stain map: PO global sweeps and hand labelling.

The PushAll-Onetime (PO) baseline of the paper is a diffusion policy trained on
*global sweep* plans: at each re-observation one continuous pushing path that traverses
the whole current stain region in one stroke (long paths, large orientation changes).
This module synthesises that supervision from a mask alone:

1. Regions: the stain pixels are grouped into regions (connected components of the mask
   after a dilation of ``merge_radius_m``, so specks next to a blob are swept with it).
2. Per region, a boustrophedon: lanes ``lane_spacing_m`` apart along the region's longer
   side, each lane running over the stain's extent inside its band plus a lead-in and a
   lead-out of ``lead_m``, alternating direction.
3. The regions are chained into one path by a greedy nearest-neighbour tour (each region
   in whichever of its four traversal variants starts closest to where the last ended).
4. The dense path is resampled to ``n_actions`` actions evenly spaced in arc length with
   :func:`pushwiper.stroke.resample_polyline`; the sponge yaw follows the travel direction
   (broadside push: the long side perpendicular to the motion).

Every coordinate is in the capture frame [m] of the mask's :class:`CaptureFrame`; yaws are
[rad] about the capture z axis relative to p_cap.  Sponge centres are kept at least
``margin_m`` inside the image footprint (a planning choice, recorded in the stroke's meta).

The same tool renders a plan like the paper's PO figure (stain map, path, sponge as a blue
rectangle at the start and a green one at the end) and has an interactive mode in which a
mouse drag moves the sponge over the mask and records a stroke (keys: ``r``/``R`` rotate,
Enter accept, Backspace undo, Esc quit).  pygame is imported inside the functions that
need it; set ``SDL_VIDEODRIVER=dummy`` for headless use (done by default here).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pushwiper._validate import as_mask, in_range, positive
from pushwiper.errors import InvalidInputError, InvalidTypeError, NothingToClean
from pushwiper.frames import CaptureFrame
from pushwiper.maskops import MAX_KERNEL_PX
from pushwiper.stroke import (
    N_ACTIONS,
    ROTATION_ARM_M,
    SPONGE,
    Stroke,
    resample_polyline,
    sponge_corners,
)

#: RGB colours of the rendering (paper's PO figure: blue start, green end).
COLOR_BACKGROUND = (235, 235, 228)
COLOR_STAIN = (150, 40, 30)
COLOR_PATH = (250, 170, 20)
COLOR_ACTION = (60, 60, 60)
COLOR_START = (30, 90, 230)
COLOR_END = (20, 170, 60)
COLOR_GHOST = (120, 120, 120)


#: Most boustrophedon lanes one region may get (a 0.11 m sponge needs about 10 across the
#: whole proxy image; a spacing of a few nanometres asked for tens of millions).
MAX_LANES = 1000


@dataclass(frozen=True)
class SweepConfig:
    """Parameters of the global-sweep synthesis.

    Attributes:
        lane_spacing_m: distance between neighbouring boustrophedon lanes [m]; below the
            sponge's long side (0.11 m) so swaths overlap.
        lead_m: lead-in before and lead-out after the stain along each lane [m], so a lane
            starts outside the stain and pushes through it.
        merge_radius_m: stain pixels closer than about twice this are swept as one region [m].
        margin_m: minimum distance from a sponge centre to the image footprint's edge [m].
        n_actions: actions in the resampled stroke (the policy's n = 16).
    """

    lane_spacing_m: float = 0.09
    lead_m: float = 0.04
    merge_radius_m: float = 0.015
    margin_m: float = 0.04
    n_actions: int = N_ACTIONS

    def __post_init__(self) -> None:
        positive(self.lane_spacing_m, "lane_spacing_m")
        positive(self.lead_m, "lead_m", allow_zero=True)
        positive(self.merge_radius_m, "merge_radius_m", allow_zero=True)
        positive(self.margin_m, "margin_m", allow_zero=True)
        if isinstance(self.n_actions, bool) or int(self.n_actions) != self.n_actions:
            raise InvalidInputError(f"n_actions must be an integer >= 2, got {self.n_actions}")
        if self.n_actions < 2:
            raise InvalidInputError(f"n_actions must be an integer >= 2, got {self.n_actions}")


# ---------------------------------------------------------------------------------------
# Synthesis (pure numpy + OpenCV)
# ---------------------------------------------------------------------------------------
def _check_frame(mask: np.ndarray, frame: CaptureFrame | None) -> CaptureFrame:
    if frame is None:
        if mask.shape == (480, 640):
            return CaptureFrame.orthographic()
        raise InvalidInputError(
            f"frame is required for a mask of shape {mask.shape} (the default frame is 480x640)"
        )
    if not isinstance(frame, CaptureFrame):
        raise InvalidTypeError(f"frame must be a CaptureFrame, got {type(frame).__name__}")
    if tuple(frame.image_shape) != mask.shape:
        raise InvalidInputError(
            f"mask shape {mask.shape} does not match frame image_shape {frame.image_shape}"
        )
    return frame


def stain_regions(
    mask: np.ndarray, frame: CaptureFrame, *, merge_radius_m: float = 0.015
) -> list[np.ndarray]:
    """Stain pixel centres [m] grouped into sweep regions, largest first.

    Regions are the 8-connected components of the mask dilated by a disk of
    ``merge_radius_m``; each returned array (N_i, 2) holds the original stain pixels of one
    region.  Ties in size are broken by the region's first pixel in raster order.
    """
    import cv2

    mask = as_mask(mask)
    r_px = round(
        positive(merge_radius_m, "merge_radius_m", allow_zero=True) / min(frame.sx, frame.sy)
    )
    if 2 * r_px + 1 > MAX_KERNEL_PX:
        raise InvalidInputError(
            f"merge_radius_m = {merge_radius_m} m is {r_px} px at this frame's scale: the "
            f"dilation kernel would be {2 * r_px + 1} px, more than MAX_KERNEL_PX = {MAX_KERNEL_PX}"
        )
    grown = mask.astype(np.uint8)
    if r_px > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r_px + 1, 2 * r_px + 1))
        grown = cv2.dilate(grown, kernel)
    n, labels = cv2.connectedComponents(grown, connectivity=8)
    rows, cols = np.nonzero(mask)
    lab = labels[rows, cols]
    out = []
    for k in range(1, n):
        sel = lab == k
        if not sel.any():
            continue
        uv = np.column_stack((cols[sel], rows[sel])).astype(float)
        out.append(frame.pixels_to_metres(uv))
    out.sort(key=lambda p: -p.shape[0])
    return out


def _region_lanes(points_m: np.ndarray, config: SweepConfig) -> tuple[list[np.ndarray], int]:
    """Boustrophedon lanes of one region: list of (2, 2) segments, in lane order.

    Lanes run along the region's longer bounding-box side (axis 0 = x, 1 = y).
    """
    lo, hi = points_m.min(axis=0), points_m.max(axis=0)
    ext = hi - lo
    along = 0 if ext[0] >= ext[1] else 1
    across = 1 - along
    span = ext[across]
    n_lanes = max(1, math.ceil(span / config.lane_spacing_m - 1e-9))
    if n_lanes > MAX_LANES:
        raise InvalidInputError(
            f"lane_spacing_m = {config.lane_spacing_m} m gives {n_lanes} lanes across a "
            f"region {span:.4g} m wide; at most {MAX_LANES} (the stroke has "
            f"{config.n_actions} actions)"
        )
    band = max(span / n_lanes, 1e-12)
    idx = np.minimum(((points_m[:, across] - lo[across]) / band).astype(int), n_lanes - 1)
    lanes = []
    for i in range(n_lanes):
        sel = points_m[idx == i]
        if sel.shape[0] == 0:
            continue
        c = lo[across] + (i + 0.5) * band
        a0 = sel[:, along].min() - config.lead_m
        a1 = sel[:, along].max() + config.lead_m
        seg = np.zeros((2, 2))
        seg[:, along] = (a0, a1)
        seg[:, across] = c
        lanes.append(seg)
    return lanes, along


def _variants(lanes: list[np.ndarray]) -> list[np.ndarray]:
    """The four boustrophedon traversals of a region's lanes as (M, 2) polylines."""
    out = []
    for order in (lanes, lanes[::-1]):
        for first_forward in (True, False):
            pts = []
            for j, seg in enumerate(order):
                forward = first_forward == (j % 2 == 0)
                pts.extend(seg if forward else seg[::-1])
            out.append(np.asarray(pts))
    return out


def synthesise_sweep_path(
    mask: np.ndarray, frame: CaptureFrame | None = None, config: SweepConfig | None = None
) -> np.ndarray:
    """Dense global-sweep polyline (M, 2) [m] in the capture frame, before resampling.

    Raises:
        NothingToClean: the mask holds no stain pixel.
    """
    mask = as_mask(mask)
    frame = _check_frame(mask, frame)
    config = config or SweepConfig()
    if not mask.any():
        raise NothingToClean("the mask holds no stain pixel: there is no sweep to synthesise")
    x0, x1, y0, y1 = frame.bounds_m
    m = config.margin_m
    if not (x0 + m < x1 - m and y0 + m < y1 - m):
        raise InvalidInputError(
            f"margin_m {m} leaves no room inside the frame footprint {frame.bounds_m}"
        )
    regions = stain_regions(mask, frame, merge_radius_m=config.merge_radius_m)
    # Greedy nearest-neighbour tour, starting from the top-left corner of the stain's box.
    all_pts = np.vstack(regions)
    position = all_pts.min(axis=0)
    remaining = [_variants(_region_lanes(r, config)[0]) for r in regions]
    path: list[np.ndarray] = []
    while remaining:
        best = min(
            (
                (float(np.linalg.norm(v[0] - position)), i, j)
                for i, vs in enumerate(remaining)
                for j, v in enumerate(vs)
            ),
        )
        _, i, j = best
        chosen = remaining.pop(i)[j]
        path.append(chosen)
        position = chosen[-1]
    pts = np.vstack(path)
    pts[:, 0] = np.clip(pts[:, 0], x0 + m, x1 - m)
    pts[:, 1] = np.clip(pts[:, 1], y0 + m, y1 - m)
    keep = np.concatenate(([True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9))
    pts = pts[keep]
    if pts.shape[0] < 2:  # a speck pinned against the margin: push across it along x
        c = pts[0]
        half = max(config.lead_m, 0.01)
        a = np.clip(c[0] - half, x0 + m, x1 - m)
        b = np.clip(c[0] + half, x0 + m, x1 - m)
        pts = np.array([[a, c[1]], [b, c[1]]])
    return pts


def synthesise_sweep(
    mask: np.ndarray, frame: CaptureFrame | None = None, config: SweepConfig | None = None
) -> Stroke:
    """PO supervision for one mask: the global sweep resampled to ``n_actions`` actions.

    Args:
        mask: (H, W) bool, True = stain.
        frame: pixel <-> metre map of ``mask`` (None: the proxy's default 480x640 frame).
        config: synthesis parameters.

    Returns:
        A :class:`Stroke` (n, 3) in the capture frame with ``bounds_m`` = the frame
        footprint; yaw broadside to the travel direction.  ``meta`` records the dense path
        length [m], the number of regions and the total absolute yaw change [rad].

    Raises:
        NothingToClean: the mask holds no stain pixel.
    """
    config = config or SweepConfig()
    mask = as_mask(mask)
    frame = _check_frame(mask, frame)
    pts = synthesise_sweep_path(mask, frame, config)
    stroke = resample_polyline(pts, None, n=config.n_actions, bounds_m=frame.bounds_m)
    dense_len = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    turn = float(np.abs(np.diff(np.unwrap(stroke.yaws))).sum())
    meta = {
        "planner": "po_synth",
        "dense_path_length_m": dense_len,
        "regions": len(stain_regions(mask, frame, merge_radius_m=config.merge_radius_m)),
        "total_yaw_change_rad": turn,
        "margin_m": config.margin_m,
    }
    return Stroke(stroke.actions, stroke.bounds_m, meta)


# ---------------------------------------------------------------------------------------
# pygame rendering
# ---------------------------------------------------------------------------------------
def _import_pygame():
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    from pushwiper._deps import require

    return require("pygame", extra="sim")


def _mask_surface(pygame, mask: np.ndarray, scale: float):
    rgb = np.empty((*mask.shape, 3), dtype=np.uint8)
    rgb[:] = COLOR_BACKGROUND
    rgb[mask] = COLOR_STAIN
    surf = pygame.surfarray.make_surface(np.ascontiguousarray(rgb.transpose(1, 0, 2)))
    if scale != 1.0:
        size = (round(mask.shape[1] * scale), round(mask.shape[0] * scale))
        surf = pygame.transform.scale(surf, size)  # nearest: keeps a binary map binary
    return surf


def _to_screen(frame: CaptureFrame, xy: np.ndarray, scale: float) -> list[tuple[float, float]]:
    uv = frame.metres_to_pixels(np.atleast_2d(xy))
    return [((u + 0.5) * scale, (v + 0.5) * scale) for u, v in uv]


def _draw_sponge(pygame, surf, frame, action, color, scale: float, width: int = 3) -> None:
    corners = sponge_corners(float(action[0]), float(action[1]), float(action[2]), SPONGE)
    pygame.draw.polygon(surf, color, _to_screen(frame, corners, scale), width)


def _draw_stroke(pygame, surf, frame, stroke: Stroke, scale, path_m=None, ghosts=True) -> None:
    if path_m is not None and len(path_m) >= 2:
        pygame.draw.lines(surf, COLOR_GHOST, False, _to_screen(frame, path_m, scale), 1)
    pts = _to_screen(frame, stroke.positions, scale)
    if ghosts:
        for a in stroke.actions[1:-1]:
            _draw_sponge(pygame, surf, frame, a, COLOR_GHOST, scale, 1)
    pygame.draw.lines(surf, COLOR_PATH, False, pts, max(2, round(2 * scale)))
    for p in pts:
        pygame.draw.circle(surf, COLOR_ACTION, p, max(2, round(3 * scale)))
    _draw_sponge(pygame, surf, frame, stroke.actions[0], COLOR_START, scale)
    _draw_sponge(pygame, surf, frame, stroke.actions[-1], COLOR_END, scale)


def _surface_to_rgb(pygame, surf) -> np.ndarray:
    return np.ascontiguousarray(pygame.surfarray.array3d(surf).transpose(1, 0, 2))


def render_plan(
    mask: np.ndarray,
    stroke: Stroke,
    frame: CaptureFrame | None = None,
    *,
    path_m: np.ndarray | None = None,
    scale: float = 1.0,
    ghosts: bool = True,
) -> np.ndarray:
    """Draw a plan like the paper's PO figure; returns an RGB (H*scale, W*scale, 3) uint8.

    Stain pixels dark red, the action polyline orange with a dot per action, the optional
    dense ``path_m`` grey, intermediate sponge faces grey (``ghosts``), the sponge at the
    first action blue and at the last action green.
    """
    mask = as_mask(mask)
    frame = _check_frame(mask, frame)
    if not isinstance(stroke, Stroke):
        raise InvalidTypeError(f"stroke must be a Stroke, got {type(stroke).__name__}")
    scale = in_range(scale, "scale", 0.05, 8.0)
    pygame = _import_pygame()
    surf = _mask_surface(pygame, mask, scale)
    _draw_stroke(pygame, surf, frame, stroke, scale, path_m, ghosts)
    return _surface_to_rgb(pygame, surf)


def save_plan_png(
    path: str | os.PathLike,
    mask: np.ndarray,
    stroke: Stroke,
    frame: CaptureFrame | None = None,
    **kwargs,
) -> Path:
    """Render with :func:`render_plan` and write the PNG atomically."""
    from pushwiper._io import write_png

    return write_png(path, render_plan(mask, stroke, frame, **kwargs))


# ---------------------------------------------------------------------------------------
# Interactive labelling
# ---------------------------------------------------------------------------------------
@dataclass
class LabelSession:
    """State of a hand-labelling session (pure Python; the pygame loop feeds it).

    Screen positions are pixels of the displayed window (``scale`` x mask pixels).
    ``yaw`` [rad] is the sponge yaw recorded with every dragged point; ``rotate`` changes
    it by ``rotate_step_rad``.
    """

    frame: CaptureFrame
    scale: float = 1.0
    n_actions: int = N_ACTIONS
    rotate_step_rad: float = math.pi / 12.0
    yaw: float = 0.0

    def __post_init__(self) -> None:
        self.accepted: list[Stroke] = []
        self.drag: list[tuple[float, float, float]] = []
        self.dragging = False
        self.cursor_m: tuple[float, float] = (0.0, 0.0)

    def _metres(self, pos: tuple[float, float]) -> tuple[float, float]:
        uv = np.array([[pos[0] / self.scale - 0.5, pos[1] / self.scale - 0.5]])
        x, y = self.frame.pixels_to_metres(uv)[0]
        return float(x), float(y)

    def press(self, pos: tuple[float, float]) -> None:
        """Mouse button down: start a new drag (discarding an unaccepted one)."""
        self.dragging = True
        self.cursor_m = self._metres(pos)
        self.drag = [(*self.cursor_m, self.yaw)]

    def move(self, pos: tuple[float, float]) -> None:
        self.cursor_m = self._metres(pos)
        if self.dragging and (not self.drag or self.drag[-1][:2] != self.cursor_m):
            self.drag.append((*self.cursor_m, self.yaw))

    def release(self, pos: tuple[float, float]) -> None:
        self.move(pos)
        self.dragging = False

    def rotate(self, direction: int = 1) -> None:
        self.yaw = float(self.yaw + direction * self.rotate_step_rad)
        if self.dragging and self.drag:
            self.drag.append((*self.cursor_m, self.yaw))

    def accept(self) -> Stroke | None:
        """Enter: resample the current drag to ``n_actions`` and keep it (None if too short)."""
        if len(self.drag) < 2:
            return None
        d = np.asarray(self.drag)
        if np.linalg.norm(np.diff(d[:, :2], axis=0), axis=1).sum() <= 0:
            return None
        stroke = resample_polyline(  # a rotation while the cursor is still keeps its actions
            d[:, :2],
            d[:, 2],
            n=self.n_actions,
            bounds_m=self.frame.bounds_m,
            rotation_arm_m=ROTATION_ARM_M,
        )
        stroke = Stroke(stroke.actions, stroke.bounds_m, {"planner": "hand_label"})
        self.accepted.append(stroke)
        self.drag = []
        self.dragging = False
        return stroke

    def undo(self) -> None:
        """Backspace: drop the unaccepted drag, else the last accepted stroke."""
        if self.drag:
            self.drag = []
            self.dragging = False
        elif self.accepted:
            self.accepted.pop()


def label_interactively(
    mask: np.ndarray,
    frame: CaptureFrame | None = None,
    *,
    scale: float = 1.0,
    n_actions: int = N_ACTIONS,
    on_ready: Callable[[], None] | None = None,
    max_frames: int | None = None,
    fps: int = 60,
) -> list[Stroke]:
    """Label strokes by hand: drag the sponge over ``mask`` with the mouse.

    Mouse: press, drag and release to record a path (the sponge follows the cursor).
    Keys: ``r`` rotate the sponge +15 deg (``R`` / shift-r: -15 deg), Enter accept the
    drag as a stroke of ``n_actions`` actions, Backspace undo, Esc (or closing the
    window) quit.  Returns the accepted strokes in order.

    ``on_ready`` is called once the window exists (tests post pygame events there, which
    is how the mode runs headless); ``max_frames`` bounds the loop (None: until Esc).
    """
    mask = as_mask(mask)
    frame = _check_frame(mask, frame)
    scale = in_range(scale, "scale", 0.05, 8.0)
    pygame = _import_pygame()
    pygame.display.init()
    try:
        size = (round(mask.shape[1] * scale), round(mask.shape[0] * scale))
        screen = pygame.display.set_mode(size)
        pygame.display.set_caption("pushwiper synth: drag, r rotate, Enter accept, Esc quit")
        background = _mask_surface(pygame, mask, scale)
        session = LabelSession(frame, scale=scale, n_actions=n_actions)
        clock = pygame.time.Clock()
        pygame.event.clear()
        if on_ready is not None:
            on_ready()
        frames = 0
        running = True
        while running:
            for ev in pygame.event.get():
                if ev.type == pygame.QUIT:
                    running = False
                elif ev.type == pygame.MOUSEBUTTONDOWN and ev.button == 1:
                    session.press(ev.pos)
                elif ev.type == pygame.MOUSEMOTION:
                    session.move(ev.pos)
                elif ev.type == pygame.MOUSEBUTTONUP and ev.button == 1:
                    session.release(ev.pos)
                elif ev.type == pygame.KEYDOWN:
                    if ev.key == pygame.K_ESCAPE:
                        running = False
                    elif ev.key == pygame.K_r:
                        session.rotate(-1 if ev.mod & pygame.KMOD_SHIFT else 1)
                    elif ev.key in (pygame.K_RETURN, pygame.K_KP_ENTER):
                        session.accept()
                    elif ev.key == pygame.K_BACKSPACE:
                        session.undo()
            screen.blit(background, (0, 0))
            for s in session.accepted:
                _draw_stroke(pygame, screen, frame, s, scale, ghosts=False)
            if len(session.drag) >= 2:
                pts = np.asarray(session.drag)[:, :2]
                pygame.draw.lines(screen, COLOR_PATH, False, _to_screen(frame, pts, scale), 2)
            _draw_sponge(
                pygame, screen, frame, (*session.cursor_m, session.yaw), COLOR_START, scale
            )
            pygame.display.flip()
            frames += 1
            if max_frames is not None and frames >= max_frames:
                break
            clock.tick(fps)
        return list(session.accepted)
    finally:
        pygame.display.quit()
