"""Planners as an entry-point group, `pushwiper planners`, `--version`, `sim --planner`."""

from __future__ import annotations

from importlib.metadata import entry_points, version

import pytest

from pushwiper.cli import main


def test_version_comes_from_the_package_metadata(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"pushwiper {version('pushwiper')}"


def test_builtin_planners_are_entry_points_and_listed(capsys):
    from pushwiper.planning import PLANNERS, planner_names, planner_targets

    eps = {ep.name: ep.value for ep in entry_points(group="pushwiper.planners")}
    assert eps == PLANNERS  # the installed metadata and the source-tree fallback agree
    assert set(planner_names()) == {
        "policy",
        "policy_proxy",
        "policy_guard",
        "expert",
        "teacher",
        "po",
        "po_synth",
        "fc",
    }
    assert main(["planners"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split("\t")[0] for line in out] == sorted(planner_targets())


def test_sim_builds_any_registered_planner_and_binds_the_teacher():
    from pushwiper.commands.sim import make_sim_planner
    from pushwiper.sim import StainEnv
    from pushwiper.teacher import LookaheadTeacher

    env = StainEnv()
    env.reset(seed=0, options={"layout": "simple"})
    teacher = make_sim_planner("teacher", env, seed=3)
    assert isinstance(teacher, LookaheadTeacher) and teacher.env is env
    assert type(make_sim_planner("full_cover", env, 0)).__name__ == "FullCoverPlanner"
    scored = make_sim_planner("policy_proxy", env, seed=3)
    assert scored.material is env.material  # bound to the episode's stain
    guarded = make_sim_planner("policy_guard", env, seed=3)
    assert type(guarded).__name__ == "GuardedPolicy" and guarded.material is env.material
    assert type(make_sim_planner("auto", env, 0)).__name__ == "ExpertPlanner"
    assert type(make_sim_planner("inward", env, 0)).__name__ == "InwardPlanner"


def test_sim_runs_the_fc_planner(capsys):
    assert main(["sim", "--planner", "fc", "--strokes", "1", "--layout", "simple"]) == 0
    assert "planner FullCoverPlanner" in capsys.readouterr().out
