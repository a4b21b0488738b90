"""Benchmark ``ProxyScoredPolicy.plan`` (policy_proxy) settings against the plain policy.

Run:  python benchmarks/bench_policy_proxy.py [--layouts 6] [--rounds 3] [--solid]

In one process and in alternating rounds (so load hits all alike) it times the first
plan on ``--layouts`` complex layouts (ketchup and peanut butter in turn, task seeds
100..; ``--solid``: the five-disk solid layouts, where the guard checks that a push
lowers J) with:

* the plain shipped policy (one sample, ``Planner.plan``: the baseline);
* policy_proxy at its defaults (8 samples, depth 2, 4 children each: up to 40 simulated
  pushes), with a beam of 3 (``width=3``: up to 20), with 4 samples and 2 children (up
  to 12), and at depth 1 (8);
* the guarded policy (``GuardedPolicy``, policy_guard: up to 4 draws, one simulated push
  each, the first that does not end the gathering early is played);

with the settings a user gets (the planners' own thread count: one intra-op thread),
and prints the median per plan, its ratio to the plain policy and to the default, and
the mean number of pushes simulated per plan.  Cleaning scores of these settings are
measured by ``bench_plan_closed_loop.py --select proxy`` (docs/policy.md).
"""

from __future__ import annotations

import argparse
import statistics
import time

from _timing import machine_line, ratio_line  # benchmarks/ is on sys.path as a script

SETTINGS = {
    "default (K 8, depth 2, 4 children)": {},
    "beam of 3 (width=3)": {"width": 3},
    "K 4, 2 children": {"num_samples": 4, "child_samples": 2},
    "depth 1 (K 8)": {"depth": 1},
}
#: GuardedPolicy settings (a ProxyScoredPolicy that stops at the first acceptable draw)
GUARDED = {"guarded (<= 4 draws)": {}}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--layouts", type=int, default=6, help="complex layouts timed per round")
    p.add_argument("--rounds", type=int, default=3, help="alternating rounds")
    p.add_argument("--solid", action="store_true", help="solid pieces instead of pastes")
    args = p.parse_args()

    from pushwiper.guarded_policy import GuardedPolicy
    from pushwiper.policy.planner import Planner
    from pushwiper.proxy_scored import ProxyScoredPolicy
    from pushwiper.sim import StainEnv

    envs = []
    for i in range(args.layouts):
        env = StainEnv()
        material = "solid" if args.solid else ("ketchup", "peanut_butter")[i % 2]
        layout = "solid" if args.solid else "complex"
        env.reset(seed=100 + i, options={"layout": layout, "material": material})
        envs.append(env)
    planners = {"plain policy (K 1)": Planner(seed=0, num_threads=None)}
    planners.update({k: ProxyScoredPolicy(seed=0, **kw) for k, kw in SETTINGS.items()})
    planners.update({k: GuardedPolicy(seed=0, **kw) for k, kw in GUARDED.items()})
    for pl in planners.values():  # warm-up: load, trace, first rebuild
        if isinstance(pl, ProxyScoredPolicy):
            pl.bind(envs[0])
        pl.plan(envs[0].observation())
        if isinstance(pl, ProxyScoredPolicy):
            pl.stats["plans"] = pl.stats["simulated_strokes"] = 0
    times: dict[str, list[float]] = {k: [] for k in planners}
    names = list(planners)
    for r in range(args.rounds):
        for env in envs:
            obs = env.observation()
            order = names[r % len(names) :] + names[: r % len(names)]
            for name in order:
                pl = planners[name]
                pl.reset(0)
                if isinstance(pl, ProxyScoredPolicy):
                    pl.bind(env)
                t0 = time.perf_counter()
                pl.plan(obs)
                times[name].append(time.perf_counter() - t0)

    print(machine_line())
    base_name = "plain policy (K 1)"
    base = statistics.median(times[base_name])
    default_name = next(iter(SETTINGS))
    default = statistics.median(times[default_name])
    kind = "solid" if args.solid else "complex"
    print(f"\nfirst plan of {args.layouts} {kind} layouts x {args.rounds} rounds, medians:")
    print(ratio_line(base_name, base, base_name, base))
    for name in (*SETTINGS, *GUARDED):
        t = statistics.median(times[name])
        pl = planners[name]
        sims = pl.stats["simulated_strokes"] / max(pl.stats["plans"], 1)
        print(
            f"{ratio_line(name, t, base_name, base)}; {t / default:.2f}x the default; "
            f"{sims:.1f} pushes simulated per plan"
        )


if __name__ == "__main__":
    main()
