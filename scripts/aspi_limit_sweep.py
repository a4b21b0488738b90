"""Sweep ASPI's turn-rate and bend limits over random strokes: how many break the bounds.

With the UR7e's timing (``ASPIConfig(max_turn_rate_radps=0.9, max_centripetal_mps2=0.25)``,
the default ``a_max_mps2`` 0.25) every sample should accelerate within
``sqrt(a_max^2 + a_c^2)`` = 0.354 m/s^2 (central differences of the 100 Hz samples, 1%
slack), turn within 0.9 rad/s and keep to ``v_max``.  For each stroke family and surface
it prints one Markdown row: strokes, refusals (``InvalidInputError``), the strokes over
the acceleration bound, the largest peak acceleration and its seed, the largest turn
rate and speed.  Families (seeded, 16 waypoints ``(x, y, dtheta)`` in the capture frame):

* ``jittery``: a push with uneven spacing (1.5-14 mm) and a wandering yaw, as the
  shipped policy samples (:func:`jittery`, also the tests' stroke);
* ``zigzag``: back and forth along a line (2-20 mm steps), 0.1 mm across it;
* ``reversal``: along a line with one to three exact reversals (3-30 mm steps, 4-16
  waypoints, no yaw; half of them exactly on the line, half 1 um across it), where
  a cusp can fall inside a table interval;
* ``uniform``: waypoints uniform in the 0.4 x 0.3 m work area, yaw in [-3, 3] rad.

Surfaces, as in tests/test_aspi.py: ``plane`` (the capture plane), ``cylinder`` (convex,
R 0.3 m), ``cylinder_concave`` (R 0.3 m), ``sphere`` (convex, R 0.35 m),
``sphere_concave`` (R 0.4 m), ``heightfield`` (a 3 cm sine bump field).

    python scripts/aspi_limit_sweep.py [--n 300] [--families jittery,zigzag,reversal,uniform]
        [--surfaces plane,cylinder,cylinder_concave,sphere,sphere_concave,heightfield]

(``uniform`` runs on the plane only: its strokes leave the curved test surfaces.)
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np


def jittery(seed: int, n: int = 16) -> np.ndarray:
    """A push with uneven waypoint spacing and a wandering yaw, as the policy samples."""
    rng = np.random.default_rng(seed)
    steps = rng.uniform(0.0015, 0.014, n - 1)
    heading = rng.uniform(-math.pi, math.pi)
    xy = np.vstack(
        (
            [0.0, 0.0],
            np.cumsum(np.column_stack((steps * np.cos(heading), steps * np.sin(heading))), axis=0),
        )
    )
    xy += rng.normal(0.0, 0.002, xy.shape)
    yaw = heading - math.pi / 2 + np.cumsum(rng.normal(0.0, 0.05, n))
    return np.column_stack((xy - xy.mean(axis=0), yaw))


def zigzag(seed: int, n: int = 16) -> np.ndarray:
    """Back and forth along x in 2-20 mm steps, N(0, 0.1 mm) across, a small yaw noise."""
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.choice([-1.0, 1.0], n) * rng.uniform(0.002, 0.02, n))
    return np.column_stack((x, rng.normal(0.0, 1e-4, n), rng.normal(0.0, 0.1, n)))


def reversal(seed: int, n: int = 16) -> np.ndarray:
    """Along x with 1-3 exact reversals, 3-30 mm steps, 4 to ``n`` waypoints, no yaw."""
    rng = np.random.default_rng(seed)
    m = int(rng.integers(4, n + 1))
    flips = rng.choice(np.arange(1, m - 1), size=min(int(rng.integers(1, 4)), m - 2), replace=False)
    sign = np.ones(m - 1)
    for f in flips:
        sign[f:] *= -1.0
    x = np.concatenate(([0.0], np.cumsum(rng.uniform(0.003, 0.03, m - 1) * sign)))
    y = rng.normal(0.0, 1e-6, m) * float(rng.integers(0, 2))
    return np.column_stack((x - x.mean(), y, np.zeros(m)))


def uniform(seed: int, n: int = 16) -> np.ndarray:
    """Waypoints uniform in the default work area, yaw uniform in [-3, 3] rad."""
    rng = np.random.default_rng(seed)
    return np.column_stack(
        (rng.uniform(-0.2, 0.2, n), rng.uniform(-0.15, 0.15, n), rng.uniform(-3.0, 3.0, n))
    )


FAMILIES = {"jittery": jittery, "zigzag": zigzag, "reversal": reversal, "uniform": uniform}


def surfaces() -> dict:
    """The test surfaces by name (None: the capture plane)."""
    from pushwiper.surfaces import Cylinder, HeightField, Sphere

    return {
        "plane": None,
        "cylinder": Cylinder(np.array([0.45, 0.0, -0.25]), np.array([1.0, 0.3, 0.0]), 0.3),
        "cylinder_concave": Cylinder(
            np.array([0.45, 0.0, 0.3]), np.array([0.0, 1.0, 0.0]), 0.3, convex=False
        ),
        "sphere": Sphere(np.array([0.45, 0.0, -0.3]), 0.35),
        "sphere_concave": Sphere(np.array([0.45, 0.0, 0.35]), 0.4, convex=False),
        "heightfield": HeightField.from_function(
            lambda x, y: 0.03 * np.sin(8 * x) * np.cos(5 * y), (0.1, 0.8), (-0.3, 0.3), (81, 81)
        ),
    }


def peak_acceleration(traj) -> float:
    """Largest |d^2 p / dt^2| of the samples, by central differences [m/s^2]."""
    t, p = traj.times, traj.positions
    return float(np.linalg.norm(np.gradient(np.gradient(p, t, axis=0), t, axis=0), axis=1).max())


def turn_rates(traj) -> np.ndarray:
    """Rotation angle between consecutive samples over their time step [rad/s], (N-1,)."""
    R = traj.rotation_matrices()
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return np.arccos(cos) / np.diff(traj.times)


def sweep(family: str, surface_name: str, n: int, config) -> dict:
    """Statistics of ``n`` strokes of ``family`` on ``surface_name`` under ``config``."""
    from pushwiper import aspi
    from pushwiper.errors import InvalidInputError
    from pushwiper.frames import default_capture_pose

    bound = math.hypot(config.a_max_mps2, config.max_centripetal_mps2) * 1.01
    T = default_capture_pose()
    surf = surfaces()[surface_name]
    out = {"n": n, "refused": 0, "over": 0, "acc": 0.0, "acc_seed": None, "turn": 0.0, "speed": 0.0}
    for seed in range(n):
        try:
            tr = aspi.interpolate(FAMILIES[family](seed), T, surf, config)
        except InvalidInputError:
            out["refused"] += 1
            continue
        acc = peak_acceleration(tr)
        out["over"] += acc > bound
        if acc > out["acc"]:
            out["acc"], out["acc_seed"] = acc, seed
        out["turn"] = max(out["turn"], float(turn_rates(tr).max()))
        step = np.linalg.norm(np.diff(tr.positions, axis=0), axis=1) / np.diff(tr.times)
        out["speed"] = max(out["speed"], float(step.max()))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300, help="strokes per family and surface")
    ap.add_argument("--families", default="jittery,zigzag,reversal,uniform")
    ap.add_argument(
        "--surfaces", default="plane,cylinder,cylinder_concave,sphere,sphere_concave,heightfield"
    )
    args = ap.parse_args()
    from pushwiper import aspi

    config = aspi.ASPIConfig(max_turn_rate_radps=0.9, max_centripetal_mps2=0.25)
    print(
        "| strokes | surface | refused | over 0.357 m/s^2 | peak acceleration [m/s^2] (seed) "
        "| peak turn rate [rad/s] | peak speed [m/s] | wall [s] |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for family in args.families.split(","):
        for name in args.surfaces.split(","):
            if family == "uniform" and name != "plane":
                continue
            t0 = time.perf_counter()
            r = sweep(family, name, args.n, config)
            print(
                f"| {r['n']} {family} | {name} | {r['refused']} | {r['over']} | "
                f"{r['acc']:.3f} ({r['acc_seed']}) | {r['turn']:.4f} | {r['speed']:.5f} | "
                f"{time.perf_counter() - t0:.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
