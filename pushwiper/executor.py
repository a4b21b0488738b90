"""The executor protocol: one interface for the 2D proxy, a Pinocchio UR7e and a real UR7e.

Executors live in the ``executors/`` plugins folder (installed as
``pushwiper.executors``) or in third-party packages, and register through the
entry-point group ``pushwiper.executors`` (see :mod:`pushwiper.registry`).  The core
only knows this protocol.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from pushwiper.frames import CaptureFrame
from pushwiper.trajectory import PoseTrajectory

if TYPE_CHECKING:
    from pushwiper.postprocess import Primitive, StationConfig
    from pushwiper.surfaces import Surface


@dataclass(frozen=True)
class Observation:
    """What the wrist camera gives at the capture pose.

    Attributes:
        mask: (H, W) bool stain mask, True = stain.
        T_base_cap: (4, 4) capture pose (capture frame -> robot base).
        frame: pixel <-> metre map of ``mask``.
        time_s: executor clock at capture [s] (simulated time for the proxy).
        image_bgr: optional (H, W, 3) uint8 camera image the mask was detected from.
    """

    mask: np.ndarray
    T_base_cap: np.ndarray
    frame: CaptureFrame
    time_s: float = 0.0
    image_bgr: np.ndarray | None = None


@dataclass
class ExecutionReport:
    """What happened while a trajectory or primitive ran.

    Arrays are sampled at the controller rate; forces are along tool z [N] (positive =
    pushing into the surface).  ``fault`` is None on success, else a short reason
    (``"over_force"``, ``"contact_lost"``, ``"stale_measurement"``, ``"nan_input"``,
    ``"connection_lost"``, ``"refused"`` ...).
    """

    times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    achieved_positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    commanded_positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    force_z_n: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tracking_error_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    force_error_n: np.ndarray = field(default_factory=lambda: np.zeros(0))
    duration_s: float = 0.0
    fault: str | None = None
    message: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.fault is None


#: Least time [s] between the last sample of one piece and the first of the next when
#: reports are joined (a piece whose duration ends at its last sample).
PIECE_GAP_S = 1e-3


def concatenate_reports(reports: list[ExecutionReport]) -> ExecutionReport:
    """One report from consecutive ones (the pieces of a primitive, in order).

    Each piece's times are shifted to start where the previous piece's duration ends
    (at least :data:`PIECE_GAP_S` after its last sample), so the times increase; the
    per-sample arrays are joined; the first fault wins, and the non-empty messages are
    joined with ``"; "``.  In ``extra``, per-sample arrays and lists (as long as the
    last piece's samples) are joined, other values are the last piece's, and
    ``"pieces"`` counts the pieces.  A single report is returned as it is.
    """
    if len(reports) == 1:
        return reports[0]
    times, offset = [], 0.0
    for r in reports:
        if r.times.size:
            t = r.times - r.times[0] + offset
            times.append(t)
            offset = max(offset + r.duration_s - float(r.times[0]), float(t[-1]) + PIECE_GAP_S)
        else:
            offset += r.duration_s

    def per_sample(key: str, kind: type) -> bool:  # one value a sample, in every piece
        return all(
            isinstance(r.extra.get(key), kind) and len(r.extra[key]) == len(r.times)
            for r in reports
        )

    extra: dict = {}
    for key, value in reports[-1].extra.items():
        if isinstance(value, np.ndarray) and per_sample(key, np.ndarray):
            extra[key] = np.concatenate([r.extra[key] for r in reports])
        elif isinstance(value, list) and per_sample(key, list):
            extra[key] = [v for r in reports for v in r.extra[key]]
        else:
            extra[key] = value
    extra["pieces"] = len(reports)
    fault = next((r.fault for r in reports if r.fault is not None), None)
    return ExecutionReport(
        times=np.concatenate(times) if times else np.zeros(0),
        achieved_positions=np.vstack([r.achieved_positions for r in reports]),
        commanded_positions=np.vstack([r.commanded_positions for r in reports]),
        force_z_n=np.concatenate([r.force_z_n for r in reports]),
        tracking_error_m=np.concatenate([r.tracking_error_m for r in reports]),
        force_error_n=np.concatenate([r.force_error_n for r in reports]),
        duration_s=float(sum(r.duration_s for r in reports)),
        fault=fault,
        message="; ".join(r.message for r in reports if r.message),
        extra=extra,
    )


@runtime_checkable
class Executor(Protocol):
    """A body that can look at the stain and execute pose trajectories.

    ``observe`` returns the current mask at the capture pose.  ``execute`` runs one
    pushing trajectory under the hybrid force-position controller and returns a report
    (it refuses, before moving, anything outside its limits by raising
    :class:`~pushwiper.errors.TrajectoryRefused`).  ``run_primitive`` runs a
    post-processing primitive (:class:`pushwiper.postprocess.Primitive`): scrape, dab,
    rinse, squeeze, final wipe.  ``elapsed_s`` is the executor's clock (simulated
    seconds for the proxy).

    The runner (:func:`pushwiper.runner.clean`) reads every member declared here:
    ``name`` for the run folder, ``surface`` for ASPI (None = the plane facing the
    camera) and ``stations`` for the scrape and the other station primitives (None = the
    default :class:`~pushwiper.postprocess.StationConfig`).  One optional member is read
    where an executor has it: ``aspi_config``, the :class:`~pushwiper.aspi.ASPIConfig`
    the runner times strokes with when its own ``aspi_config`` argument is None (the
    UR7e and Pinocchio executors give their turn-rate and across-path limits this way).
    """

    name: str
    surface: Surface | None
    stations: StationConfig | None

    def observe(self) -> Observation: ...

    def execute(self, trajectory: PoseTrajectory) -> ExecutionReport: ...

    def run_primitive(self, primitive: Primitive) -> ExecutionReport: ...

    @property
    def elapsed_s(self) -> float: ...

    def close(self) -> None: ...


#: every member of :class:`Executor`, in the order the protocol declares them
EXECUTOR_MEMBERS = (
    "name",
    "surface",
    "stations",
    "observe",
    "execute",
    "run_primitive",
    "elapsed_s",
    "close",
)
_METHODS = ("observe", "execute", "run_primitive", "close")


def missing_members(executor: object) -> list[str]:
    """The :class:`Executor` members ``executor`` lacks (methods must be callable)."""
    missing = []
    for member in EXECUTOR_MEMBERS:
        try:
            value = getattr(executor, member)
        except AttributeError:
            missing.append(member)
            continue
        if member in _METHODS and not callable(value):
            missing.append(member)
    return missing
