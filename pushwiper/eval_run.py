"""Running evaluation cases: one episode, one case, and the process pool over cases.

:func:`run_episode` drives :func:`pushwiper.runner.clean` with the matched time budget
and records the CS curve; :func:`run_case` runs every method of a :class:`Case` on the
same seeded proxy layout; :func:`run_cases` runs many (in a spawn process pool when
``jobs > 1``), results in case order whatever the worker order.  Re-exported by
:mod:`pushwiper.evaluation`.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from pushwiper.errors import UnknownNameError
from pushwiper.eval_cases import (
    CHECKPOINT_PLANNERS,
    MAIN_METHODS,
    PROXY_PLANNERS,
    Case,
    EvalConfig,
    derive_seed,
)
from pushwiper.paper import Q_TH_PX, RUNTIME_S

#: the harness logs under one name, ``pushwiper.evaluation`` (job logs filter on it)
logger = logging.getLogger("pushwiper.evaluation")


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
    from pushwiper.mask import cleaning_score
    from pushwiper.stop_rule import solid_score

    if material == "solid":  # regions as the detector counts them (its closing, its minimum)
        return solid_score(before, after)
    return cleaning_score(before, after)


def policy_kwargs(config: EvalConfig, name: str | None = None) -> dict:
    """The keyword arguments the configuration gives the policy planner ``name`` (default
    the Push-Wiper one; ``Planner``, ``ProxyScoredPolicy``, ``GuardedPolicy``): its
    checkpoint and sample count, when set; the beam width to ``policy_proxy`` and the
    proxy's material to the two proxy planners, the planners that take them."""
    name = config.push_wiper if name is None else name
    kw: dict = {}
    if config.checkpoint is not None:
        kw["checkpoint_dir"] = config.checkpoint
    if config.num_samples is not None:
        kw["num_samples"] = config.num_samples
    if config.width is not None and name == "policy_proxy":
        kw["width"] = config.width
    if config.proxy_material is not None and name in PROXY_PLANNERS:
        kw["material"] = config.proxy_material
    return kw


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
    from pushwiper.planning import make_planner

    kwargs: dict = {"seed": seed}
    if name in ("policy", "po"):
        kwargs["num_threads"] = 1  # one torch thread per worker process (--jobs)
    if name in CHECKPOINT_PLANNERS:
        kwargs.update(policy_kwargs(config, name))
    # policy_proxy, policy_guard and the teacher are bound to the case's episode in run_case
    return make_planner(name, **kwargs)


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
        cs = _score(self.initial, mask, self._material)  # 0 at the start, but for solids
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
    overruns (``info["overrun_first"]``).  Solid pieces (``material="solid"``) cannot be
    shrunk, so for them the area rule is off and the gathering stops once they form one
    region (:func:`pushwiper.stop_rule.gathered`).

    ``cs_at_horizon``: CS at ``horizon_s`` simulated seconds (the paper's mean run time,
    130 s), the same for every method: the CS of the last stopping point within it (the
    best one for a budgeted baseline, which then runs for ``max(budget_s, horizon_s)``).
    """
    from pushwiper.runner import clean
    from pushwiper.stop_rule import clean_kwargs

    t_wall = time.perf_counter()
    rec = _Recorder(executor, material, keep_masks)

    def score(before: np.ndarray, after: np.ndarray) -> float:
        return _score(before, after, material)

    solid = material == "solid"  # pieces a sponge cannot shrink: gathered = one region
    stop = clean_kwargs(solid)  # the runner's rule for them (the score is ``score`` above)
    result = clean(
        rec,
        planner,
        q_th_px=stop.get("q_th_px", q_th_px),
        q_th_shape=q_th_shape,
        stop_regions=stop.get("stop_regions"),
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
    cs_final = scores[-1] if scores else curve[0][1]  # no stroke: the start's own score
    cs = max(scores) if (budget_s is not None and scores) else cs_final
    ep = Episode(
        method=method,
        cs=float(cs),
        cs_final=float(cs_final),
        time_s=float(curve[-1][0]),
        strokes=len(curve) - 1,
        completed=bool(result.stop_reason == "gathered" if solid else low[-1] < q_th_px),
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
    from pushwiper.sim import SimConfig

    # the proxy counts the stop rule as the runner does (the teacher's clones use it)
    config = SimConfig(**dict(cfg.sim_overrides), q_th_px=cfg.q_th_px, q_th_shape=cfg.q_th_shape)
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
        from pushwiper.proxy_scored import ProxyScoredPolicy
        from pushwiper.teacher import LookaheadTeacher

        if isinstance(planner, LookaheadTeacher | ProxyScoredPolicy):  # needs the proxy
            planner.bind(executor)
        try:
            ep, extra = run_episode(
                executor,
                planner,
                material=case.material,
                budget_s=None if is_pw else budget,
                max_strokes=cfg.max_strokes if is_pw else cfg.max_baseline_trajectories,
                q_th_px=cfg.q_th_px,
                q_th_shape=cfg.q_th_shape,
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
    if progress and cases and is_available("tqdm"):
        from tqdm import tqdm

        bar = tqdm(total=len(cases), desc="eval", unit="case", file=sys.stderr)
    from pushwiper._workers import pool_map

    def finished(i: int, result: dict) -> None:
        results[i] = result
        done(i)
        if bar:
            bar.update(1)

    try:
        pool_map(run_case, list(cases), jobs, finished)
    finally:
        if bar:
            bar.close()
    return [r for r in results if r is not None]


__all__ = [
    "Episode",
    "make_case_executor",
    "make_method_planner",
    "run_case",
    "run_cases",
    "run_episode",
]
