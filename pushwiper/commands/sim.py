"""Run the pymunk stain proxy with a scripted push sequence and print the cleaning score.

Example::

    pushwiper sim --layout complex --material peanut_butter --record out.mp4

The pushes come from ``--planner``: any planner registered in the ``pushwiper.planners``
entry-point group (``pushwiper planners`` lists them: ``policy``, ``policy_guard``,
``policy_proxy``, ``teacher``, ``expert``, ``fc``, ``po``, ``po_synth``), or ``inward``, a built-in script of broadside pushes from
the stain's far side towards its centroid; ``auto`` (the default) is the scripted expert.
The episode runs through :func:`pushwiper.runner.clean` on the sim executor, the same
loop as on the robot (plan, ASPI, execute, scrape, observe; the stop rule, ``--strokes``
and ``--budget_s`` end it; no post-processing).  ``--record`` writes an H.264 MP4 or a
GIF of the episode.
"""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

from pushwiper.commands import _args

if TYPE_CHECKING:
    from pushwiper.executor import Observation
    from pushwiper.stroke import Stroke


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--layout", default="complex", help="simple, complex, solid or a PNG mask path"
    )
    parser.add_argument(
        "--material", default="ketchup", help="ketchup, peanut_butter, liquid, solid, ..."
    )
    parser.add_argument("--seed", type=_args.seed, default=0)
    parser.add_argument(
        "--strokes", type=_args.int_in(0, 1000), default=12, help="maximum number of pushes"
    )
    parser.add_argument(
        "--budget_s",
        type=_args.float_in(0.0, 1e5, open_lo=True),
        default=130.0,
        help="simulated time budget [s]: no push starts once it is spent (the push that "
        "crosses it is finished, as a Gymnasium episode is truncated)",
    )
    parser.add_argument(
        "--planner",
        choices=("auto", "inward", "full_cover", *_planner_names()),
        default="auto",
        help="a registered planner (pushwiper planners), inward pushes, or auto = expert; "
        "full_cover is the older name of fc",
    )
    parser.add_argument("--record", default=None, help="write the episode to this .mp4 or .gif")
    parser.add_argument(
        "--fps",
        type=_args.float_in(0.01, 240.0),
        default=8.0,
        help="frames per simulated second",
    )


def _planner_names() -> list[str]:
    from pushwiper.planning import planner_names

    return planner_names()


def make_sim_planner(name: str, env, seed: int, **kwargs):
    """The planner ``name`` for a proxy episode of ``env`` (``pushwiper sim``, ``pushwiper
    demo``): its seed, the episode for a planner that simulates in copies of it (the
    teacher) or reads the stain's material from it (policy_proxy, policy_guard), and
    ``kwargs`` (e.g. ``checkpoint_dir``)."""
    import inspect

    from pushwiper.planning import load_planner

    if name == "inward":
        return InwardPlanner()
    name = {"auto": "expert", "full_cover": "fc"}.get(name, name)
    factory = load_planner(name)
    params = inspect.signature(factory).parameters
    if "seed" in params:
        kwargs["seed"] = seed
    if "env" in params:  # a planner that simulates in copies of the episode (teacher)
        kwargs["env"] = env
    return factory(**kwargs)


class InwardPlanner:
    """The built-in script as a planner: push ``k`` is :func:`inward_stroke` ``k``."""

    name = "inward"

    def __init__(self) -> None:
        self.k = 0

    def plan(self, obs: Observation) -> Stroke:
        from pushwiper.errors import NothingToClean

        if not obs.mask.any():
            raise NothingToClean("the mask holds no stain pixel")
        stroke = inward_stroke(obs.mask, obs.frame, self.k)
        self.k += 1
        return stroke


def inward_stroke(mask, frame, k: int):
    """A broadside push from beyond the farthest stain pixel (in a rotating direction) to
    the stain centroid; ``k`` selects the direction (8 directions, 135 deg apart)."""
    import numpy as np

    from pushwiper.stroke import SPONGE, Stroke

    pts = frame.mask_points_m(mask)
    c = pts.mean(axis=0)
    ang = k * 3.0 * math.pi / 4.0
    d = np.array([math.cos(ang), math.sin(ang)])
    reach = float(np.max((pts - c) @ d))
    x0, x1, y0, y1 = frame.bounds_m
    start = c + d * (reach + SPONGE.width_m / 2 + 0.01)
    end = c + d * (SPONGE.width_m / 2)
    start = np.clip(start, [x0, y0], [x1, y1])
    line = np.linspace(start, end, 16)
    yaw = math.atan2(-d[1], -d[0]) - math.pi / 2
    return Stroke(np.column_stack((line, np.full(16, yaw))), frame.bounds_m, {"planner": "inward"})


def run(args: argparse.Namespace) -> int:
    from pushwiper.executors.sim import SimExecutor
    from pushwiper.runner import clean
    from pushwiper.sim import StainEnv
    from pushwiper.sim.render import annotate, recording_sink
    from pushwiper.sim.video import VideoWriter
    from pushwiper.stop_rule import clean_kwargs

    env = StainEnv()
    _, info = env.reset(seed=args.seed, options={"layout": args.layout, "material": args.material})
    planner = make_sim_planner(args.planner, env, args.seed)
    executor = SimExecutor(env=env)
    writer = VideoWriter(args.record, fps=args.fps) if args.record else None
    title = f"{args.material} {args.layout}"
    if writer:
        writer.add(annotate(env.render(), env, title=title))
        env.start_recording(recording_sink(writer.add, env, title=title), fps=args.fps)
    n0 = info["stain_pixels"]
    print(
        f"sim: {args.layout} {args.material} seed {args.seed}: {n0} px, "
        f"planner {type(planner).__name__}"
    )
    try:  # the same runner as every executor: plan -> ASPI -> execute -> scrape -> observe
        result = clean(
            executor,
            planner,
            max_strokes=args.strokes,
            time_budget_s=args.budget_s,
            post_process=False,
            **clean_kwargs(env.material.rigid),
        )
    except BaseException:
        if writer:
            writer.abort()  # no half-written video
        raise
    for k, (px, t) in enumerate(zip(result.stain_pixels[1:], result.times_s[1:], strict=True), 1):
        print(f"  stroke {k}: {px} px, CS {(1 - px / n0) * 100:.1f}, t {t:.1f} s")
    rule = " (solid pieces: 100 once they form one region)" if env.material.rigid else ""
    print(
        f"CS {result.cs_before_post:.2f}{rule}  (sim time {env.sim_time_s:.1f} s, stop: "
        f"{result.stop_reason})"
    )
    if writer:
        env.stop_recording()
        print(f"wrote {writer.close()}")
    return 0
