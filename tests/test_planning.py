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
