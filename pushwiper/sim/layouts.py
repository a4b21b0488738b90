"""Seeded stain layouts: the paper's "simple" and "complex" cases, solids, user masks.

* ``simple``: exactly one 8-connected region covering < 20 % of the image (a digit or
  letter drawn with an OpenCV font, a blob, or a thick stroke);
* ``complex``: two or more regions, or >= 20 % of the image (scattered digits,
  splatters, smears);
* ``solid``: five disks (solid residue pieces), pairwise apart;
* a user mask: a bool array or a PNG path (e.g. a real camera mask, resized to the
  image shape with nearest-neighbour sampling).

Every generator checks its output against the rule by construction and redraws until it
holds.  Generated stains keep a clean border (default: one sponge width, 0.07 m, of the
default 0.50 x 0.40 m work area) so the sponge can be lowered on clean table behind any
stain from every side, as on the paper's table.  Sizes are in pixels of the (H, W) mask.
"""

from __future__ import annotations

import string
from pathlib import Path

import numpy as np

from pushwiper import paper
from pushwiper._validate import as_mask
from pushwiper.errors import InvalidInputError, InvalidTypeError, UnknownNameError

#: Layout kinds the generators know.
LAYOUT_KINDS = ("simple", "complex", "solid")
#: Simple layouts cover less than this fraction of the image (paper: 20 %).
SIMPLE_MAX_FRACTION = paper.SIMPLE_AREA_FRACTION
#: Glyphs that an OpenCV Hershey font draws as one connected stroke.
CONNECTED_GLYPHS = "0123456789" + "".join(c for c in string.ascii_uppercase if c not in "IJ")
_MAX_TRIES = 200


def _components(mask: np.ndarray) -> int:
    import cv2

    return int(cv2.connectedComponents(mask.view(np.uint8), connectivity=8)[0]) - 1


def classify(mask: np.ndarray) -> str:
    """``"simple"`` (one 8-connected region, < 20 % of the image) or ``"complex"``: the
    paper's class, :func:`pushwiper.mask.classify_layout` (every pixel counts)."""
    from pushwiper.mask import classify_layout

    return classify_layout(mask)


def _glyph(canvas: np.ndarray, rng: np.random.Generator, height_px: float, centre: tuple) -> None:
    import cv2

    ch = str(rng.choice(list(CONNECTED_GLYPHS)))
    font = cv2.FONT_HERSHEY_SIMPLEX
    scale = height_px / 22.0  # Hershey simplex cap height is ~22 px at scale 1
    thick = max(3, round(height_px * rng.uniform(0.12, 0.2)))
    (w, h), _ = cv2.getTextSize(ch, font, scale, thick)
    org = (int(centre[0] - w / 2), int(centre[1] + h / 2))
    glyph = np.zeros_like(canvas)
    cv2.putText(glyph, ch, org, font, scale, 255, thick, cv2.LINE_8)
    angle = rng.uniform(-30, 30)
    rot = cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])), angle, 1.0)
    glyph = cv2.warpAffine(glyph, rot, canvas.shape[::-1], flags=cv2.INTER_NEAREST)
    canvas |= glyph


def _blob(canvas: np.ndarray, rng: np.random.Generator, radius_px: float, centre: tuple) -> None:
    """A smooth star-convex blob (random low-order Fourier radius)."""
    import cv2

    t = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    r = np.ones_like(t)
    for k in range(2, 5):
        r += rng.uniform(-0.25, 0.25) / k * np.cos(k * t + rng.uniform(0, 2 * np.pi))
    pts = np.column_stack(
        (centre[0] + radius_px * r * np.cos(t), centre[1] + radius_px * r * np.sin(t))
    )
    cv2.fillPoly(canvas, [np.round(pts).astype(np.int32)], 255)


def _stroke(
    canvas: np.ndarray, rng: np.random.Generator, length_px: float, centre: tuple, thick: int
) -> None:
    """A thick smooth curve (a squeezed line of sauce)."""
    import cv2

    heading = rng.uniform(0, 2 * np.pi)
    curv = rng.uniform(-2.0, 2.0) / length_px
    s = np.linspace(-length_px / 2, length_px / 2, 40)
    ang = heading + curv * s
    x = centre[0] + np.cumsum(np.cos(ang)) * (s[1] - s[0])
    y = centre[1] + np.cumsum(np.sin(ang)) * (s[1] - s[0])
    x += centre[0] - x.mean()
    y += centre[1] - y.mean()
    cv2.polylines(canvas, [np.round(np.column_stack((x, y))).astype(np.int32)], False, 255, thick)


def default_border_px(shape: tuple[int, int]) -> tuple[int, int]:
    """One sponge width (0.07 m) of the default work area (0.50 x 0.40 m) in (rows, cols) px."""
    from pushwiper.frames import DEFAULT_WORK_AREA_M
    from pushwiper.stroke import SPONGE

    h, w = shape
    return (
        int(np.ceil(SPONGE.width_m / (DEFAULT_WORK_AREA_M[1] / h) - 1e-9)),
        int(np.ceil(SPONGE.width_m / (DEFAULT_WORK_AREA_M[0] / w) - 1e-9)),
    )


def _centre(
    rng: np.random.Generator, shape: tuple[int, int], margin: float, border: tuple[int, int]
) -> tuple[float, float]:
    h, w = shape
    by, bx = border
    mx = min(margin + bx, w / 2 - 1)
    my = min(margin + by, h / 2 - 1)
    return (rng.uniform(mx, w - mx), rng.uniform(my, h - my))


def _inside_border(m: np.ndarray, border: tuple[int, int]) -> bool:
    by, bx = border
    if by == 0 and bx == 0:
        return True
    inner = np.zeros_like(m)
    inner[by : m.shape[0] - by, bx : m.shape[1] - bx] = True
    return not np.any(m & ~inner)


def _simple_once(
    rng: np.random.Generator, shape: tuple[int, int], border: tuple[int, int]
) -> np.ndarray:
    h, _ = shape
    canvas = np.zeros(shape, np.uint8)
    kind = rng.choice(["glyph", "glyph", "blob", "stroke"])
    if kind == "glyph":
        size = rng.uniform(0.3, 0.5) * h
        _glyph(canvas, rng, size, _centre(rng, shape, 0.4 * size + 20, border))
    elif kind == "blob":
        rad = rng.uniform(0.08, 0.16) * h
        _blob(canvas, rng, rad, _centre(rng, shape, 1.4 * rad + 20, border))
    else:
        length = rng.uniform(0.4, 0.8) * h
        _stroke(
            canvas,
            rng,
            length,
            _centre(rng, shape, 0.5 * length + 20, border),
            int(rng.integers(14, 30)),
        )
    return canvas > 0


def _complex_once(
    rng: np.random.Generator, shape: tuple[int, int], border: tuple[int, int]
) -> np.ndarray:
    h, _ = shape
    canvas = np.zeros(shape, np.uint8)
    kind = rng.choice(["digits", "splatter", "smears", "mixed"])
    if kind in ("digits", "mixed"):
        for _ in range(int(rng.integers(2, 5))):
            size = rng.uniform(0.18, 0.32) * h
            _glyph(canvas, rng, size, _centre(rng, shape, 0.4 * size + 20, border))
    if kind in ("splatter", "mixed"):
        c = _centre(rng, shape, 0.25 * h, border)
        _blob(canvas, rng, rng.uniform(0.05, 0.1) * h, c)
        for _ in range(int(rng.integers(6, 16))):
            d = rng.uniform(0.12, 0.35) * h
            a = rng.uniform(0, 2 * np.pi)
            by, bx = border
            p = (
                float(np.clip(c[0] + d * np.cos(a), 20 + bx, shape[1] - 20 - bx)),
                float(np.clip(c[1] + d * np.sin(a), 20 + by, shape[0] - 20 - by)),
            )
            _blob(canvas, rng, rng.uniform(0.012, 0.035) * h, p)
    if kind == "smears":
        for _ in range(int(rng.integers(2, 5))):
            length = rng.uniform(0.3, 0.6) * h
            _stroke(
                canvas,
                rng,
                length,
                _centre(rng, shape, 0.5 * length + 20, border),
                int(rng.integers(12, 28)),
            )
    return canvas > 0


def _solid_once(
    rng: np.random.Generator,
    shape: tuple[int, int],
    n: int,
    radius_px: float,
    border: tuple[int, int],
) -> np.ndarray:
    import cv2

    canvas = np.zeros(shape, np.uint8)
    centres: list[tuple[float, float]] = []
    for _ in range(_MAX_TRIES):
        c = _centre(rng, shape, radius_px + 10, border)
        if all(np.hypot(c[0] - q[0], c[1] - q[1]) > 3.0 * radius_px for q in centres):
            centres.append(c)
            if len(centres) == n:
                break
    for c in centres:
        cv2.circle(canvas, (round(c[0]), round(c[1])), round(radius_px), 255, -1)
    return canvas > 0


def make_layout(
    kind: str,
    *,
    seed: int | np.random.Generator | None = None,
    shape: tuple[int, int] = (480, 640),
    solid_disks: int = 5,
    solid_radius_px: float = 15.0,
    border_px: int | tuple[int, int] | None = None,
) -> np.ndarray:
    """A seeded stain mask (bool (H, W), True = stain) of the given kind.

    Args:
        kind: ``"simple"``, ``"complex"`` or ``"solid"``.
        seed: int seed or a numpy Generator (the same seed gives the same mask).
        shape: (H, W) [px].
        solid_disks, solid_radius_px: the solid layout's disk count and radius [px].
        border_px: clean border (rows, cols) [px] no stain pixel may enter (an int for
            both); default :func:`default_border_px` (one sponge width).
    """
    if kind not in LAYOUT_KINDS:
        raise UnknownNameError(f"unknown layout kind {kind!r}; known: {', '.join(LAYOUT_KINDS)}")
    if border_px is None:
        border = default_border_px(shape)
    elif isinstance(border_px, (int, np.integer)) and not isinstance(border_px, bool):
        border = (int(border_px), int(border_px))
    elif isinstance(border_px, tuple) and len(border_px) == 2:
        border = (int(border_px[0]), int(border_px[1]))
    else:
        raise InvalidTypeError(f"border_px must be an int or (rows, cols), got {border_px!r}")
    if min(border) < 0 or 2 * border[0] >= 0.8 * shape[0] or 2 * border[1] >= 0.8 * shape[1]:
        raise InvalidInputError(f"border_px {border} must be >= 0 and leave room in {shape}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    for _ in range(_MAX_TRIES):
        if kind == "simple":
            m = _simple_once(rng, shape, border)
            ok = m.mean() >= 0.01 and m.mean() < SIMPLE_MAX_FRACTION and _components(m) == 1
            if ok and _inside_border(m, border):
                return m
        elif kind == "complex":
            m = _complex_once(rng, shape, border)
            frac = m.mean()
            ok = 0.02 <= frac <= 0.45 and (_components(m) >= 2 or frac >= SIMPLE_MAX_FRACTION)
            if ok and _inside_border(m, border):
                return m
        else:
            m = _solid_once(rng, shape, solid_disks, solid_radius_px, border)
            if _components(m) == solid_disks and _inside_border(m, border):
                return m
    raise RuntimeError(f"could not draw a {kind} layout in {_MAX_TRIES} tries")  # pragma: no cover


def read_mask_png(path: str | Path) -> np.ndarray:
    """Read a mask PNG at its own size.  A two-level image, 0 and one other value (a 0/1,
    0/255 or 16-bit 0/1000 mask), is stain where it is not 0; any other image is stain
    where it is brighter than half its bit depth (127 of 255, 32767 of 65535), so
    compression noise, a grey background or a faint label stays clean and an
    anti-aliased edge counts where it is more than half lit.  A colour image is read as
    its grey level (its alpha channel ignored).

    Raises:
        InvalidInputError: the file does not exist or is not a readable image.
    """
    import cv2

    p = Path(path)
    if not p.is_file():
        raise InvalidInputError(f"mask PNG {p} does not exist")
    img = cv2.imread(str(p), cv2.IMREAD_ANYDEPTH | cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InvalidInputError(f"{p} is not a readable image")
    hi = int(img.max())
    if int(img.min()) == 0 and hi > 0 and not np.count_nonzero((img != 0) & (img != hi)):
        return img > 0  # two levels: the mask a program wrote
    return img > (32767 if img.dtype == np.uint16 else 127)


def load_mask_png(path: str | Path, shape: tuple[int, int] = (480, 640)) -> np.ndarray:
    """:func:`read_mask_png`, resized to ``shape`` (nearest neighbour)."""
    import cv2

    m = read_mask_png(path)
    if m.shape != tuple(shape):
        m = cv2.resize(m.view(np.uint8), (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
        m = m.astype(bool)
    return m


def resolve_layout(
    layout: object, rng: np.random.Generator, shape: tuple[int, int], **kwargs: float
) -> np.ndarray:
    """A layout spec (kind name, bool mask, or PNG path) -> bool mask of ``shape``."""
    if isinstance(layout, str) and layout in LAYOUT_KINDS:
        return make_layout(layout, seed=rng, shape=shape, **kwargs)
    if isinstance(layout, (str, Path)):
        if (
            isinstance(layout, str)
            and not layout.lower().endswith(".png")
            and not Path(layout).exists()
        ):
            raise UnknownNameError(
                f"unknown layout {layout!r}; give one of {', '.join(LAYOUT_KINDS)}, a bool mask "
                "or a PNG path"
            )
        return load_mask_png(layout, shape)
    if isinstance(layout, np.ndarray):
        m = as_mask(layout, "layout", allow_empty=False)
        if m.shape != tuple(shape):
            raise InvalidInputError(f"layout mask must have shape {tuple(shape)}, got {m.shape}")
        return m.copy()
    raise InvalidTypeError(
        f"layout must be a kind name, a bool mask or a PNG path, got {type(layout).__name__}"
    )
