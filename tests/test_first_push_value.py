"""scripts/first_push_value.py: the aggregation, and one layout against a hand replay."""

from __future__ import annotations

from argparse import Namespace

import pytest


def test_table_means_shares_and_best_of_k(load_script):
    fpv = load_script("first_push_value")
    rows = [
        {"material": "ketchup", "layout": "simple", "teacher": 80.0,
         "samples": [(False, 70.0), (True, 50.0)]},
        {"material": "ketchup", "layout": "complex", "teacher": 60.0,
         "samples": [(False, 90.0), (False, 30.0)]},
    ]  # fmt: skip
    lines = fpv._table(rows, 2)
    assert lines[0].startswith("| material | layouts | teacher |") and "best of 2" in lines[0]
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    # teacher mean 70; sample mean 60; best of 2 = mean(70, 90) = 80; one of four stops
    # after one push (CS 50); the other three average 63.3
    assert cells == ["ketchup", "2", "70.0", "60.0", "80.0", "0.25, 50.0", "63.3"]


def test_one_layout_matches_a_replay_of_its_samples(load_script):
    pytest.importorskip("torch")
    from pushwiper.policy.closed_loop import Task
    from pushwiper.policy.planner import Planner
    from pushwiper.stop_rule import Q_TH_PX
    from pushwiper.stroke import Stroke

    fpv = load_script("first_push_value")
    seed = 102003  # a small peanut-butter stain: every sample ends it in one push
    args = Namespace(checkpoint=None, samples=2, max_strokes=3)
    row = fpv._one(("peanut_butter", "simple", seed, args))
    assert row["material"] == "peanut_butter" and len(row["samples"]) == 2
    env, _ = Task("t", "peanut_butter", "simple", seed, None).make_env()
    obs = env.observation()
    strokes = Planner(seed=seed).sample_strokes(
        obs.mask, obs.T_base_cap, obs.frame, num_samples=2, seed=seed
    )
    for (stop, value), actions in zip(row["samples"], strokes, strict=True):
        twin = env.clone()
        _, _, _, _, info = twin.step(Stroke(actions, obs.frame.bounds_m, {}))
        assert stop == (info["stop_pixels"] < Q_TH_PX)
        if stop:  # the gathering ended with the policy's push: its CS, no teacher after
            assert value == pytest.approx(twin.cleaning_score(info["stain_pixels"]))
        assert 0.0 <= value <= 100.0
    assert any(stop for stop, _ in row["samples"])
    # the teacher's value, replayed by hand: it plans from a copy of the first state (the
    # script's clone) until the stop rule, no improving push, or the 3-push cap
    from pushwiper.errors import NothingToClean
    from pushwiper.teacher import LookaheadTeacher

    env, info = Task("t", "peanut_butter", "simple", seed, None).make_env()
    twin, pushes = env.clone(), 0
    while info["stop_pixels"] >= Q_TH_PX and pushes < 3:
        try:
            stroke = LookaheadTeacher(twin, seed=seed).plan()
        except NothingToClean:
            break
        _, _, terminated, _, info = twin.step(stroke)
        pushes += 1
        if terminated:
            break
    assert pushes >= 1
    assert row["teacher"] == pytest.approx(twin.cleaning_score(info["stain_pixels"]), abs=1e-9)
