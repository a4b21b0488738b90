"""The inference fast path: traced/folded U-Net vs eager, thread control, save/load round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from pushwiper.errors import InvalidInputError  # noqa: E402
from pushwiper.policy.config import PolicyConfig  # noqa: E402
from pushwiper.policy.fast import (  # noqa: E402
    FoldedUnetStep,
    TracedDenoiser,
    _conv_gemm,
    _conv_transpose_gemm,
    default_threads,
    intra_op_threads,
)
from pushwiper.policy.model import ConditionalUnet1D  # noqa: E402
from pushwiper.policy.planner import Planner  # noqa: E402


def layout(seed: int) -> np.ndarray:
    """A seeded two- or three-blob stain (480 x 640)."""
    import cv2

    rng = np.random.default_rng(seed)
    img = np.zeros((480, 640), np.uint8)
    for _ in range(2 + seed % 2):
        c = (int(rng.integers(150, 490)), int(rng.integers(120, 360)))
        cv2.circle(img, c, int(rng.integers(20, 45)), 1, -1)
    return img > 0


@pytest.fixture(scope="module")
def planners() -> tuple[Planner, Planner]:
    return Planner(seed=0, jit=True), Planner(seed=0, jit=False)


@pytest.mark.parametrize("k", [1, 3, 8])
def test_traced_plans_equal_eager_plans_for_the_same_noise(planners, k):
    fast, eager = planners
    for seed in range(3):
        m = layout(seed)
        a = fast.plan_mask(m, seed=seed, num_samples=k).actions
        b = eager.plan_mask(m, seed=seed, num_samples=k).actions
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-5)
        if k == 1:  # native convolutions traced: bit-identical
            np.testing.assert_array_equal(a, b)
        # the raw (unscored) samples agree too, every one of the K
        st = fast._state(None)
        m96 = (m[::5, ::6][:96, :96]).astype(bool)
        np.testing.assert_allclose(
            fast.sample(m96, st, k, seed), eager.sample(m96, st, k, seed), rtol=0, atol=1e-5
        )


def test_gemm_convolutions_match_torch_on_random_layers():
    """The folded convolutions against torch's own Conv1d / ConvTranspose1d (independent
    implementations), for several widths, kernels, strides and batch sizes."""
    g = torch.Generator().manual_seed(0)
    for c_in, c_out, k, s, p, t in [(3, 8, 5, 1, 2, 16), (16, 16, 3, 2, 1, 16), (8, 4, 1, 1, 0, 5)]:
        conv = torch.nn.Conv1d(c_in, c_out, k, s, p)
        for n in (1, 2, 7):
            x = torch.randn(n, c_in, t, generator=g)
            with torch.no_grad():
                torch.testing.assert_close(_conv_gemm(x, conv), conv(x), atol=1e-5, rtol=1e-5)
    for c, t in [(8, 4), (16, 8)]:
        up = torch.nn.ConvTranspose1d(c, c, 4, 2, 1)
        for n in (1, 5):
            x = torch.randn(n, c, t, generator=g)
            with torch.no_grad():
                torch.testing.assert_close(_conv_transpose_gemm(x, up), up(x), atol=1e-5, rtol=1e-5)


def test_folded_unet_matches_eager_on_a_random_three_level_net():
    torch.manual_seed(1)
    cfg = PolicyConfig(down_dims=(16, 32, 64), encoder_channels=(8, 16))
    unet = ConditionalUnet1D(cfg, 20).eval()
    x = torch.randn(6, cfg.horizon, cfg.action_dim)
    with torch.no_grad():
        films = unet.films(torch.full((6,), 40), torch.randn(6, 20))
        ref = unet(x, films=films)
        out = FoldedUnetStep(unet)(x, [a for a, _ in films], [b for _, b in films])
        traced = TracedDenoiser(unet)(x, [a for a, _ in films], [b for _, b in films])
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(traced, ref, atol=1e-5, rtol=1e-5)


def test_traced_denoiser_falls_back_to_eager_when_tracing_fails(monkeypatch, caplog):
    torch.manual_seed(2)
    unet = ConditionalUnet1D(PolicyConfig(), 71).eval()
    den = TracedDenoiser(unet)

    def boom(*a, **k):
        raise RuntimeError("no tracing today")

    monkeypatch.setattr(torch.jit, "trace", boom)
    x = torch.randn(1, 16, 3)
    with torch.no_grad():
        films = unet.films(torch.full((1,), 10), torch.randn(1, 71))
        out = den(x, [a for a, _ in films], [b for _, b in films])
        torch.testing.assert_close(out, unet(x, films=films), atol=0, rtol=0)
    assert "running eagerly" in caplog.text


def test_threads_are_set_for_the_call_and_restored():
    before = torch.get_num_threads()
    seen = []
    with intra_op_threads(1):
        seen.append(torch.get_num_threads())
    assert seen == [1] and torch.get_num_threads() == before
    with pytest.raises(KeyError), intra_op_threads(1):
        raise KeyError("inside")
    assert torch.get_num_threads() == before
    assert default_threads(1, "cpu") == 1 and default_threads(8, "cpu") == 1
    assert default_threads(9, "cpu") is None and default_threads(1, "cuda") is None


def test_planner_runs_at_its_thread_count_and_restores_torch(monkeypatch, planners):
    fast, _ = planners
    during = []
    real = fast._denoiser

    class Spy:
        def __call__(self, *a):
            during.append(torch.get_num_threads())
            return real(*a)

    monkeypatch.setattr(fast, "_denoiser", Spy())
    torch.set_num_threads(2)
    try:
        fast.plan_mask(layout(0), seed=0)
        assert set(during) == {1}  # default: one thread for K <= 8 on CPU
        assert torch.get_num_threads() == 2  # restored
        during.clear()
        fast.num_threads = 2
        fast.plan_mask(layout(0), seed=0)
        assert set(during) == {2}
    finally:
        fast.num_threads = None


def test_argument_bounds_are_checked_before_loading():
    for bad in (0, -1, 10**6, 1.5, True):
        with pytest.raises(InvalidInputError, match="num_samples"):
            Planner("/nonexistent", num_samples=bad)
    for bad in (0, 10**6, 2.0):
        with pytest.raises(InvalidInputError, match="num_threads"):
            Planner("/nonexistent", num_threads=bad)
    with pytest.raises(InvalidInputError, match="seed"):
        Planner("/nonexistent", seed=-3)
    with pytest.raises(InvalidInputError, match="jit"):
        Planner("/nonexistent", jit="yes")


def test_plan_bounds(planners):
    fast, _ = planners
    with pytest.raises(InvalidInputError, match="num_samples"):
        fast.plan_mask(layout(0), num_samples=100_000)
    with pytest.raises(InvalidInputError, match="seed"):
        fast.plan_mask(layout(0), seed=-1)


def test_save_pretrained_round_trip(tmp_path, planners):
    fast, _ = planners
    out = fast.save_pretrained(tmp_path / "ckpt")
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "model.safetensors"]
    from safetensors.torch import load_file

    saved = load_file(str(out / "model.safetensors"))
    shipped = load_file(str(fast.checkpoint_dir / "model.safetensors"))
    assert saved.keys() == shipped.keys()
    for k in saved:
        torch.testing.assert_close(saved[k], shipped[k], atol=0, rtol=0)
    a = json.loads((out / "config.json").read_text())
    b = json.loads((fast.checkpoint_dir / "config.json").read_text())
    for key in ("normalizer", "capture_frame", "format_version"):
        assert a[key] == b[key]
    # the same network: a field added since the shipped config was written reads as its
    # default there (encoder_blocks = 0)
    assert PolicyConfig.from_dict(a["policy"]) == PolicyConfig.from_dict(b["policy"])
    again = Planner.from_pretrained(out, seed=0)
    for k in (1, 4):
        np.testing.assert_array_equal(
            again.plan_mask(layout(1), seed=5, num_samples=k).actions,
            fast.plan_mask(layout(1), seed=5, num_samples=k).actions,
        )
