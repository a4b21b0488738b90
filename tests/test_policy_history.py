"""The policy's observation horizon (``PolicyConfig.n_obs_steps``): earlier masks of the
episode stacked as channels, in training (history stacks, augmentation) and planning."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from pushwiper.errors import InvalidInputError  # noqa: E402
from pushwiper.frames import CaptureFrame  # noqa: E402
from pushwiper.policy.augment import augment  # noqa: E402
from pushwiper.policy.config import PolicyConfig, TrainConfig  # noqa: E402
from pushwiper.policy.dataset import DemoArrays  # noqa: E402
from pushwiper.policy.train import history_stacks, train  # noqa: E402


def _arrays(episodes: list[int]) -> DemoArrays:
    """Pushes of the given episode ids (frame index counted per episode); mask i is
    filled with the value i so that a stack can be read back."""
    n = len(episodes)
    frame_index, seen = [], {}
    for e in episodes:
        frame_index.append(seen.get(e, 0))
        seen[e] = seen.get(e, 0) + 1
    masks = np.zeros((n, 4, 4), bool)
    for i in range(n):  # mask i holds the binary digits of i in its first row
        masks[i, 0] = [(i >> b) & 1 for b in range(4)]
    return DemoArrays(
        masks,
        np.zeros((n, 7), np.float32),
        np.zeros((n, 16, 3), np.float32),
        np.asarray(episodes, np.int64),
        np.asarray(frame_index, np.int64),
        np.asarray(["ketchup"] * n),
        np.asarray(["simple"] * n),
    )


def _ids(stacks: np.ndarray) -> np.ndarray:
    return (stacks[..., 0, :] * (1 << np.arange(4))).sum(-1)


def test_history_stacks_are_the_episode_newest_first_and_repeat_at_its_start():
    # two interleaved episodes: rows 0, 2, 3 are episode 5; rows 1, 4 episode 7
    a = _arrays([5, 7, 5, 5, 7])
    ids = _ids(history_stacks(a, 3))
    assert ids.tolist() == [[0, 0, 0], [1, 1, 1], [2, 0, 0], [3, 2, 0], [4, 1, 1]]
    assert np.array_equal(history_stacks(a, 1)[:, 0], a.masks)


def test_augment_moves_a_stack_as_one():
    frame = CaptureFrame.orthographic((60, 80))
    rng = np.random.default_rng(0)
    m = np.zeros((3, 60, 80), bool)
    m[:, 25:35, 30:50] = True
    prev = m.copy()
    prev[:, 25:35, 30:40] = False  # inside the current mask: the same valid transforms
    acts = np.zeros((3, 16, 3))
    acts[:, :, 0] = np.linspace(-0.05, 0.05, 16)
    single = augment(m, acts, frame, 4, np.random.default_rng(1))
    stacked = augment(np.stack([m, prev], axis=1), acts, frame, 4, np.random.default_rng(1))
    assert stacked[0].shape == (len(single[0]), 2, 60, 80)
    assert np.array_equal(stacked[0][:, 0], single[0])
    assert np.array_equal(stacked[1], single[1]) and np.array_equal(stacked[2], single[2])
    # the older mask moved by the same transform: it stays inside the current one
    assert not (stacked[0][:, 1] & ~stacked[0][:, 0]).any()
    assert stacked[0][:, 1].sum() < stacked[0][:, 0].sum()
    with pytest.raises(InvalidInputError, match="masks"):
        augment(np.zeros((3, 1, 2, 60, 80), bool), acts, frame, 2, rng)


def test_n_obs_steps_is_validated():
    with pytest.raises(InvalidInputError, match="n_obs_steps"):
        PolicyConfig(n_obs_steps=0)
    with pytest.raises(InvalidInputError, match="n_obs_steps"):
        PolicyConfig(n_obs_steps=9)
    assert PolicyConfig.from_dict({}).n_obs_steps == 1  # older checkpoints read as 1


@pytest.fixture(scope="module")
def history_planner(tmp_path_factory):
    from test_policy_train import FRAME, SMALL

    from pushwiper.frames import default_capture_pose
    from pushwiper.policy.dataset import DemoWriter
    from pushwiper.policy.planner import Planner

    root = tmp_path_factory.mktemp("history")
    ds = root / "demos"
    line = np.column_stack((np.linspace(-0.1, 0.1, 16), np.zeros(16), np.zeros(16)))
    with DemoWriter(ds, frame=FRAME) as w:  # 4 episodes of 2 pushes, straight strokes
        for ep in range(4):
            w.begin_episode(f"synthetic/{ep}", material="ketchup", layout="simple")
            for k in range(2):
                m = np.zeros((120, 160), bool)
                m[40 + 5 * ep : 60 + 5 * ep, 50 + 10 * k : 90] = True
                w.add(m, default_capture_pose(), line + np.array([0.0, 0.02 * k, 0.0]))
            w.end_episode()
    cfg = TrainConfig(
        steps=6, batch_size=8, warmup_steps=1, val_every=6, device="cpu", val_fraction=0.0
    )
    policy = dataclasses.replace(SMALL, n_obs_steps=2)
    train(ds, root / "run", policy=policy, config=cfg, progress=False, log=lambda *_: None)
    return Planner(root / "run", seed=0)


def _obs(mask, frame):
    from types import SimpleNamespace

    from pushwiper.frames import default_capture_pose

    return SimpleNamespace(mask=mask, T_base_cap=default_capture_pose(), frame=frame)


def test_planner_reads_the_history_and_forgets_it_on_reset(history_planner):
    p = history_planner
    frame = CaptureFrame.orthographic((120, 160))
    now = np.zeros((120, 160), bool)
    now[40:60, 50:90] = True
    before = np.zeros((120, 160), bool)
    before[30:70, 40:110] = True
    alone = p.plan_mask(now, frame=frame, seed=3).actions
    # no history = the current mask repeated
    same = p.plan_mask(now, frame=frame, seed=3, history=[now]).actions
    moved = p.plan_mask(now, frame=frame, seed=3, history=[before]).actions
    assert np.array_equal(alone, same)
    assert not np.allclose(alone, moved)
    # plan(): the first call of an episode sees no past, the second the first's mask
    p.reset(3)
    p.plan(_obs(before, frame))
    p.reset(3)
    first = p.plan(_obs(before, frame))
    second = p.plan(_obs(now, frame)).actions
    assert np.array_equal(
        second, p.plan_mask(now, frame=frame, seed=_seed_after(3), history=[before]).actions
    )
    p.reset(3)
    p.plan(_obs(now, frame))  # a new episode: the old masks are gone
    assert p._history[0] is not before and np.array_equal(p._history[0], now)
    assert first.actions.shape == (16, 3) and math.isfinite(float(second.sum()))


def _seed_after(seed: int) -> int:
    """The per-call seed :class:`Planner`'s RNG gives its second call after reset(seed)."""
    rng = np.random.default_rng(seed)
    rng.integers(2**63 - 1)
    return int(rng.integers(2**63 - 1))


def test_history_is_validated(history_planner):
    frame = CaptureFrame.orthographic((120, 160))
    now = np.zeros((120, 160), bool)
    now[40:60, 50:90] = True
    with pytest.raises(InvalidInputError, match="history"):
        history_planner.plan_mask(now, frame=frame, history=now)
    with pytest.raises(InvalidInputError, match=r"history\[0\]"):
        history_planner.plan_mask(now, frame=frame, history=[np.zeros((10, 10), bool)])


@pytest.mark.parametrize("kind", ["proxy", "guard"])
def test_proxy_planners_pass_the_episode_history(history_planner, kind):
    """policy_proxy and policy_guard hand the policy the episode's earlier masks (for a
    depth-2 line: the state it branches from first), and forget them on reset."""
    from pushwiper.guarded_policy import GuardedPolicy
    from pushwiper.proxy_scored import ProxyScoredPolicy
    from pushwiper.sim import StainEnv

    env = StainEnv()
    env.reset(seed=2, options={"layout": "complex", "material": "ketchup"})
    ckpt = history_planner.checkpoint_dir
    if kind == "proxy":
        planner = ProxyScoredPolicy(ckpt, num_samples=4, depth=2, child_samples=1, seed=0)
    else:
        planner = GuardedPolicy(ckpt, num_samples=2, seed=0)
    planner.bind(env)
    seen = []
    inner = planner.policy.sample_strokes

    def spy(mask, *args, history=None, **kw):
        seen.append((mask.copy(), [h.copy() for h in history]))
        return inner(mask, *args, history=history, **kw)

    planner.policy.sample_strokes = spy
    first = env.observation()
    planner.plan(first)
    assert seen[0][1] == []  # the episode's first plan: no past
    if kind == "proxy":  # the depth-2 children see the mask they branch from
        assert any(len(h) == 1 and np.array_equal(h[0], first.mask) for _, h in seen[1:])
        planner.depth, planner.num_samples = 1, 1  # the rest reads the root history only
    env.step(planner.plan(first))
    seen.clear()
    planner.plan(env.observation())
    assert np.array_equal(seen[0][1][0], first.mask)
    planner.reset(0)
    seen.clear()
    planner.plan(env.observation())
    assert seen[0][1] == []
