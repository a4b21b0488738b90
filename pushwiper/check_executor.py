"""``check_executor``: a conformance suite for executors, shipped as library code.

Like Gymnasium's ``check_env``: a third party writing an executor plugin runs
``check_executor(MyExecutor())`` and learns at once what its class gets wrong.  The
checks only use the :class:`~pushwiper.executor.Executor` protocol:

1. ``protocol``: the object has every member of the protocol (``name``, ``surface``,
   ``stations``, ``observe``, ``execute``, ``run_primitive``, ``elapsed_s``, ``close``);
2. ``observe``: returns an :class:`~pushwiper.executor.Observation` with a bool 2-D mask,
   a rigid 4x4 capture pose, a frame of the mask's shape and a finite time;
3. ``execute``: a short stroke near the centre of the view, interpolated by ASPI, returns a
   valid :class:`~pushwiper.executor.ExecutionReport` (consistent array shapes, finite
   values, a duration > 0) and advances ``elapsed_s``;
4. ``refuse``: a trajectory far outside any workspace raises
   :class:`~pushwiper.errors.TrajectoryRefused` *before motion*: ``elapsed_s`` and the
   observed mask are unchanged;
5. ``primitive``: a scrape primitive (at the executor's ``stations``) runs, returns a valid report and advances ``elapsed_s``.

The checks change the executor's state (they execute a stroke); run them on a fresh one.
"""

from __future__ import annotations

import math

import numpy as np

from pushwiper.errors import PushWiperError, TrajectoryRefused
from pushwiper.executor import ExecutionReport, Observation, missing_members
from pushwiper.frames import CaptureFrame
from pushwiper.trajectory import PoseTrajectory

CHECKS = ("protocol", "observe", "execute", "refuse", "primitive")


class ExecutorCheckError(PushWiperError, AssertionError):
    """An executor failed a conformance check; the message names the check."""


def _fail(check: str, message: str) -> None:
    raise ExecutorCheckError(f"check_executor [{check}]: {message}")


def check_observation(obs: object, check: str = "observe") -> Observation:
    """Validate one observation; raises :class:`ExecutorCheckError`."""
    from pushwiper.frames import as_transform

    if not isinstance(obs, Observation):
        _fail(check, f"observe() must return an Observation, got {type(obs).__name__}")
    m = obs.mask
    if not isinstance(m, np.ndarray) or m.dtype != np.bool_ or m.ndim != 2:
        _fail(
            check, f"Observation.mask must be a 2-D bool array, got {getattr(m, 'dtype', type(m))}"
        )
    try:
        as_transform(obs.T_base_cap, "T_base_cap")
    except PushWiperError as exc:
        _fail(check, f"Observation.T_base_cap is not a rigid 4x4 transform: {exc}")
    if not isinstance(obs.frame, CaptureFrame):
        _fail(check, f"Observation.frame must be a CaptureFrame, got {type(obs.frame).__name__}")
    if obs.frame.image_shape != m.shape:
        _fail(check, f"frame.image_shape {obs.frame.image_shape} != mask shape {m.shape}")
    if not math.isfinite(float(obs.time_s)):
        _fail(check, f"Observation.time_s must be finite, got {obs.time_s}")
    if obs.image_bgr is not None:
        img = obs.image_bgr
        if not (
            isinstance(img, np.ndarray) and img.dtype == np.uint8 and img.shape == (*m.shape, 3)
        ):
            _fail(check, "Observation.image_bgr must be None or uint8 (H, W, 3) of the mask's size")
    return obs


def check_report(report: object, check: str = "execute") -> ExecutionReport:
    """Validate one execution report; raises :class:`ExecutorCheckError`."""
    if not isinstance(report, ExecutionReport):
        _fail(check, f"must return an ExecutionReport, got {type(report).__name__}")
    n = np.shape(report.times)[0] if np.ndim(report.times) == 1 else -1
    if n < 0:
        _fail(check, f"report.times must be 1-D, got shape {np.shape(report.times)}")
    shapes = {
        "achieved_positions": (n, 3),
        "commanded_positions": (n, 3),
        "force_z_n": (n,),
        "tracking_error_m": (n,),
        "force_error_n": (n,),
    }
    for name, shape in shapes.items():
        arr = np.asarray(getattr(report, name))
        if arr.shape != shape:
            _fail(
                check, f"report.{name} must have shape {shape} (len(times) = {n}), got {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            _fail(check, f"report.{name} holds NaN or inf")
    if n > 1 and np.any(np.diff(report.times) <= 0):
        _fail(check, "report.times must be strictly increasing")
    if not (math.isfinite(report.duration_s) and report.duration_s >= 0):
        _fail(check, f"report.duration_s must be finite and >= 0, got {report.duration_s}")
    if report.fault is not None and not isinstance(report.fault, str):
        _fail(check, f"report.fault must be None or a str, got {type(report.fault).__name__}")
    if not isinstance(report.extra, dict):
        _fail(check, "report.extra must be a dict")
    return report


def probe_stroke(frame: CaptureFrame, length_m: float = 0.06):
    """A short straight broadside stroke (16 actions) through the centre of ``frame``."""
    from pushwiper.stroke import N_ACTIONS, Stroke

    x0, x1, y0, y1 = frame.bounds_m
    cx, cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0
    ys = np.linspace(cy - length_m / 2.0, cy + length_m / 2.0, N_ACTIONS)
    return Stroke(np.column_stack((np.full(N_ACTIONS, cx), ys, np.zeros(N_ACTIONS))))


def unreachable_trajectory(reference: PoseTrajectory) -> PoseTrajectory:
    """``reference`` moved 100 m away along base x: outside every arm's workspace."""
    return PoseTrajectory(
        reference.times,
        reference.positions + np.array([100.0, 0.0, 0.0]),
        reference.quaternions,
        reference.velocities,
        reference.frame,
    )


def check_executor(executor: object, *, surface=None, aspi_config=None) -> list[str]:
    """Run every conformance check on ``executor``; returns the names of the checks passed.

    Args:
        executor: the executor to check (its state changes: use a fresh one).
        surface: surface for ASPI; None = the executor's ``surface`` (None there too =
            the plane facing the camera).
        aspi_config: :class:`pushwiper.aspi.ASPIConfig` for the probe stroke.

    Raises:
        ExecutorCheckError: naming the first check that failed and why.
    """
    from pushwiper import aspi, postprocess

    passed: list[str] = []
    missing = missing_members(executor)
    if missing:
        _fail("protocol", f"{type(executor).__name__} lacks {', '.join(missing)}")
    if not isinstance(executor.name, str):
        _fail("protocol", f"{type(executor).__name__}.name must be a str")
    t = executor.elapsed_s
    if not math.isfinite(float(t)):
        _fail("protocol", f"elapsed_s must be a finite number, got {t!r}")
    passed.append("protocol")

    obs = check_observation(executor.observe())
    passed.append("observe")

    surf = surface if surface is not None else executor.surface
    traj = aspi.interpolate(probe_stroke(obs.frame), obs.T_base_cap, surf, aspi_config)
    t0 = float(executor.elapsed_s)
    try:
        report = executor.execute(traj)
    except TrajectoryRefused as exc:
        _fail("execute", f"a 6 cm stroke through the centre of the view was refused: {exc}")
    check_report(report, "execute")
    if report.fault is not None:
        _fail("execute", f"the probe stroke faulted: {report.fault} ({report.message})")
    if not float(executor.elapsed_s) > t0:
        _fail("execute", f"elapsed_s did not increase ({t0} -> {executor.elapsed_s})")
    passed.append("execute")

    mask_before = executor.observe().mask.copy()
    t1 = float(executor.elapsed_s)
    try:
        executor.execute(unreachable_trajectory(traj))
    except TrajectoryRefused:
        pass
    else:
        _fail("refuse", "a trajectory 100 m away was executed instead of raising TrajectoryRefused")
    if float(executor.elapsed_s) != t1:
        _fail(
            "refuse",
            f"elapsed_s changed during a refused trajectory ({t1} -> {executor.elapsed_s})",
        )
    if not np.array_equal(executor.observe().mask, mask_before):
        _fail("refuse", "the stain changed during a refused trajectory (something moved)")
    passed.append("refuse")

    t2 = float(executor.elapsed_s)
    prim = postprocess.scrape(obs.T_base_cap, surface=surf, stations=executor.stations)
    check_report(executor.run_primitive(prim), "primitive")
    if not float(executor.elapsed_s) > t2:
        _fail(
            "primitive",
            f"elapsed_s did not increase during a scrape ({t2} -> {executor.elapsed_s})",
        )
    passed.append("primitive")
    return passed


__all__ = ["CHECKS", "ExecutorCheckError", "check_executor", "check_observation", "check_report"]
