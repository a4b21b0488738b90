"""The paper's curved-surface table (Table II) through the Pinocchio UR7e executor.

For each surface (a convex and a concave cylinder) and material (ketchup, peanut
butter) it runs ``trials`` seeded episodes of complex layouts: the stain lives in the
surface's own (u, v) chart (the proxy's work area), the wrist camera sees it projected
along the capture axis, the planner plans in the image as on a plane, ASPI maps the
stroke onto the cylinder, the simulated UR7e executes it under the hybrid controller
against the contact model, and the TCP path it really pressed along drives the proxy.

Beside the CS (mean +- std over trials, as in the paper) it reports the execution
quality ASPI and the controller are responsible for:

- **force error**: RMS of ``|F_n - F_des|`` [N] of the true normal force over every
  control cycle after contact has settled (``PinocchioConfig.settle_s`` after first
  contact, tracking phase);
- **normal alignment**: the angle [deg] between the tool z axis and ``-n`` at the
  contact point over the same cycles (mean and worst).

``pushwiper eval --table curved`` calls :func:`curved_table`.
"""

from __future__ import annotations

import math
import pickle
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pushwiper._validate import positive
from pushwiper.errors import InvalidInputError
from pushwiper.eval_stats import sample_std
from pushwiper.frames import CaptureFrame, default_capture_pose
from pushwiper.paper import CURVED_TRIALS_PER_MATERIAL, FORCE_SETPOINT_N, Q_TH_PX, TABLE_II_CURVED
from pushwiper.stop_rule import Q_TH_SHAPE

SURFACE_KINDS = ("convex", "concave")
#: Also accepted by :func:`curved_surface` / :func:`curved_table`: the flat control case.
CONTROL_KINDS = ("plane",)
#: The paper's Table II (CS mean +- std), for side-by-side printing.
PAPER_CURVED = TABLE_II_CURVED


def curved_surface(kind: str, radius_m: float = 0.5, T_base_cap: np.ndarray | None = None):
    """A cylinder under the capture pose whose axis runs along the capture y axis.

    ``"convex"``: a pipe whose top line passes through the table point under the camera
    (base z = 0); ``"concave"``: a trough whose bottom line passes there; ``"plane"``: the
    table itself (the flat control case, same pipeline).
    """
    from pushwiper.surfaces import Cylinder, Plane

    if kind not in SURFACE_KINDS + CONTROL_KINDS:
        raise InvalidInputError(
            f"kind must be one of {SURFACE_KINDS + CONTROL_KINDS}, got {kind!r}"
        )
    r = positive(radius_m, "radius_m")
    T = default_capture_pose() if T_base_cap is None else np.asarray(T_base_cap, dtype=float)
    # the table point under the camera, base z = 0
    look = T[:3, 2]
    if look[2] > -1e-6:
        raise InvalidInputError("the capture pose must look down at the table")
    apex = T[:3, 3] + (T[2, 3] / -look[2]) * look
    up = np.array([0.0, 0.0, 1.0])
    if kind == "plane":
        return Plane.facing(T, float(np.dot(apex - T[:3, 3], look)))
    centre = apex - r * up if kind == "convex" else apex + r * up
    return Cylinder(centre, T[:3, 1], r, convex=(kind == "convex"))


@dataclass
class CurvedCell:
    """Results of one (surface, material) cell."""

    surface: str
    material: str
    cs: list[float] = field(default_factory=list)
    force_rms_n: list[float] = field(default_factory=list)
    alignment_mean_deg: list[float] = field(default_factory=list)
    alignment_max_deg: list[float] = field(default_factory=list)
    strokes: list[int] = field(default_factory=list)
    sim_time_s: list[float] = field(default_factory=list)

    @staticmethod
    def _ms(v: list[float]) -> tuple[float, float]:
        a = np.asarray(v, dtype=float)
        a = a[np.isfinite(a)]
        return (float(a.mean()), sample_std(a)) if a.size else (math.nan, math.nan)

    @property
    def cs_mean_std(self) -> tuple[float, float]:
        return self._ms(self.cs)

    def to_dict(self) -> dict:
        return {
            "surface": self.surface,
            "material": self.material,
            "cs": self.cs,
            "cs_mean": self.cs_mean_std[0],
            "cs_std": self.cs_mean_std[1],
            "force_rms_n": self.force_rms_n,
            "alignment_mean_deg": self.alignment_mean_deg,
            "alignment_max_deg": self.alignment_max_deg,
            "strokes": self.strokes,
            "sim_time_s": self.sim_time_s,
        }


@dataclass
class CurvedTable:
    """The curved-surface table: cells by (surface, material) plus per-surface averages."""

    cells: dict[tuple[str, str], CurvedCell]
    settings: dict

    def average(self, surface: str) -> CurvedCell:
        """All trials of ``surface`` pooled (the paper's "Avg" column)."""
        out = CurvedCell(surface, "avg")
        for (s, _), c in self.cells.items():
            if s == surface:
                for name in (
                    "cs",
                    "force_rms_n",
                    "alignment_mean_deg",
                    "alignment_max_deg",
                    "strokes",
                    "sim_time_s",
                ):
                    getattr(out, name).extend(getattr(c, name))
        return out

    def to_dict(self) -> dict:
        surfaces = sorted({s for s, _ in self.cells})
        return {
            "settings": self.settings,
            "cells": [c.to_dict() for c in self.cells.values()],
            "averages": [self.average(s).to_dict() for s in surfaces],
        }

    def format(self) -> str:
        """Plain-text table: CS mean +- std, force RMS error, normal alignment; paper beside."""
        lines = [
            f"{'surface':8s} {'material':14s} {'CS (proxy)':>15s} {'CS (paper)':>15s} "
            f"{'|F-Fd| rms [N]':>15s} {'align mean/max [deg]':>21s} {'strokes':>8s}"
        ]
        surfaces = [s for s in SURFACE_KINDS + CONTROL_KINDS if any(k[0] == s for k in self.cells)]
        for s in surfaces:
            cells = [c for (ss, _), c in self.cells.items() if ss == s] + [self.average(s)]
            for c in cells:
                m, sd = c.cs_mean_std
                pm = PAPER_CURVED.get((s, c.material))
                paper = f"{pm[0]:6.2f} +- {pm[1]:5.2f}" if pm else ""
                f_m, f_s = c._ms(c.force_rms_n)
                a_m, _ = c._ms(c.alignment_mean_deg)
                a_x = float(np.nanmax(c.alignment_max_deg)) if c.alignment_max_deg else math.nan
                lines.append(
                    f"{s:8s} {c.material:14s} {m:6.2f} +- {sd:5.2f} {paper:>15s} "
                    f"{f_m:7.3f} +- {f_s:5.3f} {a_m:9.4f} / {a_x:8.4f} {np.mean(c.strokes):8.1f}"
                )
        return "\n".join(lines)


def trial_statistics(reports) -> dict[str, float]:
    """Force RMS error [N] and normal alignment [deg] pooled over settled cycles of reports."""
    f_err, align = [], []
    for r in reports:
        settled = np.asarray(r.extra.get("settled", []), dtype=bool)
        if settled.size == 0 or not settled.any():
            continue
        f_err.append(
            np.asarray(r.extra["true_force_n"])[settled]
            - r.extra.get("force_setpoint_n", FORCE_SETPOINT_N)
        )
        align.append(np.asarray(r.extra["normal_alignment_rad"])[settled])
    if not f_err:
        return {
            "force_rms_n": math.nan,
            "alignment_mean_deg": math.nan,
            "alignment_max_deg": math.nan,
        }
    fe, al = np.concatenate(f_err), np.degrees(np.concatenate(align))
    return {
        "force_rms_n": float(np.sqrt(np.mean(fe**2))),
        "alignment_mean_deg": float(np.nanmean(al)),
        "alignment_max_deg": float(np.nanmax(al)),
    }


def run_trial(
    surface_kind: str,
    material: str,
    seed: int,
    *,
    planner,
    layout: str = "complex",
    radius_m: float = 0.5,
    max_strokes: int = 25,
    q_th_px: int = Q_TH_PX,
    q_th_shape: tuple[int, int] | None = Q_TH_SHAPE,
    post_process: bool = False,
    run_dir: str | Path | None = None,
):
    """One curved-surface episode; returns ``(CleaningResult, statistics dict)``."""
    from pushwiper.registry import load_executor
    from pushwiper.runner import clean

    factory = load_executor("pinocchio")
    T_cap = factory.default_capture_pose()
    surface = curved_surface(surface_kind, radius_m, T_cap)
    ex = factory.on_surface(
        surface,
        seed=seed,
        layout=layout,
        material=material,
        camera_frame=CaptureFrame.orthographic(),
        T_base_cap=T_cap,
    )
    res = clean(
        ex,
        planner,
        q_th_px=q_th_px,
        q_th_shape=q_th_shape,
        max_strokes=max_strokes,
        post_process=post_process,
        run_dir=run_dir,
        meta={"surface": surface_kind, "material": material, "layout": layout, "seed": seed},
    )
    return res, trial_statistics(res.reports)


def _trial(spec: tuple):
    """One trial of :func:`curved_table` from its picklable spec (a pool's task)."""
    from pushwiper.planning import load_planner

    surface, material, _i, planner, planner_kw, seed, trial_kw = spec
    return run_trial(
        surface, material, seed, planner=load_planner(planner)(**planner_kw), **trial_kw
    )


def _run_trials(specs: list[tuple], jobs: int, progress) -> list[tuple]:
    """``(result, stats)`` of every spec, in ``specs`` order."""
    from pushwiper._workers import pool_map

    if jobs > 1 and len(specs) > 1:
        try:
            pickle.dumps(specs)
        except Exception as exc:  # a lambda, an open env, a module ...
            raise InvalidInputError(
                f"planner_kwargs must be picklable to run trials in worker processes "
                f"(jobs={jobs}): {type(exc).__name__}: {exc}; pass jobs=1 to keep them in "
                "this process"
            ) from exc

    def finished(k: int, result: tuple) -> None:
        if progress is not None:
            progress(*specs[k][:3], *result)

    return pool_map(_trial, specs, jobs, finished)


def curved_table(
    *,
    surfaces: tuple[str, ...] = SURFACE_KINDS,
    materials: tuple[str, ...] = ("ketchup", "peanut_butter"),
    trials: int = CURVED_TRIALS_PER_MATERIAL,
    layout: str = "complex",
    planner: str = "policy",
    planner_kwargs: dict | None = None,
    seed: int = 0,
    radius_m: float = 0.5,
    max_strokes: int = 25,
    q_th_px: int = Q_TH_PX,
    q_th_shape: tuple[int, int] | None = Q_TH_SHAPE,
    post_process: bool = False,
    run_root: str | Path | None = None,
    progress=None,
    jobs: int = 1,
) -> CurvedTable:
    """Reproduce the paper's curved-surface table in the proxy.

    Args:
        surfaces: subset of ``("convex", "concave")``, optionally with ``"plane"`` (the
            same pipeline on the flat table, as a control).
        materials: proxy material names.
        trials: episodes per (surface, material) (paper: 5).
        layout: layout kind (paper: complex).
        planner: planner name for :func:`pushwiper.planning.make_planner`.
        planner_kwargs: keyword arguments of the planner (``seed`` is set per trial);
            picklable when ``jobs > 1``.
        seed: base seed; trial ``i`` uses layout seed ``seed + i`` (the same layouts on
            both surfaces and for both materials).
        radius_m: cylinder radius [m].
        max_strokes, q_th_px, q_th_shape, post_process: passed to
            :func:`pushwiper.runner.clean`.
        run_root: if given, every trial logs a run folder under it.
        progress: optional callable ``(surface, material, trial, result, stats)``, called
            as each trial finishes (in this process; in completion order when ``jobs > 1``).
        jobs: trials run at once, each in a process of its own when > 1 (the library's
            spawn pool, one OpenMP thread a worker).  Every trial is seeded on its own,
            so the table does not depend on ``jobs``.
    """
    import inspect

    from pushwiper.planning import load_planner

    factory = load_planner(planner)
    if planner == "teacher":
        raise InvalidInputError(
            "the look-ahead teacher plans in copies of a flat proxy episode; the curved "
            "table runs the planners that see only the camera's mask"
        )
    # a planner that rebuilds a proxy from the mask (policy_proxy, policy_guard) is told
    # the stain's material, as a robot would be, and sees the scene through the camera
    takes_material = "material" in inspect.signature(factory).parameters
    for s in surfaces:
        if s not in SURFACE_KINDS + CONTROL_KINDS:
            raise InvalidInputError(
                f"surfaces must be drawn from {SURFACE_KINDS + CONTROL_KINDS}, got {s!r}"
            )
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise InvalidInputError(f"trials must be an integer >= 1, got {trials!r}")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise InvalidInputError(f"jobs must be an integer >= 1, got {jobs!r}")
    specs = []
    for s in surfaces:
        for m in materials:
            for i in range(trials):
                kw = dict(planner_kwargs or {})
                kw.setdefault("seed", seed + i)
                if takes_material:
                    kw.setdefault("material", m)
                run_dir = None if run_root is None else Path(run_root) / f"{s}_{m}_{i:02d}"
                trial_kw = {
                    "layout": layout,
                    "radius_m": radius_m,
                    "max_strokes": max_strokes,
                    "q_th_px": q_th_px,
                    "q_th_shape": q_th_shape,
                    "post_process": post_process,
                    "run_dir": run_dir,
                }
                specs.append((s, m, i, planner, kw, seed + i, trial_kw))
    cells = {(s, m): CurvedCell(s, m) for s in surfaces for m in materials}
    for (s, m, *_), (res, stats) in zip(specs, _run_trials(specs, jobs, progress), strict=True):
        cell = cells[(s, m)]
        cell.cs.append(res.cs)
        cell.force_rms_n.append(stats["force_rms_n"])
        cell.alignment_mean_deg.append(stats["alignment_mean_deg"])
        cell.alignment_max_deg.append(stats["alignment_max_deg"])
        cell.strokes.append(res.n_strokes)
        cell.sim_time_s.append(res.sim_time_s)
    settings = {
        "trials": trials,
        "layout": layout,
        "planner": planner,
        "seed": seed,
        "radius_m": radius_m,
        "max_strokes": max_strokes,
        "q_th_px": q_th_px,
        "q_th_shape": None if q_th_shape is None else list(q_th_shape),
        "post_process": post_process,
    }
    return CurvedTable(cells, settings)


__all__ = [
    "CONTROL_KINDS",
    "PAPER_CURVED",
    "SURFACE_KINDS",
    "CurvedCell",
    "CurvedTable",
    "curved_surface",
    "curved_table",
    "run_trial",
]
