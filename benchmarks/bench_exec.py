"""Execution-layer benchmarks: ASPI, the hybrid controller step, post-processing primitives.

Run: ``python benchmarks/bench_exec.py`` (prints medians; targets from issue 6:
ASPI of a 16-action stroke <= 2 ms, controller step <= 20 us).
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np
from scipy.spatial.transform import Rotation

from pushwiper import aspi, postprocess
from pushwiper.control import ControllerConfig, HybridController, Phase
from pushwiper.frames import CaptureFrame, default_capture_pose, transform_from
from pushwiper.stroke import Stroke
from pushwiper.surfaces import HeightField, Sphere
from pushwiper.trajectory import PoseTrajectory


def median_time(fn, *, repeat: int = 7, number: int = 20) -> float:
    """Median over ``repeat`` runs of the mean CPU time [s] of ``number`` calls.

    CPU time of this process (``time.process_time``), so that time spent waiting for a
    core on a shared machine does not count; wall-clock medians are in ``LAST_WALL``.
    """
    fn()  # warm up (imports, caches)
    runs, walls = [], []
    for _ in range(repeat):
        w0, t0 = time.perf_counter(), time.process_time()
        for _ in range(number):
            fn()
        runs.append((time.process_time() - t0) / number)
        walls.append((time.perf_counter() - w0) / number)
    LAST_WALL[0] = statistics.median(walls)
    return statistics.median(runs)


LAST_WALL = [0.0]


def stroke_16() -> Stroke:
    """A curved 16-action push (about 0.3 m) in the default work area."""
    th = np.linspace(0.0, math.pi, 16)
    return Stroke(np.column_stack((0.12 * np.cos(th), 0.08 * np.sin(th), 0.4 * th)))


def bench_aspi() -> None:
    T = default_capture_pose()
    stroke = stroke_16()
    frame = CaptureFrame.orthographic((120, 160), (0.5, 0.4))
    u, v = np.meshgrid(np.arange(160), np.arange(120))
    depth = 0.45 - 0.02 * np.sin(u / 20.0) * np.cos(v / 25.0)  # a wavy table
    hf = HeightField.from_depth(depth, frame, T)
    T_tilt = transform_from(
        T[:3, 3], Rotation.from_euler("xy", [0.15, -0.1]).as_matrix() @ T[:3, :3]
    )
    sphere = Sphere(np.array([0.45, 0.0, -0.3]), 0.35)
    cases = [
        ("plane (surface=None)", lambda: aspi.interpolate(stroke, T)),
        ("height field 120x160, rays along grid z", lambda: aspi.interpolate(stroke, T, hf)),
        ("height field 120x160, oblique rays", lambda: aspi.interpolate(stroke, T_tilt, hf)),
        ("sphere", lambda: aspi.interpolate(stroke, T, sphere)),
        ("plane, ruckig profile", lambda: aspi.interpolate(
            stroke, T, None, aspi.ASPIConfig(profile="ruckig")
        )),
    ]  # fmt: skip
    n = len(aspi.interpolate(stroke, T))
    print(
        f"ASPI, 16-action stroke ({stroke.length_m:.3f} m, {n} samples at 100 Hz); target <= 2 ms"
    )
    for name, fn in cases:
        cpu = median_time(fn) * 1e3
        print(f"  {name:45s} {cpu:8.3f} ms CPU  ({LAST_WALL[0] * 1e3:8.3f} ms wall)")


def bench_controller() -> None:
    print("HybridController.step in TRACK (median of 7 x 5000 steps); target <= 20 us")
    base = aspi.interpolate(stroke_16(), default_capture_pose())
    traj = PoseTrajectory(base.times * 100.0, base.positions, base.quaternions)  # long
    for rate in (100.0, 500.0):
        ctrl = HybridController(ControllerConfig(rate_hz=rate))
        ctrl.reset(traj)
        T = traj.as_matrices()[0]
        T[2, 3] += 0.002
        w = np.zeros(6)
        w[2] = -20.0
        dt = 1.0 / rate
        clock = [0.0]

        def one(ctrl=ctrl, T=T, w=w, dt=dt, clock=clock) -> None:
            ctrl.step(T, w, clock[0])
            clock[0] += dt

        for _ in range(200):
            one()
        assert ctrl.phase is Phase.TRACK, ctrl.phase
        us = median_time(one, number=5000) * 1e6
        assert ctrl.phase is Phase.TRACK, ctrl.phase
        wall = LAST_WALL[0] * 1e6
        print(f"  {rate:5.0f} Hz config{'':34s} {us:8.2f} us CPU  ({wall:8.2f} us wall)")


def bench_primitives() -> None:
    T = default_capture_pose()
    frame = CaptureFrame.orthographic()
    print("post-processing primitive generation (default 0.5 x 0.4 m work area)")
    cases = [
        ("dab", lambda: postprocess.dab((0.02, -0.03), T)),
        ("scrape", postprocess.scrape),
        ("rinse", postprocess.rinse),
        ("squeeze", postprocess.squeeze),
        ("final_wipe", lambda: postprocess.final_wipe(T, frame)),
        ("post_processing_sequence", lambda: postprocess.post_processing_sequence(
            (0.02, -0.03), T, frame
        )),
    ]  # fmt: skip
    for name, fn in cases:
        cpu = median_time(fn, repeat=5, number=3) * 1e3
        print(f"  {name:45s} {cpu:8.2f} ms CPU  ({LAST_WALL[0] * 1e3:8.2f} ms wall)")


def calibration() -> None:
    us = median_time(lambda: sum(range(1000)), number=2000) * 1e6
    print(
        f"machine calibration: sum(range(1000)) {us:.2f} us CPU, {LAST_WALL[0] * 1e6:.2f} us "
        "wall (a loaded machine reads higher wall times)"
    )


if __name__ == "__main__":
    calibration()
    bench_aspi()
    bench_controller()
    bench_primitives()
