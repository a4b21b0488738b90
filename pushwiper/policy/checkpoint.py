"""Checkpoints: ``model.safetensors`` (inference = EMA weights) + ``config.json``.

``config.json`` holds the format version, the :class:`PolicyConfig`, the normaliser
stats (actions and state), the capture frame of the training actions, the training
settings and summary, and the library versions that wrote it.  Nothing is pickled.
Loading checks the version and every tensor's name and shape against a freshly built
model and raises :class:`~pushwiper.errors.CheckpointError` naming the mismatch.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from pushwiper._io import atomic_write_bytes, atomic_write_json
from pushwiper.errors import CheckpointError, InvalidInputError
from pushwiper.frames import CaptureFrame
from pushwiper.policy.config import PolicyConfig
from pushwiper.policy.normalizer import MinMaxNormalizer

#: Checkpoint format version (bump on incompatible changes).
CHECKPOINT_FORMAT = 1
CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"


@dataclass(frozen=True)
class CheckpointMeta:
    """Everything in ``config.json`` besides the weights."""

    policy: PolicyConfig
    action_normalizer: MinMaxNormalizer
    state_normalizer: MinMaxNormalizer
    frame: CaptureFrame
    extra: dict = field(default_factory=dict)


def library_versions() -> dict:
    import numpy
    import safetensors
    import torch

    import pushwiper

    return {
        "pushwiper": pushwiper.__version__,
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "safetensors": safetensors.__version__,
    }


def save_checkpoint(directory: str | os.PathLike, state_dict: dict, meta: CheckpointMeta) -> Path:
    """Write ``directory/model.safetensors`` and ``directory/config.json`` atomically."""
    from safetensors.torch import save

    d = Path(directory)
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in state_dict.items()}
    atomic_write_bytes(d / WEIGHTS_NAME, save(tensors, metadata={"format": str(CHECKPOINT_FORMAT)}))
    atomic_write_json(
        d / CONFIG_NAME,
        {
            "format_version": CHECKPOINT_FORMAT,
            "type": "pushwiper_diffusion_policy",
            "policy": meta.policy.to_dict(),
            "normalizer": {
                "action": meta.action_normalizer.to_dict(),
                "observation.state": meta.state_normalizer.to_dict(),
            },
            "capture_frame": meta.frame.to_dict(),
            "versions": library_versions(),
            **{k: v for k, v in meta.extra.items() if k not in ("policy", "normalizer")},
        },
    )
    return d


def read_meta(directory: str | os.PathLike) -> CheckpointMeta:
    """Parse and validate ``config.json`` (no torch needed)."""
    d = Path(directory)
    path = d / CONFIG_NAME
    if not path.exists():
        raise CheckpointError(f"no checkpoint at {d}: {CONFIG_NAME} is missing")
    try:
        cfg = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{path} is not valid JSON: {exc}") from exc
    version = cfg.get("format_version")
    if version != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"{path} has format_version {version!r}; this pushwiper reads {CHECKPOINT_FORMAT}"
        )
    try:
        policy = PolicyConfig.from_dict(cfg["policy"])
        act = MinMaxNormalizer.from_dict(cfg["normalizer"]["action"])
        state = MinMaxNormalizer.from_dict(cfg["normalizer"]["observation.state"])
        frame = CaptureFrame.from_dict(cfg["capture_frame"])
    except (KeyError, TypeError, InvalidInputError) as exc:
        raise CheckpointError(f"{path} is malformed: {exc}") from exc
    if act.dim != policy.action_dim or state.dim != policy.state_dim:
        raise CheckpointError(
            f"{path}: normaliser dims (action {act.dim}, state {state.dim}) do not match the "
            f"policy (action_dim {policy.action_dim}, state_dim {policy.state_dim})"
        )
    extra = {k: v for k, v in cfg.items() if k not in ("policy", "normalizer", "capture_frame")}
    return CheckpointMeta(policy, act, state, frame, extra)


def load_checkpoint(directory: str | os.PathLike, device: str = "cpu"):
    """-> (model (eval mode, on ``device``), CheckpointMeta).  Raises CheckpointError."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    from pushwiper.policy.model import DiffusionPolicyNet

    d = Path(directory)
    meta = read_meta(d)
    wpath = d / WEIGHTS_NAME
    if not wpath.exists():
        raise CheckpointError(f"no weights at {wpath}")
    try:
        tensors = load_file(str(wpath), device="cpu")
    except (SafetensorError, OSError) as exc:
        raise CheckpointError(f"{wpath} is not a readable safetensors file: {exc}") from exc
    model = DiffusionPolicyNet(meta.policy)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    if missing or unexpected:
        raise CheckpointError(
            f"{wpath} does not match the model of {CONFIG_NAME}: missing {missing[:5]}, "
            f"unexpected {unexpected[:5]}"
        )
    for k, v in expected.items():
        if tuple(tensors[k].shape) != tuple(v.shape):
            raise CheckpointError(
                f"{wpath}: tensor {k!r} has shape {tuple(tensors[k].shape)}, "
                f"the model expects {tuple(v.shape)}"
            )
    model.load_state_dict(tensors)
    return model.to(device).eval(), meta
