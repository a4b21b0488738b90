"""``pushwiper`` command line.

Each subcommand lives in its own light module under :mod:`pushwiper.commands` with two
functions, ``add_arguments(parser)`` and ``run(args) -> int``; heavy libraries are
imported inside ``run`` only, so ``pushwiper --help`` is fast.  Flag names follow
LeRobot where they overlap (``--policy.path``, ``--output_dir``, ``--steps``,
``--batch_size``, ``--seed``, ``--policy.device``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import pickle
import sys
import zipfile
from typing import NoReturn

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")

#: subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("pushwiper.commands.demo", "clean a proxy stain end to end on built-in defaults"),
    "detect": (
        "pushwiper.commands.detect",
        "detect the stain in an image; print area, D, K, layout",
    ),
    "sim": ("pushwiper.commands.sim", "run the pymunk stain proxy with a scripted push sequence"),
    "collect": ("pushwiper.commands.collect", "collect expert demonstrations in the proxy"),
    "train": ("pushwiper.commands.train", "train the diffusion policy on a demonstration dataset"),
    "eval": ("pushwiper.commands.eval", "reproduce the paper's tables in the proxy"),
    "executors": ("pushwiper.commands.executors", "list the registered executors"),
    "planners": ("pushwiper.commands.planners", "list the registered planners"),
    "report": ("pushwiper.commands.report", "summarise a cleaning run folder"),
    "synth": (
        "pushwiper.commands.synth",
        "pygame trajectory synthesis (PO sweeps, hand labelling)",
    ),
}


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line (and exit status 2), and which
    takes no abbreviated flag: ``--policy.devic`` is an error, not ``--policy.device``."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {_one_line(message)} (see {self.prog} --help)\n")


def _one_line(text: object) -> str:
    """Collapse a message onto one line."""
    return " ".join(str(text).split())


def _version() -> str:
    """The installed package's version (its metadata: one source, pyproject.toml)."""
    from pushwiper._version import package_version

    return package_version()


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="pushwiper",
        description="Push-Wiper: robotic cleaning of viscous stains by segmented pushing.",
    )
    parser.add_argument("--version", action="version", version=f"pushwiper {_version()}")
    log_level = {"choices": LOG_LEVELS, "type": str.upper, "help": "console log level"}
    parser.add_argument("--log_level", default="INFO", **log_level)
    parser.add_argument(
        "--debug",
        action="store_true",
        help="show the Python traceback of an error instead of a one-line message",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (module, help_) in COMMANDS.items():
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            continue  # command not built in this installation
        p = sub.add_parser(name, help=help_, description=(mod.__doc__ or help_).strip())
        p.add_argument(
            "--debug",
            action="store_true",
            default=argparse.SUPPRESS,
            help="show the Python traceback of an error",
        )
        mod.add_arguments(p)
        p.add_argument("--log_level", default=argparse.SUPPRESS, **log_level)
        p.set_defaults(_run=mod.run)
    return parser


def expected_error(exc: BaseException) -> bool:
    """True for failures a user can cause and fix (bad input, files, data), as opposed
    to a bug: pushwiper's own errors, OS/file errors, undecodable or corrupt files."""
    from pushwiper.errors import PushWiperError

    expected: tuple[type[BaseException], ...] = (
        PushWiperError,
        OSError,
        UnicodeError,
        json.JSONDecodeError,
        EOFError,
        zipfile.BadZipFile,
        pickle.UnpicklingError,
    )
    pa = sys.modules.get("pyarrow")
    if pa is not None:
        expected += (pa.ArrowException,)
    st = sys.modules.get("safetensors")
    if st is not None and hasattr(st, "SafetensorError"):
        expected += (st.SafetensorError,)
    return isinstance(exc, expected)


def _describe(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        where = f": {exc.filename}" if exc.filename else ""
        where += f" -> {exc.filename2}" if exc.filename2 else ""
        return f"{exc.strerror}{where}"
    if isinstance(exc, UnicodeDecodeError):
        return f"a file is not valid UTF-8 text ({exc.reason} at byte {exc.start})"
    return _one_line(exc) or type(exc).__name__


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    0 success; 2 a usage error or an expected failure (bad input, unreadable or
    unwritable files, corrupt data, an optional extra not installed: one line on stderr,
    naming the install command for the extra); 130 Ctrl-C; 1 an unexpected
    error (one line naming ``--debug``, which re-raises it with its traceback).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "_run"):
        parser.print_help()
        return 0
    from pushwiper.logs import configure

    configure(args.log_level)
    prog = f"pushwiper {args.command}"
    try:
        return int(args._run(args) or 0)
    except BrokenPipeError:
        # the reader went away (``pushwiper report RUN | head -1``): not an error of the
        # command; stdout goes to devnull so the interpreter's final flush stays quiet
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, as a shell tool killed by the closed pipe
    except KeyboardInterrupt:
        if args.debug:
            raise
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if args.debug:
            raise
        from pushwiper._deps import missing_optional

        missing = missing_optional(exc)  # an extra not installed: the user's to fix
        if missing is not None:
            print(f"{prog}: error: {missing}", file=sys.stderr)
            return 2
        if expected_error(exc):
            print(f"{prog}: error: {_describe(exc)}", file=sys.stderr)
            return 2
        print(
            f"{prog}: internal error: {type(exc).__name__}: {_describe(exc)} "
            f"(run 'pushwiper --debug {args.command} ...' for the traceback; please report it)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
