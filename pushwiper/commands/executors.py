"""List the executors registered through the ``pushwiper.executors`` entry-point group."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--check",
        action="store_true",
        help="also import each one and say whether its dependencies are installed",
    )


def run(args: argparse.Namespace) -> int:
    from pushwiper.registry import available_executors, load_executor

    for name in available_executors():
        if not args.check:
            print(name)
            continue
        try:
            load_executor(name)
            print(f"{name}\tok")
        except ImportError as exc:
            print(f"{name}\tunavailable: {exc}")
    return 0
