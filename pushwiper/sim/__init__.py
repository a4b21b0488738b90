"""pymunk stain proxy: viscous, liquid and solid stains under a pressed sponge.

``from pushwiper.sim import StainEnv, SimConfig`` is light: pymunk and pygame are
imported when an episode is reset / rendered.  See docs/sim.md.

Where gymnasium is installed (the ``sim`` extra), importing this package registers the
Gymnasium ids ``pushwiper/StainEnv-v0`` & co. (:mod:`pushwiper.sim.gym_env`).

``downsample_mask`` is :func:`pushwiper.maskops.resize_mask` under the name this package
has always exported (one resampling rule: a cell is stain when more than half of it is).
"""

from __future__ import annotations

from pushwiper._deps import is_available as _is_available
from pushwiper.maskops import resize_mask as downsample_mask
from pushwiper.sim.config import SimConfig
from pushwiper.sim.env import StainEnv
from pushwiper.sim.layouts import LAYOUT_KINDS, classify, load_mask_png, make_layout
from pushwiper.sim.materials import (
    MATERIALS,
    TRAINING_MATERIALS,
    Material,
    get_material,
    load_materials,
)

if _is_available("gymnasium"):
    from pushwiper.sim.gym_env import register_envs as _register_envs

    _register_envs()

__all__ = [
    "LAYOUT_KINDS",
    "MATERIALS",
    "TRAINING_MATERIALS",
    "Material",
    "SimConfig",
    "StainEnv",
    "classify",
    "downsample_mask",
    "get_material",
    "load_mask_png",
    "load_materials",
    "make_layout",
]
