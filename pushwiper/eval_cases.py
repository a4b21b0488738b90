"""Evaluation cases and seeds: what ``pushwiper eval`` runs, decided before anything runs.

:class:`EvalConfig` (tables, trials, planners, caps), the table and method names,
:func:`derive_seed` (every trial's seed from ``(seed, table, material, layout, trial)``,
never from worker order) and :func:`build_cases`, the fixed-order list of
:class:`Case` objects a worker runs.  Re-exported by :mod:`pushwiper.evaluation`.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np

from pushwiper._validate import MAX_SHAPE_PX, count, finite
from pushwiper.errors import InvalidInputError
from pushwiper.paper import Q_TH_PX
from pushwiper.planning import PUSH_WIPER_PLANNERS
from pushwiper.sim.materials import TRAINING_MATERIALS
from pushwiper.stop_rule import Q_TH_SHAPE, check_shape

TABLES = ("main", "unseen", "post", "curved")
#: Push-Wiper planners that run a diffusion-policy checkpoint (``EvalConfig.checkpoint``).
CHECKPOINT_PLANNERS = ("policy", "policy_proxy", "policy_guard")
#: Those of them that rebuild a proxy from the mask (``EvalConfig.proxy_material``).
PROXY_PLANNERS = ("policy_proxy", "policy_guard")
MAIN_METHODS = ("fc", "po", "push_wiper")
METHOD_LABELS = {"fc": "Full-Cover (FC)", "po": "PushAll-Onetime (PO)", "push_wiper": "Push-Wiper"}
LAYOUTS = ("simple", "complex")
UNSEEN_MATERIALS = ("solid", "liquid", "pepper_sauce", "oyster_sauce")
CVS_MATERIALS = ("pepper_sauce", "oyster_sauce")


@dataclass(frozen=True)
class EvalConfig:
    """What to evaluate and how.

    Attributes:
        tables: subset of ``("main", "unseen", "post", "curved")``.
        trials: trials per table cell (paper: 10; the post table uses ``post_trials``).
        post_trials: trials per material of the post-processing ablation (paper: 5;
            None = ``max(1, trials // 2)``).
        seed: base seed; every trial's seed is derived from it.
        jobs: worker processes (1 = in this process).
        max_strokes: Push-Wiper's stroke cap per gathering phase.
        max_baseline_trajectories: safety cap on baseline trajectories per case.
        q_th_px: gathering stops below this many stain pixels (paper: 100).
        q_th_shape: (H, W) of the map the stop rule counts on (default the policy's
            96 x 96 map, :data:`pushwiper.stop_rule.Q_TH_SHAPE`), or None for the
            full-resolution mask; the cases' proxies (and so the teacher's simulations)
            use the same rule.
        push_wiper: planner name for Push-Wiper (``"policy"`` = the shipped checkpoint,
            ``"expert"`` = the scripted demonstrator, ``"teacher"`` = the look-ahead
            teacher of :mod:`pushwiper.teacher`, which simulates its candidates in copies
            of the case's proxy episode, ``"policy_proxy"`` = the policy's samples scored
            in a proxy rebuilt from the mask, :mod:`pushwiper.proxy_scored`,
            ``"policy_guard"`` = its first sample that does not end the gathering
            early in that proxy, :mod:`pushwiper.guarded_policy`).
        checkpoint: the policy checkpoint those three planners run (a folder with
            ``config.json`` + ``model.safetensors``, a ``pushwiper train`` output folder
            or its ``last`` folder); None = the shipped one.  Stored resolved to its
            ``pretrained_model`` folder.
        num_samples: policy samples per plan for those three planners (``policy``: the
            best of K by the mask-space predicted J, :meth:`Planner.plan_mask`;
            ``policy_proxy``: K first strokes; ``policy_guard``: at most K draws); None =
            each planner's default (1, 8 and 4).
        width: ``policy_proxy`` only: at depth 2, expand only this many of its first
            strokes, those whose own simulated state scores best (a beam,
            :class:`pushwiper.proxy_scored.ProxyScoredPolicy`); None = all of them.
        proxy_material: ``policy_proxy`` and ``policy_guard`` only: the catalogue paste
            their proxy rebuilt from the mask is made of for every stain but solid pieces,
            in place of the case's own (the planner then reads no stain type); None = the
            case's material.
        po: ``"po"`` (the PO checkpoint) or ``"po_synth"`` (the synthesis tool directly).
        fc: planner name of the Full-Cover baseline.
        strip_case: (material, layout, trial) whose masks per step are kept for the strip.
        sim_overrides: ``((field, value), ...)`` of :class:`pushwiper.sim.SimConfig` for
            every case (sensitivity studies: ``(("face_carry", False),)``).
        material_scales: ``((parameter, factor), ...)`` multiplying parameters of every
            case's material (``(("yield_stress_pa", 2.0),)``); never used for the frozen
            defaults, only for scripts/sensitivity.py.
    """

    tables: tuple[str, ...] = ("main", "unseen", "post")
    trials: int = 10
    post_trials: int | None = None
    seed: int = 0
    jobs: int = 1
    max_strokes: int = 25
    max_baseline_trajectories: int = 60
    q_th_px: int = Q_TH_PX
    q_th_shape: tuple[int, int] | None = Q_TH_SHAPE
    push_wiper: str = "policy"
    checkpoint: str | None = None
    num_samples: int | None = None
    width: int | None = None
    proxy_material: str | None = None
    po: str = "po"
    fc: str = "fc"
    strip_case: tuple[str, str, int] = ("peanut_butter", "complex", 0)
    sim_overrides: tuple[tuple[str, object], ...] = ()
    material_scales: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        from dataclasses import fields as dc_fields

        from pushwiper.sim.config import SimConfig
        from pushwiper.sim.materials import Material

        sim_names = {f.name for f in dc_fields(SimConfig)}
        overrides = _pairs(self.sim_overrides, "sim_overrides")
        bad = [k for k, _ in overrides if k not in sim_names]
        if bad:
            raise InvalidInputError(f"sim_overrides: unknown SimConfig field(s) {bad}")
        if any(k in ("q_th_px", "q_th_shape") for k, _ in overrides):
            raise InvalidInputError(
                "sim_overrides: set the stop rule with q_th_px / q_th_shape, not through "
                "sim_overrides (the runner and the proxy must count it the same way)"
            )
        object.__setattr__(self, "q_th_shape", check_shape(self.q_th_shape, "q_th_shape"))
        SimConfig(**dict(overrides))  # validates the values
        object.__setattr__(self, "sim_overrides", overrides)
        mat_names = {f.name for f in dc_fields(Material) if f.type == "float"}
        scales = tuple(
            (k, finite(v, f"material_scales[{k!r}]"))
            for k, v in _pairs(self.material_scales, "material_scales")
        )
        bad = [k for k, _ in scales if k not in mat_names]
        if bad:
            raise InvalidInputError(
                f"material_scales: not a float material parameter: {bad}; known: "
                f"{sorted(mat_names)}"
            )
        if any(not (f > 0 and np.isfinite(f)) for _, f in scales):
            raise InvalidInputError(f"material_scales factors must be finite and > 0: {scales}")
        object.__setattr__(self, "material_scales", scales)
        tables = tuple(self.tables)
        bad = [t for t in tables if t not in TABLES]
        if bad or not tables:
            raise InvalidInputError(f"tables must be a non-empty subset of {TABLES}, got {tables}")
        object.__setattr__(self, "tables", tables)
        # the bounds of `pushwiper eval`'s flags
        for name, hi in (
            ("trials", 10_000),
            ("jobs", 256),
            ("max_strokes", 10_000),
            ("max_baseline_trajectories", 10_000),
            ("q_th_px", MAX_SHAPE_PX),
        ):
            object.__setattr__(self, name, count(getattr(self, name), name, 1, hi))
        if self.post_trials is not None:
            object.__setattr__(
                self, "post_trials", count(self.post_trials, "post_trials", 1, 10_000)
            )
        object.__setattr__(self, "seed", count(self.seed, "seed", 0, 2**63 - 1))
        if self.push_wiper not in PUSH_WIPER_PLANNERS:
            raise InvalidInputError(
                f"push_wiper must be one of {PUSH_WIPER_PLANNERS}, got {self.push_wiper!r}"
            )
        if self.checkpoint is not None:
            import os

            from pushwiper.policy.planner import _resolve

            if not isinstance(self.checkpoint, str | os.PathLike):
                raise InvalidInputError(
                    f"checkpoint must be None or a folder path, got {type(self.checkpoint).__name__}"
                )
            if self.push_wiper not in CHECKPOINT_PLANNERS:
                raise InvalidInputError(
                    f"checkpoint is read by the push_wiper planners {CHECKPOINT_PLANNERS}, "
                    f"not by {self.push_wiper!r}"
                )
            folder = _resolve(self.checkpoint)
            if not (folder / "config.json").is_file():
                raise InvalidInputError(
                    f"checkpoint {self.checkpoint!s}: no config.json there, nor in its "
                    "pretrained_model/ or last/pretrained_model/"
                )
            object.__setattr__(self, "checkpoint", str(folder.resolve()))
        if self.num_samples is not None:
            from pushwiper.policy.planner import MAX_SAMPLES

            k = self.num_samples
            if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= MAX_SAMPLES:
                raise InvalidInputError(
                    f"num_samples must be None or an integer in [1, {MAX_SAMPLES}], got {k!r}"
                )
            if self.push_wiper not in CHECKPOINT_PLANNERS:
                raise InvalidInputError(
                    f"num_samples is read by the push_wiper planners {CHECKPOINT_PLANNERS}, "
                    f"not by {self.push_wiper!r}"
                )
        if self.width is not None:
            from pushwiper.policy.planner import _check_num_samples
            from pushwiper.proxy_scored import NUM_SAMPLES

            _check_num_samples(self.width, "width")  # the check ProxyScoredPolicy makes
            if self.push_wiper != "policy_proxy":
                raise InvalidInputError(
                    f"width is read by the push_wiper planner 'policy_proxy', "
                    f"not by {self.push_wiper!r}"
                )
            k = NUM_SAMPLES if self.num_samples is None else self.num_samples
            if self.width > k:
                raise InvalidInputError(
                    f"width {self.width} is more than the num_samples {k} first strokes "
                    "policy_proxy draws; a beam as wide as all of them is no beam"
                )
        if self.proxy_material is not None:
            from pushwiper.sim.materials import get_material

            if self.push_wiper not in PROXY_PLANNERS:
                raise InvalidInputError(
                    f"proxy_material is read by the push_wiper planners {PROXY_PLANNERS}, "
                    f"not by {self.push_wiper!r}"
                )
            if not isinstance(self.proxy_material, str):
                raise InvalidInputError(
                    f"proxy_material must be a material name, got {self.proxy_material!r}"
                )
            if get_material(self.proxy_material).rigid:  # an unknown name fails here
                raise InvalidInputError(
                    f"proxy_material must be a paste or a liquid, not the rigid "
                    f"{self.proxy_material!r} (solid pieces keep their own material)"
                )
        if self.po not in ("po", "po_synth"):
            raise InvalidInputError(f"po must be 'po' or 'po_synth', got {self.po!r}")
        from pushwiper.planning import planner_names

        names = planner_names()
        if not isinstance(self.fc, str) or self.fc not in names:
            raise InvalidInputError(
                f"fc must be a planner name ({', '.join(names)}), got {self.fc!r}"
            )
        strip = self.strip_case
        if (
            isinstance(strip, (str, bytes))
            or not hasattr(strip, "__len__")
            or len(strip) != 3
            or strip[0] not in TRAINING_MATERIALS
            or strip[1] not in LAYOUTS
        ):
            raise InvalidInputError(
                f"strip_case must be (material, layout, trial) with a material of "
                f"{TRAINING_MATERIALS} and a layout of {LAYOUTS}, got {strip!r}"
            )
        trial = count(strip[2], "strip_case trial", 0, self.trials - 1)
        object.__setattr__(self, "strip_case", (str(strip[0]), str(strip[1]), trial))

    @property
    def n_post_trials(self) -> int:
        return self.post_trials if self.post_trials is not None else max(1, self.trials // 2)

    @classmethod
    def quick(cls, **overrides) -> EvalConfig:
        """Seconds, not minutes: one trial per cell, a few strokes."""
        base = {"trials": 1, "post_trials": 1, "max_strokes": 4, "max_baseline_trajectories": 4}
        return cls(**{**base, **overrides})


def derive_seed(base: int, *keys: object) -> int:
    """A 31-bit seed from a base seed and keys (stable across processes and runs)."""
    text = repr((int(base), *(str(k) for k in keys))).encode()
    return int.from_bytes(hashlib.sha256(text).digest()[:4], "little") & 0x7FFFFFFF


@dataclass(frozen=True)
class Case:
    """One evaluation case (picklable; everything a worker needs)."""

    table: str
    material: str
    layout: str
    trial: int
    layout_seed: int
    methods: tuple[str, ...]
    config: EvalConfig
    keep_masks: bool = False
    post: bool = False


def _pairs(value: object, name: str) -> tuple[tuple[str, object], ...]:
    """``value`` as a tuple of ``(str name, value)`` pairs, or InvalidInputError naming
    ``name`` and the first entry that is not a pair."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise InvalidInputError(f"{name} must be a sequence of (name, value) pairs, got {value!r}")
    out = []
    for i, item in enumerate(value):
        if (
            isinstance(item, (str, bytes))
            or not hasattr(item, "__len__")
            or len(item) != 2
            or not isinstance(item[0], str)
        ):
            raise InvalidInputError(f"{name}[{i}] must be a (name, value) pair, got {item!r}")
        out.append((item[0], item[1]))
    return tuple(out)


def build_cases(config: EvalConfig) -> list[Case]:
    """Every case of the requested tables (curved excluded), in a fixed order."""
    cases: list[Case] = []
    strip = config.strip_case
    if "main" in config.tables:
        for material in TRAINING_MATERIALS:
            for layout in LAYOUTS:
                for trial in range(config.trials):
                    cases.append(
                        Case(
                            "main",
                            material,
                            layout,
                            trial,
                            derive_seed(config.seed, "main", material, layout, trial),
                            ("push_wiper", "fc", "po"),
                            config,
                            keep_masks=(material, layout, trial) == tuple(strip),
                        )
                    )
    if "unseen" in config.tables:
        for material in UNSEEN_MATERIALS:
            layout = "solid" if material == "solid" else "complex"
            n = config.trials
            if material in CVS_MATERIALS:  # the paper's 10 CVS trials: half each sauce
                n = max(1, math.ceil(config.trials / 2))
            for trial in range(n):
                cases.append(
                    Case(
                        "unseen",
                        material,
                        layout,
                        trial,
                        derive_seed(config.seed, "unseen", material, layout, trial),
                        ("push_wiper",),
                        config,
                    )
                )
    if "post" in config.tables:
        for material in TRAINING_MATERIALS:
            for trial in range(config.n_post_trials):
                cases.append(
                    Case(
                        "post",
                        material,
                        "complex",
                        trial,
                        derive_seed(config.seed, "post", material, "complex", trial),
                        ("push_wiper",),
                        config,
                        post=True,
                    )
                )
    return cases


__all__ = [
    "CVS_MATERIALS",
    "LAYOUTS",
    "MAIN_METHODS",
    "METHOD_LABELS",
    "PUSH_WIPER_PLANNERS",
    "TABLES",
    "TRAINING_MATERIALS",
    "UNSEEN_MATERIALS",
    "Case",
    "EvalConfig",
    "build_cases",
    "derive_seed",
]
