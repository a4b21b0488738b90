"""Execution-layer benchmarks: ASPI, the hybrid controller step, post-processing primitives.

Run: ``python benchmarks/bench_exec.py [--rounds 15]``

Each subject is timed interleaved with an in-run baseline (alternating rounds in one
process, so load hits both alike) and printed with the ratio (issue 16 acceptance):

* ASPI on the plane vs scipy's ``make_interp_spline`` (k = 3, chord-length parameter)
  through the same waypoints plus its evaluation at the same number of samples: <= 3x;
* ``HybridController.step`` in TRACK vs a numpy no-op (``np.copyto`` of a 4 x 4): <= 10x.

The other ASPI surfaces, the post-processing primitives and the closed-loop table are
printed as before (absolute figures).
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np
from _timing import interleaved, machine_line  # benchmarks/ is on sys.path as a script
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
#: Seconds to wait for OpenBLAS's worker threads to stop spinning after a BLAS call.
BLAS_PARK_S = 0.5


def stroke_16() -> Stroke:
    """A curved 16-action push (about 0.3 m) in the default work area."""
    th = np.linspace(0.0, math.pi, 16)
    return Stroke(np.column_stack((0.12 * np.cos(th), 0.08 * np.sin(th), 0.4 * th)))


def spline_baseline(stroke: Stroke, T: np.ndarray, n: int):
    """scipy's cubic interpolating spline through the stroke's waypoints on the plane,
    evaluated at ``n`` samples: the reference cost for ASPI's planar path."""
    from scipy.interpolate import make_interp_spline

    P = aspi.poses_from_actions(stroke.actions, T)[:, :3, 3]
    u = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))))
    u /= u[-1]
    uu = np.linspace(0.0, 1.0, n)
    return lambda: make_interp_spline(u, P, k=3)(uu)


def bench_aspi(rounds: int) -> None:
    T = default_capture_pose()
    stroke = stroke_16()
    n = len(aspi.interpolate(stroke, T))
    fns = {"aspi": lambda: aspi.interpolate(stroke, T), "spline": spline_baseline(stroke, T, n)}
    print(f"ASPI on the plane, 16-action stroke ({stroke.length_m:.3f} m, {n} samples at 100 Hz):")
    for clock, cpu in (("CPU", True), ("wall", False)):
        res = interleaved(fns, rounds=rounds, number=5, cpu=cpu)
        print(
            f"  {clock:4s} {res['aspi'] * 1e3:.3f} ms = {res['aspi'] / res['spline']:.2f}x the "
            f"spline baseline ({res['spline'] * 1e3:.3f} ms; goal <= 3x)"
        )
    frame = CaptureFrame.orthographic((120, 160), (0.5, 0.4))
    u, v = np.meshgrid(np.arange(160), np.arange(120))
    depth = 0.45 - 0.02 * np.sin(u / 20.0) * np.cos(v / 25.0)  # a wavy table
    hf = HeightField.from_depth(depth, frame, T)
    T_tilt = transform_from(
        T[:3, 3], Rotation.from_euler("xy", [0.15, -0.1]).as_matrix() @ T[:3, :3]
    )
    sphere = Sphere(np.array([0.45, 0.0, -0.3]), 0.35)
    cases = [
        ("height field 120x160, rays along grid z", lambda: aspi.interpolate(stroke, T, hf)),
        ("height field 120x160, oblique rays", lambda: aspi.interpolate(stroke, T_tilt, hf)),
        ("sphere", lambda: aspi.interpolate(stroke, T, sphere)),
        ("plane, ruckig profile", lambda: aspi.interpolate(
            stroke, T, None, aspi.ASPIConfig(profile="ruckig")
        )),
        ("plane, turn rate <= 0.9 rad/s", lambda: aspi.interpolate(
            stroke, T, None, aspi.ASPIConfig(max_turn_rate_radps=0.9)
        )),
        ("plane, + across-path accel <= 0.25 (the UR7e's)", lambda: aspi.interpolate(
            stroke, T, None, aspi.ASPIConfig(max_turn_rate_radps=0.9, max_centripetal_mps2=0.25)
        )),
    ]  # fmt: skip
    for name, fn in cases:
        cpu = median_time(fn) * 1e3
        print(f"  {name:45s} {cpu:8.3f} ms CPU  ({LAST_WALL[0] * 1e3:8.3f} ms wall)")


def bench_controller(rounds: int) -> None:
    base = aspi.interpolate(stroke_16(), default_capture_pose())
    traj = PoseTrajectory(base.times * 1000.0, base.positions, base.quaternions)  # long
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
        # Building the controller ran scipy's expm, which wakes OpenBLAS's worker threads;
        # they busy-wait about 0.1 s on the other core, and process CPU time would charge
        # that to the first steps timed.  Let them park first (the step itself is
        # pure Python and calls no BLAS).
        time.sleep(BLAS_PARK_S)
        dst, src = np.empty((4, 4)), np.eye(4)
        fns = {"step": one, "noop": lambda dst=dst, src=src: np.copyto(dst, src)}
        for clock, cpu in (("CPU", True), ("wall", False)):
            res = interleaved(fns, rounds=rounds, number=2000, cpu=cpu)
            print(
                f"HybridController.step in TRACK, {rate:.0f} Hz config, {clock:4s} "
                f"{res['step'] * 1e6:.2f} us = {res['step'] / res['noop']:.1f}x a numpy no-op "
                f"(np.copyto 4x4, {res['noop'] * 1e6:.3f} us; goal <= 10x)"
            )
        assert ctrl.phase is Phase.TRACK, ctrl.phase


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


def _spring_run(cfg: ControllerConfig, k_e: float) -> np.ndarray:
    """Force trace [N] from the first CONTACT cycle: controller on a noise-free spring
    under the table plane, perfect position tracking (next pose = this command)."""
    base = aspi.interpolate(stroke_16(), default_capture_pose())
    traj = PoseTrajectory(base.times * 10.0, base.positions, base.quaternions)
    ctrl = HybridController(cfg)
    ctrl.reset(traj)
    T = traj.as_matrices()[0]
    T[2, 3] += 0.003
    forces, k = [], 0
    while k < int(3.0 * cfg.rate_hz):
        f = k_e * max(-T[2, 3], 0.0)
        w = np.zeros(6)
        w[2] = -f
        ctrl.step(T, w, k / cfg.rate_hz)
        if ctrl.phase is not Phase.APPROACH:
            forces.append(f)
        T = ctrl.command.copy()
        k += 1
    return np.array(forces)


def _model_run(cfg: ControllerConfig, k_e: float, n: int) -> np.ndarray:
    """The discretised closed loop from rest at the surface (x = x' = 0), filter included:
    x_k = A_d x_{k-1} + B_d (F_des - F_f,k), F_k = k_e x_{k-1}."""
    Ad, Bd = cfg.discrete_admittance()
    a = cfg.filter_alpha()
    X, ff, out = np.zeros(2), 0.0, []
    for _ in range(n):
        f = k_e * max(X[0], 0.0)
        ff += a * (f - ff)
        out.append(f)
        X = Ad @ X + Bd * (cfg.force_setpoint_n - ff)
    return np.array(out)


def _over_settle(f: np.ndarray, fdes: float, dt: float) -> tuple[float, float]:
    over = max(float(f.max()) - fdes, 0.0) / fdes * 100.0
    outside = np.nonzero(np.abs(f - fdes) > 0.02 * fdes)[0]
    return over, (float(outside[-1] + 1) * dt if outside.size else 0.0)


def closed_loop_table() -> None:
    print(
        "closed loop on a spring (default ControllerConfig, noise-free): overshoot [%] and "
        "2 % settling time [s]\n  model = discretised loop from rest at the surface; "
        "controller = measured from the first contact cycle (starts at approach speed)"
    )
    for rate in (100.0, 500.0):
        cfg = ControllerConfig(rate_hz=rate)
        for k_e in (2e3, 1e4, 5e4):
            fm = _model_run(cfg, k_e, int(3.0 * rate))
            fc = _spring_run(cfg, k_e)
            om, tm = _over_settle(fm, cfg.force_setpoint_n, cfg.dt_s)
            oc, tc = _over_settle(fc, cfg.force_setpoint_n, cfg.dt_s)
            print(
                f"  {rate:5.0f} Hz  k_e {k_e:7.0f} N/m   model {om:5.1f} % {tm:5.2f} s   "
                f"controller {oc:5.1f} % {tc:5.2f} s"
            )


def calibration() -> None:
    us = median_time(lambda: sum(range(1000)), number=2000) * 1e6
    print(
        f"machine calibration: sum(range(1000)) {us:.2f} us CPU, {LAST_WALL[0] * 1e6:.2f} us "
        "wall (a loaded machine reads higher wall times)"
    )


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15, help="interleaved rounds")
    args = ap.parse_args()
    print(machine_line())
    calibration()
    bench_aspi(args.rounds)
    bench_controller(args.rounds)
    bench_primitives()
    closed_loop_table()
    print(machine_line() + " (after)")
