"""Strokes: one whole segmented push as ``n`` planar actions in the capture frame.

An action ``a = (x, y, dtheta)``: the sponge centre at ``(x, y)`` [m] in the capture
frame and the sponge yaw ``dtheta`` [rad] about the capture z axis, relative to the
yaw of ``p_cap`` (absolute per action, not incremental between actions).  At
``dtheta = 0`` the sponge's long side (0.11 m) lies along capture x, so a *broadside*
push moves along the sponge's short axis (capture +-y at zero yaw).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from pushwiper._io import json_default
from pushwiper._validate import as_array, count, finite, positive, wrap_angle
from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.paper import N_ACTIONS, SPONGE_LENGTH_M, SPONGE_WIDTH_M  # n: actions per stroke

#: Most actions a resampled stroke may hold.
MAX_ACTIONS = 100_000
#: Stroke JSON schema version.
STROKE_FORMAT = 1
#: Lever arm [m] the recorders pass to :func:`resample_polyline` to count a rotation in
#: place as path length: half the sponge length (the end of its long side per radian).
ROTATION_ARM_M = SPONGE_LENGTH_M / 2.0
#: A yaw step within this of a half turn [rad] is taken as none by
#: :func:`fold_half_turns` (:func:`resample_polyline`'s broadside yaws, the Gymnasium
#: env's actions): the sponge's face is the same after a half turn.  Wider than ASPI's
#: refusal band (``aspi.YAW_STEP_TOL``), so a folded stroke always passes it.
HALF_TURN_FOLD_RAD = 1e-3


@dataclass(frozen=True)
class SpongeSize:
    """Sponge block face: ``length_m`` along tool x, ``width_m`` along tool y."""

    length_m: float = SPONGE_LENGTH_M
    width_m: float = SPONGE_WIDTH_M

    def __post_init__(self) -> None:
        positive(self.length_m, "length_m")
        positive(self.width_m, "width_m")


SPONGE = SpongeSize()


def sponge_corners(x: float, y: float, yaw: float, sponge: SpongeSize = SPONGE) -> np.ndarray:
    """(4, 2) corners [m] of the sponge face centred at ``(x, y)`` with yaw ``yaw`` [rad]."""
    hl, hw = sponge.length_m / 2.0, sponge.width_m / 2.0
    local = np.array([[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]])
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s], [s, c]])
    return local @ R.T + np.array([x, y])


def sponge_footprint(x: float, y: float, yaw: float, sponge: SpongeSize = SPONGE):
    """Shapely polygon of the sponge face at one action (metres, capture frame)."""
    from shapely.geometry import Polygon

    return Polygon(sponge_corners(x, y, yaw, sponge))


def canonical_yaw(yaw: float) -> float:
    """Yaw [rad] folded to [-pi/2, pi/2): the sponge face is symmetric under a half turn."""
    return (float(yaw) + math.pi / 2.0) % math.pi - math.pi / 2.0


def centre_limits(
    bounds_m: tuple[float, float, float, float],
    yaw: float,
    *,
    sponge: SpongeSize = SPONGE,
    margin_m: float = 0.0,
) -> tuple[float, float, float, float]:
    """``(x_lo, x_hi, y_lo, y_hi)`` [m]: where the sponge centre may be so that its face,
    at ``yaw`` [rad], stays ``margin_m`` inside the work area ``bounds_m``
    ``(x_lo, x_hi, y_lo, y_hi)`` [m] (capture frame).  Empty (lo > hi) when it cannot."""
    x0, x1, y0, y1 = (float(v) for v in as_array(bounds_m, "bounds_m", shape=(4,)))
    hl, hw = sponge.length_m / 2.0, sponge.width_m / 2.0
    ex = abs(hl * math.cos(yaw)) + abs(hw * math.sin(yaw)) + margin_m
    ey = abs(hl * math.sin(yaw)) + abs(hw * math.cos(yaw)) + margin_m
    return x0 + ex, x1 - ex, y0 + ey, y1 - ey


@dataclass(frozen=True)
class Stroke:
    """One pushing stroke: ``actions`` (n, 3) = x [m], y [m], dtheta [rad].

    Validated on construction: finite values, shape (n, 3) with n >= 2, yaw wrapped to
    [-pi, pi).  If ``bounds_m = (x_min, x_max, y_min, y_max)`` is given every sponge
    centre must lie inside it (nothing is clipped).  The stored array is read-only.
    """

    actions: np.ndarray
    bounds_m: tuple[float, float, float, float] | None = None
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        a = as_array(self.actions, "actions", shape=(None, 3)).copy()
        if a.shape[0] < 2:
            raise InvalidInputError(f"actions must hold at least 2 actions, got {a.shape[0]}")
        a[:, 2] = wrap_angle(a[:, 2])
        if self.bounds_m is not None:
            b = as_array(self.bounds_m, "bounds_m", shape=(4,))
            x0, x1, y0, y1 = (float(v) for v in b)
            if not (x0 < x1 and y0 < y1):
                raise InvalidInputError(
                    f"bounds_m must be (x_min, x_max, y_min, y_max), got {self.bounds_m}"
                )
            bad = np.nonzero((a[:, 0] < x0) | (a[:, 0] > x1) | (a[:, 1] < y0) | (a[:, 1] > y1))[0]
            if bad.size:
                i = int(bad[0])
                raise InvalidInputError(
                    f"actions[{i}] = ({a[i, 0]:.4f}, {a[i, 1]:.4f}) m lies outside the work area "
                    f"bounds_m {tuple(round(float(b), 4) for b in self.bounds_m)}"
                )
            object.__setattr__(self, "bounds_m", (x0, x1, y0, y1))
        if self.meta is None:
            object.__setattr__(self, "meta", {})
        elif not isinstance(self.meta, dict):
            raise InvalidTypeError(f"meta must be a dict, got {type(self.meta).__name__}")
        a.setflags(write=False)
        object.__setattr__(self, "actions", a)

    # -- views --------------------------------------------------------------------------
    def __eq__(self, other: object) -> bool:
        """Same actions (bit for bit) and bounds; ``meta`` is not compared."""
        if not isinstance(other, Stroke):
            return NotImplemented
        return self.bounds_m == other.bounds_m and np.array_equal(self.actions, other.actions)

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    @property
    def positions(self) -> np.ndarray:
        """(n, 2) sponge centres [m] in the capture frame."""
        return self.actions[:, :2]

    @property
    def yaws(self) -> np.ndarray:
        """(n,) sponge yaw [rad] relative to p_cap."""
        return self.actions[:, 2]

    @property
    def length_m(self) -> float:
        """Polyline length of the sponge-centre path [m]."""
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum())

    def footprints(self, sponge: SpongeSize = SPONGE) -> list:
        """Shapely polygons of the sponge face at every action."""
        return [sponge_footprint(x, y, t, sponge) for x, y, t in self.actions]

    def swept_region(self, sponge: SpongeSize = SPONGE):
        """Shapely polygon of the area the sponge face sweeps (hulls of consecutive faces)."""
        from shapely import union_all
        from shapely.geometry import MultiPoint

        pieces = []
        for a0, a1 in zip(self.actions[:-1], self.actions[1:], strict=True):
            pts = np.vstack((sponge_corners(*a0, sponge), sponge_corners(*a1, sponge)))
            pieces.append(MultiPoint(pts).convex_hull)
        return union_all(pieces)

    # -- transforms ---------------------------------------------------------------------
    def resampled(self, n: int = N_ACTIONS) -> Stroke:
        """The same path resampled to ``n`` actions evenly spaced in arc length."""
        return resample_polyline(self.positions, self.yaws, n=n, bounds_m=self.bounds_m)

    # -- (de)serialisation --------------------------------------------------------------
    def to_dict(self) -> dict:
        d = {"format": STROKE_FORMAT, "actions": self.actions.tolist()}
        if self.bounds_m is not None:
            d["bounds_m"] = list(self.bounds_m)
        if self.meta:
            d["meta"] = self.meta
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Stroke:
        if not isinstance(d, dict) or "actions" not in d:
            raise InvalidInputError("stroke dict must have an 'actions' key")
        meta = d.get("meta") or {}  # null / absent: none, as in the constructor
        if not isinstance(meta, dict):
            raise InvalidTypeError(f"stroke meta must be a dict, got {type(meta).__name__}")
        if d.get("format", STROKE_FORMAT) != STROKE_FORMAT:
            raise InvalidInputError(
                f"stroke format {d.get('format')} is not supported (expected {STROKE_FORMAT})"
            )
        b = d.get("bounds_m")
        return cls(
            as_array(d["actions"], "actions", shape=(None, 3)),
            None if b is None else tuple(as_array(b, "bounds_m", shape=(4,))),
            meta,
        )

    def to_json(self) -> str:
        """JSON of :meth:`to_dict`; numpy numbers and arrays in ``meta`` are written as
        JSON numbers and lists, anything else JSON cannot hold is an InvalidInputError."""
        try:
            return json.dumps(self.to_dict(), default=json_default)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"stroke meta cannot be written as JSON: {exc}") from exc

    @classmethod
    def from_json(cls, text: str) -> Stroke:
        if not isinstance(text, (str, bytes, bytearray)):
            raise InvalidInputError(f"stroke JSON must be text, got {type(text).__name__}")
        try:
            d = json.loads(text)
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
            raise InvalidInputError(f"stroke JSON is malformed: {exc}") from exc
        return cls.from_dict(d)


def fold_half_turns(yaws: np.ndarray) -> np.ndarray:
    """Yaws [rad] of consecutive actions with every step of a half turn taken as none.

    A step within :data:`HALF_TURN_FOLD_RAD` of +-pi (after wrapping to [-pi, pi)) has no
    shortest direction, and ASPI refuses it; the sponge's face is the same after a half
    turn, so the later yaws are shifted by an odd multiple of pi instead, leaving the
    step's rest from a half turn (the same footprints, no turn).
    Every other step is kept.  Returns a new (n,) float array.
    """
    yaw = np.array(as_array(yaws, "yaws", shape=(None,)), dtype=float)
    for i in range(1, yaw.size):
        raw = yaw[i] - yaw[i - 1]
        step = (raw + np.pi) % (2.0 * np.pi) - np.pi
        if np.pi - abs(step) < HALF_TURN_FOLD_RAD:
            # the step becomes the near-zero rest: an odd multiple of pi is added
            yaw[i:] += step - np.copysign(np.pi, step) - raw
    return yaw


def resample_polyline(
    points_m: np.ndarray,
    yaws: np.ndarray | None = None,
    *,
    n: int = N_ACTIONS,
    bounds_m: tuple[float, float, float, float] | None = None,
    rotation_arm_m: float | None = None,
) -> Stroke:
    """Resample a recorded path to a ``Stroke`` of ``n`` actions evenly spaced in arc length.

    By default a rotation in place gets no action: steps where the centre does not move
    are dropped with their yaw.  A recorder that turns the sponge on the spot (hand
    labelling, teleoperation) passes ``rotation_arm_m`` (e.g. :data:`ROTATION_ARM_M`,
    half the sponge length): each step of the path then counts as the larger of the
    distance the centre travels and the arc ``rotation_arm_m * |dyaw|`` the end of that
    lever sweeps, so a rotation in place keeps its share of the actions; where the
    centre moves farther (an ordinary push) the spacing is still the arc length.

    Args:
        points_m: (M, 2) sponge centres [m], M >= 2, in the capture frame; the centres
            must not all coincide.
        yaws: (M,) sponge yaw [rad] at each point; unwrapped before interpolation so a
            turn through +-pi is interpolated the short way.  None: each action's yaw is
            set broadside to the local direction of travel (push along the sponge's short
            axis), ``yaw = atan2(dy, dx) - pi/2``; where the travel reverses between two
            actions (a yaw step within :data:`HALF_TURN_FOLD_RAD` of pi, e.g. a sweep that
            goes out and back along one line) the later actions keep the earlier face
            instead (:func:`fold_half_turns`: the same footprint), since a half turn has
            no shortest direction and ASPI refuses it.
        n: number of actions (default 16).
        bounds_m: ``(x_min, x_max, y_min, y_max)`` [m] every action must lie in, or None.
        rotation_arm_m: lever arm [m] that counts a yaw change as path length (needs
            ``yaws``); None: arc length only.
    """
    pts = as_array(points_m, "points_m", shape=(None, 2))
    if pts.shape[0] < 2:
        raise InvalidInputError(f"points_m must hold at least 2 points, got {pts.shape[0]}")
    count(n, "n", 2, MAX_ACTIONS)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    if seg.sum() <= 0:
        raise InvalidInputError("points_m has zero length: all points coincide")
    step = seg
    if rotation_arm_m is not None:
        arm = positive(rotation_arm_m, "rotation_arm_m")
        if yaws is None:
            raise InvalidInputError("rotation_arm_m needs yaws (a yaw at every point)")
        dyaw = np.diff(np.unwrap(as_array(yaws, "yaws", shape=(pts.shape[0],))))
        step = np.maximum(seg, arm * np.abs(dyaw))
    s = np.concatenate(([0.0], np.cumsum(step)))
    keep = np.concatenate(([True], step > 0))
    pts, s = pts[keep], s[keep]
    targets = np.linspace(0.0, s[-1], int(n))
    out = np.column_stack((np.interp(targets, s, pts[:, 0]), np.interp(targets, s, pts[:, 1])))
    if yaws is None:
        d = np.gradient(out, axis=0)
        yaw = fold_half_turns(np.arctan2(d[:, 1], d[:, 0]) - np.pi / 2.0)
    else:
        y = as_array(yaws, "yaws", shape=(keep.size,))[keep]
        yaw = np.interp(targets, s, np.unwrap(y))
    return Stroke(np.column_stack((out, yaw)), bounds_m)


def straight_stroke(
    start_m: np.ndarray,
    end_m: np.ndarray,
    *,
    n: int = N_ACTIONS,
    bounds_m: tuple[float, float, float, float] | None = None,
    yaw: float | None = None,
) -> Stroke:
    """A straight push of ``n`` evenly spaced actions from ``start_m`` to ``end_m``
    ((2,) sponge centres [m], capture frame) at one yaw [rad].

    ``yaw`` None: broadside to the direction of travel, ``canonical_yaw(direction -
    pi/2)`` (the sponge's long side leads)."""
    s = as_array(start_m, "start_m", shape=(2,))
    e = as_array(end_m, "end_m", shape=(2,))
    count(n, "n", 2, MAX_ACTIONS)
    d = e - s
    if yaw is None:
        yaw = canonical_yaw(math.atan2(d[1], d[0]) - math.pi / 2.0)
    else:
        yaw = finite(yaw, "yaw")
    w = np.linspace(0.0, 1.0, int(n))[:, None]
    xy = s + w * d
    return Stroke(np.column_stack((xy, np.full(int(n), yaw))), bounds_m)
