"""The Gymnasium face of the proxy: check_env, gym.make ids, action units, rewards."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("pymunk")

import pushwiper.sim  # noqa: E402,F401  (registers the ids)
from pushwiper.errors import InvalidInputError  # noqa: E402
from pushwiper.sim.gym_env import ENV_IDS, StainGymEnv  # noqa: E402


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_check_env_passes_for_every_registered_id(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test
        check_env(env.unwrapped)
    env.close()


def test_gym_make_steps_a_stroke_where_the_action_says():
    env = gym.make("pushwiper/StainEnv-v0", render_mode="rgb_array")
    obs, info = env.reset(seed=3)
    assert obs["mask"].shape == (96, 96) and obs["mask"].dtype == np.int8
    assert env.observation_space.contains(obs)
    x0, x1, y0, y1 = env.unwrapped.sim.frame.bounds_m
    # a broadside sweep across the middle of the work area, in normalised units
    u = np.zeros((16, 3), np.float32)
    u[:, 0] = np.linspace(-0.6, 0.6, 16)
    u[:, 2] = 0.5  # dtheta = pi / 2
    obs, reward, _terminated, truncated, info = env.step(u)
    start = info["execution"]["start_pose"]
    end = info["execution"]["end_pose"]
    # de-normalisation by hand: x = x0 + (u + 1) / 2 (x1 - x0), y at u = 0 the middle
    np.testing.assert_allclose(start[:2], [x0 + 0.2 * (x1 - x0), (y0 + y1) / 2], atol=1e-9)
    np.testing.assert_allclose(end[:2], [x0 + 0.8 * (x1 - x0), (y0 + y1) / 2], atol=1e-9)
    assert math.isclose(start[2], math.pi / 2, abs_tol=1e-9)
    assert info["execution"]["steps"] > 0 and "refused" not in info
    assert isinstance(reward, float) and not truncated
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (480, 640, 3)
    env.close()


def test_rewards_add_up_to_the_cleaning_score_and_episodes_repeat():
    env = gym.make("pushwiper/StainEnv-KetchupComplex-v0")
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-0.5, 0.5, (16, 3)).astype(np.float32) for _ in range(3)]

    def episode(seed):
        obs, _ = env.reset(seed=seed)
        masks, total, info = [obs["mask"]], 0.0, {}
        for a in actions:
            obs, r, *_, info = env.step(a)
            masks.append(obs["mask"])
            total += r
        return masks, total, info

    m1, total, info = episode(11)
    assert math.isclose(total, info["cs"], abs_tol=1e-9)  # CS gains telescope
    m2, _, _ = episode(11)
    assert all(np.array_equal(a, b) for a, b in zip(m1, m2, strict=True))
    m3, _, _ = episode(12)
    assert not np.array_equal(m1[0], m3[0])
    assert env.render() is None  # no render_mode given
    env.close()


def test_metric_units_and_a_refused_stroke():
    env = StainGymEnv(action_units="metric", obs_shape=None)
    obs, _ = env.reset(seed=1)
    assert obs["mask"].shape == env.sim.config.image_shape
    x0, x1, y0, y1 = env.sim.frame.bounds_m
    assert env.action_space.low[0].tolist() == pytest.approx([x0, y0, -math.pi])
    # a zig-zag along the edge: its spline leaves the work area -> refused, nothing moves
    a = np.zeros((16, 3), np.float32)
    a[:, 0] = np.linspace(x0, x1, 16)
    a[:, 1] = np.where(np.arange(16) % 2, y1, y0)
    before = obs["mask"].copy()
    obs, reward, _terminated, _truncated, info = env.step(a)
    assert "outside the work area" in info["refused"] and reward == 0.0
    np.testing.assert_array_equal(obs["mask"], before)
    round_trip = env.to_metric(env.from_metric(a))
    np.testing.assert_allclose(round_trip, a, atol=1e-6)


def test_a_half_turn_between_actions_of_the_box_is_a_push_without_a_turn():
    """dtheta 0 then pi (u 0 then 1, a saturated policy's output) is inside the Box but
    has no shortest direction; the env takes the step as none (same footprint) and
    pushes, where ASPI alone refuses the stroke."""
    from pushwiper.aspi import interpolate

    env = StainGymEnv()
    env.reset(seed=3)
    u = np.zeros((16, 3), np.float32)
    u[:, 0] = np.linspace(-0.6, 0.6, 16)
    u[8:, 2] = 1.0
    with pytest.raises(InvalidInputError, match="half turn"):
        interpolate(env.to_metric(u), env.sim.T_base_cap)
    _obs, _reward, _terminated, _truncated, info = env.step(u)
    assert "refused" not in info and info["execution"]["steps"] > 0
    end = info["execution"]["end_pose"]
    assert math.isclose(math.cos(end[2]), 1.0, abs_tol=1e-9)  # yaw 0 (pi - pi), no turn
    env.close()


def test_fold_half_turns_keeps_other_steps_and_footprints():
    from pushwiper.stroke import fold_half_turns

    yaw = np.array([0.0, math.pi, math.pi + 0.5, -0.3, -0.3 + math.pi - 2e-3, 2.0])
    out = fold_half_turns(yaw)
    np.testing.assert_allclose(np.cos(2 * (out - yaw)), 1.0, atol=1e-12)  # mod pi equal
    step = np.diff(out)
    np.testing.assert_allclose(
        step, [0.0, 0.5, -0.8 - math.pi, math.pi - 2e-3, 2.3 - math.pi + 2e-3]
    )
    assert fold_half_turns(yaw[:1]).tolist() == [0.0]


def test_bad_arguments_name_themselves():
    with pytest.raises(InvalidInputError, match="render_mode"):
        StainGymEnv(render_mode="human")
    with pytest.raises(InvalidInputError, match="action_units"):
        StainGymEnv(action_units="pixels")
    env = StainGymEnv()
    with pytest.raises(InvalidInputError, match="reset"):
        env.step(np.zeros((16, 3), np.float32))
    env.reset(seed=0)
    with pytest.raises(InvalidInputError, match=r"action must have shape \(16, 3\)"):
        env.step(np.zeros((8, 3), np.float32))
    with pytest.raises(InvalidInputError, match="finite"):
        env.step(np.full((16, 3), np.nan, np.float32))


def test_a_rigid_material_follows_the_runners_solid_rule():
    """Solid pieces: terminated once they form one region, CS the paper's solid score
    (100 / 0), as :func:`pushwiper.runner.clean` with ``stop_rule.clean_kwargs(True)``
    scores and stops the same strokes; the rewards add up to the final CS."""
    from pushwiper.executors.sim import SimExecutor
    from pushwiper.expert import ExpertPlanner
    from pushwiper.runner import clean
    from pushwiper.stop_rule import clean_kwargs

    env = StainGymEnv(layout="solid", material="solid", action_units="metric")
    _, info = env.reset(seed=3)
    assert info["cs"] == 0.0 and "area_cs" in info  # five pieces apart
    ex = SimExecutor(env=env.sim.clone())
    res = clean(ex, ExpertPlanner(seed=0), post_process=False, max_strokes=10, **clean_kwargs(True))
    assert res.stop_reason == "gathered" and res.cs_before_post == 100.0
    total, flags = 0.0, []
    for s in res.strokes:
        _, r, terminated, _, info = env.step(s.actions)
        total += r
        flags.append(terminated)
        assert info["cs"] in (0.0, 100.0)
    assert flags == [False] * (len(flags) - 1) + [True]  # stops where the runner stopped
    assert info["cs"] == res.cs_before_post and math.isclose(total, info["cs"])
    np.testing.assert_array_equal(env.sim.world.mask(), ex.env.world.mask())
