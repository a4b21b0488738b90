"""Network shapes, conditioning and configuration validation."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from pushwiper.errors import InvalidInputError  # noqa: E402
from pushwiper.policy.config import PolicyConfig, TrainConfig  # noqa: E402
from pushwiper.policy.model import DiffusionPolicyNet, SpatialSoftmax, parameter_count  # noqa: E402


def test_shapes_and_size():
    c = PolicyConfig()
    net = DiffusionPolicyNet(c).eval()
    masks = torch.zeros(3, 1, 96, 96)
    cond = net.encode(masks, torch.zeros(3, 7))
    assert cond.shape == (3, c.obs_feature_dim + 7)
    out = net.denoise(torch.randn(3, 16, 3), torch.tensor([0, 50, 99]), cond)
    assert out.shape == (3, 16, 3) and torch.isfinite(out).all()
    assert parameter_count(net) < 5_000_000  # <= 20 MB of float32


def test_output_depends_on_the_mask_and_the_timestep():
    torch.manual_seed(0)
    net = DiffusionPolicyNet(PolicyConfig()).eval()
    a = torch.zeros(1, 1, 96, 96)
    a[..., 10:30, 10:30] = 1
    b = torch.zeros(1, 1, 96, 96)
    b[..., 60:90, 50:80] = 1
    x = torch.randn(1, 16, 3)
    s = torch.zeros(1, 7)
    with torch.no_grad():
        ya = net.denoise(x, torch.tensor([10]), net.encode(a, s))
        yb = net.denoise(x, torch.tensor([10]), net.encode(b, s))
        yt = net.denoise(x, torch.tensor([90]), net.encode(a, s))
    assert not torch.allclose(ya, yb) and not torch.allclose(ya, yt)


def test_spatial_softmax_finds_a_single_hot_spot():
    ss = SpatialSoftmax(1, 1, 12, 12)
    with torch.no_grad():
        ss.keypoints.weight.fill_(1.0)
        ss.keypoints.bias.zero_()
        ss.log_temperature.fill_(-5.0)  # sharp
    f = torch.zeros(1, 1, 12, 12)
    f[0, 0, 3, 9] = 1.0  # row 3, column 9
    uv = ss(f)[0]
    grid = torch.linspace(-1, 1, 12)
    torch.testing.assert_close(uv, torch.stack((grid[9], grid[3])), atol=1e-3, rtol=0)


def test_config_validation_names_the_field():
    with pytest.raises(InvalidInputError, match="horizon must be a multiple"):
        PolicyConfig(horizon=10, down_dims=(64, 128, 256))
    with pytest.raises(InvalidInputError, match="divisible by n_groups"):
        PolicyConfig(down_dims=(60, 128))
    with pytest.raises(InvalidInputError, match="num_inference_steps"):
        PolicyConfig(num_inference_steps=200)
    with pytest.raises(InvalidInputError, match="lr"):
        TrainConfig(lr=0.0)
    with pytest.raises(InvalidInputError, match="device"):
        TrainConfig(device="tpu")
    c = PolicyConfig.from_dict(PolicyConfig().to_dict())
    assert c == PolicyConfig()
    with pytest.raises(InvalidInputError, match="unknown keys"):
        PolicyConfig.from_dict({"bogus": 1})
