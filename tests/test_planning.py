"""Planner registry by name."""

from __future__ import annotations

import pytest

from pushwiper.errors import UnknownNameError
from pushwiper.expert import ExpertPlanner
from pushwiper.planning import PLANNERS, StrokePlanner, make_planner, planner_names


def test_make_expert_and_protocol():
    p = make_planner("expert", seed=1)
    assert isinstance(p, ExpertPlanner) and isinstance(p, StrokePlanner)


def test_unknown_name_lists_valid_ones():
    with pytest.raises(UnknownNameError) as e:
        make_planner("ur5")
    for name in ("policy", "expert", "po", "fc"):
        assert name in str(e.value)
    assert isinstance(e.value, KeyError)


def test_table_is_lazy_module_factory_strings():
    assert planner_names() == sorted(PLANNERS)
    assert PLANNERS["policy"] == "pushwiper.policy.planner:Planner"
    assert all(":" in v for v in PLANNERS.values())


@pytest.mark.parametrize("name", sorted(set(PLANNERS) - {"teacher"}))
def test_a_bare_mask_is_refused_with_a_pointer_to_the_mask_entry_points(name):
    """plan() takes an Observation; a bare (H, W) mask gets a clear type error (it used
    to fail deep inside with AttributeError).  The teacher plans from its own proxy."""
    import numpy as np

    from pushwiper.errors import InvalidTypeError

    kw = {"material": "ketchup"} if name in ("policy_proxy", "policy_guard") else {}
    mask = np.zeros((96, 96), bool)
    mask[40:50, 40:50] = True
    with pytest.raises(
        InvalidTypeError, match=r"plan\(obs\): obs must be an Observation.*plan_stroke\(mask\)"
    ):
        make_planner(name, **kw).plan(mask)
