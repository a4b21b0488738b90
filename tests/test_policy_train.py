"""End-to-end training smoke run: 20 expert demos, two epochs, checkpoint, plan, resume."""

from __future__ import annotations

import dataclasses
import json
import math

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from policy_helpers import SMALL  # noqa: E402

from pushwiper.errors import CheckpointError  # noqa: E402
from pushwiper.expert import ExpertPlanner  # noqa: E402
from pushwiper.frames import CaptureFrame, default_capture_pose  # noqa: E402
from pushwiper.policy.config import TrainConfig  # noqa: E402
from pushwiper.policy.dataset import DemoWriter  # noqa: E402
from pushwiper.policy.train import ema_decay, lr_factor, train  # noqa: E402

FRAME = CaptureFrame.orthographic((120, 160))


def _demos(root, n=20):
    rng = np.random.default_rng(0)
    expert = ExpertPlanner(seed=0)
    with DemoWriter(root, frame=FRAME) as w:
        for ep in range(n // 2):
            w.begin_episode(f"synthetic/{ep}", material="ketchup", layout="complex")
            for _ in range(2):
                img = np.zeros((120, 160), np.uint8)
                for _ in range(2):
                    c = (int(rng.integers(50, 110)), int(rng.integers(40, 80)))
                    cv2.circle(img, c, int(rng.integers(5, 10)), 1, -1)
                m = img > 0
                w.add(m, default_capture_pose(), expert.plan_mask(m, FRAME).actions)
            w.end_episode()
    return root


def test_schedules():
    assert lr_factor(0, 10, 100) == pytest.approx(0.1)
    assert lr_factor(9, 10, 100) == pytest.approx(1.0)
    assert lr_factor(55, 10, 100) == pytest.approx(0.5)
    assert lr_factor(100, 10, 100) == pytest.approx(0.0, abs=1e-12)
    assert ema_decay(0, 0.75, 0.999) == 0.0
    assert ema_decay(10**9, 0.75, 0.999) == 0.999
    assert 0 < ema_decay(100, 0.75, 0.999) == pytest.approx(1 - 101**-0.75)


def test_two_epoch_smoke_run_end_to_end(tmp_path):
    from pushwiper.policy.planner import Planner

    ds = _demos(tmp_path / "demos")
    batch = 16
    n_samples = 20 * 6
    steps = math.ceil(2 * n_samples / batch)  # two epochs of the augmented set
    cfg = TrainConfig(
        steps=steps,
        batch_size=batch,
        warmup_steps=2,
        val_every=steps,
        seed=0,
        device="cpu",
        val_fraction=0.1,
        num_threads=1,
    )
    res = train(ds, tmp_path / "run", policy=SMALL, config=cfg, progress=False, log=lambda *_: None)
    assert res.steps == steps and math.isfinite(res.train_loss) and res.val_loss is not None
    ckpt = res.checkpoint_dir
    meta = json.loads((ckpt / "config.json").read_text())
    assert meta["format_version"] == 1 and "torch" in meta["versions"]
    # nothing of the training machine: no absolute path anywhere in the config
    text = (ckpt / "config.json").read_text()
    assert str(tmp_path) not in text and meta["training"]["dataset"] == "demos"
    # one capture height: constant; x, y and the yaw span the ranges training draws from
    lo, hi = (meta["normalizer"]["observation.state"][k] for k in ("min", "max"))
    assert lo[2] == hi[2] and lo[5:] == hi[5:] == [0.0, 0.0]
    assert (lo[0], hi[0], lo[1], hi[1]) == pytest.approx((0.30, 0.70, -0.20, 0.20))
    planner = Planner(tmp_path / "run", seed=0)  # a training folder resolves to its checkpoint
    m = np.zeros((120, 160), bool)
    m[40:60, 50:90] = True
    s = planner.plan_mask(m, frame=FRAME, num_samples=3)
    assert s.actions.shape == (16, 3) and np.all(np.isfinite(s.actions))
    # resume to more steps continues from the saved step
    more = TrainConfig(**{**cfg.to_dict(), "steps": steps + 3})
    res2 = train(
        ds, tmp_path / "run", config=more, resume=True, progress=False, log=lambda *_: None
    )
    assert res2.steps == steps + 3


def test_resume_needs_a_state(tmp_path):
    with pytest.raises(CheckpointError, match="cannot resume"):
        train(_demos(tmp_path / "d", n=4), tmp_path / "none", resume=True, progress=False)


def test_training_is_seeded(tmp_path):
    ds = _demos(tmp_path / "demos", n=4)
    cfg = dataclasses.replace(RESUME_CFG, steps=3)
    a = train(ds, tmp_path / "a", policy=SMALL, config=cfg, progress=False, log=lambda *_: None)
    b = train(ds, tmp_path / "b", policy=SMALL, config=cfg, progress=False, log=lambda *_: None)
    assert a.train_loss == b.train_loss
    assert (a.checkpoint_dir / "model.safetensors").read_bytes() == (
        b.checkpoint_dir / "model.safetensors"
    ).read_bytes()


def test_training_reads_the_older_layout_exactly_like_the_new_one(tmp_path):
    """The format-1 fixture and the same pushes rewritten as LeRobot v3.0 train alike."""
    from pathlib import Path

    from pushwiper.policy.dataset import DemoDataset

    legacy = DemoDataset(Path(__file__).parent / "data" / "legacy_v1_demos")
    assert legacy.format == 1
    arr = legacy.arrays()
    with DemoWriter(tmp_path / "v3", frame=legacy.frame) as w:
        for e in legacy.episodes:
            w.begin_episode(e["key"], material=e["material"], layout=e["layout"])
            masks, states = legacy.full_masks(e["episode_index"])
            acts = arr.actions[arr.episode_index == e["episode_index"]]
            for m, s, a in zip(masks, states, acts, strict=True):
                w.add(m, s, a)
            w.end_episode()
    cfg = dataclasses.replace(RESUME_CFG, steps=2, batch_size=4, val_every=2)
    quiet = {"policy": SMALL, "config": cfg, "progress": False, "log": lambda *_: None}
    a = train(legacy, tmp_path / "a", **quiet)
    b = train(tmp_path / "v3", tmp_path / "b", **quiet)
    assert a.num_train_samples == b.num_train_samples > 0
    assert a.train_loss == b.train_loss


class _Stop(Exception):
    pass


def _stop_after(step: int):
    def log(msg: str) -> None:  # called after the checkpoint of ``step`` is written
        if msg.startswith(f"step {step}:"):
            raise _Stop

    return log


def _interrupted_run(ds, out, cfg, step: int) -> None:
    with pytest.raises(_Stop):
        train(ds, out, policy=SMALL, config=cfg, progress=False, log=_stop_after(step))


RESUME_CFG = TrainConfig(
    steps=6,
    batch_size=8,
    warmup_steps=1,
    val_every=3,
    device="cpu",
    val_fraction=0.0,
    num_threads=1,
)


def test_resumed_run_reports_the_running_loss_of_an_uninterrupted_one(tmp_path):
    """state.pt keeps the running train loss: a resumed run reports what an
    uninterrupted one does (and has its weights); an older state without it resumes."""
    ds = _demos(tmp_path / "demos", n=4)
    quiet = {"progress": False, "log": lambda *_: None}
    full = train(ds, tmp_path / "full", policy=SMALL, config=RESUME_CFG, **quiet)
    _interrupted_run(ds, tmp_path / "cut", RESUME_CFG, 3)
    res = train(ds, tmp_path / "cut", resume=True, **quiet)  # to the stored 6 steps
    assert res.steps == full.steps == 6
    assert math.isfinite(res.train_loss) and res.train_loss == full.train_loss
    weights = (full.checkpoint_dir / "model.safetensors").read_bytes()
    assert (res.checkpoint_dir / "model.safetensors").read_bytes() == weights
    # a state written before the running loss was stored still resumes, to the same weights
    _interrupted_run(ds, tmp_path / "old", RESUME_CFG, 3)
    state = tmp_path / "old" / "last" / "training_state" / "state.pt"
    saved = torch.load(state, weights_only=True)
    del saved["running_loss"]
    torch.save(saved, state)
    old = train(ds, tmp_path / "old", resume=True, **quiet)
    assert old.steps == 6 and math.isfinite(old.train_loss)
    assert (old.checkpoint_dir / "model.safetensors").read_bytes() == weights


def test_cli_resume_continues_to_the_saved_step_count(tmp_path, capsys):
    """`pushwiper train --policy.path RUN` without --steps continues to RUN's own steps,
    not the TrainConfig default; --steps / --train.steps set a new count."""
    from pushwiper.cli import main

    ds = _demos(tmp_path / "demos", n=4)
    run = tmp_path / "run"
    _interrupted_run(ds, run, RESUME_CFG, 3)
    base = ["train", "--dataset.root", str(ds), "--output_dir", str(run), "--no_progress"]
    capsys.readouterr()
    assert main([*base, "--policy.path", str(run)]) == 0
    assert "trained 6 steps" in capsys.readouterr().out
    assert main([*base, "--policy.path", str(run), "--steps", "8"]) == 0
    assert "trained 8 steps" in capsys.readouterr().out
    assert main([*base, "--policy.path", str(run / "last"), "--train.steps", "9"]) == 0
    assert "trained 9 steps" in capsys.readouterr().out


def test_a_run_without_the_bar_logs_progress_and_trains_the_same_weights(tmp_path, monkeypatch):
    """``--no_progress`` used to print nothing until the first validation (step 500):
    a line every PROGRESS_EVERY steps now (100; 2 here, for time), and the weights are
    those of a run with the bar (the lines read no RNG)."""
    from pushwiper.policy import train as train_mod

    assert train_mod.PROGRESS_EVERY == 100
    monkeypatch.setattr(train_mod, "PROGRESS_EVERY", 2)
    PROGRESS_EVERY = 2
    ds = _demos(tmp_path / "demos", n=4)
    steps = 2 * PROGRESS_EVERY + 1
    cfg = dataclasses.replace(RESUME_CFG, steps=steps, val_every=steps)
    lines: list[str] = []
    quiet = train(ds, tmp_path / "a", policy=SMALL, config=cfg, progress=False, log=lines.append)
    bar = train(ds, tmp_path / "b", policy=SMALL, config=cfg, progress=True, log=lambda *_: None)
    progress = [m for m in lines if "left)" in m]
    assert [m.split(":")[0] for m in progress] == [
        f"step {PROGRESS_EVERY}/{steps}",
        f"step {2 * PROGRESS_EVERY}/{steps}",
    ]
    assert (quiet.checkpoint_dir / "model.safetensors").read_bytes() == (
        bar.checkpoint_dir / "model.safetensors"
    ).read_bytes()
