"""How far a policy's stroke moves when only the capture x, y or yaw does.

Looking straight down at a plane, the camera sees the same mask wherever it is moved
parallel to the table and however it is turned about its optical axis, so the right
stroke in its frame is the same (docs/policy.md, "The capture pose").  For the first
masks of ``--tasks`` protocol tasks (seed block ``--seed``, the default height 0.45 m)
this plans each mask with the same seed from the default pose (x 0.45 m, y 0, yaw 0)
and from each moved pose, and prints, per pose, the distance of the sponge path from
the default pose's path (the mean over the 16 waypoints): mean, median and largest over
the masks, in mm.  0 everywhere is a policy that ignores x, y and yaw.

    python scripts/capture_invariance.py [--checkpoint DIR] [--tasks 20] [--seed 5]
"""

from __future__ import annotations

import argparse

import numpy as np

#: (name, x [m], y [m], yaw [rad]) of the moved capture poses, at the default height.
POSES: tuple[tuple[str, float, float, float], ...] = (
    ("x 0.40 m", 0.40, 0.0, 0.0),
    ("x 0.50 m", 0.50, 0.0, 0.0),
    ("x 0.55 m (Pinocchio cell)", 0.55, 0.0, 0.0),
    ("x 0.65 m", 0.65, 0.0, 0.0),
    ("y 0.10 m", 0.45, 0.10, 0.0),
    ("yaw 0.3 rad", 0.45, 0.0, 0.3),
    ("yaw 1.5 rad", 0.45, 0.0, 1.5),
    ("yaw 3.13 rad (qy near its jump at pi)", 0.45, 0.0, 3.13),
)


def path_shifts(planner, masks, seed: int = 3) -> dict[str, np.ndarray]:
    """Per pose of :data:`POSES`: (len(masks),) mean distance [m] of the sponge path
    planned from that pose to the one planned from the default pose (same mask, seed)."""
    from pushwiper.frames import capture_pose

    ref = [planner.plan_mask(m, capture_pose(), seed=seed).actions[:, :2] for m in masks]
    out = {}
    for name, x, y, yaw in POSES:
        T = capture_pose(x, y, 0.45, yaw)
        out[name] = np.array(
            [
                np.linalg.norm(planner.plan_mask(m, T, seed=seed).actions[:, :2] - r, axis=1).mean()
                for m, r in zip(masks, ref, strict=True)
            ]
        )
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default=None, help="policy checkpoint (default: shipped)")
    p.add_argument("--tasks", type=int, default=20, help="protocol tasks (first masks)")
    p.add_argument("--seed", type=int, default=5, help="seed block of the tasks")
    args = p.parse_args(argv)
    from pushwiper.policy.closed_loop import protocol_tasks
    from pushwiper.policy.planner import Planner

    masks = [t.make_env()[0].mask() for t in protocol_tasks(args.tasks, seed=args.seed)]
    planner = Planner(args.checkpoint, seed=0)
    print(f"| capture pose moved to | mean | median | max |  ({len(masks)} masks, mm)")
    print("|---|---|---|---|")
    for name, d in path_shifts(planner, masks).items():
        mm = 1000 * d
        print(f"| {name} | {mm.mean():.1f} | {np.median(mm):.1f} | {mm.max():.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
