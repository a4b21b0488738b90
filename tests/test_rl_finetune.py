"""scripts/rl_finetune.py: the chain against the planner's DDIM, its density against the
noise that drew it, the advantages and the clipped loss against hand arithmetic."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")


def _load():
    """The script as module ``rl_finetune``, registered so that worker processes can
    unpickle its functions."""
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "scripts" / "rl_finetune.py"
    spec = importlib.util.spec_from_file_location("rl_finetune", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["rl_finetune"] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def rl():
    return _load()


@pytest.fixture(scope="module")
def case(rl):
    from pushwiper.frames import default_capture_pose, pose_to_vector
    from pushwiper.sim import StainEnv

    env = StainEnv()
    env.reset(seed=100_000, options={"layout": "complex", "material": "peanut_butter"})
    planner = rl.make_planner()
    m96 = planner._strokes(
        env.observation().mask, pose_to_vector(default_capture_pose()), env.frame, 1, 0
    )[0]
    return planner, m96, pose_to_vector(default_capture_pose())


def test_without_noise_the_chain_is_the_planners_ddim(rl, case):
    from pushwiper.policy.planner import Planner

    planner, m96, state = case
    planner.stochastic = False
    got, record = rl.sample_chain(planner, m96, state, 3, seed=11)
    want = Planner(jit=False).sample(m96, state, 3, seed=11)
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert record["xs"].shape == (rl.N_STOCH + 1, 16, 3)


def test_step_density_is_the_gaussian_of_the_noise_that_drew_it(rl, case):
    planner, m96, state = case
    planner.stochastic = True
    _, record = rl.sample_chain(planner, m96, state, 1, seed=5)
    g = torch.Generator().manual_seed(5)
    draws = [torch.randn((1, 16, 3), generator=g) for _ in range(rl.N_STOCH + 1)]
    want = [-0.5 * float((z**2).sum()) for z in draws[1:]]  # draws[0] is x_T
    masks = torch.as_tensor(record["mask"][None, None], dtype=torch.float32)
    with torch.no_grad():
        lp = rl.chain_log_prob(
            planner.model,
            masks,
            torch.as_tensor(record["state"][None]),
            torch.as_tensor(record["xs"][None]),
            planner.schedule,
            planner.config.clip_sample,
        )
    np.testing.assert_allclose(lp[0].numpy(), want, rtol=2e-4, atol=2e-3)
    sigmas = [s[3] for s in planner.schedule]
    assert all(s > 0.1 for s in sigmas[: rl.N_STOCH]) and sigmas[rl.N_STOCH :] == [0.0, 0.0]


def test_a_positive_advantage_step_raises_the_chain_density(rl, case):
    planner, m96, state = case
    net = rl.make_planner().model  # a private copy to update
    planner.stochastic = True
    _, rec = rl.sample_chain(planner, m96, state, 1, seed=9)
    args = (
        torch.as_tensor(rec["mask"][None, None], dtype=torch.float32),
        torch.as_tensor(rec["state"][None]),
        torch.as_tensor(rec["xs"][None]),
        planner.schedule,
        True,
    )
    with torch.no_grad():
        old = rl.chain_log_prob(net, *args)
    opt = torch.optim.SGD(net.parameters(), lr=1e-4)
    loss = rl.ppo_loss(rl.chain_log_prob(net, *args), old, torch.tensor([1.0]), 0.2)
    assert float(loss.detach()) == pytest.approx(-1.0)  # ratio 1: minus the mean advantage
    loss.backward()
    opt.step()
    with torch.no_grad():
        assert float(rl.chain_log_prob(net, *args).sum()) > float(old.sum())


def test_group_advantages_against_hand_arithmetic(rl):
    np.testing.assert_allclose(
        rl.group_advantages([70.0, 80.0, 90.0]), [-1.2247449, 0.0, 1.2247449], rtol=1e-6
    )
    np.testing.assert_allclose(rl.group_advantages([80.0, 81.0]), [-0.25, 0.25])  # std floor 2
    assert not rl.group_advantages([75.0] * 4).any()


def test_the_clipped_loss_stops_pushing_past_the_clip(rl):
    old = torch.zeros(2, 1)
    lp = torch.log(torch.tensor([[1.5], [0.7]])).requires_grad_()
    loss = rl.ppo_loss(lp, old, torch.tensor([1.0, 1.0]), 0.2)
    # sample 0: ratio 1.5 > 1.2 with A > 0 -> clipped, no gradient; sample 1: 0.7 -> 0.7 A
    assert float(loss.detach()) == pytest.approx(-(1.2 + 0.7) / 2)
    loss.backward()
    assert float(lp.grad[0, 0]) == 0.0 and float(lp.grad[1, 0]) == pytest.approx(-0.35)


@pytest.mark.slow  # ~16 s: two held-out evaluations of 4 episodes
def test_one_iteration_writes_its_log_and_a_loadable_updated_checkpoint(rl, tmp_path, monkeypatch):
    import json
    import sys

    from pushwiper.policy.planner import Planner

    argv = ["rl_finetune", "--output_dir", str(tmp_path), "--iters", "1", "--tasks", "2"]
    argv += [
        "--group",
        "2",
        "--eval_per_cell",
        "1",
        "--jobs",
        "1",
        "--lr",
        "1e-3",
        "--max_strokes",
        "2",
    ]
    monkeypatch.setattr(sys, "argv", argv)
    rl.main()
    rows = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [r["iter"] for r in rows] == [-1, 0]
    assert rows[1]["episodes"] == 4 and rows[1]["pushes"] >= 4
    assert set(rows[1]["eval"]) == {"ketchup", "peanut_butter"}
    tuned = Planner(tmp_path / "pretrained_model").model.state_dict()
    shipped = Planner().model.state_dict()
    assert any(not torch.equal(tuned[k], shipped[k]) for k in shipped)
