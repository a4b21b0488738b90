"""scripts/imitation_gap.py: distances against hand arithmetic, the noisy teacher at
sigma 0 against the teacher itself, and argument checks."""

from __future__ import annotations

import numpy as np
import pytest


def test_path_distance_is_the_mean_over_actions_of_the_xy_distance(load_script):
    ig = load_script("imitation_gap")
    target = np.zeros((16, 3))
    same = target.copy()
    same[:, 2] = 1.0  # yaw does not count
    moved = target.copy()
    moved[:, :2] = (0.003, 0.004)  # 5 mm everywhere
    half = target.copy()
    half[8:, 0] = 0.010  # 10 mm on half of the actions
    d = ig.path_distances_mm(np.stack([same, moved, half]), target)
    assert d == pytest.approx([0.0, 5.0, 5.0])
    with pytest.raises(ValueError, match="expected"):
        ig.path_distances_mm(np.zeros((2, 16, 3)), np.zeros((15, 3)))


def test_shift_moves_positions_exactly_and_keeps_yaw(load_script):
    ig = load_script("imitation_gap")
    a = np.random.default_rng(0).normal(size=(16, 3))
    b = ig.shifted(a, (0.01, -0.02))
    assert np.array_equal(b[:, 2], a[:, 2])
    assert b[:, :2] - a[:, :2] == pytest.approx(np.tile([0.01, -0.02], (16, 1)))
    assert not np.shares_memory(a, b)


def test_episodes_are_grouped_by_push_count_against_their_demonstrations(load_script):
    ig = load_script("imitation_gap")
    demos = {"a": (90.0, 2), "b": (80.0, 2), "c": (70.0, 3), "d": (60.0, 1)}
    rows = [("a", 85.0, 2), ("b", 50.0, 1), ("c", 74.0, 3), ("d", 66.0, 4), ("x", 1.0, 1)]
    out = {g: (n, d) for g, n, d in ig.compare_to_demonstrations(rows, demos)}
    assert out["as many pushes"] == (2, pytest.approx((-5.0 + 4.0) / 2))
    assert out["fewer pushes"] == (1, pytest.approx(-30.0))
    assert out["more pushes"] == (1, pytest.approx(6.0))
    assert out["all"] == (4, pytest.approx((-5.0 - 30.0 + 4.0 + 6.0) / 4))  # "x": no demo
    empty = {g: n for g, n, _ in ig.compare_to_demonstrations([("a", 1.0, 2)], demos)}
    assert empty == {"as many pushes": 1, "fewer pushes": 0, "more pushes": 0, "all": 1}


@pytest.mark.slow  # ~12 s (two default teacher plans); CI time
def test_noise_at_sigma_zero_is_the_teacher(load_script):
    ig = load_script("imitation_gap")
    from pushwiper.policy.closed_loop import cell_tasks, run_task
    from pushwiper.teacher import LookaheadTeacher

    task = cell_tasks(1, 1)[2]  # peanut butter, simple
    sigma, material, cs, pushes, _ = ig._noise_one((0.0, task, 1))
    ref = run_task(task, LookaheadTeacher(seed=task.seed), max_strokes=1)
    assert (sigma, material, pushes) == (0.0, "peanut_butter", len(ref.actions))
    assert cs == ref.cs


@pytest.mark.parametrize(
    "argv",
    [
        ["replay", "--blocks", "-1"],
        ["noise", "--sigma_mm", "-5"],
        ["noise", "--per_cell", "0"],
        ["replay", "--jobs", "0"],
        ["fit"],  # --dataset is required
        ["dagger", "--dataset", "x", "--push", "0"],
        ["dagger"],
    ],
)
def test_bad_arguments_are_refused_by_name(argv, capsys, load_script):
    ig = load_script("imitation_gap")
    with pytest.raises(SystemExit):
        ig.main(argv)
    assert "--" in capsys.readouterr().err


def test_dagger_round_is_read_from_the_episode_key(load_script):
    ig = load_script("imitation_gap")
    assert ig.dagger_round("ketchup/simple/0000") is None
    assert ig.dagger_round("s11/ketchup/simple/0000") is None
    assert ig.dagger_round("dagger/ketchup/simple/0000") == "dagger/s0"
    assert ig.dagger_round("dagger/s11/peanut_butter/complex/0120") == "dagger/s11"
    assert ig.dagger_round("dagger/simple/0001") == "dagger/s0"  # "simple" is not a seed


def test_labels_are_paired_by_task_at_the_asked_push(load_script):
    ig = load_script("imitation_gap")
    keys = np.array(["a", "a", "dagger/a", "dagger/a", "b", "b", "dagger/c", "dagger/c"])
    frame = np.array([0, 1, 0, 1, 0, 1, 0, 1])
    masks = np.zeros((8, 4, 4), dtype=bool)
    masks[1, 0, :] = True  # the teacher's own state at push 1: 4 px
    masks[3, 0, :2] = True  # the DAgger state at push 1: 2 of them
    actions = np.zeros((8, 16, 3))
    actions[3, :, 1] = 0.012  # the DAgger label 12 mm away in y
    actions[3, :, 2] = 3.0  # yaw does not count
    pairs = ig.paired_labels(keys, frame, masks, actions, push=1)
    assert len(pairs) == 1  # "b" has no DAgger episode, "c" no demonstration
    i, j, xor, d = pairs[0]
    assert (i, j, xor) == (1, 3, 2)
    assert d == pytest.approx(12.0)
    assert ig.paired_labels(keys, frame, masks, actions, push=2) == []
    with pytest.raises(ValueError):  # per-push arrays of different lengths
        ig.paired_labels(keys[:-1], frame, masks, actions, push=1)
