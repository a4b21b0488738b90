"""Push-Wiper: robotic cleaning of viscous stains by segmented pushing.

``import pushwiper`` is light (numpy only); torch, pymunk, pygame, pinocchio and
ur_rtde are imported where they are used.  The planner entry point::

    from pushwiper import plan_stroke
    stroke = plan_stroke(mask)      # bool (H, W), True = stain
    stroke.actions                  # (16, 3): x, y [m], dtheta [rad] in the capture frame
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pushwiper.errors import (
    CheckpointError,
    ExecutionFault,
    InvalidInputError,
    NoPushFound,
    NothingToClean,
    PushWiperError,
    TrajectoryRefused,
    UnknownNameError,
)
from pushwiper.frames import CaptureFrame
from pushwiper.stroke import N_ACTIONS, SPONGE, SpongeSize, Stroke
from pushwiper.trajectory import PoseTrajectory

__all__ = [
    "N_ACTIONS",
    "SPONGE",
    "CaptureFrame",
    "CheckpointError",
    "ExecutionFault",
    "InvalidInputError",
    "NoPushFound",
    "NothingToClean",
    "Planner",
    "PoseTrajectory",
    "PushWiperError",
    "SpongeSize",
    "Stroke",
    "TrajectoryRefused",
    "UnknownNameError",
    "plan_stroke",
]

if TYPE_CHECKING:  # pragma: no cover
    from pushwiper.policy.planner import Planner, plan_stroke

_LAZY = {"plan_stroke": "pushwiper.policy.planner", "Planner": "pushwiper.policy.planner"}


def __getattr__(name: str) -> Any:
    if name == "__version__":  # one source: the package metadata (pushwiper._version)
        from pushwiper._version import package_version

        globals()["__version__"] = version = package_version()
        return version
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'pushwiper' has no attribute {name!r}")
