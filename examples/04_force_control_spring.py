"""The hybrid force-position controller pressing on a spring surface.

A 10 cm stroke on the table plane, a contact spring of stiffness k_e under it (with
0.5 N sensor noise) and a robot that reaches each command by the next cycle.  The
controller approaches, finds contact, settles at F_des = 20 N, tracks the stroke and
retracts, at 100 Hz and at 500 Hz.  Writes ``runs/examples/force_control_spring.png``
(raw and filtered force trace, admittance offset).

    python examples/04_force_control_spring.py [--out runs/examples/force_control_spring.png] [--k 1e4]
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import numpy as np

from pushwiper import aspi
from pushwiper._io import atomic_write_bytes
from pushwiper.control import ControllerConfig, ControlStatus, HybridController, Phase
from pushwiper.frames import default_capture_pose
from pushwiper.stroke import Stroke


def simulate(k_e: float, rate_hz: float, noise_n: float, seed: int = 0) -> dict:
    T_cap = default_capture_pose()
    s = np.linspace(-0.05, 0.05, 16)
    traj = aspi.interpolate(Stroke(np.column_stack((s, 0.3 * s, np.zeros(16)))), T_cap)
    cfg = ControllerConfig(rate_hz=rate_hz)
    ctrl = HybridController(cfg)
    ctrl.reset(traj)
    rng = np.random.default_rng(seed)
    T = traj.as_matrices()[0]
    T[2, 3] += 0.004  # start 4 mm above the surface z = 0
    log: dict[str, list] = {"t": [], "f": [], "ff": [], "x": [], "phase": []}
    status, k = ControlStatus.WORKING, 0
    while status is ControlStatus.WORKING:
        t = k / rate_hz
        pen = -T[2, 3]  # the surface z = 0 pushes along +z = -tool z
        f = k_e * pen if pen > 0 else 0.0
        w = np.zeros(6)
        w[2] = -f + rng.normal(0.0, noise_n)
        status = ctrl.step(T, w, t)
        for key, val in (("t", t), ("f", -w[2]), ("ff", ctrl.force_z_filtered_n)):
            log[key].append(val)
        log["x"].append(ctrl.adm_offset_m)
        log["phase"].append(ctrl.phase)
        T = ctrl.command.copy()
        k += 1
    if status is ControlStatus.FAULT:
        raise RuntimeError(f"controller fault: {ctrl.fault_reason}: {ctrl.fault_message}")
    out = {key: np.array(v) for key, v in log.items() if key != "phase"}
    out["phase"] = log["phase"]
    out["cfg"] = cfg
    return out


def main(out: Path, k_e: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for rate, color in ((100.0, "tab:blue"), (500.0, "tab:orange")):
        log = simulate(k_e, rate, noise_n=0.5)
        cfg = log["cfg"]
        axes[0].plot(log["t"], log["f"], color=color, lw=0.6, alpha=0.5)
        axes[0].plot(log["t"], log["ff"], color=color, lw=1.5, label=f"{rate:.0f} Hz (filtered)")
        axes[1].plot(log["t"], 1e3 * log["x"], color=color, label=f"{rate:.0f} Hz")
        phases = log["phase"]
        for ph, ls in ((Phase.TRACK, "--"), (Phase.RETRACT, ":")):
            i = next(j for j, p in enumerate(phases) if p is ph)
            axes[0].axvline(log["t"][i], color=color, ls=ls, lw=0.8)
    axes[0].axhline(cfg.force_setpoint_n, color="k", lw=0.8, label="F_des")
    axes[0].axhline(cfg.max_force_n, color="tab:red", lw=0.8, label="over-force limit")
    axes[0].set_ylabel("contact force F_z [N]")
    axes[0].set_title(
        f"spring k_e = {k_e:.0f} N/m; admittance m = {cfg.mass_kg} kg, "
        f"b = {cfg.damping_nspm} N s/m, k = {cfg.stiffness_npm} N/m\n"
        "thin: raw force with 0.5 N noise; dashed: TRACK starts; dotted: RETRACT starts",
        fontsize=9,
    )
    axes[0].legend(fontsize=8)
    axes[1].set_ylabel("admittance offset x [mm]")
    axes[1].set_xlabel("time [s]")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(out, buf.getvalue())
    print(f"wrote {out}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/examples/force_control_spring.png"))
    parser.add_argument("--k", type=float, default=1e4, help="spring stiffness [N/m]")
    args = parser.parse_args()
    main(args.out, args.k)
