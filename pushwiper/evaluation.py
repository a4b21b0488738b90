"""Evaluation harness: the paper's experiments reproduced in the pymunk stain proxy.

Tables (``EvalConfig.tables``):

- ``main`` (paper Table I): FC, PO and Push-Wiper on ketchup and peanut butter, simple
  and complex layouts, ``trials`` distinct seeded layouts per cell.  Matched time budget
  as in the paper: Push-Wiper gathers until the stain is below ``q_th`` (or its stroke
  cap); its completion time ``T`` [simulated s] is the case's budget.  Each baseline then
  runs as many full trajectories as fit in ``T`` (each followed by a sponge scrape; a
  trajectory that ends after ``T`` does not count) and reports the best CS at any
  stopping point within ``T``.
- ``unseen``: Push-Wiper only, zero-shot, on solid disks (CS 100 iff one region), a liquid
  spill and the two unseen sauces (pepper and oyster; pooled they are the paper's CVS),
  complex layouts.
- ``post``: Push-Wiper's CS before and after the post-processing phase.
- ``curved``: delegated to :func:`pushwiper.curved_eval.curved_table`.

Every trial's seed is derived from ``(seed, table, material, layout, trial)`` only (never
from worker order), so results are identical whatever ``jobs`` is.  Times are simulated
seconds of the proxy (trajectory + approach/retract + scraping + capture/planning).
"""

from __future__ import annotations

import hashlib
import logging
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from pushwiper.errors import InvalidInputError, UnknownNameError
from pushwiper.paper import PAPER, Q_TH_PX, RUNTIME_S
from pushwiper.sim.materials import TRAINING_MATERIALS

logger = logging.getLogger(__name__)

TABLES = ("main", "unseen", "post", "curved")
MAIN_METHODS = ("fc", "po", "push_wiper")
METHOD_LABELS = {"fc": "Full-Cover (FC)", "po": "PushAll-Onetime (PO)", "push_wiper": "Push-Wiper"}
LAYOUTS = ("simple", "complex")
UNSEEN_MATERIALS = ("solid", "liquid", "pepper_sauce", "oyster_sauce")
CVS_MATERIALS = ("pepper_sauce", "oyster_sauce")


@dataclass(frozen=True)
class EvalConfig:
    """What to evaluate and how.

    Attributes:
        tables: subset of ``("main", "unseen", "post", "curved")``.
        trials: trials per table cell (paper: 10; the post table uses ``post_trials``).
        post_trials: trials per material of the post-processing ablation (paper: 5;
            None = ``max(1, trials // 2)``).
        seed: base seed; every trial's seed is derived from it.
        jobs: worker processes (1 = in this process).
        max_strokes: Push-Wiper's stroke cap per gathering phase.
        max_baseline_trajectories: safety cap on baseline trajectories per case.
        q_th_px: gathering stops below this many stain pixels (paper: 100).
        push_wiper: planner name for Push-Wiper (``"policy"`` = the shipped checkpoint,
            ``"expert"`` = the scripted demonstrator, ``"teacher"`` = the look-ahead
            teacher of :mod:`pushwiper.teacher`, which simulates its candidates in copies
            of the case's proxy episode).
        po: ``"po"`` (the PO checkpoint) or ``"po_synth"`` (the synthesis tool directly).
        fc: planner name of the Full-Cover baseline.
        strip_case: (material, layout, trial) whose masks per step are kept for the strip.
        sim_overrides: ``((field, value), ...)`` of :class:`pushwiper.sim.SimConfig` for
            every case (sensitivity studies: ``(("face_carry", False),)``).
        material_scales: ``((parameter, factor), ...)`` multiplying parameters of every
            case's material (``(("yield_stress_pa", 2.0),)``); never used for the frozen
            defaults, only for scripts/sensitivity.py.
    """

    tables: tuple[str, ...] = ("main", "unseen", "post")
    trials: int = 10
    post_trials: int | None = None
    seed: int = 0
    jobs: int = 1
    max_strokes: int = 25
    max_baseline_trajectories: int = 60
    q_th_px: int = Q_TH_PX
    push_wiper: str = "policy"
    po: str = "po"
    fc: str = "fc"
    strip_case: tuple[str, str, int] = ("peanut_butter", "complex", 0)
    sim_overrides: tuple[tuple[str, object], ...] = ()
    material_scales: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        from dataclasses import fields as dc_fields

        from pushwiper.sim.config import SimConfig
        from pushwiper.sim.materials import Material

        sim_names = {f.name for f in dc_fields(SimConfig)}
        overrides = tuple((str(k), v) for k, v in self.sim_overrides)
        bad = [k for k, _ in overrides if k not in sim_names]
        if bad:
            raise InvalidInputError(f"sim_overrides: unknown SimConfig field(s) {bad}")
        SimConfig(**dict(overrides))  # validates the values
        object.__setattr__(self, "sim_overrides", overrides)
        mat_names = {f.name for f in dc_fields(Material) if f.type == "float"}
        scales = tuple((str(k), float(v)) for k, v in self.material_scales)
        bad = [k for k, _ in scales if k not in mat_names]
        if bad:
            raise InvalidInputError(
                f"material_scales: not a float material parameter: {bad}; known: "
                f"{sorted(mat_names)}"
            )
        if any(not (f > 0 and np.isfinite(f)) for _, f in scales):
            raise InvalidInputError(f"material_scales factors must be finite and > 0: {scales}")
        object.__setattr__(self, "material_scales", scales)
        tables = tuple(self.tables)
        bad = [t for t in tables if t not in TABLES]
        if bad or not tables:
            raise InvalidInputError(f"tables must be a non-empty subset of {TABLES}, got {tables}")
        object.__setattr__(self, "tables", tables)
        for name in ("trials", "jobs", "max_strokes", "max_baseline_trajectories", "q_th_px"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InvalidInputError(f"{name} must be an integer >= 1, got {v!r}")
        if self.post_trials is not None and (
            isinstance(self.post_trials, bool)
            or not isinstance(self.post_trials, int)
            or self.post_trials < 1
        ):
            raise InvalidInputError(
                f"post_trials must be None or an integer >= 1, got {self.post_trials!r}"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InvalidInputError(f"seed must be an integer >= 0, got {self.seed!r}")
        if self.push_wiper not in ("policy", "expert", "teacher"):
            raise InvalidInputError(
                f"push_wiper must be 'policy', 'expert' or 'teacher', got {self.push_wiper!r}"
            )
        if self.po not in ("po", "po_synth"):
            raise InvalidInputError(f"po must be 'po' or 'po_synth', got {self.po!r}")

    @property
    def n_post_trials(self) -> int:
        return self.post_trials if self.post_trials is not None else max(1, self.trials // 2)

    @classmethod
    def quick(cls, **overrides) -> EvalConfig:
        """Seconds, not minutes: one trial per cell, a few strokes."""
        base = {"trials": 1, "post_trials": 1, "max_strokes": 4, "max_baseline_trajectories": 4}
        return cls(**{**base, **overrides})


def derive_seed(base: int, *keys: object) -> int:
    """A 31-bit seed from a base seed and keys (stable across processes and runs)."""
    text = repr((int(base), *(str(k) for k in keys))).encode()
    return int.from_bytes(hashlib.sha256(text).digest()[:4], "little") & 0x7FFFFFFF


# ---------------------------------------------------------------------------------------
# One case: a layout, a material, and the methods run on it
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One evaluation case (picklable; everything a worker needs)."""

    table: str
    material: str
    layout: str
    trial: int
    layout_seed: int
    methods: tuple[str, ...]
    config: EvalConfig
    keep_masks: bool = False
    post: bool = False


@dataclass
class Episode:
    """One method on one case.

    ``curve`` holds ``(time_s, cs, stain_px)`` at every stopping point (after each
    trajectory + scrape), the first entry being the start ``(0, 0, N_before)``.
    """

    method: str
    cs: float
    cs_final: float
    time_s: float
    strokes: int
    completed: bool
    budget_s: float | None
    curve: list[tuple[float, float, int]]
    wall_s: float
    cs_post: float | None = None
    time_post_s: float | None = None
    masks: list[np.ndarray] | None = field(default=None, repr=False)
    cs_at_horizon: float | None = None


def _score(before: np.ndarray, after: np.ndarray, material: str) -> float:
    from pushwiper.mask import cleaning_score, solid_cleaning_score

    if material == "solid":  # K as the detector counts it (specks below its minimum dropped)
        from pushwiper.mask import DetectorConfig

        return solid_cleaning_score(after, min_area=DetectorConfig.min_area_px)
    return cleaning_score(before, after)


def make_method_planner(method: str, config: EvalConfig, seed: int):
    """The planner object for a method name of the harness."""
    if method == "push_wiper":
        name = config.push_wiper
    elif method == "po":
        name = config.po
    elif method == "fc":
        name = config.fc
    else:
        raise UnknownNameError(f"unknown method {method!r}; known: {', '.join(MAIN_METHODS)}")
    if name == "po":
        from pushwiper.baselines.po import POPlanner

        return POPlanner(seed=seed, num_threads=1)
    if name == "po_synth":
        from pushwiper.baselines.po import POSynthPlanner

        return POSynthPlanner()
    if name == "fc":
        from pushwiper.baselines.full_cover import FullCoverPlanner

        return FullCoverPlanner()
    if name == "policy":
        from pushwiper.policy.planner import Planner

        return Planner(seed=seed, num_threads=1)
    if name == "expert":
        from pushwiper.expert import ExpertPlanner

        return ExpertPlanner(seed=seed)
    if name == "teacher":
        from pushwiper.teacher import LookaheadTeacher

        return LookaheadTeacher(seed=seed)  # bound to the case's episode in run_case
    from pushwiper.planning import make_planner

    return make_planner(name, seed=seed)


class _Recorder:
    """Executor wrapper that records every observation: (time [s] since the first
    observation, CS [%], stain pixels) and optionally the masks.  Everything else is
    delegated to the wrapped executor."""

    def __init__(self, executor, material: str, keep_masks: bool) -> None:
        self._executor = executor
        self._material = material
        self._keep = keep_masks
        self.initial: np.ndarray | None = None
        self.t0 = 0.0
        self.points: list[tuple[float, float, int]] = []
        self.masks: list[np.ndarray] = []

    def observe(self):
        obs = self._executor.observe()
        mask = np.asarray(obs.mask, dtype=bool)
        t = float(self._executor.elapsed_s)
        if self.initial is None:
            self.initial, self.t0 = mask.copy(), t
            cs = 0.0
        else:
            cs = _score(self.initial, mask, self._material)
        self.points.append((t - self.t0, cs, int(np.count_nonzero(mask))))
        if self._keep:
            self.masks.append(mask.copy())
        return obs

    def execute(self, trajectory):
        return self._executor.execute(trajectory)

    def run_primitive(self, primitive):
        return self._executor.run_primitive(primitive)

    @property
    def elapsed_s(self) -> float:
        return float(self._executor.elapsed_s)

    def close(self) -> None:
        self._executor.close()

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._executor, name)


def run_episode(
    executor,
    planner,
    *,
    material: str,
    budget_s: float | None = None,
    max_strokes: int = 25,
    q_th_px: int = Q_TH_PX,
    keep_masks: bool = False,
    post: bool = False,
    method: str = "",
    horizon_s: float = RUNTIME_S,
    q_th_shape: tuple[int, int] | None = (96, 96),
) -> tuple[Episode, dict]:
    """Run the re-observe -> plan -> execute -> scrape loop (:func:`pushwiper.runner.clean`).

    ``executor`` holds a fresh seeded episode.  Without ``budget_s`` (Push-Wiper): until
    fewer than ``q_th_px`` stain pixels remain, the planner finds nothing to clean, or
    ``max_strokes``; ``cs`` is the final CS of the gathering phase, and with ``post`` the
    post-processing phase runs afterwards (``cs_post``).  With ``budget_s`` (baselines):
    trajectories run while they fit; a stopping point (observation after a trajectory and
    its scrape) later than the budget does not count; ``cs`` is the best CS at any
    stopping point within the budget.  The first trajectory counts even if it alone
    overruns (``info["overrun_first"]``).

    ``cs_at_horizon``: CS at ``horizon_s`` simulated seconds (the paper's mean run time,
    130 s), the same for every method: the CS of the last stopping point within it (the
    best one for a budgeted baseline, which then runs for ``max(budget_s, horizon_s)``).
    """
    from pushwiper.runner import clean

    t_wall = time.perf_counter()
    rec = _Recorder(executor, material, keep_masks)

    def score(before: np.ndarray, after: np.ndarray) -> float:
        return _score(before, after, material)

    result = clean(
        rec,
        planner,
        q_th_px=q_th_px,
        q_th_shape=q_th_shape,
        max_strokes=max_strokes,
        time_budget_s=None if budget_s is None else max(budget_s, horizon_s),
        post_process=post,
        score=score,
    )
    n_gather = result.n_strokes + 1
    curve = rec.points[:n_gather]
    within = [c[1] for c in curve[1:] if c[0] <= horizon_s + 1e-9]
    if not within:
        cs_h = 0.0
    else:
        cs_h = max(within) if budget_s is not None else within[-1]
    low = result.stop_pixels[:n_gather]
    masks = rec.masks[:n_gather] if keep_masks else None
    overrun_first = False
    if budget_s is not None:  # stopping points are in time order: keep the prefix within T
        n_ok = 1 + sum(1 for c in curve[1:] if c[0] <= budget_s + 1e-9)
        if n_ok == 1 and len(curve) > 1:  # even the first trajectory overran
            n_ok, overrun_first = 2, True
        curve = curve[:n_ok]
        low = low[:n_ok]
        masks = masks[:n_ok] if masks is not None else None
    scores = [c[1] for c in curve[1:]]
    cs_final = scores[-1] if scores else 0.0
    cs = max(scores) if (budget_s is not None and scores) else cs_final
    ep = Episode(
        method=method,
        cs=float(cs),
        cs_final=float(cs_final),
        time_s=float(curve[-1][0]),
        strokes=len(curve) - 1,
        completed=bool(low[-1] < q_th_px),
        budget_s=budget_s,
        curve=curve,
        wall_s=time.perf_counter() - t_wall,
        masks=masks,
        cs_at_horizon=float(cs_h),
    )
    if post and result.cs_after_post is not None:
        ep.cs_post = float(result.cs_after_post)
        ep.time_post_s = float(result.sim_time_s - result.gathering_time_s)
    return ep, {"overrun_first": overrun_first, "stop_reason": result.stop_reason}


def _seed_globals(seed: int) -> None:
    import random

    random.seed(seed)
    if "torch" in sys.modules:
        import torch

        torch.manual_seed(seed)
        torch.set_num_threads(1)


def make_case_executor(case: Case):
    """A fresh proxy executor holding the case's seeded layout and material."""
    from pushwiper.executors.sim import SimExecutor

    cfg = case.config
    material: object = case.material
    config = None
    if cfg.sim_overrides:
        from pushwiper.sim import SimConfig

        config = SimConfig(**dict(cfg.sim_overrides))
    if cfg.material_scales:
        from pushwiper.sim import get_material

        base = get_material(case.material)
        material = base.replace(**{k: getattr(base, k) * f for k, f in cfg.material_scales})
    return SimExecutor(config=config, layout=case.layout, material=material, seed=case.layout_seed)


def run_case(case: Case, executor_factory: Callable[[Case], object] | None = None) -> dict:
    """Run every method of ``case`` on the same seeded layout (a worker's unit of work)."""
    cfg = case.config
    factory = executor_factory or make_case_executor
    out: dict = {
        "table": case.table,
        "material": case.material,
        "layout": case.layout,
        "trial": case.trial,
        "layout_seed": case.layout_seed,
        "episodes": {},
    }
    budget = None
    for method in case.methods:  # push_wiper first: it sets the budget
        seed = derive_seed(case.layout_seed, method)
        planner = make_method_planner(method, cfg, seed)
        _seed_globals(seed)
        is_pw = method == "push_wiper"
        executor = factory(case)
        from pushwiper.teacher import LookaheadTeacher

        if isinstance(planner, LookaheadTeacher):  # it plans in copies of this episode
            planner.bind(executor)
        try:
            ep, extra = run_episode(
                executor,
                planner,
                material=case.material,
                budget_s=None if is_pw else budget,
                max_strokes=cfg.max_strokes if is_pw else cfg.max_baseline_trajectories,
                q_th_px=cfg.q_th_px,
                keep_masks=case.keep_masks,
                post=is_pw and case.post,
                method=method,
            )
        finally:
            executor.close()
        if is_pw:
            budget = max(ep.time_s, 1e-6)
        rec = asdict(ep)
        masks = rec.pop("masks")
        if masks is not None:
            rec["masks_packed"] = [np.packbits(m).tobytes() for m in masks]
            rec["mask_shape"] = list(masks[0].shape)
        rec.update(extra)
        out["episodes"][method] = rec
    return out


def build_cases(config: EvalConfig) -> list[Case]:
    """Every case of the requested tables (curved excluded), in a fixed order."""
    cases: list[Case] = []
    strip = config.strip_case
    if "main" in config.tables:
        for material in TRAINING_MATERIALS:
            for layout in LAYOUTS:
                for trial in range(config.trials):
                    cases.append(
                        Case(
                            "main",
                            material,
                            layout,
                            trial,
                            derive_seed(config.seed, "main", material, layout, trial),
                            ("push_wiper", "fc", "po"),
                            config,
                            keep_masks=(material, layout, trial) == tuple(strip),
                        )
                    )
    if "unseen" in config.tables:
        for material in UNSEEN_MATERIALS:
            layout = "solid" if material == "solid" else "complex"
            n = config.trials
            if material in CVS_MATERIALS:  # the paper's 10 CVS trials: half each sauce
                n = max(1, math.ceil(config.trials / 2))
            for trial in range(n):
                cases.append(
                    Case(
                        "unseen",
                        material,
                        layout,
                        trial,
                        derive_seed(config.seed, "unseen", material, layout, trial),
                        ("push_wiper",),
                        config,
                    )
                )
    if "post" in config.tables:
        for material in TRAINING_MATERIALS:
            for trial in range(config.n_post_trials):
                cases.append(
                    Case(
                        "post",
                        material,
                        "complex",
                        trial,
                        derive_seed(config.seed, "post", material, "complex", trial),
                        ("push_wiper",),
                        config,
                        post=True,
                    )
                )
    return cases


def _worker_init() -> None:
    import os

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def run_cases(
    cases: Sequence[Case],
    *,
    jobs: int = 1,
    progress: bool = True,
    on_result: Callable[[int, dict], None] | None = None,
) -> list[dict]:
    """Run cases (in a spawn process pool when ``jobs > 1``); results in ``cases`` order."""
    from pushwiper._deps import is_available

    results: list[dict | None] = [None] * len(cases)

    def done(i: int) -> None:
        c = cases[i]
        cs = {m: e.get("cs") for m, e in results[i].get("episodes", {}).items()}
        logger.info(
            "case %d/%d done: %s %s %s trial %d, CS %s",
            sum(r is not None for r in results),
            len(cases),
            c.table,
            c.material,
            c.layout,
            c.trial,
            ", ".join(f"{m} {v:.1f}" for m, v in cs.items() if v is not None),
            extra={
                "data": {
                    "case": i,
                    "table": c.table,
                    "material": c.material,
                    "layout": c.layout,
                    "trial": c.trial,
                    "cs": cs,
                }
            },
        )
        if on_result:
            on_result(i, results[i])

    bar = None
    if progress and is_available("tqdm"):
        from tqdm import tqdm

        bar = tqdm(total=len(cases), desc="eval", unit="case", file=sys.stderr)
    try:
        if jobs <= 1 or len(cases) <= 1:
            for i, c in enumerate(cases):
                results[i] = run_case(c)
                done(i)
                if bar:
                    bar.update(1)
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            ctx = mp.get_context("spawn")
            with ProcessPoolExecutor(
                max_workers=jobs, mp_context=ctx, initializer=_worker_init
            ) as pool:
                futures = {pool.submit(run_case, c): i for i, c in enumerate(cases)}
                for fut in as_completed(futures):
                    i = futures[fut]
                    results[i] = fut.result()
                    done(i)
                    if bar:
                        bar.update(1)
    finally:
        if bar:
            bar.close()
    return [r for r in results if r is not None]


# ---------------------------------------------------------------------------------------
# Summaries
# ---------------------------------------------------------------------------------------
def _stats(values: Sequence[float]) -> dict:
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(a.mean()), "std": float(a.std()), "n": int(a.size)}


def summarise(results: Sequence[dict]) -> dict:
    """Mean +- std (population std over trials) per table cell, with timings."""
    out: dict = {}
    main = [r for r in results if r["table"] == "main"]
    if main:
        cells: dict = {}
        for method in MAIN_METHODS:
            for material in (*TRAINING_MATERIALS, "overall"):
                for layout in (*LAYOUTS, "avg"):
                    if material == "overall" and layout != "avg":
                        continue
                    sel = [
                        r["episodes"][method]
                        for r in main
                        if method in r["episodes"]
                        and (material == "overall" or r["material"] == material)
                        and (layout == "avg" or r["layout"] == layout)
                    ]
                    if not sel:
                        continue
                    cells[f"{method}/{material}/{layout}"] = {
                        "cs": _stats([e["cs"] for e in sel]),
                        "cs_130": _stats([e.get("cs_at_horizon") for e in sel]),
                        "time_s": _stats([e["time_s"] for e in sel]),
                        "strokes": _stats([e["strokes"] for e in sel]),
                        "wall_s": _stats([e["wall_s"] for e in sel]),
                        "completed": float(np.mean([e["completed"] for e in sel])),
                    }
        out["main"] = cells
    unseen = [r for r in results if r["table"] == "unseen"]
    if unseen:
        cells = {}
        for material in (*UNSEEN_MATERIALS, "cvs"):
            mats = CVS_MATERIALS if material == "cvs" else (material,)
            sel = [r["episodes"]["push_wiper"] for r in unseen if r["material"] in mats]
            if sel:
                cells[material] = {
                    "cs": _stats([e["cs"] for e in sel]),
                    "time_s": _stats([e["time_s"] for e in sel]),
                    "strokes": _stats([e["strokes"] for e in sel]),
                    "wall_s": _stats([e["wall_s"] for e in sel]),
                }
        out["unseen"] = cells
    post = [r for r in results if r["table"] == "post"]
    if post:
        cells = {}
        for material in (*TRAINING_MATERIALS, "avg"):
            sel = [
                r["episodes"]["push_wiper"]
                for r in post
                if material == "avg" or r["material"] == material
            ]
            if sel:
                cells[material] = {
                    "before": _stats([e["cs"] for e in sel]),
                    "after": _stats([e["cs_post"] for e in sel]),
                    "time_s": _stats([e["time_s"] for e in sel]),
                    "time_post_s": _stats([e["time_post_s"] for e in sel]),
                }
        out["post"] = cells
    return out


def _fmt(s: dict | None) -> str:
    if not s or s.get("mean") is None:
        return "-"
    return f"{s['mean']:.2f} ± {s['std']:.2f}"


def _fmt_paper(p: tuple[float, float] | None) -> str:
    return "-" if p is None else f"{p[0]:.2f} ± {p[1]:.2f}"


def markdown_tables(summary: dict, config: EvalConfig, curved: dict | None = None) -> str:
    """Markdown: the proxy's tables with the paper's real-robot numbers beside them."""
    lines = [
        "# pushwiper eval: the paper's tables in the proxy",
        "",
        f"Proxy results (this run: seed {config.seed}, {config.trials} trials per cell, "
        f"Push-Wiper = `{config.push_wiper}`, PO = `{config.po}`). Rows marked *paper* are the "
        "paper's real-robot UR7e numbers, printed for comparison only; the proxy was "
        "calibrated against the paper's FC row alone.",
        "",
    ]
    if "main" in summary:
        cells = summary["main"]
        lines += [
            "## Table I: CS of three methods (mean ± std over trials)",
            "",
            "| Method | Ketchup simple | Ketchup complex | Ketchup avg | PB simple | PB complex | PB avg | Overall |",
            "|---|---|---|---|---|---|---|---|",
        ]
        keys = [
            ("ketchup", "simple"),
            ("ketchup", "complex"),
            ("ketchup", "avg"),
            ("peanut_butter", "simple"),
            ("peanut_butter", "complex"),
            ("peanut_butter", "avg"),
            ("overall", "avg"),
        ]
        for method in MAIN_METHODS:
            row = [_fmt(cells.get(f"{method}/{m}/{lay}", {}).get("cs")) for m, lay in keys]
            lines.append(f"| {METHOD_LABELS[method]} (proxy) | " + " | ".join(row) + " |")
            prow = [_fmt_paper(PAPER["main"].get((method, m, lay))) for m, lay in keys]
            lines.append(
                f"| {METHOD_LABELS[method]} (*paper, real robot*) | " + " | ".join(prow) + " |"
            )
        lines += [
            "",
            f"### CS at {RUNTIME_S:.0f} simulated seconds (every method, the same clock)",
            "",
            f"The paper's mean Push-Wiper run time is {RUNTIME_S:.0f} s. Each method's CS at "
            f"its last stopping point within {RUNTIME_S:.0f} s (a baseline: its best one).",
            "",
            "| Method | Ketchup simple | Ketchup complex | Ketchup avg | PB simple | PB complex | PB avg | Overall |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for method in MAIN_METHODS:
            row = [_fmt(cells.get(f"{method}/{m}/{lay}", {}).get("cs_130")) for m, lay in keys]
            lines.append(f"| {METHOD_LABELS[method]} (proxy) | " + " | ".join(row) + " |")
        lines += [
            "",
            "### Time and strokes per trial (proxy, simulated seconds)",
            "",
            "Push-Wiper's time is its completion time T (the baselines' budget); a baseline's "
            f"time is that of its last trajectory within T. Paper: Push-Wiper ~{RUNTIME_S:.0f} s "
            "per trial.",
            "",
            "| Method | Material | Layout | sim time [s] | strokes | completed (area < q_th at 96 x 96) | wall [s] |",
            "|---|---|---|---|---|---|---|",
        ]
        for method in MAIN_METHODS:
            for m, lay in keys:
                c = cells.get(f"{method}/{m}/{lay}")
                if c:
                    lines.append(
                        f"| {METHOD_LABELS[method]} | {m} | {lay} | {_fmt(c['time_s'])} | "
                        f"{_fmt(c['strokes'])} | {100 * c['completed']:.0f} % | {_fmt(c['wall_s'])} |"
                    )
        lines.append("")
    if "unseen" in summary:
        cells = summary["unseen"]
        lines += [
            "## Unseen objects and stains (Push-Wiper, zero-shot)",
            "",
            "| | Solid | Liquid | Pepper sauce | Oyster sauce | CVS (both sauces) |",
            "|---|---|---|---|---|---|",
            "| Push-Wiper (proxy) | "
            + " | ".join(
                _fmt(cells.get(m, {}).get("cs"))
                for m in ("solid", "liquid", "pepper_sauce", "oyster_sauce", "cvs")
            )
            + " |",
            "| Push-Wiper (*paper, real robot*) | "
            + " | ".join(
                _fmt_paper(PAPER["unseen"].get(m))
                for m in ("solid", "liquid", "pepper_sauce", "oyster_sauce", "cvs")
            )
            + " |",
            "",
            "Solid: CS = 100 iff the final mask is one connected region, else 0.",
            "",
        ]
    if "post" in summary:
        cells = summary["post"]
        lines += [
            "## Post-processing ablation (Push-Wiper)",
            "",
            "| | Ketchup | Peanut butter | Avg |",
            "|---|---|---|---|",
        ]
        for label, key, idx in (
            ("w/o post-processing", "before", 0),
            ("w/ post-processing", "after", 1),
        ):
            row = [_fmt(cells.get(m, {}).get(key)) for m in ("ketchup", "peanut_butter", "avg")]
            prow = [f"{PAPER['post'][m][idx]:.2f}" for m in ("ketchup", "peanut_butter", "avg")]
            lines.append(f"| {label} (proxy) | " + " | ".join(row) + " |")
            lines.append(f"| {label} (*paper, real robot*) | " + " | ".join(prow) + " |")
        lines.append("")
    if curved:
        lines += [
            "## Unseen curved surfaces (Push-Wiper; pushwiper.curved_eval)",
            "",
            "```",
            curved.get("text", ""),
            "```",
            "",
        ]
    return "\n".join(lines) + "\n"


def csv_tables(summary: dict) -> dict[str, str]:
    """CSV text per table: one row per cell with proxy and paper numbers."""
    out = {}
    if "main" in summary:
        rows = [
            "method,material,layout,cs_mean,cs_std,n,time_s_mean,strokes_mean,paper_cs_mean,paper_cs_std"
        ]
        for key, c in summary["main"].items():
            method, material, layout = key.split("/")
            p = PAPER["main"].get((method, material, layout))
            rows.append(
                f"{method},{material},{layout},{c['cs']['mean']:.4f},{c['cs']['std']:.4f},"
                f"{c['cs']['n']},{c['time_s']['mean']:.3f},{c['strokes']['mean']:.3f},"
                f"{'' if p is None else p[0]},{'' if p is None else p[1]}"
            )
        out["main"] = "\n".join(rows) + "\n"
    if "unseen" in summary:
        rows = ["material,cs_mean,cs_std,n,time_s_mean,strokes_mean,paper_cs_mean"]
        for m, c in summary["unseen"].items():
            p = PAPER["unseen"].get(m)
            rows.append(
                f"{m},{c['cs']['mean']:.4f},{c['cs']['std']:.4f},{c['cs']['n']},"
                f"{c['time_s']['mean']:.3f},{c['strokes']['mean']:.3f},{'' if p is None else p[0]}"
            )
        out["unseen"] = "\n".join(rows) + "\n"
    if "post" in summary:
        rows = ["material,before_mean,before_std,after_mean,after_std,n,paper_before,paper_after"]
        for m, c in summary["post"].items():
            p = PAPER["post"].get(m)
            rows.append(
                f"{m},{c['before']['mean']:.4f},{c['before']['std']:.4f},{c['after']['mean']:.4f},"
                f"{c['after']['std']:.4f},{c['before']['n']},{p[0]},{p[1]}"
            )
        out["post"] = "\n".join(rows) + "\n"
    return out


def trials_csv(results: Sequence[dict]) -> str:
    rows = [
        "table,material,layout,trial,layout_seed,method,cs,cs_final,cs_post,time_s,strokes,completed,budget_s,wall_s"
    ]
    for r in results:
        for method, e in r["episodes"].items():
            rows.append(
                f"{r['table']},{r['material']},{r['layout']},{r['trial']},{r['layout_seed']},"
                f"{method},{e['cs']:.4f},{e['cs_final']:.4f},"
                f"{'' if e['cs_post'] is None else round(e['cs_post'], 4)},{e['time_s']:.3f},"
                f"{e['strokes']},{int(e['completed'])},"
                f"{'' if e['budget_s'] is None else round(e['budget_s'], 3)},{e['wall_s']:.3f}"
            )
    return "\n".join(rows) + "\n"


# ---------------------------------------------------------------------------------------
# Plots
# ---------------------------------------------------------------------------------------
def plot_cs_curves(results: Sequence[dict], path: str | Path) -> Path | None:
    """CS-versus-time curves per method (mean over the main table's trials), one panel per
    material; written atomically as PNG.  None if there is no main-table result."""
    main = [r for r in results if r["table"] == "main"]
    if not main:
        return None
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pushwiper._io import atomic_write_bytes

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    colors = {"fc": "tab:orange", "po": "tab:purple", "push_wiper": "tab:blue"}
    for ax, material in zip(axes, TRAINING_MATERIALS, strict=True):
        sel = [r for r in main if r["material"] == material]
        t_max = max((e["curve"][-1][0] for r in sel for e in r["episodes"].values()), default=1.0)
        grid = np.linspace(0.0, max(t_max, 1.0), 200)
        for method in MAIN_METHODS:
            ys = []
            for r in sel:
                e = r["episodes"].get(method)
                if not e:
                    continue
                c = np.asarray(e["curve"], dtype=float)
                idx = np.searchsorted(c[:, 0], grid, side="right") - 1
                ys.append(c[np.clip(idx, 0, len(c) - 1), 1])
                ax.step(c[:, 0], c[:, 1], where="post", color=colors[method], alpha=0.12, lw=0.8)
            if ys:
                ax.plot(
                    grid,
                    np.mean(ys, axis=0),
                    color=colors[method],
                    lw=2,
                    label=METHOD_LABELS[method],
                )
        ax.set_title(material.replace("_", " "))
        ax.set_xlabel("simulated time [s]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("CS [%]")
    axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle("CS versus time in the proxy (thin: trials, thick: mean)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def plot_mask_strip(results: Sequence[dict], path: str | Path, max_steps: int = 8) -> Path | None:
    """A strip of masks per step (rows: methods) for the case whose masks were kept."""
    import cv2

    from pushwiper._io import write_png

    case = next(
        (r for r in results if any("masks_packed" in e for e in r["episodes"].values())),
        None,
    )
    if case is None:
        return None
    rows = []
    tile_hw = (120, 160)
    for method in reversed(MAIN_METHODS):  # Push-Wiper first
        e = case["episodes"].get(method)
        if not e or "masks_packed" not in e:
            continue
        shape = tuple(e["mask_shape"])
        masks = [
            np.unpackbits(np.frombuffer(b, dtype=np.uint8), count=shape[0] * shape[1])
            .reshape(shape)
            .astype(bool)
            for b in e["masks_packed"]
        ]
        pick = np.unique(
            np.linspace(0, len(masks) - 1, min(max_steps, len(masks))).round().astype(int)
        )
        tiles = []
        for k in range(max_steps):
            tile = np.full((*tile_hw, 3), 255, np.uint8)
            if k < len(pick):
                m = cv2.resize(
                    masks[pick[k]].astype(np.uint8), tile_hw[::-1], interpolation=cv2.INTER_AREA
                )
                tile[m > 0] = (150, 40, 30)
                cs = e["curve"][pick[k]][1]
                cv2.putText(
                    tile,
                    f"#{pick[k]} CS {cs:.0f}",
                    (4, 14),
                    cv2.FONT_HERSHEY_SIMPLEX,
                    0.4,
                    (0, 0, 0),
                    1,
                )
            cv2.rectangle(tile, (0, 0), (tile_hw[1] - 1, tile_hw[0] - 1), (180, 180, 180), 1)
            tiles.append(tile)
        label = np.full((tile_hw[0], 150, 3), 255, np.uint8)
        name = {"push_wiper": "Push-Wiper", "fc": "FC", "po": "PO"}[method]
        where = f"{case['material']} {case['layout']} #{case['trial']}"
        font = cv2.FONT_HERSHEY_SIMPLEX
        cv2.putText(label, name, (4, tile_hw[0] // 2), font, 0.5, (0, 0, 0), 1)
        cv2.putText(label, where, (4, tile_hw[0] // 2 + 18), font, 0.3, (80, 80, 80), 1)
        rows.append(np.hstack([label, *tiles]))
    if not rows:
        return None
    return write_png(path, np.vstack(rows))


# ---------------------------------------------------------------------------------------
# The whole run
# ---------------------------------------------------------------------------------------
def evaluate(
    config: EvalConfig,
    output_dir: str | Path | None = None,
    *,
    progress: bool = True,
    resume: bool = False,
) -> dict:
    """Run the requested tables; write JSON, Markdown, CSV and PNGs to ``output_dir``.

    With ``output_dir``, every finished case is written at once to ``output_dir/cases/``
    (:mod:`pushwiper.eval_store`); ``resume=True`` reuses the finished cases of the same
    configuration and runs only the others.

    Returns ``{"config", "summary", "results", "markdown", "timing", "files"}``.
    """
    from pushwiper._io import atomic_write_json, atomic_write_text
    from pushwiper.eval_store import CaseStore

    t0 = time.perf_counter()
    cases = build_cases(config)
    store = None if output_dir is None else CaseStore(output_dir, config, resume=resume)
    done = {} if store is None else store.load(cases)
    todo = [i for i in range(len(cases)) if i not in done]
    fresh = run_cases(
        [cases[i] for i in todo],
        jobs=config.jobs,
        progress=progress,
        on_result=None if store is None else (lambda j, r: store.save(cases[todo[j]], r)),
    )
    done.update(zip(todo, fresh, strict=True))
    results = [done[i] for i in range(len(cases))]
    wall = time.perf_counter() - t0
    curved = None
    if "curved" in config.tables:
        from pushwiper.curved_eval import curved_table

        table = curved_table(
            trials=max(1, config.trials // 2),  # paper: 10 per surface, 5 per material
            seed=config.seed,
            planner=config.push_wiper,
            max_strokes=config.max_strokes,
            q_th_px=config.q_th_px,
        )
        curved = {**table.to_dict(), "text": table.format()}
    summary = summarise(results)
    md = markdown_tables(summary, config, curved)
    timing = {
        "wall_s": time.perf_counter() - t0,
        "cases_wall_s": wall,
        "cases": len(cases),
        "resumed_cases": len(cases) - len(todo),
    }
    md += f"\nHarness wall time: {timing['wall_s']:.1f} s for {len(cases)} cases, jobs={config.jobs}.\n"
    report = {
        "config": asdict(config),
        "summary": summary,
        "paper": _paper_json(),
        "timing": timing,
        "results": [_strip_masks(r) for r in results],
        "curved": curved,
        "markdown": md,
        "files": {},
    }
    if output_dir is not None:
        out = Path(output_dir)
        files = {
            "json": atomic_write_json(
                out / "results.json", {k: v for k, v in report.items() if k != "files"}
            ),
            "markdown": atomic_write_text(out / "tables.md", md),
            "trials_csv": atomic_write_text(out / "trials.csv", trials_csv(results)),
        }
        for name, text in csv_tables(summary).items():
            files[f"{name}_csv"] = atomic_write_text(out / f"{name}.csv", text)
        p = plot_cs_curves(results, out / "cs_vs_time.png")
        if p:
            files["cs_vs_time"] = p
        p = plot_mask_strip(results, out / "mask_strip.png")
        if p:
            files["mask_strip"] = p
        report["files"] = {k: str(v) for k, v in files.items()}
    report["results_full"] = results
    return report


def _strip_masks(r: dict) -> dict:
    r = {
        **r,
        "episodes": {
            m: {k: v for k, v in e.items() if k != "masks_packed"} for m, e in r["episodes"].items()
        },
    }
    return r


def _paper_json() -> dict:
    return {
        "main": {"/".join(k): v for k, v in PAPER["main"].items()},
        "unseen": PAPER["unseen"],
        "post": PAPER["post"],
        "curved": {"/".join(k): v for k, v in PAPER["curved"].items()},
        "runtime_s": PAPER["runtime_s"],
    }
