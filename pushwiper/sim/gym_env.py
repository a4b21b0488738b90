"""``StainGymEnv``: the stain proxy as a genuine :class:`gymnasium.Env`.

A thin shell over :class:`pushwiper.sim.StainEnv` (whose physics and ``step`` are
unchanged): one Gymnasium step = one whole segmented push.

::

    import gymnasium as gym
    import pushwiper.sim  # registers the pushwiper/ namespace

    env = gym.make("pushwiper/StainEnv-v0", render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

**Action** ``Box(-1, 1, (16, 3), float32)``: the stroke's 16 actions
``(x, y, dtheta)`` in the capture frame, normalised: ``x = x_min + (u + 1) / 2 *
(x_max - x_min)`` over the work area ``SimConfig.frame.bounds_m`` [m] (likewise y) and
``dtheta = pi * u`` [rad]; values outside [-1, 1] are clipped.  A yaw step of a
half turn between consecutive actions (within 1e-3 rad of pi, e.g. ``u`` 0 then 1)
has no shortest direction; it is taken as none (the sponge's face is the same after a
half turn, :func:`pushwiper.stroke.fold_half_turns`), so every action of the Box is a
push.  With
``action_units="metric"`` the Box is ``[x_min, x_max] x [y_min, y_max] x [-pi, pi]``
in metres and radians directly.  The sponge centre is pressed along the ASPI
interpolation of the 16 actions (see :meth:`pushwiper.planar.PlanarPath.from_stroke`).

**Observation** ``Dict(mask=MultiBinary((H, W)), p_cap=Box((4, 4), float32))``:
``mask`` int8 0/1 (1 = stain) resampled to ``obs_shape`` (default 96 x 96, the
policy's input; ``None`` = the scoring resolution ``SimConfig.image_shape``) by the
library's one rule (:func:`pushwiper.maskops.resize_mask`: area average, a cell is stain
when more than half of it is); ``p_cap`` the capture pose ``T_base_cap`` (base frame,
metres; every entry within +-:data:`P_CAP_BOUND_M`).

**Reward**: the cleaning-score gain of the push [percentage points of the initial stain
pixels]; **terminated**: fewer than ``SimConfig.q_th_px`` stain pixels remain (for a
rigid material, solid pieces: the score and stop rule of :func:`pushwiper.runner.clean`
with :func:`pushwiper.stop_rule.clean_kwargs`, see :class:`StainGymEnv`);
**truncated**: ``SimConfig.time_budget_s`` of simulated time is spent (the registered
ids also truncate after ``max_episode_steps`` pushes).  A stroke whose interpolation
leaves the work area is refused before anything moves: reward 0, ``info["refused"]``
holds the reason.  ``info`` is the :class:`StainEnv` info (``cs``, ``stain_pixels``,
``sim_time_s``, ...).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pushwiper.errors import InvalidInputError, TrajectoryRefused
from pushwiper.sim.config import SimConfig
from pushwiper.sim.env import StainEnv
from pushwiper.stroke import N_ACTIONS, Stroke, fold_half_turns

#: Registered ids -> reset defaults (``pushwiper/StainEnv-v0`` and per-material/layout variants).
ENV_IDS: dict[str, dict[str, str]] = {"pushwiper/StainEnv-v0": {}}
for _material, _mname in (("ketchup", "Ketchup"), ("peanut_butter", "PeanutButter")):
    for _layout in ("simple", "complex"):
        ENV_IDS[f"pushwiper/StainEnv-{_mname}{_layout.title()}-v0"] = {
            "material": _material,
            "layout": _layout,
        }
#: Bound of the ``p_cap`` entries in the observation space (rotation entries lie in
#: [-1, 1]; the translation [m] of any capture pose within reach of a UR arm is far below).
P_CAP_BOUND_M = 10.0
#: Pushes per episode of the registered ids (``gym.make(..., max_episode_steps=...)``).
MAX_EPISODE_STEPS = 20


class StainGymEnv(gym.Env):
    """Gymnasium environment: one step = one 16-action push of the pressed sponge.

    Args:
        render_mode: None or "rgb_array" (``render()`` returns (H, W, 3) uint8).
        config: proxy configuration (default ``SimConfig()``).
        layout: default stain layout ("simple", "complex", "solid", a bool mask or a PNG
            path); ``reset(options={"layout": ...})`` overrides it per episode.
        material: default material name; ``options={"material": ...}`` overrides it.
        obs_shape: (H, W) of the observed mask [px], or None for ``config.image_shape``.
        action_units: "normalized" (Box [-1, 1]) or "metric" (metres, radians).

    Solids: for a rigid material (``Material.rigid``, e.g. "solid") the episode follows
    the runner's solid rule (:func:`pushwiper.stop_rule.clean_kwargs`), not the area
    rule of :meth:`StainEnv.step`: ``terminated`` once the pieces form one region as
    the detector counts them (:func:`pushwiper.stop_rule.gathered`), and ``info["cs"]``
    the paper's solid score (:func:`pushwiper.stop_rule.solid_score`: 100 if one region,
    else 0; Sec. IV-E); the area CS is kept in ``info["area_cs"]``.  The reward is the
    step's gain in that score, so the rewards of an episode add up to the last
    ``info["cs"]`` minus the reset's (0 unless the pieces start as one region).
    :class:`StainEnv` itself is unchanged.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        config: SimConfig | None = None,
        layout: Any = "simple",
        material: str = "ketchup",
        obs_shape: tuple[int, int] | None = (96, 96),
        action_units: str = "normalized",
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidInputError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        if action_units not in ("normalized", "metric"):
            raise InvalidInputError(
                f"action_units must be 'normalized' or 'metric', got {action_units!r}"
            )
        self.render_mode = render_mode
        self.action_units = action_units
        self.sim = StainEnv(config)
        self._defaults = {"layout": layout, "material": material}
        self._solid_cs = 0.0  # solid score after the last step (rigid materials)
        cfg = self.sim.config
        if obs_shape is None:
            obs_shape = cfg.image_shape
        if len(obs_shape) != 2 or any(int(s) != s or s < 1 for s in obs_shape):
            raise InvalidInputError(f"obs_shape must be two integers >= 1, got {obs_shape}")
        self.obs_shape = (int(obs_shape[0]), int(obs_shape[1]))
        x0, x1, y0, y1 = self.sim.frame.bounds_m
        #: (3,) metric lower / upper bounds of one action: x [m], y [m], dtheta [rad].
        self.action_low_m = np.array([x0, y0, -math.pi])
        self.action_high_m = np.array([x1, y1, math.pi])
        if action_units == "normalized":
            self.action_space = spaces.Box(-1.0, 1.0, (N_ACTIONS, 3), np.float32)
        else:
            self.action_space = spaces.Box(
                np.tile(self.action_low_m, (N_ACTIONS, 1)).astype(np.float32),
                np.tile(self.action_high_m, (N_ACTIONS, 1)).astype(np.float32),
                (N_ACTIONS, 3),
                np.float32,
            )
        self.observation_space = spaces.Dict(
            {
                "mask": spaces.MultiBinary(list(self.obs_shape)),
                "p_cap": spaces.Box(-P_CAP_BOUND_M, P_CAP_BOUND_M, (4, 4), np.float32),
            }
        )

    # ------------------------------------------------------------------ helpers --
    def _rigid(self) -> bool:
        return bool(self.sim.material.rigid)

    def _solid_info(self, info: dict[str, Any]) -> dict[str, Any]:
        """``info`` with the solid score as ``cs`` (the area CS as ``area_cs``)."""
        from pushwiper.stop_rule import solid_score

        m = self.sim.world.mask()
        info["area_cs"] = info["cs"]
        info["cs"] = solid_score(m, m)
        return info

    def _solid_gathered(self) -> bool:
        """The runner's solid stop rule: the pieces form one region (detector's count)."""
        from pushwiper.mask import DetectorConfig
        from pushwiper.stop_rule import gathered

        return gathered(self.sim.world.mask(), 1, min_area=DetectorConfig.min_area_px)

    def to_metric(self, action: np.ndarray) -> np.ndarray:
        """(16, 3) action in this env's units -> metres / radians (clipped to the Box)."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (N_ACTIONS, 3):
            raise InvalidInputError(f"action must have shape ({N_ACTIONS}, 3), got {a.shape}")
        if not np.isfinite(a).all():
            raise InvalidInputError("action must be finite")
        if self.action_units == "metric":
            return np.clip(a, self.action_low_m, self.action_high_m)
        u = np.clip(a, -1.0, 1.0)
        return self.action_low_m + (u + 1.0) / 2.0 * (self.action_high_m - self.action_low_m)

    def from_metric(self, actions_m: np.ndarray) -> np.ndarray:
        """(16, 3) metres / radians -> this env's action units (float32), e.g. for a planner."""
        a = np.asarray(actions_m, dtype=np.float64)
        if a.shape != (N_ACTIONS, 3):
            raise InvalidInputError(f"actions_m must have shape ({N_ACTIONS}, 3), got {a.shape}")
        if self.action_units == "metric":
            return a.astype(np.float32)
        u = 2.0 * (a - self.action_low_m) / (self.action_high_m - self.action_low_m) - 1.0
        return np.clip(u, -1.0, 1.0).astype(np.float32)

    def _observe(self, obs: dict) -> dict[str, np.ndarray]:
        from pushwiper.maskops import _resize

        m = obs["mask"]
        if m.shape != self.obs_shape:
            m = _resize(m, self.obs_shape)
        return {"mask": m.astype(np.int8), "p_cap": np.asarray(obs["p_cap"], np.float32)}

    # ---------------------------------------------------------------- Gymnasium --
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """New stain; ``options`` as :meth:`StainEnv.reset` ({"layout", "material"})."""
        super().reset(seed=seed)
        opts = {**self._defaults, **(options or {})}
        # the proxy's layout draw follows this env's seeded generator
        inner_seed = int(self.np_random.integers(0, 2**63 - 1))
        obs, info = self.sim.reset(seed=inner_seed, options=opts)
        if self._rigid():
            info = self._solid_info(info)
            self._solid_cs = info["cs"]
        return self._observe(obs), info

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Press the sponge along the stroke ``action``, scrape, re-capture."""
        if self.sim.world is None:
            raise InvalidInputError("call reset() before step()")
        actions_m = self.to_metric(action)
        # every action of the Box is a push: a half-turn yaw step (e.g. dtheta 0 then pi,
        # a saturated policy's output) has no shortest direction; the face is the same
        actions_m[:, 2] = fold_half_turns(actions_m[:, 2])
        try:
            stroke = Stroke(actions_m, self.sim.frame.bounds_m, {"planner": "gymnasium"})
            obs, reward, terminated, truncated, info = self.sim.step(stroke)
        except TrajectoryRefused as exc:
            m = self.sim.world.mask()
            info = self.sim._info(m)
            info["refused"] = str(exc)
            obs, reward = self.sim._obs(m), 0.0
            terminated = False
            budget = self.sim.config.time_budget_s
            truncated = budget is not None and self.sim.sim_time_s >= budget
        if self._rigid():  # the runner's solid rule (class docstring)
            info = self._solid_info(info)
            reward = info["cs"] - self._solid_cs
            self._solid_cs = info["cs"]
            terminated = "refused" not in info and self._solid_gathered()
        return self._observe(obs), float(reward), bool(terminated), bool(truncated), info

    def render(self) -> np.ndarray | None:
        """(H, W, 3) uint8 RGB frame in ``render_mode="rgb_array"``; None otherwise."""
        if self.render_mode != "rgb_array":
            return None
        if self.sim.world is None:
            raise InvalidInputError("call reset() before render()")
        return self.sim.render()

    def close(self) -> None:
        """Drop the physics world (nothing else is held: rendering needs no display)."""
        self.sim.stop_recording()
        self.sim.world = None


def register_envs() -> None:
    """Register :data:`ENV_IDS` with Gymnasium (idempotent)."""
    from gymnasium.envs.registration import register, registry

    for env_id, kwargs in ENV_IDS.items():
        if env_id not in registry:
            register(
                id=env_id,
                entry_point="pushwiper.sim.gym_env:StainGymEnv",
                kwargs=dict(kwargs),
                max_episode_steps=MAX_EPISODE_STEPS,
            )
