"""Training loop: AdamW, warm-up + cosine LR, EMA weights, seeded, resumable.

Output folder::

    output_dir/last/pretrained_model/{model.safetensors, config.json}   EMA weights: load
                                                                        with Planner(dir)
    output_dir/last/training_state/state.pt    raw weights, EMA, optimiser, step, RNGs,
                                               running train loss (torch.save of
                                               tensors/dicts, read back with
                                               weights_only=True)

A checkpoint is written every ``val_every`` steps and at the end; ``resume=True``
continues from ``last`` (the same data and seed give the same run: the same weights
and the same reported running train loss).  Works on CUDA
when present (``device="auto"``), CPU otherwise.
"""

from __future__ import annotations

import copy
import logging
import math
import os
import pickle
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pushwiper._io import atomic_write_bytes
from pushwiper.errors import CheckpointError, InvalidInputError
from pushwiper.policy.checkpoint import CheckpointMeta, save_checkpoint
from pushwiper.policy.config import PolicyConfig, TrainConfig
from pushwiper.policy.dataset import DemoArrays, DemoDataset
from pushwiper.policy.normalizer import MinMaxNormalizer

logger = logging.getLogger(__name__)

#: Steps between the progress lines of a run without the progress bar.
PROGRESS_EVERY = 100

LAST = "last"
MODEL_DIR = "pretrained_model"
STATE_FILE = "training_state/state.pt"


@dataclass(frozen=True)
class TrainResult:
    """Summary of a run: checkpoint dir, steps done, last losses, wall time [s]."""

    checkpoint_dir: Path
    steps: int
    train_loss: float
    val_loss: float | None
    seconds: float
    num_train_samples: int


def resume_state_path(run: Path) -> Path:
    """The training state of a run folder, its ``last`` folder or its checkpoint folder."""
    for cand in (run / LAST / STATE_FILE, run / STATE_FILE, run.parent / STATE_FILE):
        if cand.exists():
            return cand
    raise CheckpointError(f"cannot resume: no {STATE_FILE} under {run}")


def lr_factor(step: int, warmup: int, total: int) -> float:
    """Linear warm-up to 1 over ``warmup`` steps, then cosine decay to 0 at ``total``."""
    if step < warmup:
        return (step + 1) / warmup
    progress = (step - warmup) / max(1, total - warmup)
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def ema_decay(step: int, power: float, max_decay: float) -> float:
    """Diffusion Policy's EMA warm-up: ``1 - (1 + step) ** -power``, capped."""
    return min(max_decay, max(0.0, 1.0 - (1.0 + step) ** -power))


def split_episodes(
    episode_index: np.ndarray, val_fraction: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Boolean (train, val) row masks, split by whole episodes."""
    eps = np.unique(episode_index)
    n_val = round(val_fraction * len(eps))
    if val_fraction > 0 and len(eps) >= 2:
        n_val = max(1, n_val)
    val_eps = rng.choice(eps, size=min(n_val, len(eps) - 1), replace=False) if n_val else []
    val = np.isin(episode_index, val_eps)
    return ~val, val


def history_stacks(arrays: DemoArrays, n_obs_steps: int) -> np.ndarray:
    """(N, n_obs_steps, H, W) bool: each push's mask, then the masks of the pushes
    before it in its episode, newest first; before the episode's first push the oldest
    mask repeats (as :meth:`Planner.plan` does at an episode's start)."""
    keys = [(int(e), int(f)) for e, f in zip(arrays.episode_index, arrays.frame_index, strict=True)]
    index = {key: i for i, key in enumerate(keys)}
    rows = np.empty((len(arrays), n_obs_steps), dtype=np.int64)
    for i, (e, f) in enumerate(keys):
        j = i
        for k in range(n_obs_steps):
            j = index.get((e, f - k), j)
            rows[i, k] = j
    return arrays.masks[rows]


def prepare_arrays(
    arrays: DemoArrays, frame, policy: PolicyConfig, factor: int, rng: np.random.Generator
):
    """Augment, resize to the policy shape -> (masks (M,H,W) bool, states (M,7), actions (M,16,3));
    masks (M, n_obs_steps, H, W) for a policy with an observation horizon."""
    from pushwiper.maskops import resize_mask
    from pushwiper.policy.augment import augment

    masks = arrays.masks
    shape = tuple(policy.image_shape)
    f = frame.resized(masks.shape[1:])
    if policy.n_obs_steps > 1:
        masks = history_stacks(arrays, policy.n_obs_steps)
    m, a, src = augment(masks, arrays.actions.astype(float), f, factor, rng)
    if m.shape[-2:] != shape:
        flat = m.reshape(-1, *m.shape[-2:])
        m = np.stack([resize_mask(x, shape) for x in flat]).reshape(*m.shape[:-2], *shape)
    return m, arrays.states[src].astype(float), a


def _device(name: str) -> str:
    import torch

    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise InvalidInputError("device 'cuda' was asked for but torch sees no CUDA device")
    return name


def _load_state(
    torch, src: Path, config: TrainConfig | None
) -> tuple[dict, float, PolicyConfig, TrainConfig]:
    """A stored training state to resume: (the state, its running train loss, its policy
    config, its train config with ``config.steps`` when ``config`` is given).

    Raises:
        CheckpointError: ``src`` is unreadable, corrupt or not a pushwiper training state.
    """
    try:
        saved = torch.load(src, map_location="cpu", weights_only=True)
        if not isinstance(saved, dict) or not {"policy", "train", "model"} <= set(saved):
            raise ValueError("not a pushwiper training state")
        # the running train loss (absent from states written before it was stored)
        running = saved.get("running_loss", math.nan)
        if isinstance(running, bool) or not isinstance(running, int | float):
            raise ValueError(f"running_loss is not a number: {running!r}")
    except (OSError, EOFError, RuntimeError, ValueError, pickle.UnpicklingError) as exc:
        raise CheckpointError(f"cannot resume: {src} is unreadable or corrupt: {exc}") from exc
    policy = PolicyConfig.from_dict(saved["policy"])
    if not isinstance(saved["train"], dict):
        raise CheckpointError(f"cannot resume: {src} holds no train config (a dict)")
    # a run stored before capture_augment existed trained without it
    old = TrainConfig.from_dict({"capture_augment": False, **saved["train"]})
    steps = config.steps if config is not None else old.steps
    return saved, float(running), policy, TrainConfig.from_dict({**old.to_dict(), "steps": steps})


def train(
    dataset: str | os.PathLike | DemoDataset,
    output_dir: str | os.PathLike,
    *,
    policy: PolicyConfig | None = None,
    config: TrainConfig | None = None,
    resume: bool | str | os.PathLike = False,
    overwrite: bool = False,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> TrainResult:
    """Train a diffusion policy on a :class:`DemoDataset`; returns the summary.

    ``resume=True`` continues from ``output_dir/last``; ``resume=PATH`` from another run
    (its output folder, its ``last`` folder or its ``pretrained_model`` folder).  The
    stored policy/train configs win, except ``config.steps`` when ``config`` is given
    (``config=None``: continue to the stored run's own step count).  The running train
    loss (an exponential average over steps) continues from the stored one; a state
    written before it was stored restarts it from the next step's loss.
    Progress goes to this module's logger (INFO, with the numbers in ``extra["data"]``),
    or to ``log(message)`` when given.

    A fresh run (``resume=False``) into an ``output_dir`` that already holds one raises
    :class:`InvalidInputError` unless ``overwrite=True``.
    """
    from pushwiper._deps import require

    torch = require("torch", extra="policy")  # an ImportError naming the extra

    bar = None  # the progress bar, once it runs

    def report(msg: str, **data) -> None:
        if log is not None:
            log(msg)
        elif bar is not None:  # console lines above the bar, not through it
            from tqdm.contrib.logging import logging_redirect_tqdm

            with logging_redirect_tqdm(loggers=[logging.getLogger("pushwiper")]):
                logger.info(msg, extra={"data": data})
        else:
            logger.info(msg, extra={"data": data})

    from pushwiper.policy.ddim import DDIM
    from pushwiper.policy.model import DiffusionPolicyNet

    out = Path(output_dir)
    ds = dataset if isinstance(dataset, DemoDataset) else DemoDataset(dataset)
    state_path = out / LAST / STATE_FILE
    saved = None
    saved_running = math.nan
    if not isinstance(overwrite, bool):
        raise InvalidInputError(f"overwrite must be a bool, got {overwrite!r}")
    own = {out.resolve(), (out / LAST).resolve(), (out / LAST / MODEL_DIR).resolve()}
    resumes_itself = resume is True or (resume is not False and Path(resume).resolve() in own)
    if (out / LAST).exists() and not overwrite and not resumes_itself:
        raise InvalidInputError(
            f"output_dir {out} already holds a training run ({LAST}/); resume it "
            "(--policy.path / resume=True) or pass --overwrite (overwrite=True) to replace it"
        )
    if resume is not False:
        src = resume_state_path(out if resume is True else Path(resume))
        saved, saved_running, policy, config = _load_state(torch, src, config)
    policy = policy or PolicyConfig()
    config = config or TrainConfig()
    if config.num_threads:
        torch.set_num_threads(config.num_threads)
    device = _device(config.device)

    # -- data (deterministic for the seed) ----------------------------------------------
    rng = np.random.default_rng(config.seed)
    arrays = ds.arrays()
    if config.capture_augment:  # every push, before the split, named by its episode
        from pushwiper.policy.capture_augment import (
            draw_states,
            range_states,
            straight_down_heights,
            torch_normalize,
        )

        keys = {int(e["episode_index"]): e.get("key", "?") for e in ds.episodes}
        straight_down_heights(
            arrays.states,
            "the dataset's p_cap (observation.state)",
            lambda i: (
                f"push {int(arrays.frame_index[i])} of episode "
                f"{keys.get(int(arrays.episode_index[i]), int(arrays.episode_index[i]))}"
            ),
        )
    tr, va = split_episodes(arrays.episode_index, config.val_fraction, rng)
    m_tr, s_tr, a_tr = prepare_arrays(
        arrays.subset(tr), ds.frame, policy, config.augment_factor, rng
    )
    act_norm = MinMaxNormalizer.fit(a_tr)
    H = None  # the samples' capture heights, when x, y and yaw are drawn per batch
    if config.capture_augment:
        heights = s_tr[:, 2].copy()  # checked above: straight down, above the plane
        state_norm = MinMaxNormalizer.fit(range_states(heights))  # the drawn states alone
        H = torch.as_tensor(heights, dtype=torch.float32, device=device)
        normalize_drawn = torch_normalize(state_norm, device)
    else:
        state_norm = MinMaxNormalizer.fit(s_tr)

    def tensors(m, s, a):
        return (
            torch.as_tensor(m[:, None] if m.ndim == 3 else m, dtype=torch.float32, device=device),
            torch.as_tensor(state_norm.normalize(s), dtype=torch.float32, device=device),
            torch.as_tensor(act_norm.normalize(a), dtype=torch.float32, device=device),
        )

    M, S, A = tensors(m_tr, s_tr, a_tr)

    def batch_states(idx):
        """The batch's normalised p_cap: as demonstrated, or with x, y, yaw drawn."""
        return S[idx] if H is None else normalize_drawn(draw_states(H[idx], gen))

    if va.any():
        m_va, s_va, a_va = prepare_arrays(arrays.subset(va), ds.frame, policy, 1, rng)
        VM, VS, VA = tensors(m_va, s_va, a_va)
    else:
        VM = None

    # -- model, EMA, optimiser ------------------------------------------------------------
    torch.manual_seed(config.seed)
    model = DiffusionPolicyNet(policy).to(device)
    ema = copy.deepcopy(model).eval()
    for p in ema.parameters():
        p.requires_grad_(False)
    opt = torch.optim.AdamW(
        model.parameters(), lr=config.lr, betas=(0.95, 0.999), weight_decay=config.weight_decay
    )
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, config.warmup_steps, config.steps)
    )
    ddim = DDIM(
        policy.num_train_timesteps,
        policy.num_inference_steps,
        policy.beta_schedule,
        policy.clip_sample,
    )
    gen = torch.Generator(device=device).manual_seed(config.seed)
    step = 0
    if saved is not None:
        model.load_state_dict(saved["model"])
        ema.load_state_dict(saved["ema"])
        opt.load_state_dict(saved["optimizer"])
        sched.load_state_dict(saved["scheduler"])
        gen.set_state(saved["generator"].to(gen.get_state().device))
        step = int(saved["step"])
    n = M.shape[0]

    def loss_on(net, m, s, a, g):
        t = torch.randint(0, policy.num_train_timesteps, (a.shape[0],), device=device, generator=g)
        noise = torch.randn(a.shape, device=device, generator=g)
        pred = net.denoise(ddim.add_noise(a, noise, t), t, net.encode(m, s))
        return torch.nn.functional.mse_loss(pred, a)

    def val_loss() -> float | None:
        if VM is None:
            return None
        g = torch.Generator(device=device).manual_seed(12345)
        with torch.no_grad():
            total, count = 0.0, 0
            for i in range(0, VM.shape[0], 256):
                sl = slice(i, i + 256)
                b = VM[sl].shape[0]
                total += float(loss_on(ema, VM[sl], VS[sl], VA[sl], g)) * b
                count += b
        return total / count

    def save(train_loss: float, vloss: float | None, seconds: float) -> Path:
        ckpt = out / LAST / MODEL_DIR
        save_checkpoint(
            ckpt,
            ema.state_dict(),
            CheckpointMeta(
                policy,
                act_norm,
                state_norm,
                ds.frame,
                {
                    "train": config.to_dict(),
                    "training": {
                        "step": step,
                        "train_loss": train_loss,
                        "val_loss": vloss,
                        "wall_time_s": seconds,
                        "num_train_samples": int(n),
                        # the folder's name, not its path: nothing of the machine
                        "dataset": ds.root.resolve().name,
                        "dataset_episodes": len(ds.episodes),
                        # pushes (samples before augmentation) and LeRobot frames
                        # (rows: one per action, N_ACTIONS per push)
                        "dataset_pushes": len(arrays),
                        "dataset_frames": int(ds.info.get("total_frames", len(arrays))),
                        "device": device,
                    },
                },
            ),
        )
        import io

        buf = io.BytesIO()
        torch.save(
            {
                "policy": policy.to_dict(),
                "train": config.to_dict(),
                "model": model.state_dict(),
                "ema": ema.state_dict(),
                "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(),
                "generator": gen.get_state(),
                "step": step,
                "running_loss": float(train_loss),  # NaN before the first step
            },
            buf,
        )
        atomic_write_bytes(state_path, buf.getvalue())
        return ckpt

    report(
        f"training on {n} samples ({len(arrays)} pushes x{config.augment_factor} augmentation"
        + (", capture x, y and yaw drawn per sample" if config.capture_augment else "")
        + f"), device {device}, steps {step}->{config.steps}",
        samples=int(n),
        pushes=len(arrays),
        device=device,
        start_step=step,
        steps=config.steps,
    )
    t0 = time.perf_counter()
    start_step = step
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=config.steps, initial=step, desc="train", unit="step")
    # the running loss goes on from the stored one (NaN: none yet, or an older state)
    running = float(saved_running)
    vloss = None
    model.train()
    while step < config.steps:
        idx = torch.randint(0, n, (min(config.batch_size, n),), device=device, generator=gen)
        loss = loss_on(model, M[idx], batch_states(idx), A[idx], gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        decay = ema_decay(step, config.ema_power, config.ema_max_decay)
        with torch.no_grad():
            for pe, pm in zip(ema.parameters(), model.parameters(), strict=True):
                pe.mul_(decay).add_(pm.detach(), alpha=1.0 - decay)
            for be, bm in zip(ema.buffers(), model.buffers(), strict=True):
                be.copy_(bm)
        step += 1
        lv = loss.item()
        running = lv if math.isnan(running) else 0.98 * running + 0.02 * lv
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{running:.4f}", lr=f"{sched.get_last_lr()[0]:.1e}")
        elif step % PROGRESS_EVERY == 0 and step % config.val_every and step < config.steps:
            # without the bar, a line now and then (the validation lines come every
            # val_every steps); reads no RNG, so the weights are those of a run with the bar
            took = time.perf_counter() - t0
            left = took / max(step - start_step, 1) * (config.steps - step)
            report(
                f"step {step}/{config.steps}: train loss {running:.4f} "
                f"({took:.0f} s, about {left:.0f} s left)",
                step=step,
                train_loss=running,
            )
        if step % config.val_every == 0 or step == config.steps:
            vloss = val_loss()
            save(running, vloss, time.perf_counter() - t0)
            msg = f"step {step}: train loss {running:.4f}"
            if vloss is not None:
                msg += f", val loss {vloss:.4f}"
            report(msg, step=step, train_loss=running, val_loss=vloss)
    if bar is not None:
        bar.close()
    seconds = time.perf_counter() - t0
    if saved is not None and step == int(saved["step"]):
        vloss = val_loss()
    ckpt = save(running, vloss, seconds)
    return TrainResult(ckpt, step, running, vloss, seconds, int(n))
