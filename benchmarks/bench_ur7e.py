"""UR7e executor on the fake arm: loop cost per cycle and the force/tracking figures.

    python benchmarks/bench_ur7e.py [--reps 5]

Runs a 3 s straight push (0.15 m along base x on the table plane, 100 Hz and 500 Hz)
through the full executor (checks, free move, zeroing, hybrid controller, servoL) against
:mod:`pushwiper.executors.ur7e_fake` with its simulated clock, and prints medians over
the repetitions.  The wall time measures the host-side Python cost of the loop (executor
+ controller + the fake's physics), not the arm.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
from _timing import machine_line  # benchmarks/ is on sys.path as a script

from pushwiper.control import ControllerConfig
from pushwiper.executors.ur7e import UR7eConfig, UR7eExecutor
from pushwiper.executors.ur7e_fake import FakeUR7e
from pushwiper.trajectory import PoseTrajectory

START = (0.40, 0.0, 0.05, math.pi, 0.0, 0.0)


def push(rate_hz: float) -> PoseTrajectory:
    t = np.arange(0.0, 3.0 + 1e-9, 1.0 / rate_hz)
    pos = np.column_stack((0.40 + 0.05 * t, np.zeros_like(t), np.zeros_like(t)))
    return PoseTrajectory(t, pos, np.tile((1.0, 0.0, 0.0, 0.0), (t.size, 1)))


def run(rate_hz: float, reps: int) -> None:
    walls, per_cycle, stats = [], [], []
    for k in range(reps + 1):
        cell = FakeUR7e(START, force_noise_n=0.3, seed=k)
        ex = UR7eExecutor.fake(
            UR7eConfig(host="fake", frequency_hz=rate_hz),
            cell=cell,
            controller_config=ControllerConfig(rate_hz=rate_hz),
        )
        traj = push(rate_hz)
        t0 = time.perf_counter()
        rep = ex.execute(traj)
        wall = time.perf_counter() - t0
        assert rep.ok, rep.message
        if k == 0:
            continue  # warm-up: first-use imports, kinematic model build
        track = np.array(rep.extra["phase"]) == "TRACK"
        idx = np.nonzero(track)[0][int(0.3 * rate_hz) :]
        fz = rep.force_z_n[idx]
        err = np.linalg.norm(
            rep.achieved_positions[idx, :2] - rep.extra["reference_positions"][idx, :2], axis=1
        )
        walls.append(wall)
        per_cycle.append(wall / len(rep.times))
        stats.append(
            (
                fz.mean(),
                fz.std(),
                np.abs(fz - 20.0).max(),
                err.max(),
                len(rep.times),
                rep.duration_s,
            )
        )
    s = np.median(np.array(stats), axis=0)
    print(
        f"{rate_hz:.0f} Hz: execute() median {statistics.median(walls):.3f} s wall for "
        f"{s[4]:.0f} cycles ({s[5]:.2f} s simulated) -> {statistics.median(per_cycle) * 1e3:.3f} ms/cycle "
        f"= {statistics.median(per_cycle) * rate_hz:.3f}x the cycle period, "
        f"real-time factor {s[5] / statistics.median(walls):.1f}x"
    )
    print(
        f"        force while tracking (after 0.3 s): mean {s[0]:.2f} N, std {s[1]:.2f} N, "
        f"max |F - 20| {s[2]:.2f} N; max x-y tracking error {s[3] * 1e3:.2f} mm"
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--reps", type=int, default=5, help="timed repetitions at 100 Hz (500 Hz: 3/5 of it)"
    )
    args = parser.parse_args()
    if args.reps < 1:
        parser.error(f"--reps must be >= 1, got {args.reps}")
    print(machine_line())
    run(100.0, reps=args.reps)
    run(500.0, reps=max(1, round(0.6 * args.reps)))
    print(machine_line() + " (after)")
