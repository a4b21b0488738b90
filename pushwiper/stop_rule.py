"""The paper's stop rule for the gathering phase, with the resolution it is counted at.

"Planning terminates once the detected stain area drops below 100 pixels" (paper,
Sec. IV-B).  The paper's own numbers fix the resolution: its Push-Wiper CS of 86-94 with
fewer than 100 px left means the stain covered only about 700-1,700 px at the start
(``100 / (1 - CS/100)``), far fewer than a 480 x 640 camera mask of the same stains
holds.  The count is therefore taken on a low-resolution map; the most likely one is the
policy's own 96 x 96 observation map, and that is the default (:data:`Q_TH_SHAPE`).
``None`` counts on the full-resolution mask.  The proxy's layouts cover a median ~410 px
of that map, fewer than the paper's implied sizes (~1,600 of a 192 x 192 map), so the
rule fires early; ``pushwiper eval --q_th_shape H,W|full`` (``EvalConfig.q_th_shape``)
gives every table under another count (docs/evaluation.md).

The map is made the way the policy makes its observation (area average, a cell is stain
when more than half of it is): :func:`pushwiper.maskops.resize_mask`.

Solid residue is the exception.  A sponge gathers solid pieces but cannot shrink them,
so their area never drops and the area rule cannot tell a pile from scattered pieces:
the paper's five disks cover 100-108 px of the 96 x 96 map (measured on 40 seeded
layouts), so a push that moves one disk across a cell boundary can end the gathering
with five pieces apart.  For them the gathering is done when the pieces form one region,
the paper's own success rule for solids (Sec. IV-E: "if the final number of connected
regions is one, the CS is set to 100"): :func:`gathered`, used by
:func:`pushwiper.runner.clean` through ``stop_regions``.  Regions are counted as the
detector sees them, after its closing (:data:`SOLID_CLOSE_PX`, the 7-px kernel of
:class:`pushwiper.mask.DetectorConfig`).  Each proxy piece collides with its
circumcircle plus a pixel, so that pieces never overlap, and two pieces pressed together
keep a gap in the raw mask (nearest pixels 2-5 px apart) that neither a camera nor the
detector would resolve; counted raw, five disks pushed into one cluster stayed five.
"""

from __future__ import annotations

import numpy as np

from pushwiper import paper
from pushwiper._validate import MAX_SHAPE_PX, as_mask, count, hw_shape
from pushwiper.errors import InvalidTypeError
from pushwiper.maskops import _resize, close_gaps

#: Stop gathering when fewer stain pixels remain (:data:`pushwiper.paper.Q_TH_PX`: 100).
Q_TH_PX = paper.Q_TH_PX
#: (H, W) of the map the stop rule counts on: the policy's observation map.
Q_TH_SHAPE: tuple[int, int] = (96, 96)
#: Kernel [px] of the closing before the solid rule counts regions: the detector's
#: (:attr:`pushwiper.mask.DetectorConfig.close_px`).
SOLID_CLOSE_PX = 7


def stop_pixels(mask: np.ndarray, shape: tuple[int, int] | None = Q_TH_SHAPE) -> int:
    """Stain pixels of ``mask`` (bool (H, W)) counted at ``shape`` (H, W); None: at full
    resolution (:func:`pushwiper.maskops.resize_mask`'s rule, threshold 0.5)."""
    m = as_mask(mask)
    shape = check_shape(shape, "shape")
    return int(np.count_nonzero(m if shape is None else _resize(m, shape)))


def gathered(
    mask: np.ndarray, max_regions: int = 1, *, min_area: int = 1, close_px: int = SOLID_CLOSE_PX
) -> bool:
    """True when the stain of ``mask`` (bool (H, W)) forms at most ``max_regions``
    8-connected regions of at least ``min_area`` px (full resolution), and at least one,
    counted after a closing with an elliptic kernel of ``close_px`` px (default the
    detector's; 0: the mask as it is): the stop rule for pieces a sponge cannot shrink
    (solids)."""
    from pushwiper.objective import _components

    max_regions = count(max_regions, "max_regions", 1, MAX_SHAPE_PX)
    min_area = count(min_area, "min_area", 1, MAX_SHAPE_PX)
    m = close_gaps(as_mask(mask), close_px, name="close_px")
    k = _components(m, min_area=min_area)
    return 1 <= k <= max_regions


def solid_score(before: np.ndarray, after: np.ndarray) -> float:
    """CS of solid pieces, as :func:`pushwiper.runner.clean`'s ``score`` callback: 100 if
    ``after`` (bool (H, W)) is one region as the detector counts them (its closing and
    its minimum area, :class:`pushwiper.mask.DetectorConfig`), else 0 (paper Sec. IV-E).
    ``before`` is not used: pieces keep their area."""
    from pushwiper.mask import DetectorConfig, solid_cleaning_score

    return solid_cleaning_score(
        after, min_area=DetectorConfig.min_area_px, close_px=DetectorConfig.close_px
    )


def clean_kwargs(rigid: bool) -> dict:
    """The stop rule and CS of :func:`pushwiper.runner.clean` for a stain that a sponge
    can shrink (``rigid=False``: ``{}``, the area rule and the paper's CS) or for rigid
    pieces (a material's ``rigid``): the area rule off, the gathering done once they
    form one region, and :func:`solid_score`."""
    if not isinstance(rigid, bool | np.bool_):
        raise InvalidTypeError(f"rigid must be a bool, got {type(rigid).__name__}")
    if not rigid:
        return {}
    return {"q_th_px": 0, "stop_regions": 1, "score": solid_score}


def describe(shape: tuple[int, int] | None) -> str:
    """Where a stop-rule count of resolution ``shape`` is taken, in words for reports."""
    return "the full-resolution mask" if shape is None else f"the {shape[0]} x {shape[1]} map"


def check_shape(shape: object, name: str = "q_th_shape") -> tuple[int, int] | None:
    """Validate a stop-rule resolution: None or two integers >= 1 (H, W)."""
    return hw_shape(shape, name, allow_none=True)
