"""PushAll-Onetime (PO) baseline planners.

PO follows the same episodic re-observe -> plan -> execute loop as Push-Wiper, but each
plan is a *single global* sweep meant to traverse the whole current stain region in one
stroke (paper, "Baselines and Implementation").

- :class:`POPlanner` is the paper's PO: the same diffusion policy class with the same
  settings as Push-Wiper (:class:`pushwiper.policy.planner.Planner`), loaded from the PO
  checkpoint (``pushwiper/checkpoints/po_dp``) trained on global sweeps synthesised by
  :mod:`pushwiper.baselines.po_synthesis` for the masks the Push-Wiper demos were planned
  from (``scripts/build_po_checkpoint.sh``).
- :class:`POSynthPlanner` plans with the synthesis tool directly: the policy's teacher,
  useful as an oracle (what PO would do if it imitated its supervision perfectly) and in
  tests that must not depend on a trained network.

Both return :class:`~pushwiper.stroke.Stroke` objects in the capture frame of the
observation (metres, radians) and raise :class:`~pushwiper.errors.NothingToClean` on an
empty mask.
"""

from __future__ import annotations

import os
from dataclasses import replace
from importlib.resources import files
from pathlib import Path

from pushwiper._validate import as_mask, require_observation
from pushwiper.baselines.po_synthesis import SweepConfig, synthesise_sweep
from pushwiper.errors import CheckpointError, InvalidTypeError, NothingToClean
from pushwiper.executor import Observation
from pushwiper.planar import PlanarPath
from pushwiper.stroke import Stroke

#: Name of the PO checkpoint folder inside ``pushwiper/checkpoints``.
PO_CHECKPOINT_NAME = "po_dp"


def po_checkpoint_dir() -> Path:
    """Folder of the shipped PO checkpoint (``config.json`` + ``model.safetensors``)."""
    return Path(str(files("pushwiper") / "checkpoints" / PO_CHECKPOINT_NAME))


def _check_obs(obs: object) -> Observation:
    require_observation(obs, "POPlanner")
    mask = as_mask(obs.mask, "obs.mask")
    if not mask.any():
        raise NothingToClean("the observed mask holds no stain pixel")
    return obs


#: Extra margin [m] a re-synthesised sweep keeps beyond the overshoot it corrects.
OVERSHOOT_SLACK_M = 0.005

#: Re-syntheses with a wider margin before the sweep is returned as it is.
MAX_RESYNTH = 3


def _overshoot_m(stroke: Stroke, bounds_m: tuple[float, float, float, float]) -> float:
    """How far [m] ASPI's path of ``stroke`` (its spline through the waypoints, in the
    capture plane) leaves the footprint ``bounds_m``; <= 0 when it stays inside."""
    xy = PlanarPath.from_stroke(stroke).xy
    x0, x1, y0, y1 = bounds_m
    return float(
        max(x0 - xy[:, 0].min(), xy[:, 0].max() - x1, y0 - xy[:, 1].min(), xy[:, 1].max() - y1)
    )


class POSynthPlanner:
    """PO by the synthesis tool itself: one global boustrophedon sweep per observation.

    Deterministic: ``seed`` is accepted for the planner-registry signature and unused.
    ``config`` sets lane spacing, lead-in and margin.  The waypoints keep ``margin_m``
    inside the image footprint, but ASPI's spline through a sharp lane reversal can
    swing past them (up to 5 cm, a sweep over a scattered residue); where the path would
    leave the footprint, which an executor refuses, the sweep is synthesised again with
    the margin widened by the overshoot plus ``OVERSHOOT_SLACK_M`` (``meta["margin_m"]``
    says which margin the stroke kept).  A deterministic planner refused once is refused
    again, so this runs before the stroke is returned.  The PO training data
    (:mod:`pushwiper.baselines.po_dataset`) uses :func:`synthesise_sweep` as it is.
    """

    name = "po_synth"

    def __init__(self, config: SweepConfig | None = None, seed: int | None = None) -> None:
        if config is not None and not isinstance(config, SweepConfig):
            raise InvalidTypeError(f"config must be a SweepConfig, got {type(config).__name__}")
        self.config = config or SweepConfig()

    def plan(self, obs: Observation) -> Stroke:
        """Global sweep over ``obs.mask`` in ``obs.frame`` (16 actions by default)."""
        obs = _check_obs(obs)
        mask = as_mask(obs.mask, "obs.mask")
        bounds = obs.frame.bounds_m
        config = self.config
        stroke = synthesise_sweep(mask, obs.frame, config)
        for _ in range(MAX_RESYNTH):
            over = _overshoot_m(stroke, bounds)
            if over <= 0.0:
                break
            margin = config.margin_m + over + OVERSHOOT_SLACK_M
            if not (2 * margin < min(bounds[1] - bounds[0], bounds[3] - bounds[2])):
                break  # no room for a wider margin: the executor judges the path
            config = replace(config, margin_m=margin)
            stroke = synthesise_sweep(mask, obs.frame, config)
        return stroke


class POPlanner:
    """PO: the Push-Wiper diffusion policy class with the PO checkpoint.

    Args:
        checkpoint_dir: checkpoint folder or a ``pushwiper train`` output folder
            (default: the shipped ``po_dp``).
        **planner_kwargs: passed to :class:`pushwiper.policy.planner.Planner` (seed,
            num_samples, device ...), the same settings Push-Wiper uses.

    Raises:
        CheckpointError: the folder holds no checkpoint (build it with
            ``scripts/build_po_checkpoint.sh``).
    """

    name = "po"

    def __init__(self, checkpoint_dir: str | os.PathLike | None = None, **planner_kwargs) -> None:
        from pushwiper.policy.planner import Planner

        root = Path(checkpoint_dir) if checkpoint_dir is not None else po_checkpoint_dir()
        # a checkpoint folder, or a `pushwiper train` output folder holding one
        candidates = (root, root / "pretrained_model", root / "last" / "pretrained_model")
        path = next((c for c in candidates if (c / "config.json").is_file()), root)
        if not (path / "config.json").is_file():
            raise CheckpointError(
                f"no PO checkpoint in {path} (expected config.json and model.safetensors); "
                "build it with scripts/build_po_checkpoint.sh"
            )
        self.checkpoint_dir = path
        self._planner = Planner(path, **planner_kwargs)

    def plan(self, obs: Observation) -> Stroke:
        """One global sweep predicted by the PO policy for ``obs``."""
        obs = _check_obs(obs)
        stroke = self._planner.plan(obs)
        meta = {**stroke.meta, "planner": "po"}
        return Stroke(stroke.actions, stroke.bounds_m, meta)

    def __getattr__(self, name: str):
        # reseeding and other Planner controls (e.g. ``reset``) pass through
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._planner, name)
