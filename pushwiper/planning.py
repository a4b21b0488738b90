"""The stroke-planner protocol and a registry of planners by name.

Every planner (diffusion policy, scripted expert, look-ahead teacher, PushAll-Onetime,
Full-Cover) has ``plan(obs: Observation) -> Stroke`` and raises
:class:`~pushwiper.errors.NothingToClean` on an empty mask.  Planners register, like
executors, through an entry-point group, ``pushwiper.planners``; a third party adds one
in its ``pyproject.toml``::

    [project.entry-points."pushwiper.planners"]
    myplanner = "mypkg.planner:MyPlanner"

The built-in ones are also listed in :data:`PLANNERS`, so a source tree that is not
installed still finds them.  ``make_planner(name, **kw)`` imports the implementation only
when asked, so ``import pushwiper.planning`` stays light.
"""

from __future__ import annotations

import importlib
from typing import Protocol, runtime_checkable

from pushwiper.errors import UnknownNameError
from pushwiper.executor import Observation
from pushwiper.stroke import Stroke


@runtime_checkable
class StrokePlanner(Protocol):
    """Plans one stroke from one observation."""

    def plan(self, obs: Observation) -> Stroke: ...


#: planner name -> "module:factory" (factory(**kw) returns a StrokePlanner)
PLANNERS: dict[str, str] = {
    "policy": "pushwiper.policy.planner:Planner",
    "expert": "pushwiper.expert:ExpertPlanner",
    "po": "pushwiper.baselines.po:POPlanner",
    "po_synth": "pushwiper.baselines.po:POSynthPlanner",
    "fc": "pushwiper.baselines.full_cover:FullCoverPlanner",
    "teacher": "pushwiper.teacher:LookaheadTeacher",
    "policy_proxy": "pushwiper.proxy_scored:ProxyScoredPolicy",
    "policy_guard": "pushwiper.guarded_policy:GuardedPolicy",
}


#: Planners the evaluation runs as Push-Wiper (``pushwiper eval --push_wiper``).
PUSH_WIPER_PLANNERS = ("policy", "policy_proxy", "policy_guard", "expert", "teacher")

#: The entry-point group planners register in.
GROUP = "pushwiper.planners"


def _entry_points() -> dict[str, str]:
    from importlib.metadata import entry_points

    return {ep.name: ep.value for ep in entry_points(group=GROUP)}


def planner_targets() -> dict[str, str]:
    """name -> ``"module:factory"`` of every registered planner (entry points, then the
    built-ins for names no entry point gives)."""
    return {**PLANNERS, **_entry_points()}


def planner_names() -> list[str]:
    """The registered planner names, sorted."""
    return sorted(planner_targets())


def load_planner(name: str):
    """The factory (class or callable) registered as ``name``; imports its module now."""
    targets = planner_targets()
    if not isinstance(name, str) or name not in targets:
        raise UnknownNameError(
            f"unknown planner {name!r}; registered: {', '.join(sorted(targets))}"
        )
    module, _, attr = targets[name].partition(":")
    return getattr(importlib.import_module(module), attr)


def make_planner(name: str, **kwargs) -> StrokePlanner:
    """Build the planner registered as ``name`` with keyword arguments ``kwargs``.

    Raises :class:`~pushwiper.errors.UnknownNameError` (listing the valid names) for an
    unknown name.
    """
    return load_planner(name)(**kwargs)
