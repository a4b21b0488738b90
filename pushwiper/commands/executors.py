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
    from pushwiper._deps import install_hint, is_available
    from pushwiper.registry import available_executors, load_executor

    for name in available_executors():
        if not args.check:
            print(name)
            continue
        try:
            factory = load_executor(name)
        except ImportError as exc:
            print(f"{name}\tunavailable: {exc}")
            continue
        # modules an executor imports only when it drives its hardware (its class's
        # RUNTIME_REQUIRES), e.g. ur_rtde for the real UR7e, whose fake runs without it
        missing = [m for m in getattr(factory, "RUNTIME_REQUIRES", ()) if not is_available(m)]
        if missing:
            print(
                f"{name}\timports, but its hardware needs {', '.join(missing)} "
                f"({install_hint(missing[0])})"
            )
        else:
            print(f"{name}\tok")
    return 0
