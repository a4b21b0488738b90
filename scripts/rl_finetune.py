"""Fine-tune the diffusion policy on its own closed-loop cleaning score (policy gradient).

DPPO (Ren et al., "Diffusion Policy Policy Optimization", ICLR 2025) with a group-relative
advantage (GRPO, Shao et al. 2024):

* **The denoising chain is the policy.**  Sampling runs DDIM with eta = 1 on its first
  :data:`N_STOCH` steps (t = 90 -> 10 of the shipped 10-step schedule; standard
  deviations 0.85 ... 0.16 of the normalised actions) and deterministically on the last
  two, so every stochastic step is a Gaussian ``N(mu_theta(x_t, t, obs), sigma_t^2)``
  whose log-density the network gives in closed form (:func:`chain_log_prob`).  With the
  noise switched off the sampler is exactly the planner's DDIM (eta = 0).
* **Episodes in groups.**  Each iteration draws ``--tasks`` training tasks (seed blocks
  30-39, capture pose varied as in the demonstrations) and runs ``--group`` closed-loop
  episodes from each (push + scrape until the stop rule or ``--max_strokes``).  An
  episode's advantage is its gathering CS minus its group's mean, over the group's
  standard deviation (at least 2 points); every stochastic step of every push in the
  episode gets it.
* **Clipped updates** (PPO, Schulman et al. 2017) of every weight (mask encoder and
  U-Net) on the ratio of new to old step densities, ``--epochs`` passes per iteration.

Every ``--eval_every`` iterations the weights, sampled as the planner samples (eta = 0),
run the closed-loop bench's 160 held-out cases of seed block 1 (default capture pose, 12
pushes); the mean CS per paste goes to ``OUTPUT_DIR/log.jsonl`` with the iteration's
rollout statistics, and the last weights to ``OUTPUT_DIR/pretrained_model`` (a
checkpoint the planner, ``pushwiper eval --checkpoint`` and the benches load).

    python scripts/rl_finetune.py --output_dir DIR [--checkpoint CKPT] [--iters 16]
        [--tasks 32] [--group 4] [--lr 3e-5] [--clip 0.1] [--epochs 2] [--jobs 2]

Measured (docs/policy_experiments.md, "Fine-tuning on the closed-loop score"): after
2,048 and 4,096 episodes the held-out CS of the plain policy moves within noise on
ketchup and down by about 2 points on peanut butter.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np

#: Stochastic DDIM steps (the first ones of the schedule); the rest run with eta = 0.
N_STOCH = 8
#: Training tasks come from these seed blocks (the demonstrations use 0, the benches 1-12).
TRAIN_BLOCKS = range(30, 40)
#: Floor of a group's standard deviation [CS points] in the advantage's denominator.
MIN_GROUP_STD = 2.0

log = logging.getLogger("rl_finetune")


def step_schedule(ddim, n_stoch: int = N_STOCH) -> list[tuple[int, float, float, float]]:
    """``(t, abar_t, abar_prev, sigma)`` for each DDIM step of ``ddim``: sigma is eta = 1's
    posterior standard deviation for the first ``n_stoch`` steps, 0 after them."""
    a = ddim.alphas_cumprod
    ts = ddim.timesteps.tolist()
    out = []
    for i, t in enumerate(ts):
        t_prev = ts[i + 1] if i + 1 < len(ts) else -1
        at = float(a[t])
        ap = float(a[t_prev]) if t_prev >= 0 else 1.0
        sigma = math.sqrt((1 - ap) / (1 - at) * (1 - at / ap)) if i < n_stoch else 0.0
        out.append((int(t), at, ap, sigma))
    return out


def step_mean(x0, x_t, at, ap, sigma, clip: bool):
    """Mean of the DDIM step from ``x_t`` given the network's ``x0`` (eta by ``sigma``).

    ``at``, ``ap`` (abar at t and at the step's target) and ``sigma`` are floats (one
    step, when sampling) or tensors broadcast over the batch (every recorded step)."""
    if clip:
        x0 = x0.clamp(-1.0, 1.0)
    if isinstance(at, float):
        eps = (x_t - math.sqrt(at) * x0) / math.sqrt(1.0 - at)
        return math.sqrt(ap) * x0 + math.sqrt(max(1.0 - ap - sigma * sigma, 0.0)) * eps
    eps = (x_t - at.sqrt() * x0) / (1 - at).sqrt()
    return ap.sqrt() * x0 + (1 - ap - sigma**2).clamp_min(0).sqrt() * eps


def make_planner(checkpoint=None, **kwargs):
    """A :class:`~pushwiper.policy.planner.Planner` whose K = 1 sample runs the chain of
    :func:`sample_chain` and keeps each push's record in ``planner.records``."""
    from pushwiper.policy.planner import Planner

    class ChainPlanner(Planner):
        stochastic = True

        def sample(self, mask96, state7, num_samples, seed=None):
            seed = int(self.rng.integers(2**63 - 1)) if seed is None else int(seed)
            actions, record = sample_chain(self, mask96, state7, num_samples, seed)
            self.records.append(record)
            return actions

    p = ChainPlanner(checkpoint, jit=False, **kwargs)
    p.records = []
    p.schedule = step_schedule(p.ddim)
    return p


def sample_chain(planner, mask96, state7, num_samples: int, seed: int):
    """``(actions (K, 16, 3) [m, training frame], record)``: the planner's sample with
    eta = 1 on the stochastic steps (eta = 0 everywhere when ``planner.stochastic`` is
    False).  ``record`` holds the policy-resolution mask, the normalised state and the
    chain's first ``N_STOCH + 1`` states of sample 0 (``xs``, (N_STOCH + 1, 16, 3))."""
    import torch

    c = planner.config
    with torch.inference_mode():
        g = torch.Generator().manual_seed(int(seed))
        mt = torch.as_tensor(mask96, dtype=torch.float32)
        mt = mt[None, None] if mt.ndim == 2 else mt[None]
        sn = planner.meta.state_normalizer.normalize(state7)[None].astype(np.float32)
        cond = planner.model.encode(mt, torch.as_tensor(sn)).expand(num_samples, -1)
        x = torch.randn((num_samples, c.horizon, c.action_dim), generator=g)
        xs = [x]
        for t, at, ap, sigma in planner.schedule:
            s = sigma if planner.stochastic else 0.0
            x0 = planner.model.unet(x, torch.full((num_samples,), t, dtype=torch.long), cond)
            x = step_mean(x0, x, at, ap, s, c.clip_sample)
            if s > 0:
                x = x + s * torch.randn(x.shape, generator=g)
            xs.append(x)
        x = x.clamp(-1.0, 1.0)
        chain = torch.stack(xs[: N_STOCH + 1], 1)[0].numpy().astype(np.float32)
    record = {"mask": np.asarray(mask96, dtype=np.uint8), "state": sn[0], "xs": chain}
    return planner.meta.action_normalizer.unnormalize(x.numpy().astype(np.float64)), record


def chain_log_prob(net, masks, states, xs, schedule, clip: bool):
    """(P, N_STOCH) log-densities (up to a constant) of the recorded stochastic steps:
    ``log N(xs[:, k + 1]; mu(xs[:, k], t_k, obs), sigma_k^2)``.

    ``masks`` (P, C, H, W) float, ``states`` (P, 7) normalised, ``xs`` (P, N_STOCH + 1,
    16, 3) normalised actions; gradients flow into ``net`` (encoder and U-Net)."""
    import torch

    p = xs.shape[0]
    cond = net.encode(masks, states).repeat_interleave(N_STOCH, 0)
    x_k = xs[:, :N_STOCH].reshape(p * N_STOCH, *xs.shape[2:])
    x_next = xs[:, 1 : N_STOCH + 1].reshape(p * N_STOCH, *xs.shape[2:])
    steps = schedule[:N_STOCH]
    ts = torch.tensor([s[0] for s in steps]).repeat(p)

    def col(j):
        return torch.tensor([s[j] for s in steps], dtype=xs.dtype).repeat(p)[:, None, None]

    sigma = col(3)
    mu = step_mean(net.unet(x_k, ts, cond), x_k, col(1), col(2), sigma, clip)
    lp = -((x_next - mu) ** 2).sum(dim=(1, 2)) / (2 * sigma[:, 0, 0] ** 2)
    return lp.reshape(p, N_STOCH)


def group_advantages(scores: list[float]) -> np.ndarray:
    """Group-relative advantages of episode scores [CS points] from one initial state."""
    c = np.asarray(scores, dtype=float)
    return (c - c.mean()) / max(float(c.std()), MIN_GROUP_STD)


def ppo_loss(log_prob, old_log_prob, advantages, clip: float):
    """Clipped surrogate (to minimise) over (P, N_STOCH) step log-densities; ``advantages``
    (P,) broadcast over the steps."""
    ratio = (log_prob - old_log_prob).exp()
    adv = advantages[:, None]
    return -(ratio * adv).minimum(ratio.clamp(1 - clip, 1 + clip) * adv).mean()


# --------------------------------------------------------------------- rollouts --
_WORKER: dict = {}


def _episode(job: tuple) -> tuple:
    """One closed-loop episode in a worker: ``(task key, CS, records)``."""
    import torch

    from pushwiper.policy.closed_loop import run_task

    checkpoint, weights, version, task, seed, stochastic, max_strokes = job
    torch.set_num_threads(1)
    if "planner" not in _WORKER:
        _WORKER["planner"] = make_planner(checkpoint)
        _WORKER["version"] = None
    p = _WORKER["planner"]
    if _WORKER["version"] != version:
        from safetensors.torch import load_file

        p.model.load_state_dict(load_file(weights))
        _WORKER["version"] = version
    p.stochastic = stochastic
    p.records = []
    p.reset(seed)
    res = run_task(task, p, max_strokes=max_strokes)
    return task.key, float(res.cs), p.records


def train_tasks() -> list:
    """The training task pool: 50 tasks per cell in each of :data:`TRAIN_BLOCKS`, capture
    pose varied."""
    from pushwiper.policy.closed_loop import cell_tasks

    return [t for b in TRAIN_BLOCKS for t in cell_tasks(50, b, vary_capture=True, prefix=f"b{b}/")]


def held_out_tasks(per_cell: int, block: int = 1) -> list:
    """The closed-loop bench's held-out tasks (default capture pose)."""
    from pushwiper.policy.closed_loop import cell_tasks

    return cell_tasks(per_cell, block)


def evaluate(pool, args, weights: str, version: int) -> dict[str, float]:
    """Mean held-out CS per paste of ``weights`` sampled as the planner samples."""
    tasks = held_out_tasks(args.eval_per_cell)
    jobs = [(args.checkpoint, weights, version, t, t.seed, False, 12) for t in tasks]
    per: dict[str, list[float]] = {}
    for key, cs, _ in pool.map(_episode, jobs, chunksize=1):
        per.setdefault(key.split("/")[0], []).append(cs)
    return {m: float(np.mean(v)) for m, v in per.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--output_dir", required=True)
    ap.add_argument("--checkpoint", default=None, help="start from (default: the shipped one)")
    ap.add_argument("--iters", type=int, default=16)
    ap.add_argument("--tasks", type=int, default=32, help="tasks per iteration")
    ap.add_argument("--group", type=int, default=4, help="episodes per task")
    ap.add_argument("--epochs", type=int, default=2, help="update passes per iteration")
    ap.add_argument("--lr", type=float, default=3e-5)
    ap.add_argument("--clip", type=float, default=0.1, help="PPO ratio clip")
    ap.add_argument("--batch", type=int, default=32, help="pushes per update")
    ap.add_argument("--max_strokes", type=int, default=12)
    ap.add_argument("--eval_every", type=int, default=8)
    ap.add_argument("--eval_per_cell", type=int, default=40)
    ap.add_argument("--jobs", type=int, default=2, help="rollout worker processes")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")

    import torch
    from safetensors.torch import save_file

    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    planner = make_planner(args.checkpoint)
    net = planner.model
    net.train(False)
    weights = str(out / "weights.safetensors")  # the rollout workers' copy
    save_file(net.state_dict(), weights)
    opt = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=0.0)
    rng = np.random.default_rng(args.seed)
    pool_tasks = train_tasks()
    clip_sample = planner.config.clip_sample

    def put(entry: dict) -> None:
        log.info(json.dumps(entry))
        with open(out / "log.jsonl", "a") as f:
            f.write(json.dumps(entry) + "\n")

    with mp.get_context("fork").Pool(args.jobs) as pool:
        put({"iter": -1, "eval": evaluate(pool, args, weights, 0)})
        for it in range(args.iters):
            t0 = time.perf_counter()
            picked = rng.choice(len(pool_tasks), args.tasks, replace=False)
            jobs = [
                (
                    args.checkpoint,
                    weights,
                    it,
                    pool_tasks[k],
                    int(rng.integers(2**31)),
                    True,
                    args.max_strokes,
                )
                for k in picked
                for _ in range(args.group)
            ]
            groups: dict[str, list] = {}
            for key, cs, records in pool.map(_episode, jobs, chunksize=1):
                groups.setdefault(key, []).append((cs, records))
            recs, adv, scores = [], [], []
            for eps in groups.values():
                scores += [e[0] for e in eps]
                for a, (_, records) in zip(group_advantages([e[0] for e in eps]), eps, strict=True):
                    recs += records
                    adv += [a] * len(records)
            rollout_s = time.perf_counter() - t0
            masks = torch.as_tensor(np.stack([r["mask"] for r in recs]), dtype=torch.float32)
            masks = masks[:, None] if masks.ndim == 3 else masks
            states = torch.as_tensor(np.stack([r["state"] for r in recs]))
            xs = torch.as_tensor(np.stack([r["xs"] for r in recs]))
            advantages = torch.as_tensor(np.array(adv, dtype=np.float32))
            with torch.no_grad():
                old = chain_log_prob(net, masks, states, xs, planner.schedule, clip_sample)
            net.train(True)
            clipped = []
            for _ in range(args.epochs):
                perm = torch.randperm(len(recs))
                for b in range(0, len(recs), args.batch):
                    i = perm[b : b + args.batch]
                    lp = chain_log_prob(
                        net, masks[i], states[i], xs[i], planner.schedule, clip_sample
                    )
                    loss = ppo_loss(lp, old[i], advantages[i], args.clip)
                    opt.zero_grad()
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
                    opt.step()
                    ratio = (lp.detach() - old[i]).exp()
                    clipped.append(float(((ratio - 1).abs() > args.clip).float().mean()))
            net.train(False)
            save_file(net.state_dict(), weights)
            entry = {
                "iter": it,
                "episodes": len(jobs),
                "pushes": len(recs),
                "rollout_cs": round(float(np.mean(scores)), 2),
                "clip_fraction": round(float(np.mean(clipped)), 3),
                "seconds": round(time.perf_counter() - t0, 1),
                "rollout_seconds": round(rollout_s, 1),
            }
            if (it + 1) % args.eval_every == 0 or it + 1 == args.iters:
                entry["eval"] = evaluate(pool, args, weights, it + 1)  # the updated weights
            put(entry)
    planner.save_pretrained(out / "pretrained_model")


if __name__ == "__main__":
    main()
