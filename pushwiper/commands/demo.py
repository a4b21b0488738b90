"""Clean a proxy stain end to end on built-in defaults, and show it.

The whole Push-Wiper cycle through the same runner that drives a real UR7e: the
shipped diffusion-policy checkpoint plans each stroke from the 96x96 mask, ASPI turns
it into a 100 Hz trajectory, the pymunk proxy executes it pressed at 20 N, the sponge is
scraped, and so on until fewer than 100 stain pixels remain (or the stroke cap); then
the post-processing primitives (dab, scrape, rinse, squeeze, final wipe).  Solid pieces
(``--material solid``) are gathered until they form one region, and not post-processed:
a sponge cannot remove them (paper Sec. IV-E).

Writes ``OUTPUT_DIR/run_...`` (every mask, stroke and report; ``pushwiper report`` reads
it), a video ``OUTPUT_DIR/run_....mp4`` (or ``.gif``) beside it, and prints the cleaning
score before and after post-processing.  Earlier runs are never overwritten.
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

from pushwiper.commands import _args

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--material",
        default="ketchup",
        help="ketchup, peanut_butter, liquid, solid, pepper_sauce, oyster_sauce",
    )
    parser.add_argument("--layout", default="complex", help="simple, complex, solid or a mask PNG")
    parser.add_argument("--seed", type=_args.seed, default=0)
    parser.add_argument(
        "--planner",
        default="policy",
        help="a registered planner (pushwiper planners): policy (default), policy_guard, "
        "policy_proxy, teacher, expert, po or fc",
    )
    parser.add_argument(
        "--policy.path",
        dest="policy_path",
        default=None,
        help="checkpoint folder of the policy, policy_proxy and policy_guard planners (a "
        "folder with config.json + model.safetensors, or a `pushwiper train` output folder; "
        "default: the shipped one)",
    )
    parser.add_argument(
        "--max_strokes",
        type=_args.int_in(0, 1000),
        default=15,
        help="stroke cap of the gathering phase (0: none, straight to post-processing)",
    )
    parser.add_argument("--no_post", action="store_true", help="skip post-processing")
    parser.add_argument("--output_dir", default="runs/demo")
    parser.add_argument(
        "--video",
        choices=("mp4", "gif", "none"),
        default="mp4",
        help="video of the run, written beside its run folder as RUN_NAME.mp4 / .gif",
    )
    parser.add_argument(
        "--fps",
        type=_args.float_in(0.01, 240.0),
        default=6.0,
        help="video frames per simulated second",
    )


def run(args: argparse.Namespace) -> int:
    import os

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

    from pushwiper._deps import install_hint, is_available
    from pushwiper.commands.sim import make_sim_planner
    from pushwiper.errors import InvalidInputError
    from pushwiper.eval_cases import CHECKPOINT_PLANNERS
    from pushwiper.registry import make_executor
    from pushwiper.run_report import (
        layout_label,
        load_run,
        new_run_dir,
        summary_text,
        write_pictures,
    )
    from pushwiper.runner import clean
    from pushwiper.sim.render import annotate, recording_sink
    from pushwiper.sim.video import VideoWriter
    from pushwiper.stop_rule import clean_kwargs

    kwargs = {}
    if args.policy_path is not None:
        if args.planner not in CHECKPOINT_PLANNERS:
            raise InvalidInputError(
                f"--policy.path is read by the planners {CHECKPOINT_PLANNERS}, "
                f"not by --planner {args.planner!r}"
            )
        kwargs["checkpoint_dir"] = args.policy_path
    out = Path(args.output_dir)
    # a layout PNG path names the run by its stem: no folders nested inside the name
    label = layout_label(args.layout)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run_dir = new_run_dir(out, f"run_{args.material}_{label}_{args.seed}_{stamp}")
    executor = make_executor("sim", seed=args.seed, layout=args.layout, material=args.material)
    planner = make_sim_planner(args.planner, executor.env, args.seed, **kwargs)

    writer = None
    if args.video != "none":
        out.mkdir(parents=True, exist_ok=True)
        writer = VideoWriter(out / f"{run_dir.name}.{args.video}", fps=10.0)
    title = f"{args.planner}: {args.material} {label}"
    # solid pieces are gathered, not wiped off (paper Sec. IV-E): no post-processing
    post = not args.no_post and not executor.env.material.rigid
    if not args.no_post and not post:
        log.info("post-processing skipped: a sponge gathers solid pieces but cannot remove them")
    t0 = time.perf_counter()
    try:
        if writer is not None:
            # the initial stain first (as `pushwiper sim`): a run without motion
            # (--max_strokes 0, no post-processing) still has a one-frame video
            writer.add(annotate(executor.env.render(), executor.env, title=title))
            executor.env.start_recording(
                recording_sink(writer.add, executor.env, title=title), fps=args.fps
            )
        result = clean(
            executor,
            planner,
            max_strokes=args.max_strokes,
            post_process=post,
            run_dir=run_dir,
            **clean_kwargs(executor.env.material.rigid),
            meta={
                "layout": args.layout,
                "material": args.material,
                "seed": args.seed,
                "planner": args.planner,
            },
        )
    except BaseException:
        if writer is not None:
            executor.env.stop_recording()
            writer.abort()  # the run's own error is the one to report
        raise
    if writer is not None:
        executor.env.stop_recording()
        video = writer.close()
    wall = time.perf_counter() - t0
    record = load_run(run_dir)
    print(summary_text(record))
    if is_available("matplotlib"):
        for p in write_pictures(record):
            print(f"wrote        {p}")
    else:  # the run and its video are written; only the report pictures need the extra
        log.warning(
            "report pictures skipped: matplotlib is not installed (%s); "
            "`pushwiper report %s` draws them later",
            install_hint("matplotlib"),
            run_dir,
        )
    if writer is not None:
        print(f"wrote        {video}")
    print(f"wall time    {wall:.1f} s for {result.sim_time_s:.0f} s of simulated cleaning")
    return 0
