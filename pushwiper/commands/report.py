"""Summarise a cleaning run folder: CS, time, strokes; write a mask strip and a CS plot."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", help="run folder written by pushwiper.runner.clean (holds run.json)")
    parser.add_argument(
        "--output_dir",
        default=None,
        help="where to write mask_strip.png and cs_over_time.png (default: RUN/pictures)",
    )
    parser.add_argument("--no_pictures", action="store_true", help="only print the summary")


def run(args: argparse.Namespace) -> int:
    from pushwiper.run_report import load_run, summary_text, write_pictures

    record = load_run(args.run)
    print(summary_text(record))
    if not args.no_pictures:
        for path in write_pictures(record, args.output_dir):
            print(f"wrote        {path}")
    return 0
