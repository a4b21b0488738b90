"""Full-Cover (FC) baseline: a fixed full-coverage sweep over the whole work area.

The paper's FC executes "a fixed full-coverage sweeping trajectory (e.g. arched or
boustrophedon-like) that spans the entire cleaning area" repeatedly, with a sponge
scrape after every trajectory.  It ignores the stain entirely, which is why it is the
planner-independent reference the stain proxy is calibrated against.

Both sweeps are :class:`~pushwiper.stroke.Stroke` objects with many waypoints (about
one per centimetre) in the capture frame [m]; the sponge stays broadside to the rows
(its long side, tool x, across the row direction: yaw = pi/2 for rows along capture x)
and its face reaches the border of the work area (``inset_m`` inside it) everywhere.

* :func:`boustrophedon`: straight rows joined by straight side steps (sharp corners);
* :func:`arched`: the rows joined by half-circle turns, plus one pass along each side
  border (the turns reach it only at their apexes); it stops only in three corners.
"""

from __future__ import annotations

import inspect
import itertools
import math
from typing import TYPE_CHECKING

import numpy as np

from pushwiper._validate import as_mask, positive, require_observation
from pushwiper.errors import InvalidInputError, NothingToClean
from pushwiper.frames import CaptureFrame
from pushwiper.stroke import SPONGE, SpongeSize, Stroke

if TYPE_CHECKING:
    from pushwiper.executor import Observation

#: Sweep kinds of :class:`FullCoverPlanner`.
SWEEPS = ("boustrophedon", "arched")


def _rows(
    bounds_m: tuple[float, float, float, float],
    sponge: SpongeSize,
    overlap_m: float,
    inset_m: float,
) -> tuple[float, float, np.ndarray]:
    """(x_start, x_end, row y's) of rows along x that cover the area with the sponge broadside."""
    x0, x1, y0, y1 = bounds_m
    inset_m = positive(inset_m, "inset_m", allow_zero=True)
    half_w, half_l = sponge.width_m / 2.0, sponge.length_m / 2.0
    xa, xb = x0 + half_w + inset_m, x1 - half_w - inset_m
    ya, yb = y0 + half_l + inset_m, y1 - half_l - inset_m
    if xa >= xb or ya > yb:
        raise InvalidInputError(f"work area {bounds_m} is too small for the sponge {sponge}")
    pitch = sponge.length_m - positive(overlap_m, "overlap_m", allow_zero=True)
    if pitch <= 0:
        raise InvalidInputError(
            f"overlap_m must be < sponge length {sponge.length_m}, got {overlap_m}"
        )
    n = max(1, math.ceil((yb - ya) / pitch - 1e-9)) + 1
    return xa, xb, np.linspace(ya, yb, n) if yb > ya else np.array([ya])


def _polyline(points: list[np.ndarray], spacing_m: float) -> np.ndarray:
    """Densify a polyline to about ``spacing_m`` between waypoints (corners kept)."""
    out = [points[0]]
    for a, b in itertools.pairwise(points):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / spacing_m))
        t = np.linspace(0.0, 1.0, n + 1)[1:, None]
        out.extend(list(a + (b - a) * t))
    return np.array(out)


def boustrophedon(
    frame: CaptureFrame | None = None,
    *,
    sponge: SpongeSize = SPONGE,
    overlap_m: float = 0.015,
    inset_m: float = 0.004,
    spacing_m: float = 0.01,
) -> Stroke:
    """Rows along capture x, side steps along y, over the whole footprint of ``frame``.

    Args:
        frame: capture frame whose image footprint is the work area (default: the
            proxy's 0.50 x 0.40 m at 480 x 640).
        overlap_m: overlap of neighbouring rows [m].
        inset_m: the sponge face stays this far inside the border [m].
        spacing_m: waypoint spacing [m].
    """
    frame = frame or CaptureFrame.orthographic()
    xa, xb, ys = _rows(frame.bounds_m, sponge, overlap_m, inset_m)
    pts: list[np.ndarray] = []
    for i, y in enumerate(ys):
        row = [np.array([xa, y]), np.array([xb, y])]
        pts.extend(row if i % 2 == 0 else row[::-1])
    xy = _polyline(pts, positive(spacing_m, "spacing_m"))
    yaw = np.full(len(xy), math.pi / 2.0)
    return Stroke(
        np.column_stack((xy, yaw)),
        frame.bounds_m,
        {"planner": "full_cover", "sweep": "boustrophedon"},
    )


def arched(
    frame: CaptureFrame | None = None,
    *,
    sponge: SpongeSize = SPONGE,
    overlap_m: float = 0.015,
    inset_m: float = 0.004,
    spacing_m: float = 0.01,
) -> Stroke:
    """Rows along capture x joined by half-circle turns, and one pass along each side border.

    A half-circle turn reaches a side border only at its apex, so the sweep also runs
    once along each side border (the rows' full y range): it starts in the corner
    (x_min, y_max), runs down the left border, along the first row, up the right border,
    then back through the remaining rows, joined by half-circle turns inside the area.
    A sponge that keeps its yaw reaches a corner of the work area only by stopping there:
    the three corners between the border passes and the first rows are the only stops.
    Arguments as :func:`boustrophedon`.
    """
    frame = frame or CaptureFrame.orthographic()
    xa, xb, ys = _rows(frame.bounds_m, sponge, overlap_m, inset_m)
    step = positive(spacing_m, "spacing_m")
    if len(ys) == 1:  # a single row: nothing to turn
        pts = list(_polyline([np.array([xa, ys[0]]), np.array([xb, ys[0]])], step))
    else:
        r = 0.5 * (ys[1] - ys[0])
        xa2, xb2 = xa + r, xb - r
        if xa2 >= xb2:
            raise InvalidInputError("work area too narrow for arched turns")
        if r > sponge.width_m:  # the border passes would not reach the row ends
            raise InvalidInputError(
                f"arched turns of radius {r:.4f} m leave a gap beside the border passes "
                f"(sponge width {sponge.width_m} m): raise overlap_m or use boustrophedon"
            )
        ya, yb = float(ys[0]), float(ys[-1])
        corners = [(xa, yb), (xa, ya), (xb, ya), (xb, yb)]  # left border, first row, right
        pts = list(_polyline([np.array(c) for c in corners], step))
        rows = ys[:0:-1]  # the last row down to the second
        for j, y in enumerate(rows):
            leftward = j % 2 == 0
            a, b = (xb2, xa2) if leftward else (xa2, xb2)
            if j == 0:
                a = xb
            if j == len(rows) - 1:
                b = xa if leftward else xb
            n = max(1, math.ceil(abs(b - a) / step))
            pts.extend(np.column_stack((np.linspace(a, b, n + 1), np.full(n + 1, y)))[1:])
            if j < len(rows) - 1:  # half circle down to the next row, bulging outwards
                side = -1.0 if leftward else 1.0
                m = max(4, math.ceil(math.pi * r / step))
                th = np.linspace(math.pi / 2, -math.pi / 2, m + 1)[1:]
                pts.extend(np.column_stack((b + side * r * np.cos(th), y - r + r * np.sin(th))))
    xy = np.array(pts)
    yaw = np.full(len(xy), math.pi / 2.0)
    return Stroke(
        np.column_stack((xy, yaw)), frame.bounds_m, {"planner": "full_cover", "sweep": "arched"}
    )


class FullCoverPlanner:
    """``plan(obs) -> Stroke``: the same fixed sweep every time (the FC baseline).

    The sweep covers the footprint of the observation's capture frame; it raises
    :class:`~pushwiper.errors.NothingToClean` on an empty mask like every planner.
    """

    name = "full_cover"

    def __init__(
        self, sweep: str = "boustrophedon", seed: int | None = None, **kwargs: float
    ) -> None:
        """``sweep``: one of :data:`SWEEPS`; ``kwargs``: that function's keyword
        arguments (e.g. ``overlap_m``), checked here (names, and values on the default
        frame), before any plan.  Deterministic: ``seed`` is accepted for the
        planner-registry signature (``make_planner(name, seed=...)``) and unused."""
        if sweep not in SWEEPS:
            raise InvalidInputError(f"sweep must be one of {SWEEPS}, got {sweep!r}")
        fn = boustrophedon if sweep == "boustrophedon" else arched
        allowed = [k for k in inspect.signature(fn).parameters if k != "frame"]
        unknown = sorted(set(kwargs) - set(allowed))
        if unknown:
            raise InvalidInputError(
                f"FullCoverPlanner({sweep!r}) takes {', '.join(allowed)}; got {', '.join(unknown)}"
            )
        fn(None, **kwargs)  # the values too: a bad one is refused now, by name
        self.sweep = sweep
        self._sweep_fn = fn
        self.kwargs = kwargs
        self._cache: dict[tuple, Stroke] = {}

    def plan(self, obs: Observation) -> Stroke:
        require_observation(obs, "FullCoverPlanner")
        mask = as_mask(obs.mask, "obs.mask")
        frame = obs.frame
        if mask.shape != tuple(frame.image_shape):
            raise InvalidInputError(
                f"obs.mask shape {mask.shape} does not match obs.frame.image_shape "
                f"{tuple(frame.image_shape)}"
            )
        if not mask.any():
            raise NothingToClean("the observed mask holds no stain pixel")
        key = (*tuple(frame.to_dict()["image_shape"]), frame.sx, frame.sy, frame.cx, frame.cy)
        if key not in self._cache:
            self._cache[key] = self._sweep_fn(frame, **self.kwargs)
        return self._cache[key]
