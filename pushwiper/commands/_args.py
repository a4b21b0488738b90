"""argparse value types with bounds: every size, count, time and seed flag is checked
before any work starts, and a bad value is an ordinary usage error (exit status 2).

Each factory returns a callable for ``add_argument(type=...)``; argparse turns its
``ArgumentTypeError`` into ``pushwiper CMD: error: argument --flag: ...``.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

#: Largest seed the CLI takes (numpy's legacy seeding and most C RNGs take 32 bits).
MAX_SEED = 2**32 - 1


def int_in(lo: int, hi: int) -> Callable[[str], int]:
    """An integer in the closed interval [lo, hi]."""

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be in [{lo}, {hi}], got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def float_in(lo: float, hi: float, *, open_lo: bool = False) -> Callable[[str], float]:
    """A finite float in [lo, hi] (or (lo, hi] with ``open_lo``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        low_ok = value > lo if open_lo else value >= lo
        if not math.isfinite(value) or not low_ok or value > hi:
            bracket = "(" if open_lo else "["
            raise argparse.ArgumentTypeError(
                f"must be a finite number in {bracket}{lo}, {hi}], got {text}"
            )
        return value

    parse.__name__ = "number"
    return parse


#: ``--seed``: 0 .. 2**32 - 1.
seed = int_in(0, MAX_SEED)
seed.__name__ = "seed"


def stop_map(text: str) -> tuple[int, int] | None:
    """``--q_th_shape``: "H,W" (the map the stop rule counts on) or "full" (None)."""
    from pushwiper._validate import MAX_SHAPE_PX, MAX_SIDE_PX

    if text.strip().lower() == "full":
        return None
    try:
        h, w = (int(v, 10) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected H,W or 'full', got {text!r}") from None
    if not (1 <= h <= MAX_SIDE_PX and 1 <= w <= MAX_SIDE_PX and h * w <= MAX_SHAPE_PX):
        raise argparse.ArgumentTypeError(
            f"H and W must be in [1, {MAX_SIDE_PX}], H x W at most {MAX_SHAPE_PX}, got {text!r}"
        )
    return h, w


stop_map.__name__ = "H,W or full"


def add_stop_map_argument(parser: argparse.ArgumentParser) -> None:
    """``--q_th_shape H,W|full`` (default 96,96): where the stop rule counts."""
    parser.add_argument(
        "--q_th_shape",
        type=stop_map,
        default=(96, 96),
        help="H,W of the map the stop rule (< 100 px) counts on, or 'full' for the "
        "full-resolution mask (default 96,96: the policy's map; the teacher and "
        "policy_proxy simulate the same rule)",
    )
