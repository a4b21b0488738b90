"""Checkpoints: ``model.safetensors`` (inference = EMA weights) + ``config.json``.

``config.json`` holds the format version, the :class:`PolicyConfig`, the normaliser
stats (actions and state), the capture frame of the training actions, the training
settings and summary, and the library versions that wrote it.  Nothing is pickled.
Loading checks the version, the SHA-256 of the weights file (``weights_sha256`` in
``config.json``; a config without it loads with a logged warning), the model size
(before anything is allocated: the model is first built on torch's ``meta`` device) and
every tensor's name, shape, dtype and finiteness, and raises
:class:`~pushwiper.errors.CheckpointError` naming the mismatch.
"""

from __future__ import annotations

import hashlib
import json
import logging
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
#: Key of the weights file's SHA-256 (hex) in ``config.json``.
SHA256_KEY = "weights_sha256"
#: Largest model a checkpoint may describe (parameters); the shipped one has ~0.4 M.
MAX_PARAMETERS = 50_000_000
#: Largest ``config.json`` read [bytes] (the shipped one is ~2 kB).
MAX_CONFIG_BYTES = 1_000_000

logger = logging.getLogger(__name__)


def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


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
    data = save(tensors, metadata={"format": str(CHECKPOINT_FORMAT)})
    atomic_write_bytes(d / WEIGHTS_NAME, data)
    atomic_write_json(
        d / CONFIG_NAME,
        {
            "format_version": CHECKPOINT_FORMAT,
            "type": "pushwiper_diffusion_policy",
            SHA256_KEY: hashlib.sha256(data).hexdigest(),
            "policy": meta.policy.to_dict(),
            "normalizer": {
                "action": meta.action_normalizer.to_dict(),
                "observation.state": meta.state_normalizer.to_dict(),
            },
            "capture_frame": meta.frame.to_dict(),
            "versions": library_versions(),
            **{
                k: v for k, v in meta.extra.items() if k not in ("policy", "normalizer", SHA256_KEY)
            },
        },
    )
    return d


def read_meta(directory: str | os.PathLike) -> CheckpointMeta:
    """Parse and validate ``config.json`` (no torch needed).

    Raises:
        CheckpointError: the file is missing, not a file, too large, not UTF-8, not a
            JSON object, of another format version, or malformed (the message says which).
    """
    d = Path(directory)
    path = d / CONFIG_NAME
    if not path.exists():
        raise CheckpointError(f"no checkpoint at {d}: {CONFIG_NAME} is missing")
    if not path.is_file():
        raise CheckpointError(f"{path} is not a file")
    try:
        if path.stat().st_size > MAX_CONFIG_BYTES:
            raise CheckpointError(
                f"{path} is {path.stat().st_size} bytes, more than {MAX_CONFIG_BYTES}: "
                "not a checkpoint config"
            )
        cfg = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise CheckpointError(
            f"{path} is not UTF-8 text: {exc.reason} at byte {exc.start}"
        ) from exc
    except (json.JSONDecodeError, RecursionError) as exc:
        raise CheckpointError(f"{path} is not valid JSON: {exc}") from exc
    except OSError as exc:
        raise CheckpointError(f"{path} cannot be read: {exc}") from exc
    if not isinstance(cfg, dict):
        raise CheckpointError(f"{path} must hold a JSON object, got {type(cfg).__name__}")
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
    except (KeyError, TypeError, ValueError, AttributeError, InvalidInputError) as exc:
        raise CheckpointError(f"{path} is malformed: {type(exc).__name__}: {exc}") from exc
    digest = cfg.get(SHA256_KEY)
    if digest is not None and (
        not isinstance(digest, str)
        or len(digest) != 64
        or any(ch not in "0123456789abcdef" for ch in digest)
    ):
        raise CheckpointError(f"{path}: {SHA256_KEY} must be 64 lower-case hex digits")
    if act.dim != policy.action_dim or state.dim != policy.state_dim:
        raise CheckpointError(
            f"{path}: normaliser dims (action {act.dim}, state {state.dim}) do not match the "
            f"policy (action_dim {policy.action_dim}, state_dim {policy.state_dim})"
        )
    extra = {k: v for k, v in cfg.items() if k not in ("policy", "normalizer", "capture_frame")}
    return CheckpointMeta(policy, act, state, frame, extra)


#: A policy whose :func:`_parameter_bound` is at most this many parameters (1 GB of
#: float32 at worst) is built directly; a larger one is counted on the meta device first.
DIRECT_BUILD_BOUND = 250_000_000


def _parameter_bound(policy: PolicyConfig) -> int:
    """A generous upper bound on the parameter count of the policy network, from its
    widths alone (every layer is at most a k x k convolution between the widest
    feature sizes), to decide whether building it could allocate a lot."""
    cond = policy.diffusion_step_embed_dim + policy.obs_feature_dim + policy.state_dim
    width = max(
        2 * max(policy.down_dims),
        cond,
        4 * policy.diffusion_step_embed_dim,
        max(policy.encoder_channels),
        2 * policy.num_keypoints,
        policy.action_dim,
    )
    taps = max(policy.kernel_size, 5) ** 2
    layers = 10 * (len(policy.down_dims) + len(policy.encoder_channels)) + 10
    return taps * width * width * layers


def _parameter_lower_bound(policy: PolicyConfig) -> int:
    """Parameters of the largest layers the policy network certainly has (the mask
    encoder's output layer, a FiLM layer of the widest U-Net level, the middle
    convolution, the timestep MLP): the true count is at least this."""
    cond = policy.diffusion_step_embed_dim + policy.obs_feature_dim + policy.state_dim
    widest = max(policy.down_dims)
    return max(
        (2 * policy.num_keypoints + policy.encoder_channels[-1]) * policy.obs_feature_dim,
        cond * 2 * widest,
        policy.kernel_size * policy.down_dims[-1] ** 2,
        4 * policy.diffusion_step_embed_dim**2,
    )


def _on_meta(module) -> bool:
    return any(p.is_meta for p in module.parameters())


def load_checkpoint(directory: str | os.PathLike, device: str = "cpu"):
    """-> (model (eval mode, on ``device``), CheckpointMeta).  Raises CheckpointError.

    Order of the checks, each before anything large is allocated: ``config.json``
    (:func:`read_meta`); the model's size, built on torch's ``meta`` device (at most
    :data:`MAX_PARAMETERS`); the weights file's SHA-256 against ``weights_sha256`` (a
    config without it loads with a warning); tensor names, shapes, dtypes (float32) and
    finiteness.
    """
    import torch
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    from pushwiper.policy.model import DiffusionPolicyNet

    d = Path(directory)
    meta = read_meta(d)
    wpath = d / WEIGHTS_NAME
    if not wpath.is_file():
        raise CheckpointError(f"no weights at {wpath}")
    low = _parameter_lower_bound(meta.policy)
    if low > MAX_PARAMETERS:  # one layer alone is too large: no need to count
        raise CheckpointError(
            f"{d / CONFIG_NAME} describes a model of at least {low:,} parameters, more than "
            f"MAX_PARAMETERS = {MAX_PARAMETERS:,}; refusing to build it"
        )
    try:
        if _parameter_bound(meta.policy) <= DIRECT_BUILD_BOUND:
            skeleton = DiffusionPolicyNet(meta.policy)  # small for sure: build it
        else:  # count exactly without allocating (the meta device costs ~1 s once)
            with torch.device("meta"):
                skeleton = DiffusionPolicyNet(meta.policy)
    except (RuntimeError, ValueError, TypeError) as exc:
        raise CheckpointError(f"{d / CONFIG_NAME}: the policy cannot be built: {exc}") from exc
    n_params = sum(p.numel() for p in skeleton.parameters())
    if n_params > MAX_PARAMETERS:
        raise CheckpointError(
            f"{d / CONFIG_NAME} describes a model of {n_params:,} parameters, more than "
            f"MAX_PARAMETERS = {MAX_PARAMETERS:,}; refusing to build it"
        )
    expected = {k: (tuple(v.shape), v.dtype) for k, v in skeleton.state_dict().items()}
    want = meta.extra.get(SHA256_KEY)
    try:
        if want is None:
            logger.warning(
                "%s has no %s: the weights of %s cannot be verified", CONFIG_NAME, SHA256_KEY, d
            )
        elif sha256_file(wpath) != want:
            raise CheckpointError(
                f"{wpath} does not match the {SHA256_KEY} in {CONFIG_NAME}: the weights were "
                "changed or damaged after the checkpoint was written"
            )
        tensors = load_file(str(wpath), device="cpu")
    except (SafetensorError, OSError) as exc:
        raise CheckpointError(f"{wpath} is not a readable safetensors file: {exc}") from exc
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    if missing or unexpected:
        raise CheckpointError(
            f"{wpath} does not match the model of {CONFIG_NAME}: missing {missing[:5]}, "
            f"unexpected {unexpected[:5]}"
        )
    for k, (shape, dtype) in expected.items():
        t = tensors[k]
        if tuple(t.shape) != shape:
            raise CheckpointError(
                f"{wpath}: tensor {k!r} has shape {tuple(t.shape)}, the model expects {shape}"
            )
        if t.dtype != dtype:
            raise CheckpointError(f"{wpath}: tensor {k!r} has dtype {t.dtype}, expected {dtype}")
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            raise CheckpointError(f"{wpath}: tensor {k!r} holds NaN or inf")
    model = skeleton if not _on_meta(skeleton) else DiffusionPolicyNet(meta.policy)
    model.load_state_dict(tensors)
    return model.to(device).eval(), meta
