"""``PoseTrajectory``: an immutable, time-stamped 6D tool trajectory.

Positions are in metres in ``frame`` (the robot base by default), quaternions are
scalar-last ``(x, y, z, w)`` as in scipy and sign-continuous (no flips between samples),
times are seconds from the start.  Operations return new trajectories.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pushwiper._validate import as_array, finite, positive
from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.frames import as_transform
from pushwiper.rotations import slerp


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class PoseTrajectory:
    """Sampled tool poses.

    Attributes:
        times: (N,) seconds, strictly increasing.
        positions: (N, 3) TCP positions [m] in ``frame``.
        quaternions: (N, 4) TCP orientations, scalar-last (x, y, z, w), unit norm.
        velocities: (N, 3) linear TCP velocity [m/s]; finite differences if omitted.
        frame: name of the frame the poses are expressed in.
    """

    times: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    velocities: np.ndarray | None = None
    frame: str = "base"

    def __post_init__(self) -> None:
        if not isinstance(self.frame, str) or not self.frame:
            raise InvalidTypeError(f"frame must be a non-empty frame name, got {self.frame!r}")
        t = as_array(self.times, "times", shape=(None,))
        n = t.shape[0]
        if n < 1:
            raise InvalidInputError("times must hold at least one sample")
        if n > 1 and np.any(np.diff(t) <= 0):
            i = int(np.nonzero(np.diff(t) <= 0)[0][0])
            raise InvalidInputError(
                f"times must be strictly increasing; times[{i + 1}] <= times[{i}]"
            )
        p = as_array(self.positions, "positions", shape=(n, 3))
        q = as_array(self.quaternions, "quaternions", shape=(n, 4))
        norms = np.linalg.norm(q, axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-6):
            raise InvalidInputError("quaternions must have unit norm (x, y, z, w)")
        q = q / norms[:, None]
        # sign continuity: flip any sample whose dot with its predecessor is negative
        if n > 1:
            dots = np.einsum("ij,ij->i", q[1:], q[:-1])
            flips = np.cumsum(dots < 0) % 2
            q[1:][flips == 1] *= -1.0
        if self.velocities is None:
            v = np.gradient(p, t, axis=0) if n > 1 else np.zeros((1, 3))
        else:
            v = as_array(self.velocities, "velocities", shape=(n, 3))
        for name, arr in (("times", t), ("positions", p), ("quaternions", q), ("velocities", v)):
            object.__setattr__(self, name, _readonly(arr))

    @classmethod
    def _trusted(
        cls,
        times: np.ndarray,
        positions: np.ndarray,
        quaternions: np.ndarray,
        velocities: np.ndarray,
        frame: str = "base",
    ) -> PoseTrajectory:
        """Wrap arrays a producer has already made valid (float64, strictly increasing
        times, unit sign-continuous quaternions, matching shapes) without re-validating.

        Internal fast path of :func:`pushwiper.aspi.interpolate`; the arrays are taken
        over (made read-only), not copied.
        """
        obj = object.__new__(cls)
        for name, arr in (
            ("times", times),
            ("positions", positions),
            ("quaternions", quaternions),
            ("velocities", velocities),
        ):
            arr.setflags(write=False)
            object.__setattr__(obj, name, arr)
        object.__setattr__(obj, "frame", frame)
        return obj

    # -- basic properties ---------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.times.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last sample."""
        return float(self.times[-1] - self.times[0])

    def rotations(self):
        """scipy ``Rotation`` stack of the N orientations."""
        from scipy.spatial.transform import Rotation

        return Rotation.from_quat(self.quaternions)

    def rotation_matrices(self) -> np.ndarray:
        """(N, 3, 3) rotation matrices (tool -> frame)."""
        return self.rotations().as_matrix()  # scipy: faster than rotations.quat_to_matrix

    def tool_z(self) -> np.ndarray:
        """(N, 3) tool z axes in ``frame``."""
        return self.rotation_matrices()[:, :, 2]

    def as_matrices(self) -> np.ndarray:
        """(N, 4, 4) homogeneous transforms tool -> ``frame``."""
        T = np.tile(np.eye(4), (len(self), 1, 1))
        T[:, :3, :3] = self.rotation_matrices()
        T[:, :3, 3] = self.positions
        return T

    def as_ur_poses(self) -> np.ndarray:
        """(N, 6) UR poses (x, y, z, rx, ry, rz), rotation vectors [rad]."""
        return np.hstack((self.positions, self.rotations().as_rotvec()))

    # -- sampling -----------------------------------------------------------------------
    def sample(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] (linear) and quaternion (x, y, z, w) (Slerp) at time(s) ``t`` [s],
        clamped to the span.  ``t`` must be finite (InvalidInputError naming ``t``)."""
        tt = np.clip(np.atleast_1d(as_array(t, "t")), self.times[0], self.times[-1])
        pos = np.column_stack([np.interp(tt, self.times, self.positions[:, k]) for k in range(3)])
        if len(self) == 1:
            quat = np.repeat(self.quaternions, tt.size, axis=0)
        else:
            quat = slerp(self.times, self.quaternions, tt)  # keys already sign-continuous
        if np.ndim(t) == 0:
            return pos[0], quat[0]
        return pos, quat

    # -- value operations ---------------------------------------------------------------
    def shifted(self, dt: float) -> PoseTrajectory:
        """The same trajectory with every time shifted by ``dt`` seconds (finite)."""
        finite(dt, "dt")
        return PoseTrajectory(
            self.times + dt, self.positions, self.quaternions, self.velocities, self.frame
        )

    def then(self, other: PoseTrajectory, gap_s: float = 0.0) -> PoseTrajectory:
        """Concatenate ``other`` after this one (its first sample ``gap_s`` after our last).

        Args:
            other: the trajectory to append, in the same ``frame``.
            gap_s: time [s] from our last sample to ``other``'s first, > 0 used as given;
                0 (the default, "no gap") places it one sampling period after our last
                (the smallest spacing of our samples; 1 ms for a single sample), so the
                times stay strictly increasing.  Negative or non-finite values raise
                InvalidInputError naming ``gap_s``.
        """
        if not isinstance(other, PoseTrajectory):
            raise InvalidTypeError(f"other must be a PoseTrajectory, got {type(other).__name__}")
        if other.frame != self.frame:
            raise InvalidInputError(
                f"cannot join trajectories in frames {self.frame!r} and {other.frame!r}"
            )
        gap = positive(gap_s, "gap_s", allow_zero=True)
        if gap == 0.0:
            gap = float(np.min(np.diff(self.times))) if len(self) > 1 else 1e-3
        o = other.shifted(self.times[-1] - other.times[0] + gap)
        if not o.times[0] > self.times[-1]:  # a gap below the float resolution of the times
            raise InvalidInputError(
                f"gap_s = {gap_s!r} s is too small to separate the samples at "
                f"t = {self.times[-1]!r} s"
            )
        return PoseTrajectory(
            np.concatenate((self.times, o.times)),
            np.vstack((self.positions, o.positions)),
            np.vstack((self.quaternions, o.quaternions)),
            np.vstack((self.velocities, o.velocities)),
            self.frame,
        )

    def transformed(self, T_new_old: np.ndarray, frame: str) -> PoseTrajectory:
        """Express the trajectory in another frame: ``T_new_old`` maps ``self.frame`` -> new.

        ``T_new_old`` must be a rigid (4, 4) transform (orthonormal rotation with det +1,
        translation [m], last row 0 0 0 1); anything else raises InvalidInputError naming
        ``T_new_old``.
        """
        from scipy.spatial.transform import Rotation

        T = as_transform(T_new_old, "T_new_old")
        R = T[:3, :3]
        rot = Rotation.from_matrix(R) * self.rotations()
        return PoseTrajectory(
            self.times, self.positions @ R.T + T[:3, 3], rot.as_quat(), self.velocities @ R.T, frame
        )

    @classmethod
    def from_matrices(cls, times: np.ndarray, T: np.ndarray, frame: str = "base") -> PoseTrajectory:
        """Build from (N,) times [s] and (N, 4, 4) rigid transforms (pose -> ``frame``).

        Each ``T[k]`` must be rigid (orthonormal rotation with det +1, last row 0 0 0 1)
        and there must be one per time; anything else raises InvalidInputError naming
        ``T[k]`` or ``T``.
        """
        from scipy.spatial.transform import Rotation

        T = as_array(T, "T", shape=(None, 4, 4))
        n_times = np.shape(times)
        if n_times != (T.shape[0],):
            raise InvalidInputError(
                f"T must hold one transform per time: times has shape {n_times}, "
                f"T has {T.shape[0]} transforms"
            )
        for k in range(T.shape[0]):
            as_transform(T[k], f"T[{k}]")
        # scipy's quaternion sign is kept (rotations.matrix_to_quat would make w >= 0)
        return cls(times, T[:, :3, 3], Rotation.from_matrix(T[:, :3, :3]).as_quat(), frame=frame)
