"""How often the executor refuses a planner's strokes before they move, in the flat proxy.

Runs the planner to the stop rule (or ``--max_strokes``) on every combination of layout
seed ``0 .. --seeds - 1``, paste (ketchup, peanut butter) and layout (simple, complex),
through :func:`pushwiper.runner.clean` and the ``sim`` executor (no post-processing),
and counts the refusals the runner met (each refused stroke is replanned; a planner that
returns the same stroke is refused again, and the fourth refusal in a row ends the
run).  It
prints one line per run that met a refusal and a total:

    python scripts/refusal_census.py [--planner po_synth] [--seeds 15] [--max_strokes 12]

A refusal here is almost always a path that leaves the work area (the proxy executor
checks nothing else a planner can break); docs/evaluation.md, "Planners", gives the
census of ``po_synth`` before and after its margin widening.
"""

from __future__ import annotations

import argparse
import time


def census(planner: str, seeds: int, max_strokes: int) -> dict:
    """Runs, strokes, refusals, runs with a refusal and runs ended by refusals."""
    from pushwiper.executors.sim import SimExecutor
    from pushwiper.planning import make_planner
    from pushwiper.runner import clean

    out = {"runs": 0, "strokes": 0, "refusals": 0, "runs_refused": 0, "ended_refused": 0}
    for seed in range(seeds):
        for material in ("ketchup", "peanut_butter"):
            for layout in ("simple", "complex"):
                ex = SimExecutor(seed=seed, layout=layout, material=material)
                res = clean(
                    ex,
                    make_planner(planner, seed=seed),
                    max_strokes=max_strokes,
                    post_process=False,
                )
                out["runs"] += 1
                out["strokes"] += res.n_strokes
                out["refusals"] += len(res.refusals)
                out["runs_refused"] += bool(res.refusals)
                out["ended_refused"] += res.stop_reason == "refused"
                if res.refusals:
                    print(
                        f"seed {seed} {material} {layout}: {res.stop_reason}, "
                        f"{len(res.refusals)} refused; first: {res.refusals[0]}"
                    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planner", default="po_synth", help="a registered planner name")
    ap.add_argument("--seeds", type=int, default=15, help="layout seeds 0 .. N-1")
    ap.add_argument("--max_strokes", type=int, default=12)
    args = ap.parse_args()
    if args.seeds < 1 or args.max_strokes < 1:
        ap.error("--seeds and --max_strokes must be >= 1")
    t0 = time.perf_counter()
    c = census(args.planner, args.seeds, args.max_strokes)
    print(
        f"{args.planner}: {c['runs']} runs, {c['strokes']} strokes, {c['refusals']} refusals, "
        f"{c['runs_refused']} runs with a refusal, {c['ended_refused']} ended by refusals "
        f"({time.perf_counter() - t0:.0f} s)"
    )


if __name__ == "__main__":
    main()
