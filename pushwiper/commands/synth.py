"""pygame trajectory synthesis on a binary stain map.

Without ``--interactive``: synthesise the PO global sweep for ``MASK.png`` (non-zero =
stain), render it like the paper's PO figure (sponge blue at the start, green at the end)
to ``--output`` and print the stroke as JSON.  With ``--interactive``: open a window over
the mask to label strokes by hand (drag the sponge with the mouse; r/R rotate, Enter
accept, Backspace undo, Esc quit); the strokes are written as JSON to ``--strokes``.
"""

from __future__ import annotations

import argparse

from pushwiper.commands import _args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "mask",
        help="stain mask PNG, any size (a two-level 0/1, 0/255 or 16-bit mask: not 0 is stain; "
        "other images: above half the bit depth)",
    )
    parser.add_argument(
        "--output", default="plan.png", help="PNG of the plan (sweep mode; default: ./plan.png)"
    )
    parser.add_argument("--interactive", action="store_true", help="label strokes by hand")
    parser.add_argument("--strokes", default="strokes.json", help="JSON of the labelled strokes")
    parser.add_argument(
        "--work_area",
        type=_args.float_in(0.0, 100.0, open_lo=True),
        nargs=2,
        default=(0.50, 0.40),
        metavar=("WIDTH_M", "HEIGHT_M"),
        help="metres covered by the image along x (columns) and y (rows)",
    )
    parser.add_argument(
        "--scale",
        type=_args.float_in(0.0, 16.0, open_lo=True),
        default=1.0,
        help="display/render scale",
    )
    parser.add_argument(
        "--lane_spacing",
        type=_args.float_in(0.0, 100.0, open_lo=True),
        default=0.09,
        help="sweep lane spacing [m]",
    )


def headless_reason(environ=None, platform: str | None = None) -> str | None:
    """Why no window can be shown here, or None: ``SDL_VIDEODRIVER`` names a driver
    without a window (``dummy``, ``offscreen``), or Linux has no ``DISPLAY`` /
    ``WAYLAND_DISPLAY`` and no driver is named."""
    import os
    import sys

    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    driver = environ.get("SDL_VIDEODRIVER", "")
    if driver in ("dummy", "offscreen"):
        return f"SDL_VIDEODRIVER={driver} shows no window"
    if (
        platform.startswith("linux")
        and not driver
        and not (environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))
    ):
        return "no DISPLAY or WAYLAND_DISPLAY is set"
    return None


def run(args: argparse.Namespace) -> int:
    import json

    from pushwiper._io import atomic_write_json, refuse_overwriting_inputs
    from pushwiper.baselines.po_synthesis import (
        SweepConfig,
        label_interactively,
        save_plan_png,
        synthesise_sweep,
        synthesise_sweep_path,
    )
    from pushwiper.errors import InvalidInputError
    from pushwiper.frames import CaptureFrame
    from pushwiper.sim.layouts import read_mask_png

    mask = read_mask_png(args.mask)
    frame = CaptureFrame.orthographic(mask.shape, tuple(args.work_area))
    if args.interactive:
        refuse_overwriting_inputs(args.strokes, "--strokes", {"MASK": args.mask})
    else:
        if not str(args.output).lower().endswith(".png"):
            raise InvalidInputError(
                f"--output {args.output!r}: the plan is written as PNG; end it in .png"
            )
        refuse_overwriting_inputs(args.output, "--output", {"MASK": args.mask})
    if args.interactive:
        reason = headless_reason()
        if reason is not None:  # the window would be invisible and wait for ever
            raise InvalidInputError(
                f"--interactive opens a window to label strokes with the mouse, but {reason}; "
                "run it on a desktop session (or drop --interactive for the PO sweep)"
            )
        strokes = label_interactively(mask, frame, scale=args.scale)
        atomic_write_json(
            args.strokes, {"frame": frame.to_dict(), "strokes": [s.to_dict() for s in strokes]}
        )
        print(f"{len(strokes)} strokes -> {args.strokes}")
        return 0
    config = SweepConfig(lane_spacing_m=args.lane_spacing)
    stroke = synthesise_sweep(mask, frame, config)
    path = synthesise_sweep_path(mask, frame, config)
    save_plan_png(args.output, mask, stroke, frame, path_m=path, scale=args.scale)
    print(json.dumps(stroke.to_dict()))
    print(f"plan -> {args.output}")
    return 0
