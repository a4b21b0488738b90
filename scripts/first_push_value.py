"""What a policy's first push is worth: K samples, each finished by the teacher.

For held-out first states (task seeds ``seed * 100000 + 1000 c + i``, as in
``benchmarks/bench_plan_closed_loop.py``; the default capture pose), the look-ahead
teacher plays the episode to the stop rule once (its CS), and the policy draws K first
strokes.  Each stroke is pushed (+ scrape) in a copy of the proxy, and the teacher
then plays that copy to the stop rule (cap ``--max_strokes``).  Per material it prints:

* ``teacher``: the teacher's own CS;
* ``policy first, teacher after``: the mean over samples and layouts of the CS when
  only the first push is the policy's (the value of its first push);
* ``best of K``: the mean over layouts of the best sample's value;
* ``stop after 1``: how often a sample reaches the stop rule (< 100 px on the 96 x 96
  map) in one push, and the mean CS those samples end with;
* ``continue``: the mean value of the samples that do not.

It separates the first push from the rest of the episode with far less noise than the
closed loop (K samples per state instead of one episode), and it says whether a gap
comes from pushes that end the gathering early.

    python scripts/first_push_value.py [--checkpoint DIR] [--per_cell 10] [--samples 8]
        [--materials peanut_butter ketchup] [--seed 1] [--jobs 2]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time


def _teacher_to_stop(env, info: dict, seed: int, max_strokes: int) -> float:
    """CS after the look-ahead teacher plays ``env`` to the stop rule (or gives up)."""
    from pushwiper.errors import NothingToClean
    from pushwiper.stop_rule import Q_TH_PX
    from pushwiper.teacher import LookaheadTeacher

    n = 0
    while info["stop_pixels"] >= Q_TH_PX and n < max_strokes:
        try:
            stroke = LookaheadTeacher(env, seed=seed).plan()
        except NothingToClean:
            break
        _, _, terminated, _, info = env.step(stroke)
        n += 1
        if terminated:
            break
    return float(env.cleaning_score(info["stain_pixels"]))


def _one(job: tuple) -> dict:
    material, layout, seed, args = job
    import torch

    torch.set_num_threads(1)
    from pushwiper.policy.closed_loop import Task
    from pushwiper.policy.planner import Planner
    from pushwiper.stop_rule import Q_TH_PX
    from pushwiper.stroke import Stroke

    task = Task(f"{material}/{layout}/{seed}", material, layout, seed, None)
    env, info = task.make_env()
    teacher = _teacher_to_stop(env.clone(), dict(info), seed, args.max_strokes)
    obs = env.observation()
    planner = Planner(args.checkpoint, seed=seed)
    strokes = planner.sample_strokes(
        obs.mask, obs.T_base_cap, obs.frame, num_samples=args.samples, seed=seed
    )
    samples = []
    for actions in strokes:
        twin = env.clone()
        _, _, terminated, _, after = twin.step(Stroke(actions, obs.frame.bounds_m, {}))
        stop = after["stop_pixels"] < Q_TH_PX
        if terminated:
            value = float(twin.cleaning_score(after["stain_pixels"]))
        else:
            value = _teacher_to_stop(twin, after, seed, args.max_strokes - 1)
        samples.append((stop, value))
    return {"material": material, "layout": layout, "teacher": teacher, "samples": samples}


def _table(rows: list[dict], k: int) -> list[str]:
    out = [
        "| material | layouts | teacher | policy first, teacher after | best of "
        f"{k} | stop after 1 (share, CS) | continue (CS) |",
        "|---|---|---|---|---|---|---|",
    ]
    for material in dict.fromkeys(r["material"] for r in rows):
        rs = [r for r in rows if r["material"] == material]
        vals = [v for r in rs for _, v in r["samples"]]
        stop = [v for r in rs for s, v in r["samples"] if s]
        cont = [v for r in rs for s, v in r["samples"] if not s]
        best = [max(v for _, v in r["samples"]) for r in rs]

        def mean(x: list[float]) -> str:
            return f"{statistics.mean(x):.1f}" if x else "-"

        out.append(
            f"| {material} | {len(rs)} | {mean([r['teacher'] for r in rs])} | {mean(vals)} "
            f"| {mean(best)} | {len(stop) / len(vals):.2f}, {mean(stop)} | {mean(cont)} |"
        )
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default=None, help="policy checkpoint (default: shipped)")
    p.add_argument("--per_cell", type=int, default=10, help="layouts per material x layout")
    p.add_argument("--samples", type=int, default=8, help="policy first strokes per layout")
    p.add_argument(
        "--materials", nargs="+", default=["peanut_butter", "ketchup"], help="pastes to run"
    )
    p.add_argument("--seed", type=int, default=1, help="held-out task seed block (>= 1)")
    p.add_argument("--max_strokes", type=int, default=12)
    p.add_argument("--jobs", type=int, default=2, help="worker processes")
    args = p.parse_args()
    if args.per_cell < 1 or args.samples < 1 or args.jobs < 1 or args.max_strokes < 2:
        p.error("--per_cell, --samples and --jobs must be >= 1, --max_strokes >= 2")
    if args.seed < 1:
        p.error("--seed must be >= 1: block 0 holds the shipped demonstrations")
    cell = {"ketchup": 0, "peanut_butter": 2}
    jobs = []
    for material in args.materials:
        if material not in cell:
            p.error(f"--materials: expected ketchup or peanut_butter, got {material!r}")
        for c, layout in enumerate(("simple", "complex")):
            for i in range(args.per_cell):
                seed = args.seed * 100_000 + 1000 * (cell[material] + c) + i
                jobs.append((material, layout, seed, args))
    from pushwiper._workers import pool_map

    t0 = time.perf_counter()
    done = [0]

    def progress(_k: int, _row) -> None:  # a layout takes 10-60 s: say so as each ends
        done[0] += 1
        print(
            f"layout {done[0]}/{len(jobs)} done ({time.perf_counter() - t0:.0f} s)",
            file=sys.stderr,
            flush=True,
        )

    rows = pool_map(_one, jobs, args.jobs, on_result=progress)
    for line in _table(rows, args.samples):
        print(line)
    print(
        f"\ncheckpoint {args.checkpoint or 'shipped'}, seed block {args.seed}, "
        f"{args.samples} samples per layout, {args.jobs} job(s), "
        f"{time.perf_counter() - t0:.0f} s"
    )


if __name__ == "__main__":
    main()
