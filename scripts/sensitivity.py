"""Sensitivity of Table I to the contact laws that the FC calibration cannot pin down.

The sponge-paste contact paths (pushwiper.sim.contact) come from published rheology and
sponge data, not from any planner's score.  Their parameters are swept here, one at a
time, at x0.5 and x2 of the frozen value, plus the lift-off carry switched off, and
Table I (main, fixed seeds, the same cases for every variant) is re-run for each:

* ``yield_stress_pa`` of both pastes (sets the layer a vertical face carries off,
  tau_y / (rho g), and how deep the press pushes paste into the pores);
* ``sponge_permeability_m2`` (Darcy rate of pore filling);
* ``sponge_pore_radius_m`` (the Bingham plug depth P r_p / (2 tau_y));
* ``face_carry`` off (no paste leaves on the faces at lift-off).

Nothing is refitted per variant: the verdict is published as a function of each
parameter.  Writes ``sensitivity.md``, ``sensitivity.json`` and, where matplotlib is
installed (the ``plot`` extra), ``sensitivity.png`` (atomically) to ``--output_dir``.

Push-Wiper is the shipped policy unless ``--push_wiper`` names another planner
(``policy_guard``, ``policy_proxy``, ``teacher``, ...), so the sweep also asks whether a
planner's lead rests on a contact law.

Usage::

    python scripts/sensitivity.py --output_dir outputs/sensitivity           # 3 trials
    python scripts/sensitivity.py --trials 10 --jobs 2 --output_dir outputs/sensitivity
    python scripts/sensitivity.py --trials 10 --push_wiper policy_guard --output_dir DIR
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

from pushwiper.planning import PUSH_WIPER_PLANNERS

log = logging.getLogger("pushwiper.sensitivity")

#: (label, sim_overrides, material_scales)
VARIANTS: tuple[tuple[str, tuple, tuple], ...] = (
    ("default", (), ()),
    ("tau_y x0.5", (), (("yield_stress_pa", 0.5),)),
    ("tau_y x2", (), (("yield_stress_pa", 2.0),)),
    ("permeability x0.5", (("sponge_permeability_m2", 0.75e-9),), ()),
    ("permeability x2", (("sponge_permeability_m2", 3.0e-9),), ()),
    ("pore radius x0.5", (("sponge_pore_radius_m", 1e-4),), ()),
    ("pore radius x2", (("sponge_pore_radius_m", 4e-4),), ()),
    ("face carry off", (("face_carry", False),), ()),
)
METHODS = ("fc", "po", "push_wiper")
COLUMNS = (("ketchup", "avg"), ("peanut_butter", "avg"), ("overall", "avg"))


def run(
    trials: int,
    jobs: int,
    seed: int,
    variants=VARIANTS,
    push_wiper: str = "policy",
    checkpoint: str | None = None,
) -> list[dict]:
    """Table I (main) per variant; one row dict per variant, in the order given."""
    from pushwiper.evaluation import EvalConfig, evaluate

    rows = []
    for label, sim, mats in variants:
        cfg = EvalConfig(
            tables=("main",),
            trials=trials,
            jobs=jobs,
            seed=seed,
            sim_overrides=sim,
            material_scales=mats,
            push_wiper=push_wiper,
            checkpoint=checkpoint,
        )
        t0 = time.perf_counter()
        rep = evaluate(cfg, None, progress=False)
        cells = rep["summary"]["main"]
        row = {"variant": label, "wall_s": time.perf_counter() - t0, "cells": {}}
        for method in METHODS:
            for material, layout in COLUMNS:
                c = cells.get(f"{method}/{material}/{layout}")
                row["cells"][f"{method}/{material}"] = {
                    "cs": c["cs"]["mean"] if c else None,
                    "cs_130": c["cs_130"]["mean"] if c else None,
                    "completed": c["completed"] if c else None,
                }
        log.info(
            "%-18s FC %6.1f  PO %6.1f  PW %6.1f  (%.0f s)",
            label,
            row["cells"]["fc/overall"]["cs"],
            row["cells"]["po/overall"]["cs"],
            row["cells"]["push_wiper/overall"]["cs"],
            row["wall_s"],
        )
        rows.append(row)
    return rows


def markdown(rows: list[dict], trials: int, seed: int, push_wiper: str = "policy") -> str:
    """The sweep as a markdown table: matched-budget CS and, in brackets, CS at 130 s."""
    planner = "the shipped policy" if push_wiper == "policy" else f"the `{push_wiper}` planner"

    def f(v):
        return "-" if v is None else f"{v:.1f}"

    lines = [
        f"Table I (main) in the proxy per contact-law variant: mean CS over {trials} trials per "
        f"cell (seed {seed}, the same layouts for every variant); the matched budget (the "
        "paper's protocol) and, in brackets, CS at 130 simulated seconds. PW = Push-Wiper "
        f"({planner}). Nothing is refitted per variant.",
        "",
        "| Variant | FC ketchup | PO ketchup | PW ketchup | FC PB | PO PB | PW PB | FC overall "
        "| PO overall | PW overall | PW > PO > FC |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        c = r["cells"]
        vals = []
        for material in ("ketchup", "peanut_butter", "overall"):
            for m in METHODS:
                cell = c[f"{m}/{material}"]
                vals.append(f"{f(cell['cs'])} ({f(cell['cs_130'])})")
        fc, po, pw = (c[f"{m}/overall"]["cs"] for m in METHODS)
        order = "yes" if None not in (fc, po, pw) and pw > po > fc else "no"
        lines.append(f"| {r['variant']} | " + " | ".join(vals) + f" | {order} |")
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], path, push_wiper: str = "policy"):
    """Overall CS per variant and method as grouped bars (matched budget; the dots: CS at
    130 simulated seconds), written atomically as PNG.  None without matplotlib."""
    try:
        import matplotlib
    except ImportError:
        log.info("matplotlib not installed (the plot extra): no sensitivity.png")
        return None
    import io

    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pushwiper._io import atomic_write_bytes

    names = {"fc": "FC", "po": "PO", "push_wiper": f"Push-Wiper ({push_wiper})"}
    colors = {"fc": "tab:orange", "po": "tab:purple", "push_wiper": "tab:blue"}
    x = np.arange(len(rows))
    width = 0.27
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(rows) + 2.0), 3.8))
    for i, m in enumerate(METHODS):
        cells = [r["cells"][f"{m}/overall"] for r in rows]
        cs = [np.nan if c["cs"] is None else c["cs"] for c in cells]
        cs_130 = [np.nan if c["cs_130"] is None else c["cs_130"] for c in cells]
        ax.bar(x + (i - 1) * width, cs, width, color=colors[m], label=names[m])
        ax.plot(x + (i - 1) * width, cs_130, "o", color="black", ms=3)
    ax.axhline(0.0, color="grey", lw=0.8)
    ax.set_xticks(x, [r["variant"] for r in rows], rotation=30, ha="right")
    ax.set_ylabel("overall CS [%]")
    ax.set_title("Table I per contact-law variant (bars: matched budget; dots: at 130 s)")
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.0, 0.5))
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def main(argv: list[str] | None = None) -> int:
    from pushwiper._io import atomic_write_json, atomic_write_text

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--output_dir", default="outputs/sensitivity")
    ap.add_argument("--trials", type=int, default=3, help="trials per Table I cell")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    ap.add_argument("--seed", type=int, default=7301, help="base seed of the layouts")
    ap.add_argument("--only", nargs="*", default=None, help="variant labels to run")
    ap.add_argument(
        "--push_wiper",
        default="policy",
        choices=PUSH_WIPER_PLANNERS,
        help="Push-Wiper planner (default: the shipped policy)",
    )
    ap.add_argument(
        "--checkpoint", default=None, help="policy checkpoint folder (default: the shipped one)"
    )
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    variants = VARIANTS
    if args.only:
        variants = tuple(v for v in VARIANTS if v[0] in set(args.only))
        if not variants:
            ap.error(f"--only: no such variant; known: {[v[0] for v in VARIANTS]}")
    rows = run(args.trials, args.jobs, args.seed, variants, args.push_wiper, args.checkpoint)
    from pathlib import Path

    out = Path(args.output_dir)
    md = markdown(rows, args.trials, args.seed, args.push_wiper)
    atomic_write_text(out / "sensitivity.md", md)
    meta = {
        "trials": args.trials,
        "seed": args.seed,
        "push_wiper": args.push_wiper,
        "checkpoint": args.checkpoint,
    }
    atomic_write_json(out / "sensitivity.json", {**meta, "rows": rows})
    plot(rows, out / "sensitivity.png", args.push_wiper)
    sys.stdout.write(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
