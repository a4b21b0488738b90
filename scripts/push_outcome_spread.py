"""How far one push's outcome spreads: across policy samples vs millimetre shifts of one.

For each held-out case (the closed-loop bench's task seeds, default capture pose) the
shipped policy draws ``--samples`` strokes for the first mask; each is pushed once
(+ scrape) in its own copy of the episode (``StainEnv.clone()``) and the CS after it is
read.  Then the first sample is shifted rigidly by a random (dx, dy) ~ N(0, sigma) per
axis, ``--samples`` times for each ``--jitter_mm`` sigma, and pushed the same way.

Per source it prints, as the mean over the cases:

* ``best - mean``: what choosing the best of the strokes gains over a random one
  [CS points] (an oracle's one-push selection gain);
* ``sd``: the standard deviation of the CS after the push [points];
* ``stop split``: cases where the stop rule fires after some strokes but not all.

If mm shifts of one stroke spread the outcome as widely as different samples do, the
proxy is chaotic at the scale of an imitation error and choosing among samples exploits
noise; if they spread it far less, samples differ by strategy (where and which way to
push), which a better choice can exploit.

    python scripts/push_outcome_spread.py [--cases 20] [--samples 8] [--jitter_mm 1,3]
        [--materials ketchup,peanut_butter] [--seed 1] [--jobs 2] [--picture PNG]
"""

from __future__ import annotations

import argparse
import logging
import statistics
import sys

MATERIAL_CELL = {"ketchup": 0, "peanut_butter": 2}  # the closed-loop bench's cell index


def case_outcomes(job: tuple) -> dict[str, list[tuple[float, bool] | None]]:
    """CS after one push (and whether the stop rule then holds) for every stroke of one
    case: ``{"samples": [...], "1.0 mm": [...], ...}``; None for a refused stroke."""
    material, i, block, samples, jitters_mm = job
    import numpy as np
    import torch

    torch.set_num_threads(1)
    from pushwiper.errors import InvalidInputError, TrajectoryRefused
    from pushwiper.policy.closed_loop import Task
    from pushwiper.policy.planner import Planner
    from pushwiper.stroke import Stroke

    layout = "simple" if i % 2 == 0 else "complex"
    seed = block * 100_000 + 1000 * (MATERIAL_CELL[material] + i % 2) + i
    env, _ = Task(f"{material}/{layout}/{i}", material, layout, seed, None).make_env(None)
    planner = Planner(num_samples=1)
    planner.reset(seed)
    obs = env.observation()
    q_th = env.config.q_th_px

    def push(stroke: Stroke) -> tuple[float, bool] | None:
        twin = env.clone()
        try:
            _, _, _, _, info = twin.step(stroke)
        except TrajectoryRefused:
            return None
        return float(info["cs"]), bool(info["stop_pixels"] < q_th)

    strokes = [planner.plan(obs) for _ in range(samples)]
    out: dict[str, list] = {"samples": [push(s) for s in strokes]}
    out["_picture"] = [obs.mask, env.frame, [np.asarray(s.actions) for s in strokes]]
    rng = np.random.default_rng(seed)
    first = np.asarray(strokes[0].actions)
    for mm in jitters_mm:
        rows = []
        for _ in range(samples):
            shifted = first.copy()
            shifted[:, :2] += rng.normal(0.0, mm * 1e-3, 2)
            try:
                rows.append(push(Stroke(shifted, bounds_m=strokes[0].bounds_m)))
            except InvalidInputError:  # shifted out of the work area
                rows.append(None)
        out[f"{mm:g} mm"] = rows
    return out


def summarise(results: list[dict]) -> list[tuple[str, float, float, int, int]]:
    """(source, mean best - mean, mean sd, stop-split cases, cases) per source."""
    rows = []
    for key in (k for k in results[0] if not k.startswith("_")):
        gains, sds, split, n = [], [], 0, 0
        for r in results:
            ok = [o for o in r[key] if o is not None]
            if len(ok) < 2:
                continue
            cs = [o[0] for o in ok]
            stops = sum(o[1] for o in ok)
            n += 1
            gains.append(max(cs) - statistics.mean(cs))
            sds.append(statistics.stdev(cs))
            split += 0 < stops < len(ok)
        rows.append((key, statistics.mean(gains), statistics.mean(sds), split, n))
    return rows


def picture(path: str, panels: list[tuple[str, dict]]) -> None:
    """PNG of each panel's first mask with its policy samples drawn as sponge-centre
    paths (dot: start), coloured from red (lowest CS after the push) to green (highest),
    each labelled with that CS (``*``: the stop rule holds after it)."""
    import cv2
    import numpy as np

    from pushwiper._io import write_png

    tiles = []
    for title, case in panels:
        mask, frame, strokes = case["_picture"]
        img = np.full((*mask.shape, 3), 255, np.uint8)
        img[mask] = (150, 150, 150)
        outcomes = case["samples"]
        cs = [o[0] for o in outcomes if o is not None]
        lo, hi = (min(cs), max(cs)) if cs else (0.0, 1.0)
        for a, o in zip(strokes, outcomes, strict=True):
            if o is None:
                continue
            f = (o[0] - lo) / (hi - lo) if hi > lo else 1.0
            rgb = (int(220 * (1 - f)), int(170 * f), 40)
            px = np.round(frame.metres_to_pixels(a[:, :2])).astype(np.int32)
            cv2.polylines(img, [px], False, rgb, 3, cv2.LINE_AA)
            cv2.circle(img, tuple(int(v) for v in px[0]), 7, rgb, -1, cv2.LINE_AA)
            label = f"{o[0]:.0f}{'*' if o[1] else ''}"
            cv2.putText(img, label, tuple(int(v) + 8 for v in px[-1]), 0, 0.6, rgb, 2)
        cv2.putText(img, title, (10, 30), 0, 0.8, (0, 0, 0), 2)
        tiles.append(img)
    write_png(path, np.hstack(tiles))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", type=int, default=20, help="cases per material (simple, complex)")
    p.add_argument("--samples", type=int, default=8, help="strokes per source and case")
    p.add_argument("--jitter_mm", default="1,3", help="comma-separated shift sigmas [mm]")
    p.add_argument("--materials", default="ketchup,peanut_butter")
    p.add_argument("--seed", type=int, default=1, help="held-out task seed block (>= 1)")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument(
        "--picture", default=None, help="PNG path: the first case of each paste, samples drawn"
    )
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    materials = [m for m in args.materials.split(",") if m]
    for m in materials:
        if m not in MATERIAL_CELL:
            p.error(f"--materials: {m!r} is not one of {sorted(MATERIAL_CELL)}")
    jitters = [float(v) for v in args.jitter_mm.split(",") if v]
    if args.cases < 1 or args.samples < 2 or any(j <= 0 for j in jitters):
        p.error("--cases must be >= 1, --samples >= 2 and every --jitter_mm > 0")
    panels = []
    print("| material | strokes | best - mean CS | sd of CS | stop split (cases) |")
    print("|---|---|---|---|---|")
    for m in materials:
        jobs = [(m, i, args.seed, args.samples, jitters) for i in range(args.cases)]
        if args.jobs > 1:
            import multiprocessing as mp

            from pushwiper._workers import worker_init

            with mp.get_context("spawn").Pool(args.jobs, initializer=worker_init) as pool:
                results = pool.map(case_outcomes, jobs, chunksize=1)
        else:
            results = [case_outcomes(j) for j in jobs]
        panels.append((f"{m}, case 0: CS after one push", results[0]))
        for key, gain, sd, split, n in summarise(results):
            label = (
                f"{args.samples} policy samples" if key == "samples" else f"sample 1 shifted, {key}"
            )
            print(f"| {m} | {label} | {gain:.1f} | {sd:.1f} | {split} / {n} |")
    if args.picture:
        picture(args.picture, panels)
        print(f"wrote {args.picture}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
