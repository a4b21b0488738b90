"""Closed loop in the proxy: the diffusion policy vs its teacher on held-out seeds.

Run:  python benchmarks/bench_plan_closed_loop.py [--per_cell 8] [--seed 1]
      [--max_strokes 12] [--num_samples 8] [--teacher lookahead|lookahead_mask|expert]
      [--capture fixed|varied] [--checkpoint DIR] [--jobs 2] [--no_teacher]
      [--select predicted|guard|proxy] [--depth 1|2] [--child_samples 4] [--width W]
      [--proxy_material peanut_butter]
      [--q_th_shape 96,96|full]

Each planner runs perceive -> plan -> push -> scrape until the stain is below q_th
(100 px on the 96 x 96 map, the stop rule), the planner finds nothing to improve, or
``max_strokes`` pushes, on the same tasks: ketchup and peanut butter, simple and
complex layouts, task seeds ``seed * 100000 + 1000 c + i`` (the shipped checkpoint's
demonstrations use seed block 0, so seed >= 1 is held out).  Prints mean CS per cell,
the gap, the median strokes and how often the stop rule was reached.  ``--no_teacher``
runs the policy alone (a minute for ``--per_cell 40``: the way to compare checkpoints).
``--q_th_shape full`` counts the stop rule on the full-resolution mask instead of the
96 x 96 map (``SimConfig.q_th_shape``; every planner, the teacher's simulations included,
then stops by that rule): the comparison as a function of where the stop fires.
"""

from __future__ import annotations

import argparse
import statistics
import time

from _timing import machine_line  # benchmarks/ is on sys.path as a script

from pushwiper.commands._args import add_stop_map_argument
from pushwiper.policy.closed_loop import CELLS
from pushwiper.stop_rule import describe


def _one(job: tuple) -> tuple:
    name, task, args = job
    import torch

    torch.set_num_threads(1)
    from pushwiper.policy.closed_loop import run_task
    from pushwiper.sim import SimConfig
    from pushwiper.stop_rule import stop_pixels

    if name == "teacher":
        if args.teacher == "expert":
            from pushwiper.expert import ExpertPlanner

            planner = ExpertPlanner(seed=task.seed)
        elif args.teacher == "lookahead_mask":
            planner = _mask_teacher(task.seed)
        else:
            from pushwiper.teacher import LookaheadTeacher

            planner = LookaheadTeacher(seed=task.seed)  # the demonstrator's settings
    elif args.select == "guard":
        from pushwiper.guarded_policy import GuardedPolicy

        planner = GuardedPolicy(
            args.checkpoint,
            num_samples=args.num_samples,
            max_left=args.max_left,
            material=args.proxy_material,
            seed=task.seed,
        )
    elif args.select == "proxy":
        from pushwiper.proxy_scored import ProxyScoredPolicy

        planner = ProxyScoredPolicy(
            args.checkpoint,
            num_samples=args.num_samples,
            depth=args.depth,
            child_samples=args.child_samples,
            width=args.width,
            material=args.proxy_material,
            seed=task.seed,
        )
    else:
        planner = _policy(args.checkpoint, task.seed, args.num_samples)
    sim_config = SimConfig(q_th_shape=args.q_th_shape)
    r = run_task(task, planner, max_strokes=args.max_strokes, sim_config=sim_config)
    # the stop map (at the episode's stop-rule resolution) before the last push
    last = stop_pixels(r.masks[-1], args.q_th_shape) if r.masks else None
    return name, task, r.cs, len(r.actions), r.stop_reason, r.plan_seconds, last


def _mask_teacher(seed: int):
    """The look-ahead teacher planning, at every step, in a proxy rebuilt from the mask
    alone (the episode's material and view; no film, volumes or sponge load): how much
    of its lead rests on the hidden state the policy cannot see."""
    from pushwiper.sim import StainEnv
    from pushwiper.teacher import LookaheadTeacher

    class MaskTeacher(LookaheadTeacher):
        def bind(self, env):
            self.episode = env
            return super().bind(env)

        def plan(self, obs=None):
            ep = self.episode
            twin = StainEnv(ep.base_config)
            twin.reset(
                seed=0,
                options={
                    "layout": ep.mask(),
                    "material": ep.material,
                    "capture_pose": ep.T_base_cap,
                },
            )
            self.env = twin
            return super().plan(obs)

    return MaskTeacher(seed=seed)


_POLICIES: dict = {}


def _policy(checkpoint, seed: int, num_samples: int):
    from pushwiper.policy.planner import Planner

    if checkpoint not in _POLICIES:
        _POLICIES[checkpoint] = Planner(checkpoint, num_samples=num_samples)
    p = _POLICIES[checkpoint]
    p.reset(seed)
    return p


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--per_cell", type=int, default=8, help="tasks per material x layout cell")
    p.add_argument("--seed", type=int, default=1, help="held-out task seed block")
    p.add_argument("--max_strokes", type=int, default=12)
    p.add_argument("--num_samples", type=int, default=8, help="policy samples per plan")
    p.add_argument(
        "--teacher",
        choices=("lookahead", "lookahead_mask", "expert"),
        default="lookahead",
        help="lookahead_mask: the teacher planning in a proxy rebuilt from the mask alone",
    )
    p.add_argument("--capture", choices=("fixed", "varied"), default="fixed")
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--jobs", type=int, default=1, help="worker processes")
    p.add_argument("--no_teacher", action="store_true", help="run the policy alone")
    p.add_argument(
        "--select",
        choices=("predicted", "proxy", "guard"),
        default="predicted",
        help="how the policy picks among its K samples: the mask-space predicted J "
        "(Planner), one push each in a proxy rebuilt from the mask (ProxyScoredPolicy), "
        "or the first that does not end the gathering early in that proxy (GuardedPolicy)",
    )
    p.add_argument(
        "--max_left",
        type=float,
        default=0.10,
        help="--select guard: share of the stain a push may leave when it ends the gathering",
    )
    p.add_argument(
        "--proxy_material",
        default=None,
        help="--select guard|proxy: rebuild every paste as this material (default: the task's)",
    )
    p.add_argument("--depth", type=int, default=2, help="--select proxy: pushes looked ahead")
    p.add_argument(
        "--child_samples", type=int, default=4, help="--select proxy: strokes per state at depth 2"
    )
    p.add_argument(
        "--width", type=int, default=None, help="--select proxy: first strokes expanded (beam)"
    )
    add_stop_map_argument(p)
    args = p.parse_args()
    if args.proxy_material is not None:
        from pushwiper.sim import get_material

        if args.select not in ("guard", "proxy"):
            p.error("--proxy_material is read by --select guard and --select proxy only")
        if get_material(args.proxy_material).rigid:  # an unknown name fails here
            p.error(f"--proxy_material must be a paste or a liquid, not {args.proxy_material!r}")

    print(machine_line())
    from pushwiper.policy.closed_loop import cell_tasks

    rng_tasks = cell_tasks(args.per_cell, args.seed, vary_capture=args.capture == "varied")
    names = ("policy",) if args.no_teacher else ("teacher", "policy")
    jobs = [(name, t, args) for t in rng_tasks for name in names]
    t0 = time.perf_counter()
    if args.jobs > 1:
        import multiprocessing as mp

        from pushwiper._workers import worker_init

        with mp.get_context("spawn").Pool(args.jobs, initializer=worker_init) as pool:
            results = pool.map(_one, jobs, chunksize=1)
    else:
        results = [_one(j) for j in jobs]
    wall = time.perf_counter() - t0

    if args.no_teacher:
        _policy_table(results, args, wall)
        return
    label = {"teacher": f"teacher ({args.teacher})", "policy": _policy_label(args)}
    print(
        f"\n| material | layout | n | {label['teacher']} CS | {label['policy']} CS | "
        "policy - teacher | strokes teacher / policy (median) | stop rule reached t / p |"
    )
    print("|---|---|---|---|---|---|---|---|")
    plan_times = {"teacher": [], "policy": []}
    summary = {}
    for mat, lay in CELLS:
        per = {
            n: [r for r in results if r[0] == n and r[1].material == mat and r[1].layout == lay]
            for n in ("teacher", "policy")
        }
        cs = {n: [r[2] for r in v] for n, v in per.items()}
        st = {n: statistics.median([r[3] for r in v]) for n, v in per.items()}
        q = {n: sum(r[4] == "q_th" for r in v) for n, v in per.items()}
        for n, v in per.items():
            for r in v:
                plan_times[n] += r[5]
        e, y = statistics.mean(cs["teacher"]), statistics.mean(cs["policy"])
        se = statistics.stdev(cs["teacher"]) if len(cs["teacher"]) > 1 else 0.0
        sy = statistics.stdev(cs["policy"]) if len(cs["policy"]) > 1 else 0.0
        summary[(mat, lay)] = (e, y)
        print(
            f"| {mat} | {lay} | {len(cs['teacher'])} | {e:.1f} ± {se:.1f} | {y:.1f} ± {sy:.1f} "
            f"| {y - e:+.1f} | {st['teacher']:.1f} / {st['policy']:.1f} "
            f"| {q['teacher']}/{len(cs['teacher'])} / {q['policy']}/{len(cs['policy'])} |"
        )
    for mat in ("ketchup", "peanut_butter"):
        rows = [r for r in results if r[1].material == mat]
        t = [r[2] for r in rows if r[0] == "teacher"]
        y = [r[2] for r in rows if r[0] == "policy"]
        ts = [r[3] for r in rows if r[0] == "teacher"]
        ys = [r[3] for r in rows if r[0] == "policy"]
        print(
            f"{mat}: teacher {statistics.mean(t):.1f}, policy {statistics.mean(y):.1f} "
            f"({statistics.mean(y) - statistics.mean(t):+.1f}); median strokes "
            f"{statistics.median(ts):.1f} / {statistics.median(ys):.1f}; stop-map px before "
            f"the last push {_last_px(rows, 'teacher')} / {_last_px(rows, 'policy')}"
        )
    print(
        f"\nmax_strokes {args.max_strokes}, held-out seed block {args.seed}, stop rule on "
        f"{describe(args.q_th_shape)}, capture "
        f"{args.capture}, plan median teacher {statistics.median(plan_times['teacher']):.2f} s, "
        f"policy {statistics.median(plan_times['policy']) * 1e3:.0f} ms, "
        f"{args.jobs} job(s), total {wall:.0f} s"
    )


def _last_px(rows: list, name: str) -> str:
    """Median (and share below 120) of the stop-map px the last push started from: the
    stop rule (< 100 px on the 96 x 96 map) fires during that push, so a start just above
    100 means the gathering was brought to the threshold before it was ended."""
    v = [r[6] for r in rows if r[0] == name and r[6] is not None]
    if not v:
        return "-"
    return f"{statistics.median(v):.0f} (< 120: {sum(x < 120 for x in v) / len(v):.0%})"


def _policy_label(args) -> str:
    twin = "" if args.proxy_material is None else f", every paste as {args.proxy_material}"
    if args.select == "guard":
        return f"policy guarded (<= {args.num_samples} draws, max_left {args.max_left:g}{twin})"
    if args.select != "proxy":
        return f"policy K={args.num_samples}"
    beam = "" if args.width is None else f", width {args.width}"
    return f"policy K={args.num_samples} proxy-scored, depth {args.depth}{beam}{twin}"


def _policy_table(results: list, args, wall: float) -> None:
    """The policy's rows alone (``--no_teacher``)."""
    print(f"\n| material | layout | n | {_policy_label(args)} CS | strokes (median) | stop rule |")
    print("|---|---|---|---|---|---|")
    for mat, lay in CELLS:
        v = [r for r in results if r[1].material == mat and r[1].layout == lay]
        cs = [r[2] for r in v]
        sd = statistics.stdev(cs) if len(cs) > 1 else 0.0
        print(
            f"| {mat} | {lay} | {len(v)} | {statistics.mean(cs):.1f} ± {sd:.1f} "
            f"| {statistics.median(r[3] for r in v):.1f} | {sum(r[4] == 'q_th' for r in v)}/{len(v)} |"
        )
    for mat in ("ketchup", "peanut_butter"):
        v = [r for r in results if r[1].material == mat]
        print(
            f"{mat}: policy {statistics.mean(r[2] for r in v):.1f}, median strokes "
            f"{statistics.median(r[3] for r in v):.1f}; stop-map px before the last push "
            f"{_last_px(v, 'policy')}"
        )
    plans = [t for r in results for t in r[5]]
    print(
        f"\ncheckpoint {args.checkpoint or 'shipped'}, max_strokes {args.max_strokes}, held-out "
        f"seed block {args.seed}, stop rule on {describe(args.q_th_shape)}, capture {args.capture}, "
        "plan median "
        f"{statistics.median(plans) * 1e3:.0f} ms, {args.jobs} job(s), total {wall:.0f} s"
    )


if __name__ == "__main__":
    main()
