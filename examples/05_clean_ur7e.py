"""Clean a stain with a real UR7e over ur_rtde (or its fake), safely.

    python examples/05_clean_ur7e.py --fake --dry-run            # fresh install, no robot
    python examples/05_clean_ur7e.py --fake                      # full loop on the fake arm
    python examples/05_clean_ur7e.py --fake --dry-run --planner policy_proxy --material ketchup
    python examples/05_clean_ur7e.py --fake --dry-run --planner policy_guard --material peanut_butter
    python examples/05_clean_ur7e.py --robot-ip 192.168.1.10 --dry-run
    python examples/05_clean_ur7e.py --robot-ip 192.168.1.10 --camera realsense --capture-height 0.45

``--dry-run`` opens only the RTDE *receive* interface: it reads the arm's state, takes a
picture where the arm is, plans one stroke and prints the planned motion (capture pose,
approach, servo cycles, limits) without sending any motion command.  Without it the
executor moves: keep a hand on the e-stop (see docs/ur7e.md, "Safety").

With ``--fake`` the arm is :mod:`pushwiper.executors.ur7e_fake` (a position-servoed arm
and a spring table at z = 0) and the camera shows a synthetic ketchup stain, so the whole
path runs on any machine (real ``ur-rtde`` not needed).
"""

from __future__ import annotations

import argparse
import math


def synthetic_stain_image(shape: tuple[int, int] = (480, 640)):
    """A light table with two red blobs (BGR), what the fake camera shows."""
    import cv2
    import numpy as np

    img = np.full((*shape, 3), (200, 205, 210), np.uint8)
    cv2.ellipse(img, (300, 220), (40, 25), 20, 0, 360, (40, 40, 190), -1)
    cv2.circle(img, (390, 280), 22, (35, 45, 180), -1)
    return img


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot-ip", help="UR controller address (not needed with --fake)")
    ap.add_argument("--dry-run", action="store_true", help="connect, read, plan, print; never move")
    ap.add_argument("--fake", action="store_true", help="run against the fake RTDE interfaces")
    ap.add_argument("--frequency", type=float, default=100.0, choices=(100.0, 500.0))
    ap.add_argument("--camera", default="opencv", choices=("opencv", "realsense"))
    ap.add_argument("--camera-index", type=int, default=0)
    ap.add_argument("--capture-height", type=float, default=0.45, help="camera to surface [m]")
    ap.add_argument(
        "--planner",
        default="expert",
        choices=("expert", "policy", "policy_guard", "policy_proxy"),
        help="policy_proxy: the policy's samples scored in a proxy rebuilt from each mask; "
        "policy_guard: the first sample that does not end the gathering early in it",
    )
    ap.add_argument(
        "--material",
        default="ketchup",
        help="stain type the policy_guard and policy_proxy planners rebuild their proxy "
        "with (ketchup, peanut_butter, liquid, ...); policy_guard keeps its gain on every "
        'paste with peanut_butter (docs/policy.md, "Without the stain\'s name")',
    )
    ap.add_argument("--max-strokes", type=int, default=3)
    ap.add_argument("--kwr75", metavar="PORT", help="external KWR75 F/T sensor on this serial port")
    args = ap.parse_args()
    if not args.fake and not args.robot_ip:
        ap.error("--robot-ip is required unless --fake is given")

    from pushwiper import aspi
    from pushwiper.camera import (
        Intrinsics,
        OpenCVCamera,
        RealSenseCamera,
        StillCamera,
        calibrate_capture_frame,
    )
    from pushwiper.executors.ur7e import UR7eConfig, UR7eExecutor

    stations = None
    if args.fake:
        from pushwiper.postprocess import StationConfig

        # the fake has one contact plane (z = 0): put the scraper edge top on it
        stations = StationConfig(scraper_edge_m=(0.30, -0.32, 0.0))
    config = UR7eConfig(
        host=args.robot_ip or "fake",
        frequency_hz=args.frequency,
        dry_run=args.dry_run,
        capture_pose=(0.45, 0.0, args.capture_height, math.pi, 0.0, 0.0),
        ft_source="external" if args.kwr75 else "rtde",
        stations=stations,
        scrape_after_execute=True,
    )
    controller_config = None
    if args.frequency != 100.0:
        from pushwiper.control import ControllerConfig

        controller_config = ControllerConfig(rate_hz=args.frequency)
    ft = None
    if args.kwr75:
        from pushwiper.executors.ft_sensor import SerialFTSensor

        ft = SerialFTSensor(args.kwr75)

    if args.fake:
        from pushwiper.executors.ur7e_fake import FakeUR7e

        intr = Intrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)  # D435-like colour stream
        cell = FakeUR7e((0.45, 0.0, 0.30, math.pi, 0.0, 0.0))
        executor = UR7eExecutor.fake(
            config,
            cell=cell,
            camera=StillCamera(synthetic_stain_image(), clock=cell.clock),
            frame=calibrate_capture_frame(intr, args.capture_height),
            controller_config=controller_config,
            log=print,
        )
    else:
        from pushwiper._deps import require

        require("rtde_receive", extra="ur")  # before the camera opens: a missing extra first
        if args.camera == "realsense":
            camera = RealSenseCamera(640, 480)
            intr = camera.intrinsics
        else:
            camera = OpenCVCamera(args.camera_index, width=640, height=480)
            # replace with your camera's calibration (docs/ur7e.md, "Capture frame")
            intr = Intrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)
        executor = UR7eExecutor(
            config,
            camera=camera,
            frame=calibrate_capture_frame(intr, args.capture_height),
            ft_sensor=ft,
            controller_config=controller_config,
        )

    with executor:
        state = executor.read_state()
        print(f"connected: {config.host}" + (" (dry run)" if args.dry_run else ""))
        for k, v in state.items():
            print(f"  {k:16s} {v}")
        if args.planner == "policy":
            from pushwiper import Planner

            planner = Planner()
        elif args.planner == "policy_proxy":
            from pushwiper.proxy_scored import ProxyScoredPolicy

            # a calibrated principal point off the image centre is mapped pixel for pixel
            planner = ProxyScoredPolicy(material=args.material, seed=0)
        elif args.planner == "policy_guard":
            from pushwiper.guarded_policy import GuardedPolicy

            planner = GuardedPolicy(material=args.material, seed=0)
        else:
            from pushwiper.expert import ExpertPlanner

            planner = ExpertPlanner(seed=0)
        if args.dry_run:
            obs = executor.observe()
            print(f"stain pixels: {int(obs.mask.sum())}")
            stroke = planner.plan(obs)
            # timed as the runner times it on this arm (its turn-rate limit)
            traj = aspi.interpolate(stroke, obs.T_base_cap, executor.surface, executor.aspi_config)
            executor.execute(traj)  # prints the plan, sends nothing
            return 0
        from pushwiper.runner import clean

        result = clean(
            executor,
            planner,
            max_strokes=args.max_strokes,
            post_process=False,
            scrape_after_stroke=False,  # the executor scrapes at its configured station
        )
        print(
            f"strokes {result.n_strokes}, stop: {result.stop_reason}, CS {result.cs_before_post:.1f}"
            + (
                " (the fake camera shows the same still picture after every stroke, so the "
                "stain never shrinks: CS 0 is expected; the strokes below are what it checks)"
                if args.fake
                else ""
            )
        )
        for i, rep in enumerate(result.reports):
            track = [p == "TRACK" for p in rep.extra.get("phase", [])]
            fz = rep.force_z_n[track] if any(track) else rep.force_z_n
            scrape = rep.extra.get("scrape")
            print(
                f"  stroke {i + 1}: {rep.duration_s:.2f} s, fault {rep.fault}, "
                f"force {fz.mean():.1f} +- {fz.std():.1f} N while tracking, "
                f"scrape {'ok' if scrape is not None and scrape.ok else getattr(scrape, 'fault', None)}"
            )
    return 0


def _main_with_one_line_errors() -> int:
    """``main()``, with a fault the user can fix (no camera, no ``ur_rtde``, a refused
    trajectory, a connection error) as one line on stderr and exit status 2, as the
    ``pushwiper`` command line reports them."""
    import sys

    from pushwiper._deps import missing_optional
    from pushwiper.errors import PushWiperError

    try:
        return main()
    except (PushWiperError, ImportError, OSError, RuntimeError) as exc:
        msg = missing_optional(exc) or " ".join(str(exc).split()) or type(exc).__name__
        print(f"05_clean_ur7e.py: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(_main_with_one_line_errors())
