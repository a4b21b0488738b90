"""Capture-pose augmentation: the p_cap vectors it draws are exact capture poses, the
normaliser spans them, and training with it cannot see the demonstrated x, y or yaw."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from policy_helpers import SMALL

from pushwiper.errors import InvalidInputError
from pushwiper.frames import capture_pose, capture_state
from pushwiper.policy.capture_augment import (
    CAPTURE_AUGMENT_RANGES,
    capture_states,
    range_states,
    straight_down_heights,
)
from pushwiper.policy.config import TrainConfig
from pushwiper.policy.normalizer import MinMaxNormalizer


def _train_config(steps: int, augment_factor: int) -> TrainConfig:
    return TrainConfig(
        steps=steps, batch_size=8, warmup_steps=1, val_every=steps, device="cpu",
        val_fraction=0.0, num_threads=1, augment_factor=augment_factor,
    )  # fmt: skip


@settings(max_examples=200, deadline=None)
@given(
    x=st.floats(-1.0, 1.0),
    y=st.floats(-1.0, 1.0),
    h=st.floats(0.05, 2.0),
    yaw=st.floats(-math.pi, math.pi),
)
def test_capture_states_are_the_capture_state_of_capture_pose(x, y, h, yaw):
    assert np.allclose(
        capture_states(x, y, h, yaw)[0], capture_state(capture_pose(x, y, h, yaw)), atol=1e-12
    )


def test_a_tilted_or_buried_camera_is_refused_by_row():
    ok = capture_states([0.4, 0.5], [0.0, 0.1], [0.45, 0.41], [0.0, 0.3])
    assert straight_down_heights(ok) == pytest.approx([0.45, 0.41])
    tilted = capture_state(capture_pose(0.45, 0.0, 0.45) @ _rot_y(0.01))
    with pytest.raises(InvalidInputError, match=r"1 of 3 .*row 2.*capture_augment"):
        straight_down_heights(np.vstack([ok, tilted]))
    low = ok.copy()
    low[1, 2] = 0.0
    with pytest.raises(InvalidInputError, match=r"height must be > 0 m.*row 1"):
        straight_down_heights(low)
    with pytest.raises(InvalidInputError, match=r"states"):
        straight_down_heights(np.zeros((3, 6)))


def _rot_y(angle: float) -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(angle), math.sin(angle)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return T


def test_every_drawn_state_lies_inside_the_fitted_range():
    torch = pytest.importorskip("torch")
    from pushwiper.policy.capture_augment import draw_states

    heights = np.array([0.41, 0.45, 0.49])
    norm = MinMaxNormalizer.fit(range_states(heights))
    (x0, x1), (y0, y1), _ = CAPTURE_AUGMENT_RANGES.values()
    assert norm.min[:3] == pytest.approx([x0, y0, 0.41]) and norm.max[:3] == pytest.approx(
        [x1, y1, 0.49]
    )
    assert norm.constant.tolist() == [False] * 5 + [True] * 2
    g = torch.Generator().manual_seed(0)
    h = torch.tensor(np.resize(heights, 20_000), dtype=torch.float64)
    drawn = draw_states(h, g).numpy()
    assert np.abs(norm.normalize(drawn)).max() <= 1.0 + 1e-9
    assert drawn[:, 2] == pytest.approx(h.numpy())  # the height is kept
    # each draw is an exact capture pose, and the draws fill the ranges
    yaw = 2 * np.arctan2(drawn[:, 4], drawn[:, 3])
    assert np.allclose(capture_states(drawn[:, 0], drawn[:, 1], drawn[:, 2], yaw), drawn)
    for col, (lo, hi) in zip(
        (drawn[:, 0], drawn[:, 1], yaw), CAPTURE_AUGMENT_RANGES.values(), strict=True
    ):
        assert col.min() < lo + 0.01 * (hi - lo) and col.max() > hi - 0.01 * (hi - lo)


def _demo_set(root, p_cap_of_push):
    """Eight pushes of two synthetic episodes, seen from ``p_cap_of_push(i)``."""
    import cv2

    from pushwiper.expert import ExpertPlanner
    from pushwiper.frames import CaptureFrame
    from pushwiper.policy.dataset import DemoWriter

    frame = CaptureFrame.orthographic((120, 160))
    rng = np.random.default_rng(0)
    expert = ExpertPlanner(seed=0)
    with DemoWriter(root, frame=frame) as w:
        for ep in range(2):
            w.begin_episode(f"synthetic/{ep}", material="ketchup", layout="complex")
            for k in range(4):
                img = np.zeros((120, 160), np.uint8)
                c = (int(rng.integers(50, 110)), int(rng.integers(40, 80)))
                cv2.circle(img, c, int(rng.integers(6, 12)), 1, -1)
                m = img > 0
                w.add(m, p_cap_of_push(4 * ep + k), expert.plan_mask(m, frame).actions)
            w.end_episode()
    return root


def test_training_with_it_cannot_see_the_demonstrated_x_y_or_yaw(tmp_path):
    """Two datasets alike but for the capture x, y and yaw of every push train to the
    very same weights with the augmentation, and to different ones without it (so the
    check can fail); a dataset from a tilted camera is refused before any step."""
    pytest.importorskip("torch")
    from pushwiper.policy.train import train

    heights = [0.41, 0.45, 0.49, 0.43]
    a = _demo_set(tmp_path / "a", lambda i: capture_pose(0.45, 0.0, heights[i % 4]))
    b = _demo_set(
        tmp_path / "b",
        lambda i: capture_pose(0.40 + 0.02 * i, 0.05 - 0.01 * i, heights[i % 4], 0.3 - 0.1 * i),
    )
    cfg = _train_config(steps=4, augment_factor=2)
    quiet = {"policy": SMALL, "progress": False, "log": lambda *_: None}

    def weights(ds, out, config):
        res = train(ds, tmp_path / out, config=config, **quiet)
        return (res.checkpoint_dir / "model.safetensors").read_bytes()

    assert weights(a, "aug_a", cfg) == weights(b, "aug_b", cfg)
    off = dataclasses.replace(cfg, capture_augment=False)
    assert weights(a, "off_a", off) != weights(b, "off_b", off)

    # a camera tilted within STRAIGHT_DOWN_TOL (0.03 deg) is taken as looking straight
    # down: qz, qw stay constant dimensions and the weights are again the same
    tiny = _demo_set(
        tmp_path / "tiny",
        lambda i: capture_pose(0.45, 0.0, heights[i % 4]) @ _rot_y(5e-4 * (i == 5)),
    )
    assert weights(tiny, "aug_tiny", cfg) == weights(a, "aug_a2", cfg)
    # one further tilted push (1.1 deg) is refused before any step, named by its episode,
    # wherever the split puts it
    tilted = _demo_set(
        tmp_path / "t", lambda i: capture_pose(0.45, 0.0, 0.45) @ _rot_y(0.02 * (i == 5))
    )
    for val in (0.0, 0.5):
        with pytest.raises(InvalidInputError, match=r"1 of 8 .*push 1 of episode synthetic/1"):
            train(
                tilted,
                tmp_path / f"t_run{val}",
                config=dataclasses.replace(cfg, val_fraction=val),
                **quiet,
            )
    assert weights(tilted, "t_off", off)  # trains without it


def test_drawn_states_are_normalised_as_the_planner_normalises():
    torch = pytest.importorskip("torch")
    from pushwiper.policy.capture_augment import draw_states, torch_normalize

    norm = MinMaxNormalizer.fit(range_states(np.array([0.41, 0.49])))
    drawn = draw_states(torch.full((500,), 0.45), torch.Generator().manual_seed(1))
    np.testing.assert_allclose(
        torch_normalize(norm, "cpu")(drawn).numpy(), norm.normalize(drawn.numpy()), atol=1e-5
    )


def test_a_run_stored_before_the_option_resumes_without_it(tmp_path):
    torch = pytest.importorskip("torch")
    import json

    from pushwiper.policy.train import train

    ds = _demo_set(tmp_path / "d", lambda i: capture_pose(0.45, 0.0, 0.45))
    cfg = _train_config(steps=2, augment_factor=1)
    quiet = {"progress": False, "log": lambda *_: None}
    train(ds, tmp_path / "run", policy=SMALL, config=cfg, **quiet)
    state = tmp_path / "run" / "last" / "training_state" / "state.pt"
    saved = torch.load(state, weights_only=True)
    del saved["train"]["capture_augment"]
    torch.save(saved, state)
    res = train(
        ds, tmp_path / "run", resume=True, config=dataclasses.replace(cfg, steps=3), **quiet
    )
    meta = json.loads((res.checkpoint_dir / "config.json").read_text())
    assert meta["train"]["capture_augment"] is False
    assert meta["normalizer"]["observation.state"]["max"][0] == pytest.approx(0.45)
    # a fresh run from that checkpoint's config with the key removed (as one written
    # before it existed) trains without the draws too
    from pushwiper.cli import main

    old_cfg = {**meta, "train": {k: v for k, v in meta["train"].items() if k != "capture_augment"}}
    cfg_file = tmp_path / "old_config.json"
    cfg_file.write_text(json.dumps(old_cfg))
    argv = ["train", "--dataset.root", str(ds), "--output_dir", str(tmp_path / "again")]
    assert main([*argv, "--config", str(cfg_file), "--steps", "2", "--no_progress"]) == 0
    again = json.loads((tmp_path / "again/last/pretrained_model/config.json").read_text())
    assert again["train"]["capture_augment"] is False
    # a state whose train config is not a dict is a corrupt checkpoint, not a TypeError
    from pushwiper.errors import CheckpointError

    saved = torch.load(state, weights_only=True)
    saved["train"] = [1, 2]
    torch.save(saved, state)
    with pytest.raises(CheckpointError, match="no train config"):
        train(ds, tmp_path / "run", resume=True, **quiet)


def test_the_invariance_script_measures_a_known_shift(load_script):
    """scripts/capture_invariance.py against planners with a known response: one that
    ignores p_cap reads 0 everywhere; one that moves its stroke by (x - 0.45) * 0.1 in
    capture x reads exactly that per pose."""
    from types import SimpleNamespace

    ci = load_script("capture_invariance")
    base = np.column_stack((np.linspace(-0.1, 0.1, 16), np.zeros(16), np.zeros(16)))

    class Shifting:
        def __init__(self, gain: float) -> None:
            self.gain = gain

        def plan_mask(self, mask, p_cap, seed=None):
            yaw = math.atan2(p_cap[1, 0], p_cap[0, 0])  # capture x = base (cos, sin)
            a = base.copy()
            a[:, 0] += self.gain * (p_cap[0, 3] - 0.45) + 0.01 * mask.sum()
            a[:, 1] += self.gain * (p_cap[1, 3] + yaw)
            return SimpleNamespace(actions=a)

    masks = [np.ones((4, 4), bool), np.eye(4, dtype=bool)]
    assert all(np.all(d == 0) for d in ci.path_shifts(Shifting(0.0), masks).values())
    shifts = ci.path_shifts(Shifting(0.1), masks)
    for name, x, y, yaw in ci.POSES:
        want = 0.1 * math.hypot(x - 0.45, y + yaw)
        assert shifts[name] == pytest.approx([want] * 2, abs=1e-9), name
