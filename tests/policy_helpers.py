"""Shared by the training tests: a policy small enough to train a few steps on a CPU."""

from pushwiper.policy.config import PolicyConfig

#: U-Net 16/32, encoder 8/8, 8 keypoints: trains a step in milliseconds.
SMALL = PolicyConfig(
    down_dims=(16, 32),
    encoder_channels=(8, 8),
    diffusion_step_embed_dim=16,
    num_keypoints=8,
    obs_feature_dim=16,
)
