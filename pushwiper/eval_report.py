"""Reporting evaluation results: Markdown and CSV tables beside the paper's numbers, plots.

:func:`markdown_tables`, :func:`csv_tables` and :func:`trials_csv` (text), and
:func:`plot_cs_curves` and :func:`plot_mask_strip` (PNG, written atomically; matplotlib
and OpenCV are imported inside them).  Re-exported by :mod:`pushwiper.evaluation`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pushwiper.eval_cases import MAIN_METHODS, METHOD_LABELS, TRAINING_MATERIALS, EvalConfig
from pushwiper.paper import PAPER, RUNTIME_S
from pushwiper.stop_rule import SOLID_CLOSE_PX, describe


def _fmt(s: dict | None) -> str:
    """``mean ± std`` of a cell; one trial has no spread, so it prints ``mean (n=1)``."""
    if not s or s.get("mean") is None:
        return "-"
    if s.get("n") == 1:
        return f"{s['mean']:.2f} (n=1)"
    return f"{s['mean']:.2f} ± {s['std']:.2f}"


def _fmt_paper(p: tuple[float, float] | None) -> str:
    return "-" if p is None else f"{p[0]:.2f} ± {p[1]:.2f}"


def _checkpoint_note(config: EvalConfig) -> str:
    """' (checkpoint `PATH`, K samples)' for a run on another checkpoint or sample count."""
    parts = []
    if config.checkpoint is not None:
        parts.append(f"checkpoint `{config.checkpoint}`")
    if config.num_samples is not None:
        parts.append(f"{config.num_samples} samples per plan")
    if config.width is not None:
        parts.append(f"a beam of {config.width}")
    if config.proxy_material is not None:
        parts.append(f"its proxy rebuilt as {config.proxy_material} for every paste")
    return f" ({', '.join(parts)})" if parts else ""


def markdown_tables(summary: dict, config: EvalConfig, curved: dict | None = None) -> str:
    """Markdown: the proxy's tables with the paper's real-robot numbers beside them."""
    lines = [
        "# pushwiper eval: the paper's tables in the proxy",
        "",
        f"Proxy results (this run: seed {config.seed}, {config.trials} "
        f"trial{'s' if config.trials != 1 else ''} per cell, "
        f"Push-Wiper = `{config.push_wiper}`{_checkpoint_note(config)}, PO = `{config.po}`, "
        f"stop rule < {config.q_th_px} "
        f"px on {describe(config.q_th_shape)}). Rows marked *paper* are the "
        "paper's real-robot UR7e numbers, printed for comparison only; the proxy was "
        "calibrated against the paper's FC row alone.",
        "",
    ]
    if "main" in summary:
        cells = summary["main"]
        lines += [
            "## Table I: CS of three methods (mean ± std over trials)",
            "",
            "| Method | Ketchup simple | Ketchup complex | Ketchup avg | PB simple | PB complex | PB avg | Overall |",
            "|---|---|---|---|---|---|---|---|",
        ]
        keys = [
            ("ketchup", "simple"),
            ("ketchup", "complex"),
            ("ketchup", "avg"),
            ("peanut_butter", "simple"),
            ("peanut_butter", "complex"),
            ("peanut_butter", "avg"),
            ("overall", "avg"),
        ]
        for method in MAIN_METHODS:
            row = [_fmt(cells.get(f"{method}/{m}/{lay}", {}).get("cs")) for m, lay in keys]
            lines.append(f"| {METHOD_LABELS[method]} (proxy) | " + " | ".join(row) + " |")
            prow = [_fmt_paper(PAPER["main"].get((method, m, lay))) for m, lay in keys]
            lines.append(
                f"| {METHOD_LABELS[method]} (*paper, real robot*) | " + " | ".join(prow) + " |"
            )
        lines += [
            "",
            f"### CS at {RUNTIME_S:.0f} simulated seconds (every method, the same clock)",
            "",
            f"The paper's mean Push-Wiper run time is {RUNTIME_S:.0f} s. Each method's CS at "
            f"its last stopping point within {RUNTIME_S:.0f} s (a baseline: its best one).",
            "",
            "| Method | Ketchup simple | Ketchup complex | Ketchup avg | PB simple | PB complex | PB avg | Overall |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for method in MAIN_METHODS:
            row = [_fmt(cells.get(f"{method}/{m}/{lay}", {}).get("cs_130")) for m, lay in keys]
            lines.append(f"| {METHOD_LABELS[method]} (proxy) | " + " | ".join(row) + " |")
        lines += [
            "",
            "### Time and strokes per trial (proxy, simulated seconds)",
            "",
            "Push-Wiper's time is its completion time T (the baselines' budget); a baseline's "
            f"time is that of its last trajectory within T. Paper: Push-Wiper ~{RUNTIME_S:.0f} s "
            "per trial.",
            "",
            f"| Method | Material | Layout | sim time [s] | strokes | completed (area < q_th on "
            f"{describe(config.q_th_shape)}) | wall [s] |",
            "|---|---|---|---|---|---|---|",
        ]
        for method in MAIN_METHODS:
            for m, lay in keys:
                c = cells.get(f"{method}/{m}/{lay}")
                if c:
                    lines.append(
                        f"| {METHOD_LABELS[method]} | {m} | {lay} | {_fmt(c['time_s'])} | "
                        f"{_fmt(c['strokes'])} | {100 * c['completed']:.0f} % | {_fmt(c['wall_s'])} |"
                    )
        lines.append("")
    if "unseen" in summary:
        cells = summary["unseen"]
        lines += [
            "## Unseen objects and stains (Push-Wiper, zero-shot)",
            "",
            "| | Solid | Liquid | Pepper sauce | Oyster sauce | CVS (both sauces) |",
            "|---|---|---|---|---|---|",
            "| Push-Wiper (proxy) | "
            + " | ".join(
                _fmt(cells.get(m, {}).get("cs"))
                for m in ("solid", "liquid", "pepper_sauce", "oyster_sauce", "cvs")
            )
            + " |",
            "| Push-Wiper (*paper, real robot*) | "
            + " | ".join(
                _fmt_paper(PAPER["unseen"].get(m))
                for m in ("solid", "liquid", "pepper_sauce", "oyster_sauce", "cvs")
            )
            + " |",
            "",
            "Solid: CS = 100 iff the final mask is one connected region (counted after the "
            f"detector's {SOLID_CLOSE_PX}-px closing, as a camera mask shows touching "
            "pieces), else 0.",
            "",
        ]
    if "post" in summary:
        cells = summary["post"]
        lines += [
            "## Post-processing ablation (Push-Wiper)",
            "",
            "| | Ketchup | Peanut butter | Avg |",
            "|---|---|---|---|",
        ]
        for label, key, idx in (
            ("w/o post-processing", "before", 0),
            ("w/ post-processing", "after", 1),
        ):
            row = [_fmt(cells.get(m, {}).get(key)) for m in ("ketchup", "peanut_butter", "avg")]
            prow = [f"{PAPER['post'][m][idx]:.2f}" for m in ("ketchup", "peanut_butter", "avg")]
            lines.append(f"| {label} (proxy) | " + " | ".join(row) + " |")
            lines.append(f"| {label} (*paper, real robot*) | " + " | ".join(prow) + " |")
        lines.append("")
    if curved:
        lines += [
            "## Unseen curved surfaces (Push-Wiper; pushwiper.curved_eval)",
            "",
            "```",
            curved.get("text", ""),
            "```",
            "",
        ]
    return "\n".join(lines) + "\n"


def csv_tables(summary: dict) -> dict[str, str]:
    """CSV text per table: one row per cell with proxy and paper numbers."""
    out = {}
    if "main" in summary:
        rows = [
            "method,material,layout,cs_mean,cs_std,n,time_s_mean,strokes_mean,paper_cs_mean,paper_cs_std"
        ]
        for key, c in summary["main"].items():
            method, material, layout = key.split("/")
            p = PAPER["main"].get((method, material, layout))
            rows.append(
                f"{method},{material},{layout},{c['cs']['mean']:.4f},{c['cs']['std']:.4f},"
                f"{c['cs']['n']},{c['time_s']['mean']:.3f},{c['strokes']['mean']:.3f},"
                f"{'' if p is None else p[0]},{'' if p is None else p[1]}"
            )
        out["main"] = "\n".join(rows) + "\n"
    if "unseen" in summary:
        rows = ["material,cs_mean,cs_std,n,time_s_mean,strokes_mean,paper_cs_mean"]
        for m, c in summary["unseen"].items():
            p = PAPER["unseen"].get(m)
            rows.append(
                f"{m},{c['cs']['mean']:.4f},{c['cs']['std']:.4f},{c['cs']['n']},"
                f"{c['time_s']['mean']:.3f},{c['strokes']['mean']:.3f},{'' if p is None else p[0]}"
            )
        out["unseen"] = "\n".join(rows) + "\n"
    if "post" in summary:
        rows = ["material,before_mean,before_std,after_mean,after_std,n,paper_before,paper_after"]
        for m, c in summary["post"].items():
            p = PAPER["post"].get(m)
            rows.append(
                f"{m},{c['before']['mean']:.4f},{c['before']['std']:.4f},{c['after']['mean']:.4f},"
                f"{c['after']['std']:.4f},{c['before']['n']},{p[0]},{p[1]}"
            )
        out["post"] = "\n".join(rows) + "\n"
    return out


def trials_csv(results: Sequence[dict]) -> str:
    rows = [
        "table,material,layout,trial,layout_seed,method,cs,cs_final,cs_post,time_s,strokes,completed,budget_s,wall_s"
    ]
    for r in results:
        for method, e in r["episodes"].items():
            rows.append(
                f"{r['table']},{r['material']},{r['layout']},{r['trial']},{r['layout_seed']},"
                f"{method},{e['cs']:.4f},{e['cs_final']:.4f},"
                f"{'' if e['cs_post'] is None else round(e['cs_post'], 4)},{e['time_s']:.3f},"
                f"{e['strokes']},{int(e['completed'])},"
                f"{'' if e['budget_s'] is None else round(e['budget_s'], 3)},{e['wall_s']:.3f}"
            )
    return "\n".join(rows) + "\n"


def plot_cs_curves(results: Sequence[dict], path: str | Path) -> Path | None:
    """CS-versus-time curves per method (mean over the main table's trials), one panel per
    material; written atomically as PNG.  None if there is no main-table result."""
    main = [r for r in results if r["table"] == "main"]
    if not main:
        return None
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pushwiper._io import atomic_write_bytes

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    colors = {"fc": "tab:orange", "po": "tab:purple", "push_wiper": "tab:blue"}
    for ax, material in zip(axes, TRAINING_MATERIALS, strict=True):
        sel = [r for r in main if r["material"] == material]
        t_max = max((e["curve"][-1][0] for r in sel for e in r["episodes"].values()), default=1.0)
        grid = np.linspace(0.0, max(t_max, 1.0), 200)
        for method in MAIN_METHODS:
            ys = []
            for r in sel:
                e = r["episodes"].get(method)
                if not e:
                    continue
                c = np.asarray(e["curve"], dtype=float)
                idx = np.searchsorted(c[:, 0], grid, side="right") - 1
                ys.append(c[np.clip(idx, 0, len(c) - 1), 1])
                ax.step(c[:, 0], c[:, 1], where="post", color=colors[method], alpha=0.12, lw=0.8)
            if ys:
                ax.plot(
                    grid,
                    np.mean(ys, axis=0),
                    color=colors[method],
                    lw=2,
                    label=METHOD_LABELS[method],
                )
        ax.set_title(material.replace("_", " "))
        ax.set_xlabel("simulated time [s]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("CS [%]")
    axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle("CS versus time in the proxy (thin: trials, thick: mean)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def plot_mask_strip(results: Sequence[dict], path: str | Path, max_steps: int = 8) -> Path | None:
    """A strip of masks per step (rows: methods) for the case whose masks were kept."""
    import cv2

    from pushwiper._io import write_png

    case = next(
        (r for r in results if any("masks_packed" in e for e in r["episodes"].values())),
        None,
    )
    if case is None:
        return None
    rows = []
    tile_hw = (120, 160)
    for method in reversed(MAIN_METHODS):  # Push-Wiper first
        e = case["episodes"].get(method)
        if not e or "masks_packed" not in e:
            continue
        shape = tuple(e["mask_shape"])
        masks = [
            np.unpackbits(np.frombuffer(b, dtype=np.uint8), count=shape[0] * shape[1])
            .reshape(shape)
            .astype(bool)
            for b in e["masks_packed"]
        ]
        pick = np.unique(
            np.linspace(0, len(masks) - 1, min(max_steps, len(masks))).round().astype(int)
        )
        tiles = []
        for k in range(max_steps):
            tile = np.full((*tile_hw, 3), 255, np.uint8)
            if k < len(pick):
                m = cv2.resize(
                    masks[pick[k]].astype(np.uint8), tile_hw[::-1], interpolation=cv2.INTER_AREA
                )
                tile[m > 0] = (150, 40, 30)
                cs = e["curve"][pick[k]][1]
                cv2.putText(
                    tile,
                    f"#{pick[k]} CS {cs:.0f}",
                    (4, 14),
                    cv2.FONT_HERSHEY_SIMPLEX,
                    0.4,
                    (0, 0, 0),
                    1,
                )
            cv2.rectangle(tile, (0, 0), (tile_hw[1] - 1, tile_hw[0] - 1), (180, 180, 180), 1)
            tiles.append(tile)
        label = np.full((tile_hw[0], 150, 3), 255, np.uint8)
        name = {"push_wiper": "Push-Wiper", "fc": "FC", "po": "PO"}[method]
        where = f"{case['material']} {case['layout']} #{case['trial']}"
        font = cv2.FONT_HERSHEY_SIMPLEX
        cv2.putText(label, name, (4, tile_hw[0] // 2), font, 0.5, (0, 0, 0), 1)
        cv2.putText(label, where, (4, tile_hw[0] // 2 + 18), font, 0.3, (80, 80, 80), 1)
        rows.append(np.hstack([label, *tiles]))
    if not rows:
        return None
    return write_png(path, np.vstack(rows))


def _strip_masks(r: dict) -> dict:
    r = {
        **r,
        "episodes": {
            m: {k: v for k, v in e.items() if k != "masks_packed"} for m, e in r["episodes"].items()
        },
    }
    return r


def _paper_json() -> dict:
    return {
        "main": {"/".join(k): v for k, v in PAPER["main"].items()},
        "unseen": PAPER["unseen"],
        "post": PAPER["post"],
        "curved": {"/".join(k): v for k, v in PAPER["curved"].items()},
        "runtime_s": PAPER["runtime_s"],
    }


__all__ = [
    "csv_tables",
    "markdown_tables",
    "plot_cs_curves",
    "plot_mask_strip",
    "trials_csv",
]
