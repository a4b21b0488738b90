"""Scripted segmented-push expert: the demonstration source and a usable planner.

Each stroke is one local step that lowers the aggregation objective
``J = D + lambda K`` (:func:`pushwiper.objective.aggregation_cost`):

1. candidate *gathering points*: the centroid of the largest region, the stain's mass
   centre and the centroid of every region at least ``min_region_fraction`` of the
   largest one;
2. for each, the *farthest material*: the farthest stain pixel in each of
   ``n_sectors`` angular sectors around the point (sectors whose farthest pixel is at
   least ``far_fraction`` of the overall farthest distance);
3. a straight broadside push from just outside that material to the gathering point:
   the sponge yaw is ``push direction - pi/2`` so its 0.11 m side leads, the leading edge
   starts ``lead_gap_m`` outside the material and stops at the gathering point; the
   sponge stays ``margin_m`` inside the work area;
4. every candidate is scored by ``J`` of the mask predicted by
   :func:`pushwiper.maskops.predict_push` (a cheap mask-space push model) and one of the
   candidates within ``tie_tolerance_m`` of the best is chosen at random: several gathering points and orders are valid, and
   the demonstrations are multimodal on purpose.

Yaw is canonical in [-pi/2, pi/2) (:func:`pushwiper.stroke.canonical_yaw`: the sponge
face is symmetric under a half turn).  All positions are metres in the capture frame of
the observation.  The mask geometry (resampling, footprints, the push model) lives in
:mod:`pushwiper.maskops`; this module holds only the demonstrator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pushwiper._validate import as_mask, in_range, positive, require_observation, seed_value
from pushwiper.errors import InvalidInputError, InvalidTypeError, NoPushFound, NothingToClean
from pushwiper.frames import CaptureFrame
from pushwiper.maskops import _predict, _resize, _start_overlap
from pushwiper.objective import _cost
from pushwiper.stroke import (
    N_ACTIONS,
    SPONGE,
    SpongeSize,
    Stroke,
    canonical_yaw,
    centre_limits,
    straight_stroke,
)


@dataclass(frozen=True)
class ExpertConfig:
    """Settings of :class:`ExpertPlanner` (lengths in metres).

    Attributes:
        planning_shape: (H, W) the mask is resampled to for planning (speed).
        n_sectors: angular sectors searched for far material around a gathering point.
        far_fraction: a sector's farthest pixel must be at least this fraction of the
            overall farthest distance to give a candidate.
        min_region_fraction: regions at least this fraction of the largest one also
            offer their centroid as a gathering point.
        lead_gap_m: gap between the far material and the sponge's leading edge at start.
        end_gap_m: the leading edge stops this far before the gathering point (< 0: past).
        margin_m: the sponge face stays this far inside the work area.
        min_length_m: shorter strokes are dropped.
        lam: weight of K in J [m per component]; None = objective's default.
        min_region_px: regions smaller than this [px at the observation's resolution]
            are not counted in K (film specks; the detector's default is 40 px).
        length_weight: cost per metre of push added to the predicted J when ranking
            candidates (dragging material over clean surface leaves film and a long
            bow wave spills; shorter pushes that achieve the same J are preferred).
        max_start_overlap: a push whose first sponge face covers more than this fraction
            of stain does not start outside the stain (e.g. material against the border
            that the sponge cannot get behind) and is used only if nothing else is left.
        tie_tolerance_m: candidates within this of the best cost are equally good.
        sponge: sponge face size.
    """

    planning_shape: tuple[int, int] = (120, 160)
    n_sectors: int = 8
    far_fraction: float = 0.6
    min_region_fraction: float = 0.2
    lead_gap_m: float = 0.01
    end_gap_m: float = 0.0
    margin_m: float = 0.005
    min_length_m: float = 0.02
    lam: float | None = None
    min_region_px: int = 40
    length_weight: float = 0.0
    max_start_overlap: float = 0.05
    tie_tolerance_m: float = 0.01
    sponge: SpongeSize = SPONGE

    def __post_init__(self) -> None:
        if len(self.planning_shape) != 2 or any(
            not isinstance(s, int) or s < 8 for s in self.planning_shape
        ):
            raise InvalidInputError(
                f"planning_shape must be two integers >= 8, got {self.planning_shape}"
            )
        if not isinstance(self.n_sectors, int) or self.n_sectors < 1:
            raise InvalidInputError(f"n_sectors must be an integer >= 1, got {self.n_sectors}")
        in_range(self.far_fraction, "far_fraction", 0.0, 1.0)
        in_range(self.min_region_fraction, "min_region_fraction", 0.0, 1.0)
        positive(self.lead_gap_m, "lead_gap_m", allow_zero=True)
        in_range(self.end_gap_m, "end_gap_m", -0.05, 0.05)
        positive(self.margin_m, "margin_m", allow_zero=True)
        positive(self.min_length_m, "min_length_m")
        if self.lam is not None:
            positive(self.lam, "lam", allow_zero=True)
        if not isinstance(self.min_region_px, int) or self.min_region_px < 1:
            raise InvalidInputError(
                f"min_region_px must be an integer >= 1, got {self.min_region_px}"
            )
        positive(self.length_weight, "length_weight", allow_zero=True)
        in_range(self.max_start_overlap, "max_start_overlap", 0.0, 1.0)
        positive(self.tie_tolerance_m, "tie_tolerance_m", allow_zero=True)


# ---------------------------------------------------------------------------------------
# The planner
# ---------------------------------------------------------------------------------------
class ExpertPlanner:
    """Scripted expert: ``plan(obs) -> Stroke`` (16 actions, capture frame).

    Owns its RNG (``seed``); deterministic for a seed and a sequence of observations.
    """

    name = "expert"

    def __init__(self, config: ExpertConfig | None = None, seed: int | None = None) -> None:
        self.config = config or ExpertConfig()
        self.rng = np.random.default_rng(seed_value(seed))

    # -- public -------------------------------------------------------------------------
    def plan(self, obs) -> Stroke:
        """Plan from an :class:`~pushwiper.executor.Observation` (mask + frame)."""
        require_observation(obs, "ExpertPlanner")
        return self.plan_mask(obs.mask, obs.frame)

    def plan_mask(self, mask: np.ndarray, frame: CaptureFrame | None = None) -> Stroke:
        """Plan one stroke for a bool mask (True = stain) seen through ``frame``.

        ``frame`` defaults to the proxy's orthographic 0.50 x 0.40 m frame of the mask's
        shape.  Raises :class:`~pushwiper.errors.NothingToClean` on an empty mask, its
        subclass :class:`~pushwiper.errors.NoPushFound` where no candidate push is valid.
        """
        m, frame = self._checked(mask, frame)
        if not m.any():
            raise NothingToClean("the mask holds no stain pixel")
        cands = self._candidates(m, frame)
        if not cands:
            raise NoPushFound(
                "no valid push found for the stain (every candidate is degenerate or has no "
                "room to start behind the stain)"
            )
        overlap = np.array([c.meta["start_overlap"] for c in cands])
        allowed = overlap <= max(self.config.max_start_overlap, float(overlap.min()))
        costs = np.where(allowed, [c.meta["cost"] for c in cands], np.inf)
        ok = np.nonzero(costs <= costs.min() + self.config.tie_tolerance_m)[0]
        choice = cands[int(self.rng.choice(ok))]
        return choice

    def candidates(self, mask: np.ndarray, frame: CaptureFrame | None = None) -> list[Stroke]:
        """All candidate strokes for ``mask`` with ``meta["predicted_J"]`` (deterministic).

        ``frame`` as in :meth:`plan_mask`; an empty mask has no candidate."""
        return self._candidates(*self._checked(mask, frame))

    # -- internals ----------------------------------------------------------------------
    @staticmethod
    def _checked(mask: np.ndarray, frame: CaptureFrame | None) -> tuple[np.ndarray, CaptureFrame]:
        """The validated mask and its frame (default: the proxy's frame of its shape)."""
        m = as_mask(mask)
        if frame is None:
            return m, CaptureFrame.orthographic(m.shape)
        if not isinstance(frame, CaptureFrame):
            raise InvalidTypeError(f"frame must be a CaptureFrame, got {type(frame).__name__}")
        if frame.image_shape != m.shape:
            raise InvalidInputError(
                f"mask shape {m.shape} does not match frame.image_shape {frame.image_shape}"
            )
        return m, frame

    def _candidates(self, mask: np.ndarray, frame: CaptureFrame) -> list[Stroke]:
        cfg = self.config
        pf = frame.resized(cfg.planning_shape)
        small = _resize(mask, cfg.planning_shape, threshold=0.0)
        pts = pf._mask_points_m(small)
        goals = self._gathering_points(small, pf) if small.any() else []
        scale = (small.shape[0] * small.shape[1]) / (mask.shape[0] * mask.shape[1])
        min_area = max(1, round(cfg.min_region_px * scale))
        out: list[Stroke] = []
        seen: set[tuple] = set()
        for gname, g in goals:
            for f in self._far_points(pts, g):
                stroke = self._push(f, g, frame)
                if stroke is None:
                    continue
                key = tuple(np.round(stroke.actions[[0, -1], :2].ravel(), 3))
                if key in seen:
                    continue
                seen.add(key)
                a = stroke.actions
                pred = _predict(small, a, pf, cfg.sponge)
                overlap = _start_overlap(small, a, pf, cfg.sponge)
                j = _cost(pred, cfg.lam, pf, min_area, 8) if pred.any() else 0.0
                out.append(
                    Stroke(
                        stroke.actions,
                        frame.bounds_m,
                        {
                            "planner": "expert",
                            "gathering": gname,
                            "gathering_point_m": [float(g[0]), float(g[1])],
                            "predicted_J": float(j),
                            "cost": float(j + cfg.length_weight * stroke.length_m),
                            "start_overlap": overlap,
                        },
                    )
                )
        return out

    def _gathering_points(
        self, small: np.ndarray, pf: CaptureFrame
    ) -> list[tuple[str, np.ndarray]]:
        import cv2

        _n, _labels, stats, cents = cv2.connectedComponentsWithStats(small.astype(np.uint8), 8)
        areas = stats[1:, cv2.CC_STAT_AREA]
        order = np.argsort(-areas)
        goals = [("mass", pf._mask_points_m(small).mean(axis=0))]
        for rank, i in enumerate(order):
            if areas[i] < self.config.min_region_fraction * areas[order[0]]:
                break
            c = pf.pixels_to_metres(cents[1 + i][None])[0]
            goals.append(("largest" if rank == 0 else f"region{rank}", c))
        return goals

    def _far_points(self, pts: np.ndarray, g: np.ndarray) -> list[np.ndarray]:
        cfg = self.config
        rel = pts - g
        dist = np.hypot(rel[:, 0], rel[:, 1])
        dmax = float(dist.max())
        sector = (np.arctan2(rel[:, 1], rel[:, 0]) + math.pi) / (2 * math.pi) * cfg.n_sectors
        sector = np.minimum(sector.astype(int), cfg.n_sectors - 1)
        far = []
        for s in range(cfg.n_sectors):
            idx = np.nonzero(sector == s)[0]
            if idx.size == 0:
                continue
            j = idx[np.argmax(dist[idx])]
            if dist[j] >= cfg.far_fraction * dmax:
                far.append(pts[j])
        return far

    def _push(self, far: np.ndarray, g: np.ndarray, frame: CaptureFrame) -> Stroke | None:
        cfg = self.config
        d = g - far
        n = float(np.hypot(*d))
        if n < 1e-6:
            return None
        d = d / n
        yaw = canonical_yaw(math.atan2(d[1], d[0]) - math.pi / 2.0)
        hw = cfg.sponge.width_m / 2.0
        start = far - d * (hw + cfg.lead_gap_m)
        end = g - d * (hw + cfg.end_gap_m)
        if float((end - start) @ d) < cfg.min_length_m:
            end = start + d * cfg.min_length_m
        x0, x1, y0, y1 = centre_limits(
            frame.bounds_m, yaw, sponge=cfg.sponge, margin_m=cfg.margin_m
        )
        if x0 > x1 or y0 > y1:
            return None
        lo, hi = np.array([x0, y0]), np.array([x1, y1])
        start, end = np.clip(start, lo, hi), np.clip(end, lo, hi)
        # clipping may bend the push: keep it only if it still runs broadside (< 20 deg off)
        if float((end - start) @ d) < max(cfg.min_length_m, 0.94 * float(np.hypot(*(end - start)))):
            return None
        return straight_stroke(start, end, n=N_ACTIONS, bounds_m=frame.bounds_m, yaw=yaw)
