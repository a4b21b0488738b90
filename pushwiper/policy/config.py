"""Configuration of the diffusion-policy planner (no torch import here).

:class:`PolicyConfig` fixes the network and the diffusion schedule; :class:`TrainConfig`
the optimisation.  Both are frozen, validate themselves on construction and round-trip
through JSON (they are stored in every checkpoint's ``config.json``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from pushwiper.errors import InvalidInputError
from pushwiper.stroke import N_ACTIONS

#: Largest observation horizon :class:`PolicyConfig` accepts (masks stacked as channels).
MAX_OBS_STEPS = 8


def _pos_int(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InvalidInputError(f"{name} must be a positive integer, got {value!r}")
    return value


def _pos_ints(value: object, name: str) -> tuple[int, ...]:
    try:
        seq = tuple(value)  # type: ignore[arg-type]
    except TypeError as exc:
        raise InvalidInputError(f"{name} must be a sequence of positive integers") from exc
    if not seq:
        raise InvalidInputError(f"{name} must not be empty")
    for i, v in enumerate(seq):
        _pos_int(v, f"{name}[{i}]")
    return seq


@dataclass(frozen=True)
class PolicyConfig:
    """Network and diffusion settings.

    Attributes:
        horizon: actions per stroke (the paper's n = 16).
        action_dim: (x [m], y [m], dtheta [rad]) = 3.
        state_dim: low-dim condition, p_cap as (x, y, z, qx, qy, qz, qw) = 7.
        image_shape: policy mask size (H, W) [px]; masks of any size are resized to it.
        down_dims: channel widths of the 1-D U-Net levels (the reference DP uses
            (256, 512, 1024)); the sequence is halved len(down_dims) - 1 times.
        kernel_size: temporal convolution kernel of the U-Net.
        n_groups: GroupNorm groups (every width must be divisible by it).
        diffusion_step_embed_dim: sinusoidal timestep embedding width.
        encoder_channels: conv widths of the mask encoder (5x5 then 3x3 convs, each
            with stride 2).
        encoder_blocks: residual blocks (two 3x3 convs, GroupNorm, Mish) after each
            stride-2 conv of the mask encoder; 0 (the shipped checkpoint) = none.  Each
            block widens the receptive field by 4 cells of its level.
        num_keypoints: spatial-softmax keypoints (each gives an expected (u, v)).
        obs_feature_dim: width of the encoded mask feature.
        num_train_timesteps: diffusion steps in training (100).
        num_inference_steps: DDIM steps at inference (10).
        beta_schedule: "squaredcos_cap_v2" (as DP) or "linear".
        clip_sample: clip the predicted (normalised) sample to [-1, 1] in each DDIM step.
        n_obs_steps: masks the encoder sees, stacked as channels: the current one and
            the ``n_obs_steps - 1`` before it in the episode (Diffusion Policy's
            observation horizon; the first observation of an episode repeats the
            current mask).  1 (the shipped checkpoint) = the current mask alone.
    """

    horizon: int = N_ACTIONS
    action_dim: int = 3
    state_dim: int = 7
    image_shape: tuple[int, int] = (96, 96)
    down_dims: tuple[int, ...] = (32, 64)
    kernel_size: int = 5
    n_groups: int = 8
    diffusion_step_embed_dim: int = 64
    encoder_channels: tuple[int, ...] = (8, 16, 32)
    encoder_blocks: int = 0
    num_keypoints: int = 32
    obs_feature_dim: int = 64
    num_train_timesteps: int = 100
    num_inference_steps: int = 10
    beta_schedule: str = "squaredcos_cap_v2"
    clip_sample: bool = True
    n_obs_steps: int = 1

    def __post_init__(self) -> None:
        for name in (
            "n_obs_steps",
            "horizon",
            "action_dim",
            "state_dim",
            "kernel_size",
            "n_groups",
            "diffusion_step_embed_dim",
            "num_keypoints",
            "obs_feature_dim",
            "num_train_timesteps",
            "num_inference_steps",
        ):
            _pos_int(getattr(self, name), name)
        if self.n_obs_steps > MAX_OBS_STEPS:
            raise InvalidInputError(
                f"n_obs_steps must be at most {MAX_OBS_STEPS}, got {self.n_obs_steps}"
            )
        if isinstance(self.encoder_blocks, bool) or not isinstance(self.encoder_blocks, int):
            raise InvalidInputError(
                f"encoder_blocks must be an integer >= 0, got {self.encoder_blocks!r}"
            )
        if self.encoder_blocks < 0:
            raise InvalidInputError(f"encoder_blocks must be >= 0, got {self.encoder_blocks}")
        object.__setattr__(self, "image_shape", _pos_ints(self.image_shape, "image_shape"))
        if len(self.image_shape) != 2:
            raise InvalidInputError(f"image_shape must be (H, W), got {self.image_shape}")
        object.__setattr__(self, "down_dims", _pos_ints(self.down_dims, "down_dims"))
        object.__setattr__(
            self, "encoder_channels", _pos_ints(self.encoder_channels, "encoder_channels")
        )
        if len(self.encoder_channels) < 2:
            raise InvalidInputError(
                f"encoder_channels needs at least 2 entries, got {self.encoder_channels}"
            )
        factor = 2 ** (len(self.down_dims) - 1)
        if self.horizon % factor:
            raise InvalidInputError(
                f"horizon must be a multiple of 2**(len(down_dims) - 1) = {factor}; "
                f"got {self.horizon}"
            )
        for name in ("down_dims", "encoder_channels"):
            for w in getattr(self, name):
                if w % self.n_groups:
                    raise InvalidInputError(
                        f"every {name} entry must be divisible by n_groups = {self.n_groups}; "
                        f"got {getattr(self, name)}"
                    )
        if self.kernel_size % 2 == 0:
            raise InvalidInputError(f"kernel_size must be odd, got {self.kernel_size}")
        if self.diffusion_step_embed_dim % 2 or self.diffusion_step_embed_dim < 4:
            raise InvalidInputError(
                "diffusion_step_embed_dim must be even and at least 4 (the sinusoidal "
                f"embedding's frequencies), got {self.diffusion_step_embed_dim}"
            )
        if self.action_dim != 3:
            raise InvalidInputError(
                f"action_dim must be 3 (x, y, dtheta per action), got {self.action_dim}"
            )
        if self.state_dim != 7:
            raise InvalidInputError(
                f"state_dim must be 7 (p_cap as x, y, z, qx, qy, qz, qw), got {self.state_dim}"
            )
        if not isinstance(self.clip_sample, bool):
            raise InvalidInputError(f"clip_sample must be true or false, got {self.clip_sample!r}")
        if self.num_inference_steps > self.num_train_timesteps:
            raise InvalidInputError(
                f"num_inference_steps ({self.num_inference_steps}) must not exceed "
                f"num_train_timesteps ({self.num_train_timesteps})"
            )
        if self.beta_schedule not in ("squaredcos_cap_v2", "linear"):
            raise InvalidInputError(
                f"beta_schedule must be 'squaredcos_cap_v2' or 'linear', got {self.beta_schedule!r}"
            )

    def to_dict(self) -> dict:
        return {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()
        }

    @classmethod
    def from_dict(cls, d: dict) -> PolicyConfig:
        return _from_dict(cls, d, "policy config")


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings.

    Attributes:
        steps: optimiser steps.
        batch_size: samples per step.
        lr: peak AdamW learning rate.
        weight_decay: AdamW weight decay.
        warmup_steps: linear warm-up before the cosine decay to 0; None (the default)
            = min(200, steps // 10), so a short run still reaches its peak rate.
        ema_max_decay: cap of the EMA decay ``1 - (1 + step) ** -ema_power``.
        ema_power: exponent of the EMA warm-up.
        augment_factor: each demonstration appears this many times (itself plus
            ``augment_factor - 1`` random rigid transforms); the paper's 6x.
        capture_augment: draw every sample's capture x, y and yaw afresh in each batch
            (:mod:`pushwiper.policy.capture_augment`; the height stays): for
            demonstrations looking straight down at a plane, where neither changes the
            view.  Runs stored before it existed resume with it off.
        val_fraction: fraction of episodes held out for the validation loss.
        val_every: steps between validation losses (and checkpoints).
        seed: seeds numpy and torch (data split, augmentation, noise, init).
        device: "cpu", "cuda" or "auto" (cuda when available).
        num_threads: torch CPU threads (0 = leave torch's default).
    """

    steps: int = 4000
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-6
    warmup_steps: int | None = None
    ema_max_decay: float = 0.999
    ema_power: float = 0.75
    augment_factor: int = 6
    capture_augment: bool = True
    val_fraction: float = 0.05
    val_every: int = 500
    seed: int = 0
    device: str = "auto"
    num_threads: int = 0

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "augment_factor", "val_every"):
            _pos_int(getattr(self, name), name)
        if not isinstance(self.capture_augment, bool):
            raise InvalidInputError(f"capture_augment must be a bool, got {self.capture_augment!r}")
        if self.warmup_steps is None:
            object.__setattr__(self, "warmup_steps", min(200, self.steps // 10))
        if isinstance(self.warmup_steps, bool) or not isinstance(self.warmup_steps, int):
            raise InvalidInputError(f"warmup_steps must be an integer, got {self.warmup_steps!r}")
        if self.warmup_steps < 0:
            raise InvalidInputError(f"warmup_steps must be >= 0, got {self.warmup_steps}")
        if not (isinstance(self.lr, (int, float)) and 0 < self.lr < 1):
            raise InvalidInputError(f"lr must be in (0, 1), got {self.lr!r}")
        if not (isinstance(self.weight_decay, (int, float)) and self.weight_decay >= 0):
            raise InvalidInputError(f"weight_decay must be >= 0, got {self.weight_decay!r}")
        if not 0 <= self.ema_max_decay < 1:
            raise InvalidInputError(f"ema_max_decay must be in [0, 1), got {self.ema_max_decay}")
        if self.ema_power <= 0:
            raise InvalidInputError(f"ema_power must be > 0, got {self.ema_power}")
        if not 0 <= self.val_fraction < 1:
            raise InvalidInputError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.device not in ("cpu", "cuda", "auto"):
            raise InvalidInputError(f"device must be 'cpu', 'cuda' or 'auto', got {self.device!r}")
        if isinstance(self.num_threads, bool) or not isinstance(self.num_threads, int):
            raise InvalidInputError(f"num_threads must be an integer, got {self.num_threads!r}")
        if self.num_threads < 0:
            raise InvalidInputError(f"num_threads must be >= 0, got {self.num_threads}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        return _from_dict(cls, d, "train config")


def _from_dict(cls, d: dict, what: str):
    if not isinstance(d, dict):
        raise InvalidInputError(f"{what} must be a dict, got {type(d).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise InvalidInputError(f"{what} has unknown keys {unknown}; valid: {sorted(names)}")
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    return cls(**kw)
