"""Min-max normaliser: range, round trip, constant dimensions (mapped to 0)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pushwiper.errors import InvalidInputError
from pushwiper.policy.normalizer import CONSTANT_EPS, MinMaxNormalizer

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@given(arrays(np.float64, (12, 4), elements=finite))
@example(np.pad(np.full((1, 1), 1.5e-9), ((0, 11), (0, 3))))  # a range below CONSTANT_EPS
def test_round_trip_and_range(data):
    n = MinMaxNormalizer.fit(data)
    y = n.normalize(data)
    assert np.all(y >= -1 - 1e-9) and np.all(y <= 1 + 1e-9)
    varying = ~n.constant
    back = n.unnormalize(y)
    np.testing.assert_allclose(
        back[:, varying], data[:, varying], atol=1e-9 * (1 + np.abs(data).max())
    )
    # a dimension whose range is at most CONSTANT_EPS comes back as its constant (its min)
    assert np.all(np.abs(back[:, ~varying] - data[:, ~varying]) <= CONSTANT_EPS)
    if varying.any():
        assert np.allclose(y[:, varying].min(axis=0), -1) and np.allclose(
            y[:, varying].max(axis=0), 1
        )


def test_constant_dimension_maps_to_zero_and_back_to_its_constant():
    data = np.column_stack((np.linspace(0, 1, 5), np.full(5, 0.45)))  # p_cap-like constant
    n = MinMaxNormalizer.fit(data)
    assert n.constant.tolist() == [False, True]
    y = n.normalize(data)
    assert np.all(y[:, 1] == 0.0)
    np.testing.assert_allclose(y[:, 0], np.linspace(-1, 1, 5))
    # whatever the network says for a constant dimension, the constant comes back
    back = n.unnormalize(np.array([[0.3, 0.9], [-1.0, -0.7]]))
    np.testing.assert_allclose(back[:, 1], 0.45)
    np.testing.assert_allclose(back[:, 0], [0.65, 0.0])


def test_fit_over_leading_axes_and_serialisation():
    data = np.random.default_rng(0).normal(size=(10, 16, 3))
    n = MinMaxNormalizer.fit(data)
    assert n.dim == 3
    np.testing.assert_allclose(n.min, data.reshape(-1, 3).min(axis=0))
    m = MinMaxNormalizer.from_dict(n.to_dict())
    np.testing.assert_array_equal(m.normalize(data), n.normalize(data))


def test_validation():
    with pytest.raises(InvalidInputError, match="max must be >= min"):
        MinMaxNormalizer(np.array([1.0]), np.array([0.0]))
    n = MinMaxNormalizer(np.zeros(3), np.ones(3))
    with pytest.raises(InvalidInputError, match="dimension 3"):
        n.normalize(np.zeros((2, 4)))
    with pytest.raises(InvalidInputError, match="non-empty"):
        MinMaxNormalizer.fit(np.zeros((0, 3)))
