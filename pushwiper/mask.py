"""Perception and scoring on stain masks: the paper's area-based detector and the CS.

:func:`detect_stain` turns an OpenCV BGR image into a bool stain mask (True = stain) by
fusing colour rules in HSV, Lab and grayscale (combined by OR or by a vote), then
morphological opening (removes speckle) and closing (bridges thin gaps), filling of
small enclosed holes (specular highlights on a glossy stain) and removal of connected
regions smaller than ``min_area_px``.  :func:`default_detector_config` finds red
(ketchup), brown (peanut butter) and dark (pepper / oyster sauce) stains on a light
table; :func:`calibrate_detector` fits the rules from one photograph of the clean table
and one of the stained table.

All colour values are OpenCV 8-bit units: HSV hue in [0, 179] (degrees / 2), S and V in
[0, 255]; Lab ``L = L* x 255 / 100``, ``a = a* + 128``, ``b = b* + 128``; gray in [0, 255].

Scores: :func:`cleaning_score` is the paper's CS, :func:`solid_cleaning_score` its
variant for rigid pieces, :func:`classify_layout` its simple/complex rule.

Length (~640 lines), one module: the detector, its config and its calibration share the colour
rules; splitting them would spread one rule set over three files.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Literal

import numpy as np

from pushwiper import paper
from pushwiper._validate import as_mask, in_range
from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.maskops import MAX_KERNEL_PX, close_gaps, open_specks
from pushwiper.objective import _components

ColourSpace = Literal["hsv", "lab", "gray"]
_CHANNELS = {"hsv": 3, "lab": 3, "gray": 1}
_HUE_MAX = 179
#: The paper's area threshold between simple and complex layouts (fraction of the image).
SIMPLE_AREA_FRACTION = paper.SIMPLE_AREA_FRACTION
#: Format version of :meth:`DetectorConfig.to_dict`.
DETECTOR_FORMAT = 1


def _tuple_of_numbers(value: object, name: str, n: int) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence | np.ndarray):
        raise InvalidTypeError(f"{name} must be a sequence of {n} numbers, got {value!r}")
    if len(value) != n:
        raise InvalidInputError(f"{name} must have {n} values, got {len(value)}")
    return tuple(in_range(v, f"{name}[{i}]", 0.0, 255.0) for i, v in enumerate(value))


@dataclass(frozen=True)
class ColorRule:
    """One colour cue: a pixel votes *stain* when every channel lies in ``[lo, hi]``.

    Attributes:
        space: ``"hsv"``, ``"lab"`` or ``"gray"`` (OpenCV 8-bit units, see module doc).
        lo: per-channel lower bounds (3 values, or 1 for gray).
        hi: per-channel upper bounds.  For ``"hsv"`` a hue range with ``lo[0] > hi[0]``
            wraps through 0: e.g. ``lo[0] = 170, hi[0] = 10`` accepts H >= 170 or H <= 10
            (red).  Every other channel needs ``lo <= hi``.
        name: label for messages and docs.
    """

    space: ColourSpace
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    name: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.space, str) or self.space not in _CHANNELS:
            raise InvalidInputError(
                f"space must be one of {', '.join(_CHANNELS)}, got {self.space!r}"
            )
        n = _CHANNELS[self.space]
        lo = _tuple_of_numbers(self.lo, "lo", n)
        hi = _tuple_of_numbers(self.hi, "hi", n)
        for c in range(n):
            wraps = self.space == "hsv" and c == 0
            if wraps and max(lo[0], hi[0]) > _HUE_MAX:
                raise InvalidInputError(
                    f"hsv hue bounds must be in [0, {_HUE_MAX}], got lo {lo[0]}, hi {hi[0]}"
                )
            if not wraps and lo[c] > hi[c]:
                raise InvalidInputError(
                    f"lo[{c}] must be <= hi[{c}] for {self.space} rule {self.name!r}, "
                    f"got {lo[c]} > {hi[c]}"
                )
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @property
    def hue_wraps(self) -> bool:
        """True for an HSV rule whose hue range wraps through 0 (red)."""
        return self.space == "hsv" and self.lo[0] > self.hi[0]

    def votes(self, converted: np.ndarray) -> np.ndarray:
        """(H, W) bool: pixels of ``converted`` (already in this rule's space) inside the box."""
        return self._inrange(converted) > 0

    def _inrange(self, converted: np.ndarray) -> np.ndarray:
        """(H, W) uint8, 255 inside the box, 0 outside."""
        import cv2

        if self.space == "gray":
            return cv2.inRange(converted, self.lo[0], self.hi[0])
        if not self.hue_wraps:
            return cv2.inRange(converted, self.lo, self.hi)
        upper = cv2.inRange(converted, self.lo, (_HUE_MAX, *self.hi[1:]))
        lower = cv2.inRange(converted, (0, *self.lo[1:]), self.hi)
        return cv2.bitwise_or(upper, lower)


# MAX_KERNEL_PX (from maskops): the largest blur / opening / closing kernel a
# DetectorConfig takes [px] (a 100001 px Gaussian runs for minutes inside OpenCV).

#: Most colour rules a DetectorConfig holds (:func:`rule_votes` counts them in uint8).
MAX_RULES = 255


def _check_kernel(value: object, name: str, hi: int = 10**9) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InvalidTypeError(f"{name} must be an integer [px], got {type(value).__name__}")
    if value < 0:
        raise InvalidInputError(f"{name} must be >= 0 [px] (0 = off), got {value}")
    if value > hi:
        raise InvalidInputError(f"{name} must be <= {hi} [px], got {value}")
    return int(value)


@dataclass(frozen=True)
class DetectorConfig:
    """Settings of :func:`detect_stain`.

    Attributes:
        rules: the colour cues (at least one :class:`ColorRule`).
        combine: ``"or"`` (any rule) or ``"vote"`` (at least ``min_votes`` rules agree).
        min_votes: votes needed with ``combine="vote"`` (1 <= min_votes <= len(rules)).
        blur_px: Gaussian pre-blur kernel [px] against sensor noise (odd, or 0 = off).
        open_px: elliptic kernel of the morphological opening [px] (0 = off).
        close_px: elliptic kernel of the closing [px] (0 = off).
        max_hole_px: enclosed holes of at most this many pixels are filled (0 = off); a
            hole is a 4-connected background region not touching the image border.
        min_area_px: connected regions (8-connected) smaller than this [px] are dropped.
        meta: free-form provenance (e.g. what calibration used); not compared.
    """

    rules: tuple[ColorRule, ...]
    combine: Literal["or", "vote"] = "or"
    min_votes: int = 1
    blur_px: int = 3
    open_px: int = 3
    close_px: int = 7
    max_hole_px: int = 150
    min_area_px: int = 40
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        rules = tuple(self.rules) if isinstance(self.rules, Sequence) else self.rules
        if not isinstance(rules, tuple) or not rules:
            raise InvalidInputError(
                f"rules must be a non-empty sequence of ColorRule, got {rules!r}"
            )
        if len(rules) > MAX_RULES:  # the votes are counted in 8 bits
            raise InvalidInputError(f"rules must hold at most {MAX_RULES} rules, got {len(rules)}")
        for i, r in enumerate(rules):
            if not isinstance(r, ColorRule):
                raise InvalidTypeError(f"rules[{i}] must be a ColorRule, got {type(r).__name__}")
        object.__setattr__(self, "rules", rules)
        if self.combine not in ("or", "vote"):
            raise InvalidInputError(f"combine must be 'or' or 'vote', got {self.combine!r}")
        votes = _check_kernel(self.min_votes, "min_votes")
        if not 1 <= votes <= len(rules):
            raise InvalidInputError(
                f"min_votes must be in [1, len(rules) = {len(rules)}], got {self.min_votes}"
            )
        blur = _check_kernel(self.blur_px, "blur_px", MAX_KERNEL_PX)
        if blur and blur % 2 == 0:
            raise InvalidInputError(f"blur_px must be odd or 0 (off), got {blur}")
        for name in ("open_px", "close_px"):
            _check_kernel(getattr(self, name), name, MAX_KERNEL_PX)
        for name in ("max_hole_px", "min_area_px"):
            _check_kernel(getattr(self, name), name)
        if not isinstance(self.meta, dict):
            raise InvalidTypeError(f"meta must be a dict, got {type(self.meta).__name__}")

    # -- (de)serialisation --------------------------------------------------------------
    def to_dict(self) -> dict:
        d = asdict(self)
        d["rules"] = [
            {"space": r.space, "lo": list(r.lo), "hi": list(r.hi), "name": r.name}
            for r in self.rules
        ]
        d["format"] = DETECTOR_FORMAT
        return d

    @classmethod
    def from_dict(cls, d: dict) -> DetectorConfig:
        if not isinstance(d, dict) or "rules" not in d:
            raise InvalidInputError("detector config must be a dict with a 'rules' list")
        if d.get("format", DETECTOR_FORMAT) != DETECTOR_FORMAT:
            raise InvalidInputError(
                f"detector config format {d.get('format')} is not supported "
                f"(expected {DETECTOR_FORMAT})"
            )
        known = {f for f in cls.__dataclass_fields__ if f != "rules"}
        unknown = set(d) - known - {"rules", "format"}
        if unknown:
            raise InvalidInputError(
                f"unknown detector config keys {sorted(unknown)}; known: {sorted(known)}"
            )
        try:
            rules = tuple(ColorRule(**r) for r in d["rules"])
        except TypeError as exc:
            raise InvalidInputError(f"bad rule in detector config: {exc}") from exc
        return cls(rules, **{k: v for k, v in d.items() if k in known})

    def to_json(self) -> str:
        """JSON of :meth:`to_dict`; numpy numbers and arrays in ``meta`` are written as JSON
        numbers and lists, anything else JSON cannot hold is an InvalidInputError."""
        from pushwiper._io import json_default

        try:
            return json.dumps(self.to_dict(), indent=2, default=json_default)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(
                f"detector config meta cannot be written as JSON: {exc}"
            ) from exc

    @classmethod
    def from_json(cls, text: str) -> DetectorConfig:
        if not isinstance(text, (str, bytes, bytearray)):
            raise InvalidInputError(f"detector config JSON must be text, got {type(text).__name__}")
        try:
            d = json.loads(text)
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
            raise InvalidInputError(f"detector config JSON is malformed: {exc}") from exc
        return cls.from_dict(d)


def default_detector_config() -> DetectorConfig:
    """Rules for red, brown and dark stains on a light (white / light grey) table.

    Four cues combined by OR (a pixel is stain when any rule accepts it):

    * ``red_hsv``: hue 165..10 (wrapping through 0), S >= 90, V >= 40 (ketchup);
    * ``brown_hsv``: hue 5..30, S >= 80, V 35..240 (peanut butter, dark brown sauces);
    * ``warm_lab``: a* >= +10 and b* >= +15 (red and brown are warm and chromatic);
    * ``dark_gray``: gray <= 100 (pepper / oyster sauce; also ketchup).

    Every stain colour is accepted by at least two rules under even light, so one cue
    failing (dim light lowers Lab chroma, bright light lifts gray) does not lose it; a
    light grey-white table (S < 40, gray > 150 even under 35 % dimmer light) is accepted
    by none.  Hue and saturation do not change with a uniform dimming of the light,
    which is why the chromatic cues are HSV.  For other tables or stains calibrate.
    """
    return DetectorConfig(
        rules=(
            ColorRule("hsv", (165, 90, 40), (10, 255, 255), "red_hsv"),
            ColorRule("hsv", (5, 80, 35), (30, 255, 240), "brown_hsv"),
            ColorRule("lab", (0, 138, 143), (255, 255, 255), "warm_lab"),
            ColorRule("gray", (0,), (100,), "dark_gray"),
        ),
        combine="or",
    )


def as_bgr_image(image: object, name: str = "image_bgr") -> np.ndarray:
    """Validate an OpenCV BGR image: ``uint8`` array of shape (H, W, 3), H, W >= 1."""
    if not isinstance(image, np.ndarray):
        raise InvalidTypeError(f"{name} must be a numpy array, got {type(image).__name__}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise InvalidInputError(f"{name} must have shape (H, W, 3) (BGR), got {image.shape}")
    if image.shape[0] < 1 or image.shape[1] < 1:
        raise InvalidInputError(f"{name} must be non-empty, got shape {image.shape}")
    if image.dtype != np.uint8:
        raise InvalidTypeError(f"{name} must have dtype uint8, got {image.dtype}")
    return image


def _check_config(config: object) -> DetectorConfig:
    if config is None:
        return _DEFAULT
    if not isinstance(config, DetectorConfig):
        raise InvalidTypeError(
            f"config must be a DetectorConfig or None, got {type(config).__name__}"
        )
    return config


def _ellipse(size: int) -> np.ndarray:
    import cv2

    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))


def _fill_holes(mask_u8: np.ndarray, max_hole_px: int) -> np.ndarray:
    """Fill holes of at most ``max_hole_px`` pixels: 4-connected background regions that
    do not touch the image border (the complement's connectivity of 8-connected stain)."""
    import cv2

    background = (mask_u8 == 0).view(np.uint8)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(
        background, connectivity=4, ltype=cv2.CV_32S
    )
    fill = stats[:, cv2.CC_STAT_AREA] <= max_hole_px
    fill[0] = False  # label 0: the stain itself
    for edge in (labels[0], labels[-1], labels[:, 0], labels[:, -1]):
        fill[edge] = False  # open to the border: not enclosed
    if fill.any():
        mask_u8[fill[labels]] = 1
    return mask_u8


_CONVERSIONS = {"hsv": "COLOR_BGR2HSV", "lab": "COLOR_BGR2LAB", "gray": "COLOR_BGR2GRAY"}


def _rule_masks(image_bgr: np.ndarray, cfg: DetectorConfig) -> list[np.ndarray]:
    """One (H, W) uint8 0/255 mask per rule (after the pre-blur)."""
    import cv2

    img = image_bgr
    if cfg.blur_px:
        img = cv2.GaussianBlur(img, (cfg.blur_px, cfg.blur_px), 0)
    spaces: dict[str, np.ndarray] = {}
    out = []
    for rule in cfg.rules:
        if rule.space not in spaces:
            spaces[rule.space] = cv2.cvtColor(img, getattr(cv2, _CONVERSIONS[rule.space]))
        out.append(rule._inrange(spaces[rule.space]))
    return out


def rule_votes(image_bgr: np.ndarray, config: DetectorConfig | None = None) -> np.ndarray:
    """(H, W) uint8 number of rules of ``config`` that call each pixel stain (before
    morphology); useful to tune a configuration."""
    masks = _rule_masks(as_bgr_image(image_bgr), _check_config(config))
    votes = np.zeros(masks[0].shape, np.uint8)
    for m in masks:
        votes += m & 1
    return votes


def detect_stain(image_bgr: np.ndarray, config: DetectorConfig | None = None) -> np.ndarray:
    """Stain mask of a camera image.

    Args:
        image_bgr: (H, W, 3) uint8 BGR image (as ``cv2.imread`` returns it).
        config: detector settings; None = :func:`default_detector_config`.

    Returns:
        (H, W) bool mask, True = stain.
    """
    import cv2

    img = as_bgr_image(image_bgr)
    cfg = _check_config(config)
    masks = _rule_masks(img, cfg)
    if cfg.combine == "or" or cfg.min_votes == 1:
        m = masks[0]
        for other in masks[1:]:
            m = cv2.bitwise_or(m, other)
        m = m & 1
    else:
        votes = np.zeros(masks[0].shape, np.uint8)
        for other in masks:
            votes += other & 1
        m = (votes >= cfg.min_votes).view(np.uint8)
    if cfg.open_px > 1:
        m = open_specks(m.view(np.bool_), cfg.open_px).view(np.uint8)
    if cfg.close_px > 1:
        m = close_gaps(m.view(np.bool_), cfg.close_px).view(np.uint8)
    if cfg.max_hole_px > 0:
        m = _fill_holes(m, cfg.max_hole_px)
    out = m.view(np.bool_)
    if cfg.min_area_px > 1:
        n, labels = cv2.connectedComponents(m, connectivity=8, ltype=cv2.CV_32S)
        if n > 1:
            keep = np.bincount(labels[out], minlength=n) >= cfg.min_area_px
            keep[0] = False
            out = keep[labels]
    return out


# ---------------------------------------------------------------------------------------
# Calibration
# ---------------------------------------------------------------------------------------
def _kmeans(points: np.ndarray, k: int, iters: int = 20) -> np.ndarray:
    """Deterministic k-means on (N, 3) colours; returns (N,) labels in [0, k).

    Farthest-point initialisation: the first centre is the colour farthest from the
    median colour, each next one the colour farthest from the centres so far.
    """
    d2 = ((points - np.median(points, axis=0)) ** 2).sum(1)
    centres = [points[int(np.argmax(d2))]]
    for _ in range(1, k):
        d2 = np.min([((points - c) ** 2).sum(1) for c in centres], axis=0)
        centres.append(points[int(np.argmax(d2))])
    c = np.asarray(centres, dtype=np.float64)
    labels = np.full(points.shape[0], -1, np.intp)
    for _ in range(iters):
        new = np.argmin(((points[:, None, :] - c[None, :, :]) ** 2).sum(-1), axis=1)
        if np.array_equal(new, labels):
            break
        labels = new
        for j in range(k):
            if np.any(labels == j):
                c[j] = points[labels == j].mean(0)
    return labels


#: Percentile of the table's colours taken as its range when separating a stain box [%].
_TABLE_PCT = 0.1


def _fit_box(
    pts: np.ndarray,
    percentiles: tuple[float, float],
    margin: float,
    t_lo: np.ndarray,
    t_hi: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel [lo, hi] box of one stain colour cluster that excludes the table.

    The box is the cluster's percentiles widened by ``margin``, except that on a channel
    where the cluster lies wholly beside the table range [t_lo, t_hi] the widening stops
    halfway to it.  If no channel separates the box from the table range, the channel on
    which most of the cluster lies beside the table is clamped at the table's edge.
    """
    lo, hi = np.percentile(pts, percentiles, axis=0)
    lo_w, hi_w = lo - margin, hi + margin
    below, above = hi < t_lo, lo > t_hi
    hi_w = np.where(below, np.minimum(hi_w, (hi + t_lo) / 2), hi_w)
    lo_w = np.where(above, np.maximum(lo_w, (lo + t_hi) / 2), lo_w)
    if not np.any((hi_w < t_lo) | (lo_w > t_hi)):
        frac_below = (pts < t_lo).mean(axis=0)
        frac_above = (pts > t_hi).mean(axis=0)
        c = int(np.argmax(np.maximum(frac_below, frac_above)))
        if frac_above[c] >= frac_below[c]:
            lo_w[c] = t_hi[c] + 1.0
        else:
            hi_w[c] = t_lo[c] - 1.0
    return np.clip(lo_w, 0, 255), np.clip(hi_w, 0, 255)


def _box_rate(px: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Fraction of the (N, 3) colours ``px`` inside the box [lo, hi]."""
    return float(np.mean(np.all((px >= lo) & (px <= hi), axis=1)))


def _relax_box(
    lo: np.ndarray, hi: np.ndarray, table_px: np.ndarray, max_table_rate: float
) -> tuple[np.ndarray, np.ndarray]:
    """Open each bound to the channel's extreme (0 or 255) unless that lets more than
    ``max_table_rate`` of the table's colours in.  Lightness first: shading changes L
    across the table far more than a* and b*, so a box that needs no L bound is the one
    that still fits a stain lying in a darker or brighter part of the image."""
    lo, hi = lo.copy(), hi.copy()
    for c in range(lo.size):
        for bound, extreme in ((lo, 0.0), (hi, 255.0)):
            keep = bound[c]
            bound[c] = extreme
            if _box_rate(table_px, lo, hi) > max_table_rate:
                bound[c] = keep
    return lo, hi


def calibrate_detector(
    clean_bgr: np.ndarray,
    stained_bgr: np.ndarray,
    *,
    diff_threshold: float = 25.0,
    max_rules: int = 3,
    percentiles: tuple[float, float] = (0.5, 99.5),
    margin: float = 6.0,
    min_cluster_fraction: float = 0.03,
    max_table_rate: float = 1e-4,
    base: DetectorConfig | None = None,
) -> DetectorConfig:
    """Fit Lab colour rules from a photo of the clean table and one of the stained table.

    Both photos must be taken from the same pose under the same light.  Steps:

    1. Stain pixels: Lab colour difference to the clean table (after a 5 px blur) above
       ``diff_threshold`` and not brighter than the table (+ ``diff_threshold / 2`` in
       L), so specular highlights are not learnt as stain; eroded by 2 px to keep
       mixed edge pixels out.  Table pixels: difference below ``diff_threshold / 2``.
    2. The stain pixels' Lab colours are split into at most ``max_rules`` clusters
       (deterministic k-means; clusters under ``min_cluster_fraction`` of the stain are
       dropped) so that e.g. red, brown and dark stains get one box each.
    3. Each cluster's box: per channel the ``percentiles`` of its pixels widened by
       ``margin``; on a channel where the cluster lies wholly on one side of the table's
       colour range (its 0.1 .. 99.9 percentiles) the widening stops halfway to the
       table.  If no channel separates the box from the table, the channel on which the
       largest share of the cluster lies beside the table is clamped at the table's edge.
    4. Every bound that is not needed is opened to the channel's extreme: a bound stays
       only if opening it would let more than ``max_table_rate`` of the clean photo's
       pixels into the box.  Lightness is opened first, so the rules carry over to
       stains in darker or brighter parts of the image.

    Returns:
        ``base`` (default: :func:`default_detector_config`'s morphology) with the fitted
        Lab rules combined by OR.  ``meta`` records the pixel counts used.

    Raises:
        InvalidInputError: the images differ in shape or no stain / table pixels are found.
    """
    import cv2

    clean = as_bgr_image(clean_bgr, "clean_bgr")
    stained = as_bgr_image(stained_bgr, "stained_bgr")
    if clean.shape != stained.shape:
        raise InvalidInputError(
            f"clean_bgr {clean.shape} and stained_bgr {stained.shape} must have the same shape"
        )
    thr = in_range(diff_threshold, "diff_threshold", 1.0, 255.0)
    if isinstance(max_rules, bool) or not isinstance(max_rules, (int, np.integer)):
        raise InvalidTypeError(f"max_rules must be an integer, got {type(max_rules).__name__}")
    if max_rules < 1:
        raise InvalidInputError(f"max_rules must be >= 1, got {max_rules}")
    if (
        isinstance(percentiles, (str, bytes))
        or not isinstance(percentiles, Sequence | np.ndarray)
        or len(percentiles) != 2
    ):
        raise InvalidInputError(f"percentiles must be two numbers (lo, hi), got {percentiles!r}")
    p_lo, p_hi = (in_range(p, "percentiles", 0.0, 100.0) for p in percentiles)
    if p_lo >= p_hi:
        raise InvalidInputError(f"percentiles must be (lo, hi) with lo < hi, got {percentiles}")
    margin = in_range(margin, "margin", 0.0, 255.0)
    frac = in_range(min_cluster_fraction, "min_cluster_fraction", 0.0, 1.0)
    max_table_rate = in_range(max_table_rate, "max_table_rate", 0.0, 1.0)
    base = default_detector_config() if base is None else _check_config(base)

    lab_c = cv2.cvtColor(cv2.GaussianBlur(clean, (5, 5), 0), cv2.COLOR_BGR2LAB).astype(np.float32)
    lab_sb = cv2.cvtColor(cv2.GaussianBlur(stained, (5, 5), 0), cv2.COLOR_BGR2LAB)
    lab_s = lab_sb.astype(np.float32)
    diff = np.linalg.norm(lab_s - lab_c, axis=2)
    not_brighter = lab_s[..., 0] <= lab_c[..., 0] + thr / 2
    cand = ((diff > thr) & not_brighter).astype(np.uint8)
    cand = cv2.erode(cand, _ellipse(5)).astype(bool)
    table = cv2.erode((diff < thr / 2).astype(np.uint8), _ellipse(5)).astype(bool)
    if cand.sum() < 20:
        raise InvalidInputError(
            f"no stain found: fewer than 20 pixels differ from the clean table by more than "
            f"diff_threshold = {thr} (Lab units); are the two images of the same scene?"
        )
    if table.sum() < 20:
        raise InvalidInputError("no table pixel left: the stained image differs everywhere")

    # the colours the detector will see: blurred like detect_stain blurs
    k = base.blur_px
    lab_det = cv2.cvtColor(
        cv2.GaussianBlur(stained, (k, k), 0) if k else stained, cv2.COLOR_BGR2LAB
    )
    stain_px = lab_det[cand].astype(np.float64)
    table_px = lab_det[table].astype(np.float64)
    # the clean photo's every pixel, as the detector sees it, to bound false positives
    clean_det = cv2.GaussianBlur(clean, (k, k), 0) if k else clean
    clean_px = cv2.cvtColor(clean_det, cv2.COLOR_BGR2LAB).reshape(-1, 3)[::3].astype(np.float64)
    t_lo, t_hi = np.percentile(table_px, [_TABLE_PCT, 100.0 - _TABLE_PCT], axis=0)

    n_clusters = int(min(max_rules, max(1, stain_px.shape[0] // 50)))
    labels = _kmeans(stain_px, n_clusters)
    rules = []
    for j in range(n_clusters):
        pts = stain_px[labels == j]
        if pts.shape[0] < max(20, frac * stain_px.shape[0]):
            continue
        lo, hi = _fit_box(pts, (p_lo, p_hi), margin, t_lo, t_hi)
        lo, hi = _relax_box(lo, hi, clean_px, max_table_rate)
        rules.append(
            ColorRule(
                "lab",
                tuple(float(round(v, 2)) for v in lo),
                tuple(float(round(v, 2)) for v in hi),
                f"calibrated_{j}",
            )
        )
    if not rules:
        raise InvalidInputError("no stain colour cluster is large enough to fit a rule")
    return DetectorConfig(
        tuple(rules),
        combine="or",
        min_votes=1,
        blur_px=base.blur_px,
        open_px=base.open_px,
        close_px=base.close_px,
        max_hole_px=base.max_hole_px,
        min_area_px=base.min_area_px,
        meta={"stain_pixels": int(cand.sum()), "table_pixels": int(table.sum())},
    )


# ---------------------------------------------------------------------------------------
# Scores and layout
# ---------------------------------------------------------------------------------------
def cleaning_score(before: np.ndarray, after: np.ndarray) -> float:
    """The paper's Cleaning Score ``CS = (1 - N_after / N_before) x 100`` [%].

    ``N`` counts stain pixels.  Negative when the stain grew (smearing).

    Raises:
        InvalidInputError: ``before`` holds no stain pixel or the shapes differ.
    """
    b = as_mask(before, "before", allow_empty=False)
    a = as_mask(after, "after")
    if a.shape != b.shape:
        raise InvalidInputError(f"after shape {a.shape} must equal before shape {b.shape}")
    return float((1.0 - np.count_nonzero(a) / np.count_nonzero(b)) * 100.0)


def solid_cleaning_score(after: np.ndarray, *, min_area: int = 1, close_px: int = 0) -> float:
    """CS for solid pieces, which a sponge gathers but cannot remove: 100 if the final
    mask is exactly one 8-connected region (of at least ``min_area`` px), counted after
    a closing with an elliptic kernel of ``close_px`` px (0: none; the detector's is
    :attr:`DetectorConfig.close_px`), else 0."""
    m = close_gaps(as_mask(after, "after"), close_px, name="close_px")
    return 100.0 if _components(m, min_area=min_area) == 1 else 0.0


def classify_layout(mask: np.ndarray, *, min_area: int = 1) -> Literal["simple", "complex"]:
    """The paper's layout class: ``"simple"`` if the stain is one 8-connected region (of
    at least ``min_area`` px) covering less than 20 % of the image, else ``"complex"``.

    Raises:
        InvalidInputError: the mask holds no stain (neither class applies).
    """
    m = as_mask(mask, allow_empty=False)
    k = _components(m, min_area=min_area)
    fraction = np.count_nonzero(m) / m.size
    return "simple" if k == 1 and fraction < SIMPLE_AREA_FRACTION else "complex"


_DEFAULT = default_detector_config()
