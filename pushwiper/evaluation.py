"""Evaluation harness: the paper's experiments reproduced in the pymunk stain proxy.

Tables (``EvalConfig.tables``):

- ``main`` (paper Table I): FC, PO and Push-Wiper on ketchup and peanut butter, simple
  and complex layouts, ``trials`` distinct seeded layouts per cell.  Matched time budget
  as in the paper: Push-Wiper gathers until the stain is below ``q_th`` (or its stroke
  cap); its completion time ``T`` [simulated s] is the case's budget.  Each baseline then
  runs as many full trajectories as fit in ``T`` (each followed by a sponge scrape; a
  trajectory that ends after ``T`` does not count) and reports the best CS at any
  stopping point within ``T``.
- ``unseen``: Push-Wiper only, zero-shot, on solid disks (CS 100 iff one region), a liquid
  spill and the two unseen sauces (pepper and oyster; pooled they are the paper's CVS),
  complex layouts.
- ``post``: Push-Wiper's CS before and after the post-processing phase.
- ``curved``: delegated to :func:`pushwiper.curved_eval.curved_table`.

Every trial's seed is derived from ``(seed, table, material, layout, trial)`` only (never
from worker order), so results are identical whatever ``jobs`` is.  Times are simulated
seconds of the proxy (trajectory + approach/retract + scraping + capture/planning).

The harness is split by concern: :mod:`pushwiper.eval_cases` (configuration, cases,
seeds), :mod:`pushwiper.eval_run` (episodes, cases, the process pool),
:mod:`pushwiper.eval_stats` (statistics) and :mod:`pushwiper.eval_report` (tables, CSV,
plots); this module runs the whole evaluation and re-exports their public API.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict
from pathlib import Path

from pushwiper.eval_cases import (
    CVS_MATERIALS,
    LAYOUTS,
    MAIN_METHODS,
    METHOD_LABELS,
    TABLES,
    TRAINING_MATERIALS,
    UNSEEN_MATERIALS,
    Case,
    EvalConfig,
    build_cases,
    derive_seed,
)
from pushwiper.eval_report import (
    _paper_json,
    _strip_masks,
    csv_tables,
    markdown_tables,
    plot_cs_curves,
    plot_mask_strip,
    trials_csv,
)
from pushwiper.eval_run import (
    Episode,
    make_case_executor,
    make_method_planner,
    policy_kwargs,
    run_case,
    run_cases,
    run_episode,
)
from pushwiper.eval_stats import summarise
from pushwiper.paper import PAPER

logger = logging.getLogger(__name__)


def evaluate(
    config: EvalConfig,
    output_dir: str | Path | None = None,
    *,
    progress: bool = True,
    resume: bool = False,
) -> dict:
    """Run the requested tables; write JSON, Markdown, CSV and PNGs to ``output_dir``.

    With ``output_dir``, every finished case is written at once to ``output_dir/cases/``
    (:mod:`pushwiper.eval_store`); ``resume=True`` reuses the finished cases of the same
    configuration and runs only the others.

    Returns ``{"config", "summary", "results", "markdown", "timing", "files"}``.
    """
    from pushwiper._io import atomic_write_json, atomic_write_text
    from pushwiper.eval_store import CaseStore

    t0 = time.perf_counter()
    cases = build_cases(config)
    store = None if output_dir is None else CaseStore(output_dir, config, resume=resume)
    done = {} if store is None else store.load(cases)
    todo = [i for i in range(len(cases)) if i not in done]
    fresh = run_cases(
        [cases[i] for i in todo],
        jobs=config.jobs,
        progress=progress,
        on_result=None if store is None else (lambda j, r: store.save(cases[todo[j]], r)),
    )
    done.update(zip(todo, fresh, strict=True))
    results = [done[i] for i in range(len(cases))]
    wall = time.perf_counter() - t0
    curved = None
    if "curved" in config.tables:
        from pushwiper.curved_eval import SURFACE_KINDS, curved_table

        trials = max(1, config.trials // 2)  # paper: 10 per surface, 5 per material
        bar = (
            _curved_bar(len(SURFACE_KINDS) * len(TRAINING_MATERIALS) * trials) if progress else None
        )
        table = curved_table(
            surfaces=SURFACE_KINDS,
            materials=TRAINING_MATERIALS,
            trials=trials,
            seed=config.seed,
            planner=config.push_wiper,
            planner_kwargs=policy_kwargs(config),
            max_strokes=config.max_strokes,
            q_th_px=config.q_th_px,
            q_th_shape=config.q_th_shape,
            jobs=config.jobs,
            progress=None if bar is None else (lambda *_: bar.update(1)),
        )
        if bar is not None:
            bar.close()
        curved = {**table.to_dict(), "text": table.format()}
    summary = summarise(results)
    md = markdown_tables(summary, config, curved)
    timing = {
        "wall_s": time.perf_counter() - t0,
        "cases_wall_s": wall,
        "cases": len(cases),
        "resumed_cases": len(cases) - len(todo),
    }
    n_curved = 0 if curved is None else sum(len(c["cs"]) for c in curved["cells"])
    timing["curved_trials"] = n_curved
    resumed = timing["resumed_cases"]
    case_work = f"{len(cases)} cases"
    if resumed:
        case_work = f"{len(todo)} new cases ({resumed} of {len(cases)} resumed from the store)"
    work = " and ".join(
        [case_work] * bool(cases or not n_curved)
        + [f"{n_curved} curved-surface trials"] * bool(n_curved)
    )
    md += f"\nHarness wall time: {timing['wall_s']:.1f} s for {work}, jobs={config.jobs}.\n"
    report = {
        "config": asdict(config),
        "summary": summary,
        "paper": _paper_json(),
        "timing": timing,
        "results": [_strip_masks(r) for r in results],
        "curved": curved,
        "markdown": md,
        "files": {},
    }
    if output_dir is not None:
        out = Path(output_dir)
        files = {
            "json": atomic_write_json(
                out / "results.json", {k: v for k, v in report.items() if k != "files"}
            ),
            "markdown": atomic_write_text(out / "tables.md", md),
            "trials_csv": atomic_write_text(out / "trials.csv", trials_csv(results)),
        }
        for name, text in csv_tables(summary).items():
            files[f"{name}_csv"] = atomic_write_text(out / f"{name}.csv", text)
        p = plot_cs_curves(results, out / "cs_vs_time.png")
        if p:
            files["cs_vs_time"] = p
        p = plot_mask_strip(results, out / "mask_strip.png")
        if p:
            files["mask_strip"] = p
        report["files"] = {k: str(v) for k, v in files.items()}
        _remove_stale_outputs(out, {Path(v).name for v in files.values()})
    report["results_full"] = results
    return report


def _curved_bar(total: int):
    """A progress bar over the curved table's ``total`` trials (None without tqdm)."""
    from pushwiper._deps import is_available

    if not is_available("tqdm"):
        return None
    import sys

    from tqdm import tqdm

    return tqdm(total=total, desc="curved", unit="trial", file=sys.stderr)


#: Files an evaluation may write to its output folder; any of them this run did not
#: write is an earlier run's and is removed, so the folder holds one run's results.
_OUTPUT_FILES = (
    *(f"{t}.csv" for t in TABLES if t != "curved"),
    "cs_vs_time.png",
    "mask_strip.png",
)


def _remove_stale_outputs(out: Path, written: set[str]) -> None:
    for name in _OUTPUT_FILES:
        p = out / name
        if name not in written and p.is_file():
            p.unlink()
            logger.info("removed %s, an earlier evaluation's output", p)


__all__ = [
    "CVS_MATERIALS",
    "LAYOUTS",
    "MAIN_METHODS",
    "METHOD_LABELS",
    "PAPER",
    "TABLES",
    "TRAINING_MATERIALS",
    "UNSEEN_MATERIALS",
    "Case",
    "Episode",
    "EvalConfig",
    "build_cases",
    "csv_tables",
    "derive_seed",
    "evaluate",
    "make_case_executor",
    "make_method_planner",
    "markdown_tables",
    "plot_cs_curves",
    "plot_mask_strip",
    "run_case",
    "run_cases",
    "run_episode",
    "summarise",
    "trials_csv",
]
