"""The reliability audit (pushwiper._audit) and property tests over dtypes, shapes and
values for the public functions the reliability work touched."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from pushwiper._audit import GROUPS, run_audit, summary
from pushwiper._validate import as_array, count, seed_value
from pushwiper.errors import PushWiperError
from pushwiper.frames import CaptureFrame, as_image_shape
from pushwiper.stroke import Stroke, resample_polyline


@pytest.mark.parametrize("group", sorted(GROUPS))
def test_audit_group_has_no_crash_and_nothing_silently_wrong(group):
    pytest.importorskip("pymunk")
    if group in ("checkpoint", "planner"):
        pytest.importorskip("torch")
    rows = run_audit((group,))
    assert rows
    bad = [(c.entry, c.label, d) for c, cls, d in rows if cls in ("silent", "crash")]
    assert not bad, summary(rows)


def test_audit_classifies_a_crash_and_a_silent_acceptance():
    """The harness itself can fail: a raw exception is a crash, accepting bad input silent."""
    from pushwiper._audit import Case, classify

    assert classify(Case("x", "raw", lambda: 1 / 0))[0] == "crash"
    assert classify(Case("x", "accepted", lambda: 3))[0] == "silent"
    assert classify(Case("x", "wrong", lambda: 3, "ok", lambda r: r == 4))[0] == "silent"
    assert classify(Case("x", "right", lambda: 4, "ok", lambda r: r == 4))[0] == "correct"


# ---------------------------------------------------------------------------------------
# property tests: either a clear PushWiperError or a result that checks out
# ---------------------------------------------------------------------------------------
ANY_DTYPE = st.sampled_from(
    [np.float64, np.float32, np.float16, np.int64, np.int8, np.uint8, np.bool_, np.complex128]
)
ANY_SHAPE = hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hnp.arrays(ANY_DTYPE, ANY_SHAPE, elements={"allow_nan": True, "allow_infinity": True}))
def test_pixels_to_metres_is_exact_or_refused(uv):
    f = CaptureFrame.orthographic((48, 64))
    try:
        xy = f.pixels_to_metres(uv)
    except PushWiperError:
        ok = (
            uv.dtype in (np.bool_, np.complex128)
            or uv.ndim != 2
            or (uv.ndim == 2 and uv.shape[1] != 2)
            or not np.all(np.isfinite(uv.astype(complex)))
        )
        assert ok
        return
    assert uv.ndim == 2 and uv.shape[1] == 2 and uv.dtype not in (np.bool_, np.complex128)
    want = np.column_stack(((uv[:, 0] - f.cx) * f.sx, (uv[:, 1] - f.cy) * f.sy))
    np.testing.assert_allclose(xy, want)
    np.testing.assert_allclose(f.metres_to_pixels(xy), uv.astype(float), atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(
    st.one_of(
        st.tuples(st.integers(-5, 10**6), st.integers(-5, 10**6)),
        st.tuples(st.floats(allow_nan=True), st.floats(allow_nan=True)),
        st.lists(st.integers(0, 100), max_size=4),
        st.none(),
        st.text(max_size=3),
    )
)
def test_image_shape_is_valid_or_refused(shape):
    try:
        h, w = as_image_shape(shape)
    except PushWiperError:
        # a refusal must be of a shape that is not two integers in [1, 100,000]
        valid = (
            isinstance(shape, (tuple, list))
            and len(shape) == 2
            and all(
                isinstance(v, (int, float))
                and not isinstance(v, bool)
                and math.isfinite(v)
                and v == int(v)
                and 1 <= v <= 100_000
                for v in shape
            )
        )
        assert not valid, shape
        return
    assert isinstance(h, int) and isinstance(w, int)
    assert 1 <= h <= 100_000 and 1 <= w <= 100_000
    assert (h, w) == tuple(shape)
    f = CaptureFrame.orthographic((h, w))
    assert f.image_shape == (h, w) and f.bounds_m[1] - f.bounds_m[0] == pytest.approx(0.5)


@settings(max_examples=150, deadline=None)
@given(
    hnp.arrays(
        st.sampled_from([np.float64, np.float32, np.int16, np.bool_, np.complex64]),
        hnp.array_shapes(min_dims=1, max_dims=3, min_side=0, max_side=20),
    )
)
def test_stroke_is_valid_or_refused(actions):
    try:
        s = Stroke(actions)
    except PushWiperError:
        # a refusal must be of actions that are not a finite real (n >= 2, 3) array
        valid = (
            actions.dtype in (np.float64, np.float32, np.int16)
            and actions.ndim == 2
            and actions.shape[1] == 3
            and actions.shape[0] >= 2
            and bool(np.all(np.isfinite(actions)))
        )
        assert not valid, actions
        return
    a = actions.astype(float)
    assert a.ndim == 2 and a.shape[1] == 3 and a.shape[0] >= 2 and np.all(np.isfinite(a))
    assert actions.dtype not in (np.bool_, np.complex64)
    np.testing.assert_allclose(s.actions[:, :2], a[:, :2])
    assert np.all((s.yaws >= -math.pi) & (s.yaws < math.pi))
    assert not s.actions.flags.writeable
    assert Stroke.from_json(s.to_json()) == s


@settings(max_examples=100, deadline=None)
@given(
    hnp.arrays(
        st.sampled_from([np.float64, np.float32]),
        st.tuples(st.integers(2, 40), st.just(3)),
        elements=st.floats(-10, 10, allow_nan=False, width=32),
    )
)
def test_every_finite_real_stroke_is_accepted(actions):
    """The companion of the refusal test: valid actions are never refused."""
    s = Stroke(actions)
    np.testing.assert_allclose(s.actions[:, :2], actions[:, :2].astype(float))
    assert Stroke.from_json(s.to_json()) == s


@given(st.integers(1, 100_000), st.integers(1, 100_000), st.sampled_from([int, np.int64, float]))
def test_every_integer_image_shape_is_accepted(h, w, kind):
    assert as_image_shape((kind(h), kind(w))) == (h, w)


@settings(max_examples=100, deadline=None)
@given(
    hnp.arrays(
        np.float64,
        st.tuples(st.integers(0, 12), st.just(2)),
        elements=st.floats(-1, 1, allow_nan=False),
    ),
    st.one_of(st.integers(-3, 300), st.floats(allow_nan=True), st.booleans()),
)
@example(np.array([[1.0, 2.225073858507e-311], [0.0, 2.225073858507e-311],
                   [2.225073858507e-311, 2.225073858507e-311]]), 2)  # fmt: skip
def test_resample_polyline_is_even_or_refused(points, n):
    try:
        s = resample_polyline(points, n=n)
    except PushWiperError:
        # a refusal must be of a bad count, or of a polyline with no length to resample
        good_n = isinstance(n, int) and not isinstance(n, bool) and 2 <= n <= 256
        length = (
            float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1))) if len(points) else 0.0
        )
        assert not (good_n and len(points) >= 2 and length > 1e-6), (points, n)
        return
    assert isinstance(n, int) and not isinstance(n, bool) and n >= 2
    assert len(s) == n
    # every action lies on the recorded polyline (distance to its nearest segment)
    a, b = points[:-1], points[1:]
    d = b - a
    for p in s.positions:
        t = np.clip(np.einsum("ij,ij->i", p - a, d) / np.maximum((d * d).sum(1), 1e-300), 0, 1)
        assert np.min(np.linalg.norm(a + t[:, None] * d - p, axis=1)) < 1e-9
    # the ends, to a picometre: a step whose length underflows (2e-311 m) counts as none
    np.testing.assert_allclose(s.positions[0], points[0], atol=1e-12)
    np.testing.assert_allclose(s.positions[-1], points[-1], atol=1e-12)


@given(st.one_of(st.integers(), st.floats(), st.booleans(), st.none(), st.text(max_size=2)))
def test_seed_value_and_count(value):
    try:
        out = seed_value(value)
    except PushWiperError:
        assert value is not None
        assert isinstance(value, (bool, float, str)) or value < 0 or value >= 2**63
    else:
        assert out is None if value is None else (out == value and 0 <= out < 2**63)
    try:
        c = count(value, "n", 0, 10)
    except PushWiperError:
        assert not (isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= 10)
    else:
        assert c == value and isinstance(c, int)


@given(hnp.arrays(np.complex128, st.tuples(st.integers(1, 4), st.just(2))))
def test_complex_input_is_never_silently_truncated(z):
    with pytest.raises(PushWiperError, match="real"):
        as_array(z, "z")


def test_parameter_bound_bounds_the_real_count():
    """The cheap bounds that decide how a checkpoint's model is sized (refused at once,
    built directly, or counted on the meta device) bracket the true parameter count
    (measured on several configurations)."""
    pytest.importorskip("torch")
    from pushwiper.policy.checkpoint import _parameter_bound, _parameter_lower_bound
    from pushwiper.policy.config import PolicyConfig
    from pushwiper.policy.model import DiffusionPolicyNet

    for kw in (
        {},
        {"down_dims": (16, 32), "encoder_channels": (8, 8), "obs_feature_dim": 16},
        {"down_dims": (64, 128, 256), "horizon": 16},
        {"encoder_channels": (16, 32, 64, 128), "num_keypoints": 64, "obs_feature_dim": 128},
        {"kernel_size": 7, "diffusion_step_embed_dim": 128},
    ):
        cfg = PolicyConfig(**kw)
        n = sum(p.numel() for p in DiffusionPolicyNet(cfg).parameters())
        assert _parameter_lower_bound(cfg) <= n <= _parameter_bound(cfg), kw
