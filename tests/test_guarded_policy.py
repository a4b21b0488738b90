"""The guarded policy against brute force: the first sample that does not end the
gathering early in a proxy rebuilt from the mask."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from pushwiper.errors import InvalidInputError, InvalidTypeError, NothingToClean
from pushwiper.executor import Observation
from pushwiper.guarded_policy import GuardedPolicy
from pushwiper.sim import StainEnv


def _env(seed: int, layout="simple", material="peanut_butter") -> StainEnv:
    env = StainEnv()
    env.reset(seed=seed, options={"layout": layout, "material": material})
    return env


def _brute(obs, material: str, k: int, seed: int) -> list[tuple[np.ndarray, bool, float]]:
    """The first ``k`` policy draws (one at a time, the guard's noise), each pushed in its
    own fresh proxy of the mask: (actions, ends the gathering, share of the stain left)."""
    from pushwiper.policy.planner import Planner
    from pushwiper.stroke import Stroke

    pol = Planner(seed=seed, num_threads=1)
    out = []
    for _ in range(k):
        a = pol.sample_strokes(obs.mask, obs.T_base_cap, obs.frame, num_samples=1)[0]
        twin = StainEnv()
        twin.reset(seed=0, options={"layout": obs.mask, "material": material})
        twin.step(Stroke(a, obs.frame.bounds_m))
        out.append((a, twin.stop_pixels() < 100, twin.mask().sum() / obs.mask.sum()))
    return out


def _expected(draws, max_left: float) -> int:
    for i, (_, ends, left) in enumerate(draws):
        if not ends or left <= max_left:
            return i
    return int(np.argmin([d[2] for d in draws]))


@pytest.mark.parametrize("seed", [4, 0])
def test_plays_the_first_draw_that_does_not_end_the_gathering_early(seed):
    """Layout 4: draws 1 and 3 end the gathering (21 % and 29 % left), 2 and 4 do not;
    layout 0: every draw ends it, so the one that leaves the least is played.  Each
    max_left gives the draw brute force picks, and the choices differ between them."""
    env = _env(seed)
    obs = env.observation()
    draws = _brute(obs, "peanut_butter", 4, seed=3)
    assert any(ends for _, ends, _ in draws)  # the guard has something to refuse
    picked = set()
    for max_left in (0.0, 0.1, 0.25, 1.0):
        guard = GuardedPolicy(num_samples=4, max_left=max_left, seed=3).bind(env)
        stroke = guard.plan(obs)
        want = _expected(draws, max_left)
        np.testing.assert_allclose(stroke.actions, draws[want][0], atol=1e-9)
        assert stroke.meta["planner"] == "policy_guard"
        if max_left == 1.0:  # nothing refused: the plain policy's first draw
            assert want == 0
        picked.add(want)
    assert len(picked) > 1


def _solid_brute(obs, k: int, seed: int) -> list[tuple[np.ndarray, float, int, float]]:
    """The first ``k`` policy draws on solid pieces, each pushed in its own fresh proxy of
    the mask: (actions, J after - J before [m], regions after, J after [m]), J and the regions counted
    after OpenCV's closing with the detector's 7-px ellipse (odd: a true closing)."""
    import cv2

    from pushwiper.objective import aggregation_cost
    from pushwiper.policy.planner import Planner
    from pushwiper.stroke import Stroke

    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))

    def closed(m):
        return cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_CLOSE, kernel).astype(bool)

    pol = Planner(seed=seed, num_threads=1)
    out = []
    for _ in range(k):
        a = pol.sample_strokes(obs.mask, obs.T_base_cap, obs.frame, num_samples=1)[0]
        twin = StainEnv()
        twin.reset(seed=0, options={"layout": obs.mask, "material": "solid"})
        j0 = aggregation_cost(closed(twin.mask()), frame=obs.frame)
        twin.step(Stroke(a, obs.frame.bounds_m))
        after = closed(twin.mask())
        regions = cv2.connectedComponents(after.astype(np.uint8), connectivity=8)[0] - 1
        j1 = aggregation_cost(after, frame=obs.frame)
        out.append((a, j1 - j0, regions, j1))
    return out


@pytest.mark.parametrize(("seed", "want"), [(4, 1), (5, 0), (7, 0)])
def test_solid_pieces_the_first_draw_that_gathers_them(seed, want):
    """Solid pieces keep their area, so the guard plays the first draw that lowers
    J = D + lambda K (or joins the pieces into one region), else the one that leaves the
    lowest J.  Layout 4: draw 1 moves no piece, draw 2 lowers J; layout 5: the first
    draw gathers; layout 7: no draw moves a piece, so the first of the equal ones is
    played after all 4 were tried.  max_left does not matter for pieces; the bound
    episode never moves."""
    env = _env(seed, layout="solid", material="solid")
    obs = env.observation()
    before = env.mask().copy()
    draws = _solid_brute(obs, 4, seed=5)
    gathers = [dj < 0 or regions == 1 for _, dj, regions, _ in draws]
    first = next((i for i, g in enumerate(gathers) if g), None)
    expected = first if first is not None else int(np.argmin([d[1] for d in draws]))
    assert expected == want  # the layouts cover the three branches
    for max_left in (0.0, 1.0):
        stroke = GuardedPolicy(num_samples=4, max_left=max_left, seed=5).bind(env).plan(obs)
        np.testing.assert_allclose(stroke.actions, draws[want][0], atol=1e-9)
        assert stroke.meta["draws"] == (want + 1 if first is not None else 4)
        # the proxy's J after the played draw is reported: the brute force's, to rounding
        assert stroke.meta["j_in_proxy"] == pytest.approx(draws[want][3], rel=1e-9)
    np.testing.assert_array_equal(env.mask(), before)
    assert env.sim_time_s == 0.0


def test_validates_its_settings_and_input():
    with pytest.raises(InvalidInputError, match="max_left"):
        GuardedPolicy(max_left=1.5)
    with pytest.raises(InvalidTypeError, match="max_left"):
        GuardedPolicy(max_left="0.1")
    with pytest.raises(InvalidInputError, match="num_samples"):
        GuardedPolicy(num_samples=0)
    env = _env(1)
    guard = GuardedPolicy(seed=0).bind(env)
    obs = env.observation()
    empty = Observation(np.zeros_like(obs.mask), obs.T_base_cap, obs.frame, 0.0)
    with pytest.raises(NothingToClean):
        guard.plan(empty)
    with pytest.raises(InvalidTypeError, match="bool"):  # a float mask, never thresholded
        guard.plan(Observation(obs.mask.astype(np.float32), obs.T_base_cap, obs.frame, 0.0))
    with pytest.raises(InvalidInputError, match="0/1 or 0/255"):
        guard.plan(Observation(obs.mask.astype(np.uint8) * 7, obs.T_base_cap, obs.frame, 0.0))


def test_registered_as_a_planner_and_an_eval_method():
    from pushwiper.eval_cases import EvalConfig
    from pushwiper.planning import PUSH_WIPER_PLANNERS, make_planner

    assert "policy_guard" in PUSH_WIPER_PLANNERS
    assert isinstance(make_planner("policy_guard", seed=0), GuardedPolicy)
    assert EvalConfig(push_wiper="policy_guard").push_wiper == "policy_guard"
