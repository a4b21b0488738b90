"""Where the plain policy's gap to its teacher comes from: fit, replay, execution noise, DAgger.

Four measurements, each printed as a Markdown table:

* ``fit``: for every push of a dataset (``--dataset``, a ``pushwiper collect`` folder),
  K policy samples of its mask and p_cap.  It prints the distance of their sponge-centre
  paths to the demonstrated stroke (the mean over the 16 actions, metres of the training
  frame, shown in mm): the mean over the K samples and the nearest one.  It also prints
  the x0-prediction loss at diffusion step t (of 100) with each push's own condition and
  with the condition of another push (a fixed permutation).  At a high t the noisy actions
  say almost nothing, so the loss is what the mask and p_cap leave unexplained.
* ``replay``: the plain policy (one sample a plan) in closed loop on the protocol tasks
  of seed blocks ``--blocks`` (:func:`pushwiper.policy.closed_loop.protocol_tasks`, their
  capture poses varied as in the demonstrations).  Block 0 holds the tasks the shipped
  demonstrations were collected on, so it is the policy on its own training tasks.
  With ``--dataset`` (a collection of the same tasks) each episode is set beside its
  demonstration: the mean CS difference where the policy made as many pushes as the
  demonstration, fewer or more.
* ``noise``: the look-ahead teacher in closed loop on the held-out cells of
  ``benchmarks/bench_plan_closed_loop.py`` (seed block ``--seed``, default capture pose).
  Every push it plays is shifted rigidly by a fresh N(0, sigma) per axis.  This shows how
  much of its score survives an imitation error of that size.
* ``dagger``: for a dataset that holds the teacher's demonstrations and a DAgger round
  on the same tasks (``pushwiper collect --dagger CHECKPOINT`` with the demonstrations'
  seed, episode keys ``<key>`` and ``dagger/<key>``).  It prints how far the samples of a
  policy (``--checkpoint``: the one that drove the round, or one trained on it) lie from
  the teacher's labels at the pushes after the first, on the teacher's own states and on
  the states the driving policy visited.  It also sets the teacher's label at push
  ``--push`` of its own episode beside its label at the same push of the DAgger episode:
  the two states differ only by what the policy's earlier pushes did differently.

    python scripts/imitation_gap.py fit --dataset DEMOS [--checkpoint DIR] [--samples 8]
    python scripts/imitation_gap.py replay [--checkpoint DIR] [--blocks 0,1] [--dataset DEMOS]
    python scripts/imitation_gap.py noise [--per_cell 10] [--sigma_mm 0,5,10,20] [--jobs 2]
    python scripts/imitation_gap.py dagger --dataset DEMOS+ROUND --checkpoint DIR [--push 1]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

#: Diffusion steps (of the 100 training steps) at which ``fit`` reports the loss.
LOSS_STEPS = (10, 60, 90)


def path_distances_mm(samples: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(K,) mean distance [mm] between each sample's sponge-centre path and the target's.

    ``samples`` is (K, n, 3) and ``target`` is (n, 3): actions (x [m], y [m], dtheta
    [rad]); the distance is taken action by action in x, y and averaged over the n.
    """
    s = np.asarray(samples, dtype=float)
    t = np.asarray(target, dtype=float)
    if s.ndim != 3 or t.ndim != 2 or s.shape[1:] != t.shape or t.shape[1] < 2:
        raise ValueError(f"samples (K, n, 3) and target (n, 3) expected, got {s.shape}, {t.shape}")
    return np.linalg.norm(s[:, :, :2] - t[None, :, :2], axis=2).mean(axis=1) * 1e3


def shifted(actions: np.ndarray, shift_m: np.ndarray) -> np.ndarray:
    """``actions`` (n, 3) moved rigidly by ``shift_m`` (2,) metres; the yaws are kept."""
    a = np.array(actions, dtype=float)
    a[:, :2] += np.asarray(shift_m, dtype=float)
    return a


# -- fit -----------------------------------------------------------------------------------
def _sample_distances(planner, arrays, rows: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(mean over ``k`` samples, nearest sample) path distance [mm] to the dataset's stroke
    at each push where ``rows`` (bool, one per push) is True; NaN elsewhere.  Push i's
    samples are seeded with i."""
    mean_d = np.full(len(arrays), np.nan)
    near_d = np.full(len(arrays), np.nan)
    for i in np.flatnonzero(rows):
        s = planner.sample(arrays.masks[i].astype(np.float32), arrays.states[i], k, int(i))
        d = path_distances_mm(s, arrays.actions[i])
        mean_d[i], near_d[i] = d.mean(), d.min()
    return mean_d, near_d


def _fit(args) -> None:
    import torch

    from pushwiper.policy.dataset import DemoDataset
    from pushwiper.policy.planner import Planner

    torch.set_num_threads(1)
    arrays = DemoDataset(args.dataset).arrays()
    planner = Planner(args.checkpoint)
    mean_d, near_d = _sample_distances(planner, arrays, np.ones(len(arrays), bool), args.samples)
    losses = _losses(planner, arrays)
    print(
        "| pushes | paste | n | samples' path to the demonstration, mean of "
        f"{args.samples} (median) | nearest of {args.samples} (median) |"
    )
    print("|---|---|---|---|---|")
    for name, sel in (("first of each episode", arrays.frame_index == 0), ("all", None)):
        for mat in ("ketchup", "peanut_butter"):
            m = arrays.material == mat if sel is None else sel & (arrays.material == mat)
            print(
                f"| {name} | {mat} | {int(m.sum())} | {np.median(mean_d[m]):.0f} mm "
                f"| {np.median(near_d[m]):.0f} mm |"
            )
    print("\n| diffusion step t | x0 loss, own condition | x0 loss, another push's |")
    print("|---|---|---|")
    for t, (own, other) in losses.items():
        print(f"| {t} | {own:.4f} | {other:.4f} |")
    print(f"\ncheckpoint {args.checkpoint or 'shipped'}, dataset {args.dataset}")


def _losses(planner, arrays, reps: int = 4) -> dict[int, tuple[float, float]]:
    """x0-prediction MSE (normalised actions) per step of :data:`LOSS_STEPS`: with each
    push's own (mask, p_cap) and with those of a fixed permutation of the pushes."""
    import torch

    net = planner.model
    meta = planner.meta
    masks = torch.as_tensor(arrays.masks[:, None].astype(np.float32))
    states = torch.as_tensor(meta.state_normalizer.normalize(arrays.states).astype(np.float32))
    acts = meta.action_normalizer.normalize(arrays.actions.astype(np.float64))
    acts = torch.as_tensor(acts.astype(np.float32))
    perm = torch.as_tensor(np.random.default_rng(0).permutation(len(arrays)))
    g = torch.Generator().manual_seed(0)
    out = {}
    with torch.inference_mode():
        own_cond = net.encode(masks, states)
        other_cond = net.encode(masks[perm], states[perm])
        for step in LOSS_STEPS:
            t = torch.full((len(arrays),), step, dtype=torch.long)
            own, other = [], []
            for _ in range(reps):
                xt = planner.ddim.add_noise(acts, torch.randn(acts.shape, generator=g), t)
                own.append(float(torch.mean((net.denoise(xt, t, own_cond) - acts) ** 2)))
                other.append(float(torch.mean((net.denoise(xt, t, other_cond) - acts) ** 2)))
            out[step] = (statistics.mean(own), statistics.mean(other))
    return out


# -- replay --------------------------------------------------------------------------------
def compare_to_demonstrations(rows: list[tuple], demos: dict[str, tuple[float, int]]) -> list:
    """Policy episodes against the demonstrations of the same tasks.

    ``rows`` are (task key, CS, pushes) of the policy; ``demos`` maps a task key to the
    demonstration's (CS, pushes).  Returns (group, n, mean CS difference policy -
    demonstration) for the groups "as many pushes", "fewer pushes", "more pushes" and
    "all" (tasks without a demonstration are left out; a group without tasks: NaN).
    """
    groups: dict[str, list[float]] = {"as many pushes": [], "fewer pushes": [], "more pushes": []}
    for key, cs, pushes in rows:
        if key not in demos:
            continue
        d_cs, d_pushes = demos[key]
        if pushes == d_pushes:
            groups["as many pushes"].append(cs - d_cs)
        elif pushes < d_pushes:
            groups["fewer pushes"].append(cs - d_cs)
        else:
            groups["more pushes"].append(cs - d_cs)
    groups["all"] = [d for v in groups.values() for d in v]
    return [(g, len(v), statistics.mean(v) if v else float("nan")) for g, v in groups.items()]


def _demonstrations(root: str) -> dict[str, tuple[float, int]]:
    """Task key -> (CS, pushes) of each finished episode of a ``pushwiper collect``
    dataset (an interrupted one records no CS and is left out)."""
    import json

    from pushwiper.policy.dataset import DemoDataset

    out = {}
    for e in DemoDataset(root).episodes:
        meta = json.loads(e["meta"])  # the writer stores it as a JSON string
        if not e["interrupted"] and "cs" in meta:
            out[e["key"]] = (float(meta["cs"]), int(meta["strokes"]))
    return out


def _replay_one(job: tuple) -> tuple:
    checkpoint, task, max_strokes = job
    import torch

    torch.set_num_threads(1)
    from pushwiper.policy.closed_loop import run_task
    from pushwiper.policy.planner import Planner

    planner = Planner(checkpoint)
    planner.reset(task.seed)
    r = run_task(task, planner, max_strokes=max_strokes)
    return task.material, r.cs, len(r.actions), r.stop_reason, task.key


def _replay(args) -> None:
    from pushwiper.policy.closed_loop import protocol_tasks

    demos = _demonstrations(args.dataset) if args.dataset else None
    print("| seed block | tasks | paste | n | CS | median pushes | stop rule reached |")
    print("|---|---|---|---|---|---|---|")
    t0 = time.perf_counter()
    compared = []
    for block in args.blocks:
        tasks = protocol_tasks(150, seed=block, vary_capture=True)
        rows = _map(_replay_one, [(args.checkpoint, t, args.max_strokes) for t in tasks], args)
        kind = "the demonstrations' own" if block == 0 else "held out"
        for mat in ("ketchup", "peanut_butter"):
            rs = [r for r in rows if r[0] == mat]
            print(
                f"| {block} | {kind} | {mat} | {len(rs)} | {statistics.mean(r[1] for r in rs):.1f} "
                f"| {statistics.median(r[2] for r in rs):g} "
                f"| {sum(r[3] == 'q_th' for r in rs)} / {len(rs)} |"
            )
            if demos is not None:
                mine = [(r[4], r[1], r[2]) for r in rs]
                compared += [(mat, *g) for g in compare_to_demonstrations(mine, demos)]
    if compared:
        print("\n| paste | against the demonstration | n | CS, policy - demonstration |")
        print("|---|---|---|---|")
        for mat, group, n, diff in compared:
            print(f"| {mat} | {group} | {n} | {diff:+.1f} |")
    print(
        f"\ncheckpoint {args.checkpoint or 'shipped'}, one sample a plan, "
        f"{args.max_strokes}-push cap, {args.jobs} job(s), {time.perf_counter() - t0:.0f} s"
    )


# -- noise ---------------------------------------------------------------------------------
def _noise_one(job: tuple) -> tuple:
    sigma_mm, task, max_strokes = job
    import torch

    torch.set_num_threads(1)
    from pushwiper.policy.closed_loop import run_task
    from pushwiper.stroke import Stroke
    from pushwiper.teacher import LookaheadTeacher

    rng = np.random.default_rng([task.seed, round(sigma_mm * 1000)])

    class NoisyTeacher(LookaheadTeacher):
        """The teacher, its played push shifted by N(0, sigma) per axis."""

        def plan(self, obs=None) -> Stroke:
            s = super().plan(obs)
            d = rng.normal(0.0, sigma_mm * 1e-3, 2)
            return Stroke(shifted(s.actions, d), s.bounds_m, s.meta)

    r = run_task(task, NoisyTeacher(seed=task.seed), max_strokes=max_strokes)
    return sigma_mm, task.material, r.cs, len(r.actions), r.stop_reason


def _noise(args) -> None:
    from pushwiper.policy.closed_loop import cell_tasks

    tasks = cell_tasks(args.per_cell, args.seed)
    t0 = time.perf_counter()
    jobs = [(s, t, args.max_strokes) for t in tasks for s in args.sigma_mm]
    rows = _map(_noise_one, jobs, args)
    print("| shift sigma per axis | paste | n | CS | median pushes | stop rule reached |")
    print("|---|---|---|---|---|---|")
    for s in args.sigma_mm:
        for mat in ("ketchup", "peanut_butter"):
            rs = [r for r in rows if r[0] == s and r[1] == mat]
            print(
                f"| {s:g} mm | {mat} | {len(rs)} | {statistics.mean(r[2] for r in rs):.1f} "
                f"| {statistics.median(r[3] for r in rs):g} "
                f"| {sum(r[4] == 'q_th' for r in rs)} / {len(rs)} |"
            )
    print(
        f"\nseed block {args.seed}, {args.per_cell} tasks per cell, default capture pose, "
        f"{args.max_strokes}-push cap, {args.jobs} job(s), {time.perf_counter() - t0:.0f} s"
    )


# -- dagger --------------------------------------------------------------------------------
def paired_labels(
    keys: np.ndarray, frame_index: np.ndarray, masks: np.ndarray, actions: np.ndarray, push: int
) -> list[tuple[int, int, int, float]]:
    """The teacher's label at push ``push`` of its own episode and of the DAgger episode
    of the same task (key ``dagger/<key>``).

    Arguments are per push of a dataset: episode key, push index within the episode,
    (H, W) bool mask and (16, 3) actions.  Returns (own row, DAgger row, mask pixels that
    differ between the two states, distance [mm] between the two labels' sponge paths)
    for every task that has push ``push`` in both episodes.
    """
    rows = {(str(k), int(f)): i for i, (k, f) in enumerate(zip(keys, frame_index, strict=True))}
    out = []
    for (key, f), i in rows.items():
        if f != push or key.startswith("dagger/"):
            continue
        j = rows.get(("dagger/" + key, push))
        if j is None:
            continue
        xor = int(np.count_nonzero(masks[i] != masks[j]))
        d = float(path_distances_mm(actions[j][None], actions[i])[0])
        out.append((i, j, xor, d))
    return out


def dagger_round(key: str) -> str | None:
    """The DAgger round an episode key belongs to ("dagger/s<seed>"), None for a teacher
    episode.  Seed block 0 keys carry no seed part (``protocol_tasks``)."""
    parts = key.split("/")
    if parts[0] != "dagger":
        return None
    seed = parts[1] if len(parts) > 1 and parts[1][:1] == "s" and parts[1][1:].isdigit() else "s0"
    return f"dagger/{seed}"


def _dagger(args) -> None:
    import torch

    from pushwiper.policy.dataset import DemoDataset
    from pushwiper.policy.planner import Planner

    torch.set_num_threads(1)
    ds = DemoDataset(args.dataset)
    a = ds.arrays()
    keys = np.array([ds.episodes[i]["key"] for i in a.episode_index])
    rounds = np.array([dagger_round(k) or "" for k in keys])  # "" = a teacher episode
    is_teacher = rounds == ""
    if is_teacher.all() or not is_teacher.any():
        raise SystemExit(f"--dataset {args.dataset}: needs teacher episodes and DAgger episodes")
    planner = Planner(args.checkpoint)
    later = a.frame_index > 0
    dist, _ = _sample_distances(planner, a, later, args.samples)
    print(
        f"| states (pushes after the first) | paste | n | samples' path to the teacher's label, "
        f"mean of {args.samples}: median | 75th percentile |"
    )
    print("|---|---|---|---|---|")
    groups = [("the teacher's own", is_teacher)]
    groups += [
        (f"the driving policy's, {r}", rounds == r) for r in sorted(set(rounds[~is_teacher]))
    ]
    for name, sel in groups:
        for mat in ("ketchup", "peanut_butter"):
            m = later & sel & (a.material == mat)
            if m.any():
                print(
                    f"| {name} | {mat} | {int(m.sum())} | {np.median(dist[m]):.0f} mm "
                    f"| {np.percentile(dist[m], 75):.0f} mm |"
                )
    pairs = paired_labels(keys, a.frame_index, a.masks, a.actions, args.push)
    print(
        f"\n| paste | tasks | state difference at push {args.push}: mask pixels (median) "
        "| stain pixels (median) | teacher's two labels apart: median | share > 30 mm |"
    )
    print("|---|---|---|---|---|---|")
    for mat in ("ketchup", "peanut_butter"):
        ps = [p for p in pairs if a.material[p[0]] == mat]
        if not ps:
            continue
        d = np.array([p[3] for p in ps])
        print(
            f"| {mat} | {len(ps)} | {np.median([p[2] for p in ps]):.0f} "
            f"| {np.median([a.masks[p[0]].sum() for p in ps]):.0f} "
            f"| {np.median(d):.0f} mm | {np.mean(d > 30.0):.2f} |"
        )
    print(f"\ncheckpoint {args.checkpoint or 'shipped'}, dataset {args.dataset}")


def _map(fn, jobs: list, args) -> list:
    if args.jobs == 1:
        return [fn(j) for j in jobs]
    import multiprocessing as mp

    from pushwiper._workers import worker_init

    with mp.get_context("spawn").Pool(args.jobs, initializer=worker_init) as pool:
        return pool.map(fn, jobs, chunksize=1)


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",")]


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",")]


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="what", required=True)
    fit = sub.add_parser("fit", help="policy samples against a dataset's pushes")
    fit.add_argument("--dataset", required=True, help="a pushwiper collect folder")
    fit.add_argument("--samples", type=int, default=8, help="policy samples per push")
    replay = sub.add_parser("replay", help="closed loop on protocol tasks of seed blocks")
    replay.add_argument("--blocks", type=_ints, default=[0, 1], help="seed blocks, e.g. 0,1")
    replay.add_argument(
        "--dataset",
        default=None,
        help="a pushwiper collect folder of the same tasks: compare each episode with its "
        "demonstration (CS, pushes)",
    )
    noise = sub.add_parser("noise", help="the teacher with its pushes shifted at random")
    noise.add_argument("--per_cell", type=int, default=10, help="tasks per material x layout")
    noise.add_argument("--sigma_mm", type=_floats, default=[0.0, 5.0, 10.0, 20.0])
    noise.add_argument("--seed", type=int, default=1, help="held-out task seed block")
    dagger = sub.add_parser("dagger", help="a DAgger round's labels beside the demonstrations")
    dagger.add_argument(
        "--dataset", required=True, help="a collect folder: demonstrations + a DAgger round"
    )
    dagger.add_argument("--samples", type=int, default=8, help="policy samples per push")
    dagger.add_argument(
        "--push",
        type=int,
        default=1,
        help="push index compared, 1 = the second push (at 0 both episodes share the state)",
    )
    for sp in (fit, replay, dagger):
        sp.add_argument("--checkpoint", default=None, help="policy checkpoint (default: shipped)")
    for sp in (replay, noise):
        sp.add_argument("--max_strokes", type=int, default=12)
        sp.add_argument("--jobs", type=int, default=2, help="worker processes")
    args = p.parse_args(argv)
    if getattr(args, "samples", 1) < 1 or getattr(args, "jobs", 1) < 1:
        p.error("--samples and --jobs must be >= 1")
    if getattr(args, "max_strokes", 1) < 1 or getattr(args, "per_cell", 1) < 1:
        p.error("--max_strokes and --per_cell must be >= 1")
    if any(b < 0 for b in getattr(args, "blocks", [])):
        p.error("--blocks must be >= 0")
    if any(s < 0 for s in getattr(args, "sigma_mm", [])):
        p.error("--sigma_mm must be >= 0")
    if getattr(args, "push", 1) < 1:
        p.error("--push must be >= 1 (at push 0 both episodes have the same state)")
    {"fit": _fit, "replay": _replay, "noise": _noise, "dagger": _dagger}[args.what](args)


if __name__ == "__main__":
    main()
