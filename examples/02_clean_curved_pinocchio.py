"""Clean a stain on a curved surface with the simulated UR7e (Pinocchio executor).

The stain lives in the cylinder's own (u, v) chart; the wrist camera sees it from the
capture pose; the planner plans in the image as on a plane; ASPI maps the stroke onto
the cylinder (tool z = -n); the UR7e model executes it under the hybrid force-position
controller at 100 Hz against a simulated sponge contact; and the path the sponge really
pressed along is mapped back to the chart to move the stain.

Writes two plots next to the run folder: ``force.png`` (contact force over time, true and
as the sensor saw it, against the 20 N set-point) and ``tool_path.png`` (the TCP paths
on the surface: side view across the cylinder axis, and in the surface chart over the
initial and final stain).

    python examples/02_clean_curved_pinocchio.py                  # convex, ketchup, policy
    python examples/02_clean_curved_pinocchio.py --surface concave --planner expert
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def plot_force(reports, setpoint_n: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 3.5), dpi=100)
    t0 = 0.0
    for i, r in enumerate(reports):
        t = r.times + t0
        ax.plot(t, r.force_z_n, color="0.7", lw=0.6, label="sensor" if i == 0 else None)
        ax.plot(
            t,
            r.extra["true_force_n"],
            color="tab:blue",
            lw=1.0,
            label="true contact force" if i == 0 else None,
        )
        settled = np.asarray(r.extra["settled"])
        if settled.any():
            ax.axvspan(t[settled][0], t[settled][-1], color="tab:green", alpha=0.08)
        t0 = t[-1] + 0.5
    ax.axhline(setpoint_n, color="tab:red", ls="--", lw=1, label=f"set-point {setpoint_n:.0f} N")
    ax.set_xlabel("control time, strokes back to back [s]")
    ax.set_ylabel("normal force [N]")
    ax.set_title("Hybrid force-position control on the curved surface (green: settled tracking)")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_tool_path(executor, result, initial_chart_mask: np.ndarray, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    surf, view, env = executor.surface, executor.view, executor.env
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=100)
    # side view: base x-z plane across the cylinder axis
    phi = np.linspace(-0.6, 0.6, 200)
    c, r = surf.axis_point, surf.radius
    sign = 1.0 if surf.convex else -1.0
    ax0.plot(c[0] + r * np.sin(phi), c[2] + sign * r * np.cos(phi), "k-", lw=1, label="surface")
    for i, rep in enumerate(result.reports):
        p = rep.achieved_positions
        ax0.plot(p[:, 0], p[:, 2], lw=0.8, label="TCP paths" if i == 0 else None)
        k = np.nonzero(np.asarray(rep.extra["settled"]))[0]
        if k.size:  # tool z axes (scaled) at a few settled samples
            z = executor.model.fk_many(np.asarray(rep.extra["q"])[k[:: max(1, k.size // 4)]])[
                :, :3, 2
            ]
            q0 = p[k[:: max(1, k.size // 4)]]
            ax0.quiver(
                q0[:, 0], q0[:, 2], -z[:, 0], -z[:, 2], scale=12, width=0.003, color="tab:red"
            )
    allp = np.vstack([rep.achieved_positions for rep in result.reports])
    ax0.set_xlim(allp[:, 0].min() - 0.05, allp[:, 0].max() + 0.05)
    ax0.set_ylim(allp[:, 2].min() - 0.03, allp[:, 2].max() + 0.06)
    ax0.set_aspect("equal")
    ax0.set_xlabel("base x [m]")
    ax0.set_ylabel("base z [m]")
    ax0.set_title("side view (arrows: -tool z = surface normal)")
    ax0.legend(fontsize=8)
    # chart view: stain before (light) and after (dark), pressed paths in chart metres
    x0, x1, y0, y1 = env.frame.bounds_m
    img = np.where(initial_chart_mask, 0.75, 1.0)
    img = np.where(env.mask(), 0.2, img)
    ax1.imshow(img, cmap="gray", vmin=0, vmax=1, extent=(x0, x1, y1, y0))
    for rep in result.reports:
        k = np.asarray(rep.extra["true_force_n"]) > executor.config.contact_threshold_n
        if k.sum() > 1:
            x_axes = executor.model.fk_many(np.asarray(rep.extra["q"])[k])[:, :3, 0]
            pp = view.env_path(rep.times[k], rep.achieved_positions[k], x_axes)
            ax1.plot(pp.xy[:, 0], pp.xy[:, 1], lw=1.0)
    ax1.set_xlabel("chart x (arc length across the axis) [m]")
    ax1.set_ylabel("chart y (along the axis) [m]")
    ax1.set_title("chart: stain before (grey) / after (black), pressed paths", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--surface", default="convex", choices=("convex", "concave"))
    ap.add_argument("--radius_m", type=float, default=0.5)
    ap.add_argument(
        "--planner",
        default="policy",
        help="a registered planner (pushwiper planners): policy | policy_guard | "
        "policy_proxy | expert | po | po_synth | fc",
    )
    ap.add_argument("--layout", default="complex")
    ap.add_argument("--material", default="ketchup")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max_strokes", type=int, default=12)
    ap.add_argument("--output_dir", default="runs/clean_curved_pinocchio")
    args = ap.parse_args()
    if args.planner == "teacher":  # as `pushwiper eval --table curved` says
        ap.error(
            "the look-ahead teacher plans in copies of a flat proxy episode; on the curved "
            "surface run a planner that sees only the camera's mask"
        )

    from pushwiper.curved_eval import curved_surface, trial_statistics
    from pushwiper.frames import CaptureFrame
    from pushwiper.planning import make_planner
    from pushwiper.registry import load_executor
    from pushwiper.run_report import new_run_dir
    from pushwiper.runner import clean

    stamp = time.strftime("%H%M%S")
    out = new_run_dir(
        args.output_dir, f"{args.surface}_{args.planner}_{args.material}_{args.seed}_{stamp}"
    )
    factory = load_executor("pinocchio")
    T_cap = factory.default_capture_pose()  # the simulated cell's camera pose
    surface = curved_surface(args.surface, args.radius_m, T_cap)
    executor = factory.on_surface(
        surface,
        seed=args.seed,
        layout=args.layout,
        material=args.material,
        camera_frame=CaptureFrame.orthographic(),
        T_base_cap=T_cap,
    )
    initial_chart_mask = executor.env.mask().copy()
    kwargs = {"seed": args.seed}
    if args.planner in ("policy_guard", "policy_proxy"):  # they rebuild a proxy of the stain
        kwargs["material"] = args.material
    planner = make_planner(args.planner, **kwargs)
    t0 = time.perf_counter()
    result = clean(
        executor, planner, max_strokes=args.max_strokes, post_process=False, run_dir=out / "run"
    )
    wall = time.perf_counter() - t0
    stats = trial_statistics(result.reports)
    print(
        f"surface      {args.surface} cylinder, R = {args.radius_m} m; {args.material}, {args.layout} layout"
    )
    print(f"strokes      {result.n_strokes} ({result.stop_reason})")
    for reason in result.refusals:  # refused before anything moved, then replanned
        print(f"refused      {reason}")
    print(f"stain px     {result.stain_pixels[0]} -> {result.stain_pixels[-1]} (camera view)")
    print(f"CS           {result.cs_before_post:.2f}")
    print(f"|F - 20 N|   {stats['force_rms_n']:.3f} N rms after contact settles")
    print(
        f"alignment    {stats['alignment_mean_deg']:.4f} deg mean, {stats['alignment_max_deg']:.4f} deg max (tool z vs -n)"
    )
    print(f"time         {result.sim_time_s:.1f} s simulated in {wall:.1f} s wall")
    if result.reports:
        setpoint = executor.controller_config.force_setpoint_n
        plot_force(result.reports, setpoint, out / "force.png")
        plot_tool_path(executor, result, initial_chart_mask, out / "tool_path.png")
        print(f"wrote        {out / 'force.png'}\nwrote        {out / 'tool_path.png'}")
    else:
        print("plots        none: no stroke was executed")
    print(f"run folder   {out / 'run'}")


if __name__ == "__main__":
    main()
