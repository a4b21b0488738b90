"""Policy samples scored in a rebuilt proxy: against brute force, and blind to hidden state."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from pushwiper.errors import InvalidInputError, NothingToClean
from pushwiper.executor import Observation
from pushwiper.frames import CaptureFrame
from pushwiper.proxy_scored import J_WEIGHT, MIN_REGION_PX, ProxyScoredPolicy
from pushwiper.sim import StainEnv


def _env(seed=21, layout="complex", material="peanut_butter") -> StainEnv:
    env = StainEnv()
    env.reset(seed=seed, options={"layout": layout, "material": material})
    return env


def _brute_score(obs):
    """The teacher's score of a mask relative to ``obs``, from ``aggregation_cost``."""
    from pushwiper.objective import aggregation_cost

    n0 = obs.mask.sum()
    j0 = aggregation_cost(obs.mask, frame=obs.frame, min_area=MIN_REGION_PX)

    def score(m):
        j = aggregation_cost(m, frame=obs.frame, min_area=MIN_REGION_PX) if m.any() else 0.0
        return (m.sum() / n0 + J_WEIGHT * j / j0) / (1 + J_WEIGHT)

    return score


def _rebuilt(obs, material: str) -> StainEnv:
    """A fresh proxy holding ``obs.mask`` (what policy_proxy plans in)."""
    root = StainEnv()
    root.reset(seed=0, options={"layout": obs.mask, "material": material})
    return root


def test_plays_the_best_sample_by_brute_force_in_a_proxy_of_the_mask():
    """Depth 1: the returned stroke is the argmin of the teacher's score over the K
    samples, each pushed here in its own proxy rebuilt from the mask (same noise seed)."""
    from pushwiper.frames import map_actions
    from pushwiper.maskops import resize_mask
    from pushwiper.policy.planner import Planner
    from pushwiper.stroke import Stroke

    env = _env()
    obs = env.observation()
    chosen = ProxyScoredPolicy(num_samples=4, depth=1, seed=3).bind(env).plan(obs)
    pol = Planner(seed=3, num_threads=1)
    acts = pol.sample(resize_mask(obs.mask, (96, 96)), pol._state(obs.T_base_cap), 4)
    acts = map_actions(acts, pol.train_frame96, obs.frame.resized((96, 96)))
    score = _brute_score(obs)
    scores = []
    for a in acts:
        twin = _rebuilt(obs, "peanut_butter")
        twin.step(Stroke(a, obs.frame.bounds_m))
        scores.append(score(twin.mask()))
    best = int(np.argmin(scores))
    np.testing.assert_allclose(chosen.actions, acts[best], atol=1e-9)
    assert chosen.meta["proxy_score"] == pytest.approx(scores[best], rel=1e-9)
    assert len(set(np.round(scores, 9))) > 1  # the samples differ: the choice means something


def test_depth_two_values_a_first_push_by_the_best_state_of_its_line():
    """Depth 2 by brute force: each first sample's value is the lower of its own score
    and its best child's (``child_samples`` policy strokes drawn for the child's mask,
    in the planner's order of draws); a child at the stop rule is not expanded."""
    from pushwiper.frames import map_actions
    from pushwiper.maskops import resize_mask
    from pushwiper.policy.planner import Planner
    from pushwiper.stroke import Stroke

    env = _env(seed=8, layout="complex", material="ketchup")
    obs = env.observation()
    chosen = ProxyScoredPolicy(num_samples=3, child_samples=2, seed=4).bind(env).plan(obs)
    pol = Planner(seed=4, num_threads=1)
    f96 = obs.frame.resized((96, 96))

    def draw(mask, k):
        a = pol.sample(resize_mask(mask, (96, 96)), pol._state(obs.T_base_cap), k)
        return map_actions(a, pol.train_frame96, f96)

    score = _brute_score(obs)
    root = _rebuilt(obs, "ketchup")
    values, expanded = [], 0
    for a in draw(obs.mask, 3):
        child = root.clone()
        _, _, terminal, _, _ = child.step(Stroke(a, obs.frame.bounds_m))
        v = score(child.mask())
        if not terminal:
            expanded += 1
            for a2 in draw(child.mask(), 2):
                grand = child.clone()
                grand.step(Stroke(a2, obs.frame.bounds_m))
                v = min(v, score(grand.mask()))
        values.append((v, a))
    v, a = min(values, key=lambda t: t[0])
    assert expanded >= 1
    np.testing.assert_allclose(chosen.actions, a, atol=1e-9)
    assert chosen.meta["proxy_score"] == pytest.approx(v, rel=1e-9)


def test_a_line_ends_where_solid_pieces_form_one_region():
    """Solid pieces keep their area, so the paste stop rule (fewer than q_th stop-map
    pixels) never holds for them; policy_proxy uses the solids' rule, as the teacher: one
    piece is gathered, so no first push is expanded at depth 2."""
    layout = np.zeros((480, 640), bool)
    layout[160:300, 250:390] = True  # 588 stop-map px, above q_th = 100
    env = StainEnv()
    env.reset(seed=0, options={"layout": layout, "material": "solid"})
    planner = ProxyScoredPolicy(num_samples=3, child_samples=2, seed=2).bind(env)
    planner.plan(env.observation())
    assert planner.stats["simulated_strokes"] <= 3
    paste = StainEnv()
    paste.reset(seed=0, options={"layout": layout, "material": "peanut_butter"})
    planner = ProxyScoredPolicy(num_samples=3, child_samples=2, seed=2).bind(paste)
    planner.plan(paste.observation())
    assert planner.stats["simulated_strokes"] > 3  # a paste line above q_th goes on


def _check_a_beam_of_one(env, k: int, c: int, seed: int) -> None:
    """``width=1`` at depth 2 against brute force: every first sample is pushed once,
    only the one whose own state scores best is expanded by ``c`` strokes (drawn in the
    planner's order), and the lowest value wins."""
    from pushwiper.policy.planner import Planner
    from pushwiper.stroke import Stroke

    obs = env.observation()
    chosen = ProxyScoredPolicy(num_samples=k, child_samples=c, width=1, seed=seed).bind(env)
    stroke = chosen.plan(obs)
    pol = Planner(seed=seed, num_threads=1)
    score = _brute_score(obs)
    root = _rebuilt(obs, env.material.name)
    firsts = pol.sample_strokes(obs.mask, obs.T_base_cap, obs.frame, num_samples=k)
    lines = []
    for a in firsts:
        child = root.clone()
        _, _, terminal, _, _ = child.step(Stroke(a, obs.frame.bounds_m))
        lines.append((score(child.mask()), terminal, child))
    values = [v for v, _, _ in lines]
    open_ = [i for i, (_, t, _) in enumerate(lines) if not t]
    assert len(open_) > 1  # the beam leaves some out
    top = min(open_, key=lambda i: lines[i][0])
    for a2 in pol.sample_strokes(lines[top][2].mask(), obs.T_base_cap, obs.frame, num_samples=c):
        grand = lines[top][2].clone()
        grand.step(Stroke(a2, obs.frame.bounds_m))
        values[top] = min(values[top], score(grand.mask()))
    best = int(np.argmin(values))
    np.testing.assert_allclose(stroke.actions, firsts[best], atol=1e-9)
    assert stroke.meta["proxy_score"] == pytest.approx(values[best], rel=1e-9)
    assert chosen.stats["simulated_strokes"] == k + c


def test_a_beam_of_one_expands_only_the_best_first_push():
    """The default run's check of the beam (3 first pushes, 1 child: 4 simulated)."""
    _check_a_beam_of_one(_env(seed=8, layout="complex", material="ketchup"), k=3, c=1, seed=4)
    with pytest.raises(InvalidInputError, match="width"):
        ProxyScoredPolicy(width=0)
    with pytest.raises(InvalidInputError, match="no beam"):
        ProxyScoredPolicy(num_samples=3, width=4)
    with pytest.raises(InvalidInputError, match="child_samples"):
        ProxyScoredPolicy(child_samples=0)


@pytest.mark.slow  # 11-15 s; kept out of the default run for CI time
def test_a_beam_expands_only_the_best_first_pushes():
    """The same with 4 first pushes and 2 children; ``width >= K`` is the planner
    without a beam, to the bit."""
    env = _env(seed=8, layout="complex", material="ketchup")
    obs = env.observation()
    k, c = 4, 2
    full = ProxyScoredPolicy(num_samples=k, child_samples=c, seed=4).bind(env)
    wide = ProxyScoredPolicy(num_samples=k, child_samples=c, width=k, seed=4).bind(env)
    np.testing.assert_array_equal(wide.plan(obs).actions, full.plan(obs).actions)
    assert wide.stats == full.stats
    _check_a_beam_of_one(env, k=k, c=c, seed=4)


def test_sees_the_mask_only_and_leaves_the_episode_untouched():
    """Two episodes with the same mask but different hidden state (one after a push:
    film, moved volumes, a loaded sponge) get the same stroke for the same noise."""
    from pushwiper.expert import ExpertPlanner

    a = _env(seed=4, layout="simple", material="ketchup")
    a.step(ExpertPlanner(seed=0).plan(a.observation()))
    b = StainEnv()
    b.reset(seed=9, options={"layout": a.mask(), "material": "ketchup"})
    np.testing.assert_array_equal(a.mask(), b.mask())
    before, t_before = a.mask().copy(), a.sim_time_s
    sa = ProxyScoredPolicy(num_samples=3, child_samples=2, seed=5).bind(a).plan(a.observation())
    sb = ProxyScoredPolicy(num_samples=3, child_samples=2, seed=5).bind(b).plan(b.observation())
    np.testing.assert_array_equal(sa.actions, sb.actions)
    np.testing.assert_array_equal(a.mask(), before)
    assert a.sim_time_s == t_before


def test_bind_takes_what_a_robot_knows_not_the_episodes_hidden_settings():
    """An episode run with a scaled material and contact overrides (a sensitivity run):
    the rebuilt proxy gets the material's catalogue values and the default physics, but
    the episode's camera, stop rule and sponge; it is seen from the observation's capture
    pose, also after the episode moved the camera; an unknown material fails at once."""
    from pushwiper.errors import UnknownNameError
    from pushwiper.frames import capture_pose
    from pushwiper.sim import SimConfig, get_material

    base = get_material("peanut_butter")
    scaled = base.replace(yield_stress_pa=2.0 * base.yield_stress_pa)
    env = StainEnv(SimConfig(face_carry=False, q_th_px=150))
    env.reset(seed=3, options={"layout": "simple", "material": scaled})
    pol = ProxyScoredPolicy(num_samples=2, depth=1, seed=0).bind(env)
    assert pol.material == base
    assert pol._config.face_carry is SimConfig().face_carry and pol._config.q_th_px == 150
    env.reset(
        seed=3,
        options={
            "layout": "simple",
            "material": "peanut_butter",
            "capture_pose": capture_pose(height_m=0.6),
        },
    )
    obs = env.observation()
    rebuilt = pol._rebuild(obs)
    assert rebuilt.frame == obs.frame  # not the bind-time view from 0.45 m
    np.testing.assert_array_equal(rebuilt.mask(), obs.mask)
    with pytest.raises(UnknownNameError, match="no_such"):
        ProxyScoredPolicy(material="no_such")


def test_needs_a_material_and_a_matching_view_and_a_stain():
    env = _env()
    obs = env.observation()
    with pytest.raises(InvalidInputError, match="material"):
        ProxyScoredPolicy(num_samples=2).plan(obs)
    unbound = ProxyScoredPolicy(num_samples=2, depth=1, material="peanut_butter", seed=1)
    assert unbound.plan(obs).actions.shape == (16, 3)  # the proxy's view from the frame
    small = CaptureFrame((240, 320), obs.frame.sx, obs.frame.sy, 160.0, 120.0)
    with pytest.raises(InvalidInputError, match="image_shape"):
        ProxyScoredPolicy(num_samples=2, seed=1).bind(env).plan(
            Observation(obs.mask[::2, ::2], obs.T_base_cap, small, 0.0)
        )
    with pytest.raises(NothingToClean):
        unbound.plan(Observation(np.zeros_like(obs.mask), obs.T_base_cap, obs.frame, 0.0))
    with pytest.raises(InvalidInputError, match="num_samples"):
        ProxyScoredPolicy(num_samples=0)
    with pytest.raises(InvalidInputError, match="depth"):
        ProxyScoredPolicy(depth=3)


def test_a_camera_frame_off_centre_gets_the_same_pixels_shifted():
    """A real camera's principal point is rarely the image centre.  The unbound planner
    rebuilds its proxy on the same pixel grid, so for the same noise it picks the same
    stroke in pixels: the stroke in the off-centre frame is the centred one moved by the
    principal point's offset (and both lie on the same pixels)."""
    from pushwiper.frames import map_actions

    env = _env(seed=12, layout="complex", material="ketchup")
    obs = env.observation()
    f = obs.frame
    odd = CaptureFrame(f.image_shape, f.sx, f.sy, f.cx - 37.0, f.cy + 21.5)
    planner = ProxyScoredPolicy(num_samples=3, child_samples=2, material="ketchup", seed=6)
    centred = planner.plan(obs)
    planner.reset(6)
    shifted = planner.plan(Observation(obs.mask, obs.T_base_cap, odd, 0.0))
    np.testing.assert_allclose(shifted.actions, map_actions(centred.actions, f, odd), atol=1e-9)
    assert shifted.meta["proxy_score"] == pytest.approx(centred.meta["proxy_score"], rel=1e-9)
    assert np.abs(shifted.actions[:, 0] - centred.actions[:, 0]).min() > 37 * f.sx - 1e-9


def test_registered_as_a_planner_and_an_eval_method():
    from pushwiper.evaluation import EvalConfig, make_method_planner
    from pushwiper.planning import planner_names

    assert "policy_proxy" in planner_names()
    planner = make_method_planner("push_wiper", EvalConfig(push_wiper="policy_proxy"), seed=3)
    assert isinstance(planner, ProxyScoredPolicy) and planner.material is None


@pytest.mark.slow  # 11-15 s; kept out of the default run for CI time
def test_collect_records_the_choices_of_policy_proxy(tmp_path):
    """``pushwiper collect --teacher policy_proxy``: the recorded push is the one
    policy_proxy (the shipped policy, seeded by the task) plays on the task's episode."""
    pytest.importorskip("pyarrow")
    from pushwiper.commands.collect import collect
    from pushwiper.policy.closed_loop import protocol_tasks
    from pushwiper.policy.dataset import DemoDataset

    totals = collect(tmp_path / "d", tasks=1, max_strokes=1, progress=False, teacher="policy_proxy")
    assert totals["episodes"] == 1 and totals["pushes"] == 1
    actions = DemoDataset(tmp_path / "d").arrays().actions[0]
    task = protocol_tasks(1, 0, vary_capture=True)[0]
    env, _ = task.make_env()
    planned = ProxyScoredPolicy(seed=task.seed).bind(env).plan(env.observation())
    k = 0.45 / task.capture[2]  # stored in metres of the dataset's (default-height) frame
    np.testing.assert_allclose(actions[:, :2], planned.actions[:, :2] * k, atol=1e-6)
    np.testing.assert_allclose(actions[:, 2], planned.actions[:, 2], atol=1e-6)
    with pytest.raises(InvalidInputError, match="policy"):
        collect(tmp_path / "e", tasks=1, progress=False, teacher="lookahead", policy=tmp_path)
    with pytest.raises(InvalidInputError, match="does not exist"):
        collect(tmp_path / "f", tasks=1, progress=False, teacher="policy_proxy", policy="nope")


def test_a_material_given_is_kept_on_pastes_and_solids_keep_their_own():
    """``material=`` given at construction: :meth:`bind` keeps it for every stain that is
    not rigid (the planner then reads no stain type on pastes) and takes the episode's
    for solid pieces, whose stop rule reads it; not given, it takes the episode's."""
    given = ProxyScoredPolicy(num_samples=2, depth=1, material="peanut_butter", seed=1)
    for material in ("ketchup", "liquid", "pepper_sauce"):
        assert given.bind(_env(seed=2, layout="simple", material=material)).material.name == (
            "peanut_butter"
        )
    assert given.bind(_env(seed=2, layout="solid", material="solid")).material.name == "solid"
    assert given.bind(_env(seed=2, layout="simple", material="ketchup")).material.name == (
        "peanut_butter"
    )  # after a solid episode, the given one again
    rigid = ProxyScoredPolicy(num_samples=2, depth=1, material="solid", seed=1)
    assert rigid.material.name == "solid"  # unbound: pieces seen by a robot
    assert rigid.bind(_env(seed=2, layout="simple", material="ketchup")).material.name == (
        "ketchup"
    )  # a rigid name does not stand for a paste
    taken = ProxyScoredPolicy(num_samples=2, depth=1, seed=1)
    assert taken.bind(_env(seed=2, layout="simple", material="ketchup")).material.name == (
        "ketchup"
    )
