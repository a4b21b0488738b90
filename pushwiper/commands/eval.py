"""Reproduce the paper's tables in the pymunk stain proxy.

Table I (FC, PO, Push-Wiper on ketchup and peanut butter, simple and complex, matched
time budget), unseen stains (Push-Wiper zero-shot), the post-processing ablation and,
with ``--table curved``, the curved-surface table.  Writes results.json, tables.md,
CSV files and PNG plots (CS versus time, masks per step) to ``--output_dir``, and prints
the Markdown tables with the paper's real-robot numbers beside the proxy's.
"""

from __future__ import annotations

import argparse

from pushwiper.commands import _args
from pushwiper.planning import PUSH_WIPER_PLANNERS

TABLE_CHOICES = ("main", "unseen", "post", "curved", "all")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--quick", action="store_true", help="1 trial per cell, few strokes (seconds)"
    )
    parser.add_argument(
        "--table",
        choices=TABLE_CHOICES,
        default="all",
        help="which table to run (all = main, unseen, post; curved is run on its own: "
        "the simulated UR7e on two cylinders, its trials over --jobs as the others' cases)",
    )
    parser.add_argument(
        "--trials",
        type=_args.int_in(1, 10_000),
        default=None,
        help="trials per cell (default 10; quick 1)",
    )
    parser.add_argument(
        "--jobs",
        type=_args.int_in(1, 256),
        default=1,
        help="worker processes (results do not depend on it)",
    )
    parser.add_argument(
        "--output_dir", default="outputs/eval", help="folder for JSON/Markdown/CSV/PNG"
    )
    parser.add_argument(
        "--seed",
        type=_args.int_in(0, 2**31 - 1),
        default=0,
        help="base seed of every trial's layout and planner",
    )
    parser.add_argument(
        "--push_wiper",
        choices=PUSH_WIPER_PLANNERS,
        default="policy",
        help="Push-Wiper planner: the shipped policy checkpoint, its 8 samples scored in a "
        "proxy rebuilt from the mask (policy_proxy), its first sample (of at most 4) that "
        "does not end the gathering with more than 10%% of the stain left in that proxy "
        "(for solid pieces: that lowers J = D + lambda K) (policy_guard), the scripted "
        "expert, or the look-ahead teacher (beam search in copies of the proxy; seconds "
        "per step)",
    )
    parser.add_argument(
        "--checkpoint",
        default=None,
        help="policy checkpoint of the policy, policy_proxy and policy_guard planners (a "
        "folder with config.json + model.safetensors, or a `pushwiper train` output "
        "folder; default: the shipped one)",
    )
    parser.add_argument(
        "--num_samples",
        type=_args.int_in(1, 256),
        default=None,
        help="policy samples per plan of the policy (best by predicted J), policy_proxy "
        "and policy_guard planners (default: theirs, 1, 8 and 4)",
    )
    parser.add_argument(
        "--width",
        type=_args.int_in(1, 256),
        default=None,
        help="policy_proxy only: expand only this many of its first strokes two pushes deep, "
        "those whose own simulated state scores best (a beam; 3: about 0.5-0.7x the plan "
        "time at the same scores; default: all)",
    )
    parser.add_argument(
        "--proxy_material",
        default=None,
        metavar="MATERIAL",
        help="policy_proxy and policy_guard only: rebuild their proxy as this paste (e.g. "
        "peanut_butter) for every stain but solid pieces, in place of the case's own, so "
        "that the planner reads no stain type (default: the case's material)",
    )
    parser.add_argument(
        "--po",
        choices=("po", "po_synth"),
        default="po",
        help="PO planner: the PO checkpoint or the synthesis tool directly (oracle)",
    )
    parser.add_argument(
        "--max_strokes",
        type=_args.int_in(1, 1000),
        default=None,
        help="Push-Wiper stroke cap (default 25; quick 4)",
    )
    _args.add_stop_map_argument(parser)
    parser.add_argument(
        "--resume",
        action="store_true",
        help="reuse the finished cases in --output_dir/cases (same flags) and run the rest",
    )
    parser.add_argument("--no_progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from pushwiper.evaluation import EvalConfig, evaluate
    from pushwiper.logs import job_arguments, job_log

    tables = ("main", "unseen", "post") if args.table == "all" else (args.table,)
    overrides: dict = {
        "tables": tables,
        "seed": args.seed,
        "jobs": args.jobs,
        "push_wiper": args.push_wiper,
        "checkpoint": args.checkpoint,
        "num_samples": args.num_samples,
        "width": args.width,
        "proxy_material": args.proxy_material,
        "po": args.po,
        "q_th_shape": args.q_th_shape,
    }
    if args.trials is not None:
        overrides["trials"] = args.trials
        overrides["post_trials"] = None if not args.quick else args.trials
    if args.max_strokes is not None:
        overrides["max_strokes"] = args.max_strokes
    config = EvalConfig.quick(**overrides) if args.quick else EvalConfig(**overrides)
    with job_log(args.output_dir, "eval", job_arguments(args)):
        report = evaluate(
            config, args.output_dir, progress=not args.no_progress, resume=args.resume
        )
    print(report["markdown"])
    for name, path in report["files"].items():
        print(f"{name}: {path}")
    return 0
