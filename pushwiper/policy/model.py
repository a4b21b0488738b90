"""The conditional 1-D U-Net and the mask encoder (torch).

Shapes: a batch of normalised action sequences ``(B, horizon, action_dim)`` is denoised
conditioned on a global vector ``[encoder(mask) (obs_feature_dim), state (state_dim)]``
and the timestep.  Conditioning is FiLM: each residual block scales and shifts its
features channel-wise with a linear map of ``[timestep embedding, global condition]``
(Chi et al., Diffusion Policy, ``ConditionalUnet1D``).  The mask encoder is a small CNN
with GroupNorm and a spatial-softmax keypoint head, plus global average pooling; no
pretrained weights.  Input masks are float ``(B, 1, H, W)`` with stain = 1.
"""

from __future__ import annotations

import itertools
import math

import torch
from torch import nn

from pushwiper.policy.config import PolicyConfig


class SinusoidalPosEmb(nn.Module):
    """Timestep (B,) -> (B, dim) sinusoidal embedding."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freq = torch.exp(
            torch.arange(half, device=t.device, dtype=torch.float32)
            * -(math.log(10000) / (half - 1))
        )
        arg = t.float()[:, None] * freq[None, :]
        return torch.cat((arg.sin(), arg.cos()), dim=-1)


class Conv1dBlock(nn.Sequential):
    """Conv1d -> GroupNorm -> Mish."""

    def __init__(self, c_in: int, c_out: int, kernel_size: int, n_groups: int) -> None:
        super().__init__(
            nn.Conv1d(c_in, c_out, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, c_out),
            nn.Mish(),
        )


class CondResBlock1d(nn.Module):
    """Two conv blocks with FiLM (scale, bias) from the condition between them."""

    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel_size: int, n_groups: int):
        super().__init__()
        self.block1 = Conv1dBlock(c_in, c_out, kernel_size, n_groups)
        self.block2 = Conv1dBlock(c_out, c_out, kernel_size, n_groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.residual = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()
        self.c_out = c_out

    def film_of(self, cond: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """FiLM (scale, bias), each (B, C_out, 1), for a condition (B, cond_dim)."""
        scale, bias = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        return scale, bias

    def forward(
        self,
        x: torch.Tensor,
        cond: torch.Tensor | None = None,
        film: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """x (B, C_in, T) -> (B, C_out, T); give ``cond`` or a precomputed ``film``."""
        scale, bias = film if film is not None else self.film_of(cond)
        out = self.block2(torch.addcmul(bias, scale, self.block1(x)))
        return out + self.residual(x)


class ConditionalUnet1D(nn.Module):
    """1-D U-Net over the action sequence; returns the predicted clean sequence."""

    def __init__(self, config: PolicyConfig, global_cond_dim: int) -> None:
        super().__init__()
        c = config
        ded = c.diffusion_step_embed_dim
        self.time_emb = nn.Sequential(
            SinusoidalPosEmb(ded), nn.Linear(ded, 4 * ded), nn.Mish(), nn.Linear(4 * ded, ded)
        )
        cond_dim = ded + global_cond_dim
        dims = [c.action_dim, *c.down_dims]
        in_out = list(itertools.pairwise(dims))
        k, g = c.kernel_size, c.n_groups

        def res(a: int, b: int) -> CondResBlock1d:
            return CondResBlock1d(a, b, cond_dim, k, g)

        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(in_out):
            last = i == len(in_out) - 1
            down = nn.Conv1d(b, b, 3, 2, 1) if not last else nn.Identity()
            self.down.append(nn.ModuleList([res(a, b), res(b, b), down]))
        mid = c.down_dims[-1]
        self.mid = nn.ModuleList([res(mid, mid), res(mid, mid)])
        self.up = nn.ModuleList()
        for a, b in reversed(in_out[1:]):
            self.up.append(
                nn.ModuleList([res(2 * b, a), res(a, a), nn.ConvTranspose1d(a, a, 4, 2, 1)])
            )
        start = c.down_dims[0]
        self.final = nn.Sequential(
            Conv1dBlock(start, start, k, g), nn.Conv1d(start, c.action_dim, 1)
        )

    def res_blocks(self) -> list[CondResBlock1d]:
        """The residual blocks in the order ``forward`` runs them."""
        out: list[CondResBlock1d] = []
        for r1, r2, _ in self.down:
            out += [r1, r2]
        out += list(self.mid)
        for r1, r2, _ in self.up:
            out += [r1, r2]
        return out

    def films(
        self, timestep: torch.Tensor, global_cond: torch.Tensor
    ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Every block's FiLM (scale, bias) for timesteps (B,) and conditions (B, G).

        Sampling computes these once for all DDIM steps (the condition does not change)
        and passes one step's slice to :meth:`forward`."""
        cond = torch.cat((self.time_emb(timestep), global_cond), dim=-1)
        return [r.film_of(cond) for r in self.res_blocks()]

    def forward(
        self,
        sample: torch.Tensor,
        timestep: torch.Tensor | None = None,
        global_cond: torch.Tensor | None = None,
        films: list[tuple[torch.Tensor, torch.Tensor]] | None = None,
    ) -> torch.Tensor:
        """sample (B, T, A), timestep (B,), global_cond (B, G) -> (B, T, A).

        ``films`` (from :meth:`films`) replaces ``timestep`` and ``global_cond``."""
        if films is None:
            films = self.films(timestep, global_cond)
        it = iter(films)
        x = sample.transpose(1, 2)  # (B, A, T)
        skips = []
        for r1, r2, down in self.down:
            x = r2(r1(x, film=next(it)), film=next(it))
            skips.append(x)
            x = down(x)
        for r in self.mid:
            x = r(x, film=next(it))
        for r1, r2, up in self.up:
            x = torch.cat((x, skips.pop()), dim=1)
            x = up(r2(r1(x, film=next(it)), film=next(it)))
        return self.final(x).transpose(1, 2)


class SpatialSoftmax(nn.Module):
    """(B, C, H, W) -> (B, 2K): expected (u, v) in [-1, 1] of K learned keypoint maps."""

    def __init__(self, channels: int, num_keypoints: int, height: int, width: int) -> None:
        super().__init__()
        self.keypoints = nn.Conv2d(channels, num_keypoints, 1)
        self.log_temperature = nn.Parameter(torch.zeros(1))
        ys, xs = torch.meshgrid(
            torch.linspace(-1, 1, height), torch.linspace(-1, 1, width), indexing="ij"
        )
        self.register_buffer("grid", torch.stack((xs.flatten(), ys.flatten()), dim=1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        logits = self.keypoints(x).flatten(2) / self.log_temperature.exp()  # (B, K, HW)
        attention = torch.softmax(logits, dim=-1)
        return (attention @ self.grid).flatten(1)  # (B, 2K)


class ResBlock2d(nn.Module):
    """x + (3x3 conv -> GroupNorm -> Mish -> 3x3 conv -> GroupNorm), then Mish."""

    def __init__(self, channels: int, n_groups: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(channels, channels, 3, 1, 1),
            nn.GroupNorm(n_groups, channels),
            nn.Mish(),
            nn.Conv2d(channels, channels, 3, 1, 1),
            nn.GroupNorm(n_groups, channels),
        )
        self.act = nn.Mish()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(x + self.body(x))


class MaskEncoder(nn.Module):
    """Small CNN: (B, n_obs_steps, H, W) masks -> (B, obs_feature_dim).

    Every conv halves the resolution (96 -> 48 -> 24 -> 12 for three layers); the head
    reads the spatial-softmax keypoints (positions) and the mean feature (amount).
    ``encoder_blocks`` residual blocks follow each stride-2 conv (none by default)."""

    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        chans = config.encoder_channels
        g = config.n_groups
        layers: list[nn.Module] = []
        c_in = config.n_obs_steps
        h, w = config.image_shape
        for i, c_out in enumerate(chans):
            k, s = (5, 2) if i == 0 else (3, 2)
            layers += [nn.Conv2d(c_in, c_out, k, s, k // 2), nn.GroupNorm(g, c_out), nn.Mish()]
            layers += [ResBlock2d(c_out, g) for _ in range(config.encoder_blocks)]
            if s == 2:
                h, w = (h + 1) // 2, (w + 1) // 2
            c_in = c_out
        self.conv = nn.Sequential(*layers)
        self.softmax = SpatialSoftmax(c_in, config.num_keypoints, h, w)
        self.head = nn.Sequential(
            nn.Linear(2 * config.num_keypoints + c_in, config.obs_feature_dim), nn.Mish()
        )

    def forward(self, mask: torch.Tensor) -> torch.Tensor:
        f = self.conv(mask)
        return self.head(torch.cat((self.softmax(f), f.mean(dim=(2, 3))), dim=1))


class DiffusionPolicyNet(nn.Module):
    """Encoder + U-Net.  ``encode`` once per observation, ``denoise`` once per DDIM step."""

    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = MaskEncoder(config)
        self.unet = ConditionalUnet1D(config, config.obs_feature_dim + config.state_dim)

    def encode(self, mask: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """mask (B, n_obs_steps, H, W) float {0, 1} (current mask first), state
        (B, state_dim) normalised -> (B, G)."""
        return torch.cat((self.encoder(mask), state), dim=-1)

    def denoise(
        self, sample: torch.Tensor, timestep: torch.Tensor, global_cond: torch.Tensor
    ) -> torch.Tensor:
        return self.unet(sample, timestep, global_cond)


def parameter_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
