"""ASPI on curved surfaces: one planar stroke, mapped onto a convex and a concave cylinder.

The same 16 capture-plane actions (what the policy outputs) become 6D tool trajectories
on two surfaces; every sample lies on the surface and the tool z axis is -n there.
Writes ``runs/examples/aspi_curved_surfaces.png`` (3D views with the surface normals drawn).

    python examples/03_aspi_curved_surfaces.py [--out runs/examples/aspi_curved_surfaces.png]
"""

from __future__ import annotations

import argparse
import io
import math
from pathlib import Path

import numpy as np

from pushwiper import aspi
from pushwiper._io import atomic_write_bytes
from pushwiper.frames import default_capture_pose
from pushwiper.stroke import Stroke
from pushwiper.surfaces import Cylinder


def main(out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    T = default_capture_pose()
    th = np.linspace(0.0, math.pi, 16)
    stroke = Stroke(np.column_stack((0.12 * np.cos(th), 0.09 * np.sin(th) - 0.03, 0.5 * th)))
    r = 0.25
    surfaces = {
        "convex cylinder (r = 0.25 m)": Cylinder(np.array([0.45, 0.0, -r]), T[:3, 1], r),
        "concave cylinder (r = 0.25 m)": Cylinder(np.array([0.45, 0.0, r]), T[:3, 1], r, False),
    }
    fig = plt.figure(figsize=(12, 5.5))
    for k, (name, surf) in enumerate(surfaces.items()):
        traj = aspi.interpolate(stroke, T, surf)
        p, z = traj.positions, traj.tool_z()
        on = np.abs(surf.distance(p)).max()
        m = -surf.normals(p)
        ang = np.arctan2(np.linalg.norm(np.cross(z, m), axis=1), np.einsum("ij,ij->i", z, m)).max()
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        # the surface patch under the work area
        xs = np.linspace(0.25, 0.65, 30)
        phis = np.linspace(-0.8, 0.8, 30)
        X, PHI = np.meshgrid(xs, phis)
        uv = np.column_stack(((X - 0.45).ravel(), (r * PHI).ravel()))
        S = surf.point_at(uv).reshape(30, 30, 3)
        ax.plot_surface(S[..., 0], S[..., 1], S[..., 2], alpha=0.25, color="tab:gray")
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color="tab:blue", lw=2, label="ASPI trajectory")
        wp = aspi.poses_from_actions(stroke.actions, T, surf)[:, :3, 3]
        ax.scatter(wp[:, 0], wp[:, 1], wp[:, 2], color="k", s=12, label="actions on surface")
        idx = np.linspace(0, len(traj) - 1, 25).astype(int)
        n = -z[idx]
        ax.quiver(*p[idx].T, *n.T, length=0.04, color="tab:red", label="normal n = -tool z")
        ax.set_title(f"{name}\nmax |dist| {on:.1e} m, max angle(z, -n) {ang:.1e} rad")
        ax.set_xlabel("base x [m]")
        ax.set_ylabel("base y [m]")
        ax.set_zlabel("base z [m]")
        ax.set_box_aspect((1, 1, 0.6))
        ax.view_init(elev=25, azim=-60)
        if k == 0:
            ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=85)
    plt.close(fig)
    atomic_write_bytes(out, buf.getvalue())
    print(f"wrote {out}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/examples/aspi_curved_surfaces.png"))
    main(parser.parse_args().out)
