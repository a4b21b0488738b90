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


def test_sim_gathers_solid_pieces_by_the_region_rule(capsys):
    """Five disks cover about the area rule's 100 px, so without the region rule the
    gathering would end at once; with it the guarded policy pushes until they are one
    region (seed 2: 6 pushes) and the CS is the solid rule's 100."""
    argv = ["sim", "--planner", "policy_guard", "--layout", "solid", "--material", "solid"]
    assert main([*argv, "--seed", "2", "--strokes", "25"]) == 0
    out = capsys.readouterr().out
    assert "stop: gathered" in out and out.splitlines()[-1].startswith("CS 100.00")
    assert out.count("  stroke ") > 1


def test_demo_binds_a_planner_that_needs_the_stain(tmp_path, capsys):
    """The proxy planners read the stain's material from the episode (they used to fail
    in the demo with "needs the stain's material"); solids stop by the region rule and
    are not post-processed (a sponge cannot remove them)."""
    argv = ["demo", "--planner", "policy_guard", "--material", "solid", "--layout", "solid"]
    rc = main(
        [
            *argv,
            "--seed",
            "1",
            "--max_strokes",
            "25",
            "--video",
            "none",
            "--output_dir",
            str(tmp_path),
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert "done (gathered)" in out and "CS gathering 100.00" in out
    assert "CS final" not in out and "stain px     3545 -> 3545\n" in out
