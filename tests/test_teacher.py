"""The look-ahead teacher against brute force, and its contract as a planner."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pushwiper.errors import InvalidInputError, InvalidTypeError, NoPushFound, NothingToClean
from pushwiper.sim import StainEnv
from pushwiper.stroke import Stroke
from pushwiper.teacher import LookaheadTeacher, TeacherConfig

FAST = TeacherConfig(width=2, depth=1, expert_candidates=4, sides=4, policy_samples=0)


def _env(seed=21, layout="complex", material="peanut_butter") -> StainEnv:
    env = StainEnv()
    env.reset(seed=seed, options={"layout": layout, "material": material})
    return env


def test_greedy_teacher_plays_the_best_simulated_candidate():
    """Depth 1: the chosen push is the argmin of the score over every candidate, each
    simulated here independently in its own clone."""
    from pushwiper.objective import aggregation_cost

    env = _env()
    teacher = LookaheadTeacher(env, FAST, seed=0)
    cands = LookaheadTeacher(env, FAST, seed=0).candidates(env, policy=False)
    assert len(cands) >= 4
    n0 = int(env.mask().sum())
    j0 = aggregation_cost(env.mask(), frame=env.frame, min_area=40)
    scores = []
    for c in cands:
        twin = env.clone()
        twin.step(c)
        m = twin.mask()
        j = aggregation_cost(m, frame=env.frame, min_area=40) if m.any() else 0.0
        scores.append((m.sum() / n0 + FAST.j_weight * j / j0) / (1 + FAST.j_weight))
    chosen = teacher.plan(env.observation())
    best = cands[int(np.argmin(scores))]
    np.testing.assert_array_equal(chosen.actions, best.actions)
    assert chosen.meta["teacher_score"] == pytest.approx(min(scores), rel=1e-12)


def test_plan_leaves_the_episode_untouched_and_starts_on_clean_table():
    from pushwiper.maskops import rasterize_footprints

    env = _env(material="ketchup")
    before = env.mask().copy(), dict(env.world.ledger()), env.sim_time_s
    stroke = LookaheadTeacher(
        env, TeacherConfig(width=2, depth=2, expert_candidates=3, sides=2, policy_samples=0)
    ).plan()
    assert np.array_equal(env.mask(), before[0])
    assert env.world.ledger() == before[1] and env.sim_time_s == before[2]
    first = rasterize_footprints(stroke.actions[:1], env.frame, swept=False)
    assert (first & env.mask()).sum() <= 0.05 * first.sum()  # lowered behind the material


def test_says_so_when_no_line_improves():
    env = _env()
    strict = TeacherConfig(
        width=1, depth=1, expert_candidates=2, sides=1, policy_samples=0, min_gain=0.99
    )
    with pytest.raises(NoPushFound, match="no candidate push improves"):
        LookaheadTeacher(env, strict).plan()
    empty = StainEnv()
    m = np.zeros((480, 640), bool)
    m[200:210, 300:310] = True
    empty.reset(seed=0, options={"layout": m})
    empty.world.vol[:] = 0.0  # nothing left to see
    empty.world.alive[:] = False
    with pytest.raises(NothingToClean):
        LookaheadTeacher(empty, FAST).plan()


def test_teacher_runs_through_the_runner_on_the_sim_executor():
    from pushwiper.executors.sim import SimExecutor
    from pushwiper.runner import clean

    ex = SimExecutor(seed=21, layout="complex", material="peanut_butter")
    res = clean(ex, LookaheadTeacher(ex, FAST, seed=1), max_strokes=2, post_process=False)
    assert res.n_strokes >= 1 and res.cs_before_post > 0
    assert res.stop_reason in ("q_th", "max_strokes", "no_push", "nothing_to_clean")


def test_configuration_and_binding_are_validated():
    with pytest.raises(InvalidInputError, match="width"):
        TeacherConfig(width=0)
    with pytest.raises(InvalidInputError, match="candidate source"):
        TeacherConfig(expert_candidates=0, sides=0, policy_samples=0)
    with pytest.raises(InvalidInputError, match="min_gain"):
        TeacherConfig(min_gain=1.5)
    with pytest.raises(InvalidTypeError):
        LookaheadTeacher(env=object())
    with pytest.raises(InvalidInputError, match="bind"):
        LookaheadTeacher().plan()


def test_registered_as_a_planner_and_an_eval_method():
    from pushwiper.evaluation import EvalConfig, make_method_planner
    from pushwiper.planning import planner_names

    assert "teacher" in planner_names()
    planner = make_method_planner("push_wiper", EvalConfig(push_wiper="teacher"), seed=3)
    assert isinstance(planner, LookaheadTeacher) and planner.env is None


@pytest.mark.slow  # ~18-25 s (two default teacher plans); CI time
def test_collect_records_demonstrations_of_the_lookahead_teacher(tmp_path):
    pytest.importorskip("pyarrow")
    from pushwiper.commands.collect import collect
    from pushwiper.policy.closed_loop import protocol_tasks
    from pushwiper.policy.dataset import DemoDataset

    totals = collect(tmp_path / "d", tasks=1, max_strokes=1, progress=False, teacher="lookahead")
    assert totals["episodes"] == 1 and totals["pushes"] == 1
    ds = DemoDataset(tmp_path / "d")
    actions = ds.arrays().actions[0].reshape(-1, 3)
    # the recorded push is the teacher's first push on that task's episode
    task = protocol_tasks(1, 0, vary_capture=True)[0]
    assert task.capture is not None and task.capture[2] != 0.45  # a capture pose of its own
    env, _ = task.make_env()
    planned = LookaheadTeacher(env, TeacherConfig(policy_samples=0), seed=task.seed).plan()
    # stored at the same pixels, in metres of the dataset's (default-height) frame
    k = 0.45 / task.capture[2]
    np.testing.assert_allclose(actions[:, :2], planned.actions[:, :2] * k, atol=1e-6)
    np.testing.assert_allclose(actions[:, 2], planned.actions[:, 2], atol=1e-6)
    np.testing.assert_allclose(ds.arrays().states[0][2], task.capture[2], atol=1e-6)
    with pytest.raises(InvalidInputError, match="teacher"):
        collect(tmp_path / "e", tasks=1, progress=False, teacher="oracle")


def test_an_unchanged_state_scores_one_and_solids_are_gathered():
    """The score is normalised so a push that touches nothing scores 1 (not played:
    above 1 - min_gain).  Solid pieces keep their pixels, so only J can improve: the
    teacher still finds the push that brings the disks closer."""
    from pushwiper.objective import aggregation_cost
    from pushwiper.stroke import straight_stroke

    m = np.zeros((480, 640), bool)
    m[100:140, 100:140] = True
    env = StainEnv()
    env.reset(seed=0, options={"layout": m, "material": "peanut_butter"})
    teacher = LookaheadTeacher(env, FAST)
    far = straight_stroke(
        np.array([0.12, 0.10]), np.array([0.18, 0.10]), n=16, bounds_m=env.frame.bounds_m, yaw=0.0
    )
    node = teacher._simulate(env, far, teacher._reference(env.mask()))
    assert node.score == pytest.approx(1.0, abs=1e-12)

    solid = _env(seed=5, layout="solid", material="solid")
    j0 = aggregation_cost(solid.mask(), frame=solid.frame, min_area=40)
    px0 = int(solid.mask().sum())
    stroke = LookaheadTeacher(solid, TeacherConfig(), seed=0).plan()
    *_, info = solid.step(stroke)
    j1 = aggregation_cost(solid.mask(), frame=solid.frame, min_area=40)
    assert j1 < 0.99 * j0 and abs(info["stain_pixels"] - px0) <= 0.02 * px0


def test_simulate_push_ends_a_line_at_the_runners_stop_rule_for_the_material():
    """The shared simulate step: a paste state is terminal when the stop map holds fewer
    than q_th pixels; solid pieces (which keep their area) when they form one region,
    whatever their area (the push here passes far from the stain)."""
    from pushwiper.stop_rule import gathered
    from pushwiper.stroke import straight_stroke
    from pushwiper.teacher import simulate_push

    big = np.zeros((480, 640), bool)
    big[200:280, 300:380] = True  # 192 px on the stop map: above q_th = 100
    small = np.zeros_like(big)
    small[200:230, 300:330] = True  # 27 px on the stop map
    two = np.zeros_like(big)
    two[100:160, 100:160] = True
    two[300:360, 400:460] = True
    cases = [
        ("peanut_butter", big, False),
        ("peanut_butter", small, True),
        ("solid", big, True),  # one piece: gathered although its area is above q_th
        ("solid", two, False),
    ]
    for material, layout, want in cases:
        env = StainEnv()
        _, info = env.reset(seed=0, options={"layout": layout, "material": material})
        far = straight_stroke(
            np.array([0.12, 0.10]),
            np.array([0.18, 0.10]),
            n=16,
            bounds_m=env.frame.bounds_m,
            yaw=0.0,
        )
        twin, _, terminal = simulate_push(
            env, far, (int(layout.sum()), 1.0), min_region_px=40, j_weight=0.25
        )
        assert terminal is want, (material, int(info["stop_pixels"]))
        assert twin.sim_time_s > 0.0 and env.sim_time_s == 0.0  # the clone moved, not env
        if material == "solid":
            assert gathered(twin.mask(), 1, min_area=40) is want


class _Labeler:
    """A planner that labels with a fixed straight push and stops after ``n`` labels."""

    def __init__(self, n: int) -> None:
        self.n, self.calls = n, 0

    def plan(self, obs):
        from pushwiper.stroke import straight_stroke

        if self.calls >= self.n:
            raise NothingToClean("labeler is done")
        self.calls += 1
        return straight_stroke(
            np.array([-0.2, -0.15]), np.array([-0.1, -0.15]), bounds_m=obs.frame.bounds_m
        )


def test_a_dagger_episode_executes_the_planner_and_records_the_labels():
    """``labeler``: the rollout's pushes are the planner's (the same final state as the
    planner alone), the recorded actions are the labeler's, and the labeler's stop ends
    the episode."""
    from pushwiper.expert import ExpertPlanner
    from pushwiper.policy.closed_loop import Task, run_task

    task = Task("k/complex/0", "ketchup", "complex", 7)
    alone = run_task(task, ExpertPlanner(seed=7), max_strokes=2)
    lab = _Labeler(n=5)
    mixed = run_task(task, ExpertPlanner(seed=7), max_strokes=2, labeler=lab)
    assert lab.calls == len(mixed.actions) == len(alone.actions) == 2
    assert mixed.final_pixels == alone.final_pixels and mixed.cs == alone.cs
    want = np.array(_Labeler(1).plan(_env().observation()).actions)  # the default frame
    for a, b in zip(mixed.actions, alone.actions, strict=True):
        np.testing.assert_array_equal(a, want)
        assert not np.array_equal(a, b)
    for a, b in zip(mixed.masks, alone.masks, strict=True):
        np.testing.assert_array_equal(a, b)  # the same visited states
    short = run_task(task, ExpertPlanner(seed=7), max_strokes=3, labeler=_Labeler(n=1))
    assert len(short.actions) == 1 and short.stop_reason == "nothing_to_clean"


def test_teacher_gathers_two_solid_pieces_into_one_region_as_the_detector_counts():
    """The solid path end to end: two disks 0.06 m apart; the teacher's lines end at the
    solid rule (one region after the detector's closing), and playing them gathers the
    pieces within a few pushes, both pieces keeping their area."""
    from pushwiper.objective import components
    from pushwiper.stop_rule import gathered

    env = StainEnv()
    frame = env.frame
    rows, cols = np.mgrid[0 : frame.image_shape[0], 0 : frame.image_shape[1]]
    x, y = (cols - frame.cx) * frame.sx, (rows - frame.cy) * frame.sy
    m = ((x + 0.03) ** 2 + y**2 <= 0.012**2) | ((x - 0.03) ** 2 + y**2 <= 0.012**2)
    _, info = env.reset(seed=0, options={"layout": m, "material": "solid"})
    assert components(env.mask()) == 2 and not gathered(env.mask(), 1, min_area=40)
    teacher = LookaheadTeacher(env, FAST, seed=0)
    for _ in range(4):
        env.step(teacher.plan(env.observation()))
        if gathered(env.mask(), 1, min_area=40):
            break
    assert gathered(env.mask(), 1, min_area=40)
    assert int(env.mask().sum()) == info["stain_pixels"]  # rigid: no piece shrinks or overlaps


# -- coaching (DAgger labels near the learner's push) --------------------------------------
def _line(x0: float, y: float) -> Stroke:
    from pushwiper.stroke import straight_stroke

    return straight_stroke(np.array([x0, y]), np.array([x0 + 0.05, y]), bounds_m=_BOUNDS)


_BOUNDS = (-0.3, 0.3, -0.2, 0.2)


@settings(max_examples=40, deadline=None)
@given(
    scores=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=12),
    ys=st.lists(st.floats(-0.15, 0.15), min_size=12, max_size=12),
    ref_y=st.floats(-0.15, 0.15),
    slack=st.floats(0.0, 0.95),
)
def test_coached_choice_is_the_nearest_push_that_keeps_the_gain(scores, ys, ref_y, slack):
    """Brute force: of the lines whose gain 1 - score is at least (1 - slack) of the best
    line's, the one whose path is nearest the reference; the best line always qualifies."""
    from pushwiper.teacher import coached_choice

    lines = [(_line(-0.1, ys[i]), sc) for i, sc in enumerate(scores)]
    best = min(scores)
    ref = _line(-0.1, ref_y)
    push, score = coached_choice(lines, best, ref, slack)

    def dist(stroke):  # the mean distance of the sponge-centre paths, action by action
        return float(np.linalg.norm(stroke.actions[:, :2] - ref.actions[:, :2], axis=1).mean())

    # (the same distance as documented: a |dy| mean disagrees with it only where dy^2
    # underflows, at y differences below 1e-154 m, which a thorough search found)
    ok = [
        (dist(lines[i][0]), sc, i)
        for i, sc in enumerate(scores)
        if sc == best or 1 - sc >= (1 - slack) * (1 - best) - 1e-12
    ]
    want = min(ok)
    assert score == want[1] and (score == best or 1 - score >= (1 - slack) * (1 - best) - 1e-12)
    np.testing.assert_allclose(push.actions, lines[want[2]][0].actions)
    _, score0 = coached_choice(lines, best, ref, 0.0)
    assert score0 <= best + 1e-12


def test_coaching_keeps_a_good_learner_push_and_replaces_a_useless_one():
    """Depth 1: with the teacher's own second-best candidate as the learner's push, a
    slack that admits it returns it unchanged, one that does not returns the best; a
    push on clean table (no gain) is replaced by a push that keeps the gain."""
    env = _env()
    plain = LookaheadTeacher(env, FAST, seed=0)
    best = plain.plan()
    cands = LookaheadTeacher(env, FAST, seed=0).candidates(env, policy=False)
    ref = plain._reference(env.mask())
    scored = sorted(
        ((plain._simulate(env, c, ref).score, i) for i, c in enumerate(cands)), key=lambda t: t[0]
    )
    (s_best, _), (s_two, i_two) = scored[0], scored[1]
    assert best.meta["teacher_score"] == pytest.approx(s_best, rel=1e-12)
    need = 1 - (1 - s_two) / (1 - s_best)  # the slack at which the second best qualifies
    loose = dataclasses.replace(FAST, coach_slack=min(need + 0.05, 0.95))
    got = LookaheadTeacher(env, loose, seed=0).plan(reference=cands[i_two])
    np.testing.assert_array_equal(got.actions, cands[i_two].actions)
    assert got.meta["teacher_best_score"] == pytest.approx(s_best, rel=1e-12)
    if need > 0.02:
        tight = dataclasses.replace(FAST, coach_slack=need - 0.01)
        got = LookaheadTeacher(env, tight, seed=0).plan(reference=cands[i_two])
        assert not np.array_equal(got.actions, cands[i_two].actions)
    idle = _line(0.2, 0.17)  # a push along the clean edge of the work area
    coached = LookaheadTeacher(env, loose, seed=0).plan(reference=idle)
    assert 1 - coached.meta["teacher_score"] >= (1 - loose.coach_slack) * (1 - s_best) - 1e-12
    assert not np.array_equal(coached.actions, idle.actions)
    with pytest.raises(InvalidTypeError, match="reference"):
        LookaheadTeacher(env, loose).plan(reference=np.zeros((16, 3)))
    with pytest.raises(InvalidInputError, match="coach_slack"):
        TeacherConfig(coach_slack=1.0)


class _RecordingTeacher(LookaheadTeacher):
    """A coaching teacher that records the reference it is given and labels with a fixed push."""

    def __init__(self) -> None:
        super().__init__(config=dataclasses.replace(FAST, coach_slack=0.2))
        self.references: list = []

    def plan(self, obs=None, *, reference=None):
        self.references.append(None if reference is None else np.array(reference.actions))
        return _Labeler(10).plan(obs)


def test_a_coached_dagger_episode_gives_the_teacher_the_executed_push():
    from pushwiper.expert import ExpertPlanner
    from pushwiper.policy.closed_loop import Task, run_task

    task = Task("k/complex/0", "ketchup", "complex", 7)
    alone = run_task(task, ExpertPlanner(seed=7), max_strokes=2)
    teacher = _RecordingTeacher()
    mixed = run_task(task, ExpertPlanner(seed=7), max_strokes=2, labeler=teacher)
    assert len(teacher.references) == len(alone.actions) == 2
    for r, a in zip(teacher.references, alone.actions, strict=True):
        np.testing.assert_array_equal(r, a)  # the planner's push, the one executed
    assert mixed.final_pixels == alone.final_pixels


def test_collect_refuses_coaching_without_a_dagger_rollout(tmp_path):
    from pushwiper.commands.collect import collect

    with pytest.raises(InvalidInputError, match="coach needs dagger"):
        collect(tmp_path / "d", tasks=1, progress=False, teacher="lookahead", coach=0.2)
    with pytest.raises(InvalidInputError, match="coach must be"):
        collect(tmp_path / "d", tasks=1, progress=False, teacher="lookahead", coach=1.0)
    assert not (tmp_path / "d").exists()
