"""Min-max normalisation to [-1, 1], per feature dimension (numpy; no torch).

``normalize(x) = 2 (x - min) / (max - min) - 1``.  A *constant* dimension
(``max - min <= eps``; qz, qw of a camera looking straight down) has no scale; it is
mapped to 0, as in Diffusion Policy (LeRobot maps it to -1 instead).  Mapping to the
middle of the range keeps a constant input at the centre of the network's input range,
and ``unnormalize`` returns the stored constant for it whatever the network outputs,
so the round trip is exact on the training data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pushwiper._validate import as_array
from pushwiper.errors import InvalidInputError

#: A dimension whose range is at most this is treated as constant.
CONSTANT_EPS = 1e-8


@dataclass(frozen=True)
class MinMaxNormalizer:
    """Per-dimension min-max map to [-1, 1]; constant dimensions map to 0.

    Attributes:
        min: (D,) per-dimension minimum in data units.
        max: (D,) per-dimension maximum in data units (>= min).
    """

    min: np.ndarray
    max: np.ndarray

    def __post_init__(self) -> None:
        lo = as_array(self.min, "min", shape=(None,))
        hi = as_array(self.max, "max", shape=(lo.shape[0],))
        if np.any(hi < lo):
            raise InvalidInputError(f"max must be >= min in every dimension; got {lo} > {hi}")
        for name, a in (("min", lo), ("max", hi)):
            a = a.copy()
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @classmethod
    def fit(cls, data: np.ndarray) -> MinMaxNormalizer:
        """Stats over all leading axes of ``data`` (..., D)."""
        x = as_array(data, "data")
        if x.ndim < 1 or x.size == 0:
            raise InvalidInputError(f"data must be a non-empty (..., D) array, got {x.shape}")
        flat = x.reshape(-1, x.shape[-1])
        return cls(flat.min(axis=0), flat.max(axis=0))

    @property
    def dim(self) -> int:
        return int(self.min.shape[0])

    @property
    def constant(self) -> np.ndarray:
        """(D,) bool: dimensions treated as constant."""
        return (self.max - self.min) <= CONSTANT_EPS

    def _check(self, x: np.ndarray, name: str) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim < 1 or x.shape[-1] != self.dim:
            raise InvalidInputError(f"{name} must end in dimension {self.dim}, got {x.shape}")
        return x

    def normalize(self, x: np.ndarray) -> np.ndarray:
        """Data units -> [-1, 1] (values outside the fitted range map outside it)."""
        x = self._check(x, "x")
        const = self.constant
        scale = np.where(const, 1.0, self.max - self.min)
        out = 2.0 * (x - self.min) / scale - 1.0
        return np.where(const, 0.0, out)

    def unnormalize(self, y: np.ndarray) -> np.ndarray:
        """[-1, 1] -> data units; constant dimensions return their constant."""
        y = self._check(y, "y")
        const = self.constant
        out = (y + 1.0) / 2.0 * (self.max - self.min) + self.min
        return np.where(const, self.min, out)

    def to_dict(self) -> dict:
        return {"min": self.min.tolist(), "max": self.max.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> MinMaxNormalizer:
        if not isinstance(d, dict) or "min" not in d or "max" not in d:
            raise InvalidInputError("normalizer stats must be a dict with 'min' and 'max'")
        return cls(np.asarray(d["min"], dtype=float), np.asarray(d["max"], dtype=float))
