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


def test_encoder_blocks_add_residual_blocks_and_widen_the_receptive_field():
    """Block 0 is the shipped encoder; each block's two 3x3 convs widen the receptive
    field of a cell by 4 cells of its level.  Measured by the gradient of one output cell
    with the GroupNorms (global statistics) replaced by identities."""
    from pushwiper.policy.model import MaskEncoder, ResBlock2d

    plain, deep = MaskEncoder(PolicyConfig()), MaskEncoder(PolicyConfig(encoder_blocks=1))
    assert not any(isinstance(m, ResBlock2d) for m in plain.modules())
    assert sum(isinstance(m, ResBlock2d) for m in deep.modules()) == 3

    def reach(enc) -> int:
        for m in list(enc.conv.modules()):
            for child, sub in list(m.named_children()):
                if isinstance(sub, torch.nn.GroupNorm):
                    setattr(m, child, torch.nn.Identity())
        x = torch.zeros(1, 1, 96, 96, requires_grad=True)
        enc.conv(x + 0.5)[0, :, 6, 6].sum().backward()  # one 12 x 12 cell at the centre
        cols = (x.grad[0, 0].abs().sum(dim=0) > 0).nonzero()
        return int(cols.max() - cols.min() + 1)

    torch.manual_seed(0)
    assert reach(plain) == 17  # 5 + 2 * 2 + 2 * 4: three stride-2 convs
    assert reach(deep) == 73  # + 2 * 2 * (2 + 4 + 8): a block after each


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"encoder_blocks": -1}, "encoder_blocks must be >= 0"),
        ({"encoder_blocks": 1.0}, "encoder_blocks must be an integer"),
        ({"encoder_blocks": True}, "encoder_blocks must be an integer"),
    ],
)
def test_encoder_blocks_is_validated(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        PolicyConfig(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"clip_sample": "false"}, "clip_sample must be true or false"),
        ({"clip_sample": 0}, "clip_sample must be true or false"),
        ({"diffusion_step_embed_dim": 2}, "diffusion_step_embed_dim must be even and at least 4"),
        ({"action_dim": 2}, "action_dim must be 3"),
        ({"state_dim": 6}, "state_dim must be 7"),
    ],
)
def test_a_config_that_could_not_plan_is_refused_at_construction(kwargs, match):
    """Each of these built a model that failed only at the first plan (or, for the
    string "false", clipped anyway); from a config.json they fail at load."""
    with pytest.raises(InvalidInputError, match=match):
        PolicyConfig(**kwargs)


def test_a_config_written_before_the_options_loads_with_their_defaults():
    d = PolicyConfig().to_dict()
    del d["encoder_blocks"]
    assert PolicyConfig.from_dict(d).encoder_blocks == 0
