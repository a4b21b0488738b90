"""Statistics of evaluation results: mean +- std per table cell, with timings.

Re-exported by :mod:`pushwiper.evaluation`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pushwiper.eval_cases import (
    CVS_MATERIALS,
    LAYOUTS,
    MAIN_METHODS,
    TRAINING_MATERIALS,
    UNSEEN_MATERIALS,
)


def sample_std(a: np.ndarray) -> float:
    """The sample standard deviation (divisor n - 1), as the paper's tables give it (its
    pooled cells rebuild from its per-layout cells only with n - 1); 0.0 for one value."""
    return float(a.std(ddof=1)) if a.size > 1 else 0.0


def _stats(values: Sequence[float]) -> dict:
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(a.mean()), "std": sample_std(a), "n": int(a.size)}


def summarise(results: Sequence[dict]) -> dict:
    """Mean +- std (the sample std over trials, :func:`sample_std`) per table cell, with
    timings."""
    out: dict = {}
    main = [r for r in results if r["table"] == "main"]
    if main:
        cells: dict = {}
        for method in MAIN_METHODS:
            for material in (*TRAINING_MATERIALS, "overall"):
                for layout in (*LAYOUTS, "avg"):
                    if material == "overall" and layout != "avg":
                        continue
                    sel = [
                        r["episodes"][method]
                        for r in main
                        if method in r["episodes"]
                        and (material == "overall" or r["material"] == material)
                        and (layout == "avg" or r["layout"] == layout)
                    ]
                    if not sel:
                        continue
                    cells[f"{method}/{material}/{layout}"] = {
                        "cs": _stats([e["cs"] for e in sel]),
                        "cs_130": _stats([e.get("cs_at_horizon") for e in sel]),
                        "time_s": _stats([e["time_s"] for e in sel]),
                        "strokes": _stats([e["strokes"] for e in sel]),
                        "wall_s": _stats([e["wall_s"] for e in sel]),
                        "completed": float(np.mean([e["completed"] for e in sel])),
                    }
        out["main"] = cells
    unseen = [r for r in results if r["table"] == "unseen"]
    if unseen:
        cells = {}
        for material in (*UNSEEN_MATERIALS, "cvs"):
            mats = CVS_MATERIALS if material == "cvs" else (material,)
            sel = [r["episodes"]["push_wiper"] for r in unseen if r["material"] in mats]
            if sel:
                cells[material] = {
                    "cs": _stats([e["cs"] for e in sel]),
                    "time_s": _stats([e["time_s"] for e in sel]),
                    "strokes": _stats([e["strokes"] for e in sel]),
                    "wall_s": _stats([e["wall_s"] for e in sel]),
                }
        out["unseen"] = cells
    post = [r for r in results if r["table"] == "post"]
    if post:
        cells = {}
        for material in (*TRAINING_MATERIALS, "avg"):
            sel = [
                r["episodes"]["push_wiper"]
                for r in post
                if material == "avg" or r["material"] == material
            ]
            if sel:
                cells[material] = {
                    "before": _stats([e["cs"] for e in sel]),
                    "after": _stats([e["cs_post"] for e in sel]),
                    "time_s": _stats([e["time_s"] for e in sel]),
                    "time_post_s": _stats([e["time_post_s"] for e in sel]),
                }
        out["post"] = cells
    return out


__all__ = ["summarise"]
