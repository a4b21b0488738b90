"""Clean a stain in the 2D proxy through the executor protocol (the demo loop).

The same runner that drives the simulated and the real UR7e drives the pymunk proxy:
perceive -> plan -> ASPI -> execute -> scrape, until fewer than 100 stain pixels remain,
then the post-processing primitives.  Every step is logged to a run folder that
``pushwiper report RUN`` summarises.

    python examples/01_clean_in_proxy.py                       # policy planner, ketchup
    python examples/01_clean_in_proxy.py --planner expert --material peanut_butter
    python examples/01_clean_in_proxy.py --planner policy_guard --material solid --layout solid
"""

from __future__ import annotations

import argparse
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--planner",
        default="policy",
        help="a registered planner (pushwiper planners): policy | policy_guard | "
        "policy_proxy | teacher | expert | po | po_synth | fc",
    )
    ap.add_argument("--layout", default="simple", help="simple | complex | solid | a mask PNG")
    ap.add_argument("--material", default="ketchup")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max_strokes", type=int, default=12)
    ap.add_argument("--no_post", action="store_true", help="skip the post-processing phase")
    ap.add_argument("--output_dir", default="runs/clean_in_proxy")
    args = ap.parse_args()

    from pushwiper.planning import make_planner
    from pushwiper.registry import make_executor
    from pushwiper.run_report import (
        layout_label,
        load_run,
        new_run_dir,
        summary_text,
        write_pictures,
    )
    from pushwiper.runner import clean
    from pushwiper.sim import get_material
    from pushwiper.stop_rule import clean_kwargs

    # a mask PNG names the run by its stem (never folders nested inside the name)
    label = layout_label(args.layout)
    run_dir = new_run_dir(
        args.output_dir,
        f"{args.planner}_{args.material}_{label}_{args.seed}_{time.strftime('%H%M%S')}",
    )
    executor = make_executor("sim", seed=args.seed, layout=args.layout, material=args.material)
    rigid = get_material(args.material).rigid
    planner = make_planner(args.planner, seed=args.seed)
    if hasattr(planner, "bind"):  # policy_proxy / policy_guard: the stain's material
        planner.bind(executor)
    t0 = time.perf_counter()
    result = clean(
        executor,
        planner,
        max_strokes=args.max_strokes,
        # solid pieces are gathered, not wiped off (paper Sec. IV-D)
        post_process=not args.no_post and not rigid,
        run_dir=run_dir,
        meta={"layout": args.layout, "material": args.material, "seed": args.seed},
        **clean_kwargs(rigid),  # solids: done once the pieces form one region
    )
    wall = time.perf_counter() - t0
    run = load_run(run_dir)
    print(summary_text(run))
    for p in write_pictures(run):
        print(f"wrote        {p}")
    print(f"wall time    {wall:.1f} s for {result.sim_time_s:.0f} s of simulated cleaning")


if __name__ == "__main__":
    main()
