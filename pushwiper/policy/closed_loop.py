"""Closed-loop gathering in the proxy: perceive -> plan -> execute -> scrape, repeated.

:func:`run_task` runs one :class:`Task` (paste, layout, seed, capture pose) in the bare
proxy.  Used by ``pushwiper collect`` (the demonstrations and DAgger labels) and by the
policy-vs-teacher benchmark (``benchmarks/bench_plan_closed_loop.py``); the evaluation
tables run through the executor instead (:func:`pushwiper.eval_run.run_episode`).
Imports the proxy (pymunk) only when called.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pushwiper.errors import InvalidInputError, NoPushFound, NothingToClean
from pushwiper.sim.materials import TRAINING_MATERIALS

#: The pastes of the paper's protocol (its demonstrations and Table I).
MATERIALS = TRAINING_MATERIALS


#: Ranges the capture pose is drawn from with ``vary_capture``: base x [m], base y [m],
#: height above the table [m], yaw about base z [rad].  Inside the UR7e cell the
#: Pinocchio executor's reach study covers (docs/executors.md); the height moves the
#: view +-9 % around the default 0.45 m.  Training draws x, y and yaw again, wider
#: (:data:`pushwiper.policy.capture_augment.CAPTURE_AUGMENT_RANGES`).
CAPTURE_RANGES: dict[str, tuple[float, float]] = {
    "x_m": (0.40, 0.50),
    "y_m": (-0.05, 0.05),
    "height_m": (0.41, 0.49),
    "yaw_rad": (-0.35, 0.35),
}


def draw_capture(task_seed: int) -> tuple[float, float, float, float]:
    """(x [m], y [m], height [m], yaw [rad]) drawn uniformly from :data:`CAPTURE_RANGES`,
    seeded by ``task_seed`` alone (the same task always gets the same pose)."""
    rng = np.random.default_rng([int(task_seed), 0xCA9])
    x, y, h, yaw = (float(rng.uniform(*r)) for r in CAPTURE_RANGES.values())
    return (x, y, h, yaw)


@dataclass(frozen=True)
class Task:
    """One cleaning task: ``key`` is stable across runs (used to resume).

    ``capture`` = (x [m], y [m], height [m], yaw [rad]) of the capture pose
    (:func:`pushwiper.frames.capture_pose`); None: the default pose."""

    key: str
    material: str
    layout: str
    seed: int
    capture: tuple[float, float, float, float] | None = None

    def capture_pose(self) -> np.ndarray:
        """4x4 ``T_base_cap`` of the task."""
        from pushwiper.frames import capture_pose, default_capture_pose

        return default_capture_pose() if self.capture is None else capture_pose(*self.capture)

    def make_env(self, sim_config=None):
        """``(env, info)``: a :class:`~pushwiper.sim.StainEnv` (``sim_config``, default
        :class:`~pushwiper.sim.SimConfig`) reset to this task's episode: its layout,
        material, capture pose and seed."""
        from pushwiper.sim import SimConfig, StainEnv

        env = StainEnv(sim_config or SimConfig())
        options = {"layout": self.layout, "material": self.material}
        if self.capture is not None:
            options["capture_pose"] = self.capture_pose()
        _, info = env.reset(seed=self.seed, options=options)
        return env, info


def protocol_tasks(
    n_tasks: int = 150, seed: int = 0, materials=MATERIALS, *, vary_capture: bool = False
) -> list[Task]:
    """The paper's task mix for ``n_tasks``: split evenly over ``materials``, a third simple.

    ``n_tasks=150`` gives 75 + 75 tasks, each 25 simple + 50 complex.  Task seeds are
    ``seed * 100_000 + i`` so disjoint ``seed`` values give held-out layouts; task keys
    are ``material/layout/i`` for seed 0 and ``s<seed>/material/layout/i`` otherwise, so
    tasks of several seed blocks can share one dataset.
    ``vary_capture`` draws each task's capture pose uniformly from
    :data:`CAPTURE_RANGES` (seeded by the task seed), so that p_cap, the policy's state,
    carries information: its height sets the metric size of a mask pixel.
    """
    tasks = []
    per = [
        n_tasks // len(materials) + (1 if i < n_tasks % len(materials) else 0)
        for i in range(len(materials))
    ]
    i = 0
    for mat, n in zip(materials, per, strict=True):
        n_simple = round(n / 3)
        for j in range(n):
            layout = "simple" if j < n_simple else "complex"
            task_seed = seed * 100_000 + i
            capture = draw_capture(task_seed) if vary_capture else None
            key = f"{mat}/{layout}/{i:04d}" if seed == 0 else f"s{seed}/{mat}/{layout}/{i:04d}"
            tasks.append(Task(key, mat, layout, task_seed, capture))
            i += 1
    return tasks


#: The closed-loop bench's cells (material, layout), in the order their seeds count.
CELLS = tuple((m, lay) for m in MATERIALS for lay in ("simple", "complex"))


def cell_tasks(
    per_cell: int, block: int, *, vary_capture: bool = False, prefix: str = ""
) -> list[Task]:
    """``per_cell`` tasks of each of :data:`CELLS` from seed ``block``: task seeds
    ``block * 100_000 + 1000 c + i`` (cell c, i < per_cell <= 1000), keys
    ``prefix + material/layout/i``; the closed-loop bench's held-out tasks.
    ``vary_capture`` draws each capture pose as :func:`protocol_tasks` does."""
    if not 1 <= per_cell <= 1000:
        raise InvalidInputError(f"per_cell must be in [1, 1000], got {per_cell}")
    tasks = []
    for c, (mat, lay) in enumerate(CELLS):
        for i in range(per_cell):
            seed = block * 100_000 + 1000 * c + i
            capture = draw_capture(seed) if vary_capture else None
            tasks.append(Task(f"{prefix}{mat}/{lay}/{i}", mat, lay, seed, capture))
    return tasks


@dataclass
class EpisodeResult:
    """Outcome of one closed-loop episode (masks at the proxy's resolution)."""

    task: Task
    masks: list[np.ndarray] = field(default_factory=list)  # mask each stroke was planned from
    actions: list[np.ndarray] = field(default_factory=list)  # (16, 3) per stroke
    p_cap: np.ndarray | None = None
    frame: object = None  # the CaptureFrame the actions are in (the capture pose's view)
    initial_pixels: int = 0
    final_pixels: int = 0
    cs: float = 0.0
    stop_reason: str = ""
    plan_seconds: list[float] = field(default_factory=list)


def run_task(
    task: Task,
    planner,
    *,
    max_strokes: int = 8,
    sim_config=None,
    on_stroke=None,
    labeler=None,
) -> EpisodeResult:
    """Run ``planner`` (``plan(obs) -> Stroke``) on ``task`` until the stain is below
    q_th, the planner finds nothing to clean, or ``max_strokes`` pushes were made.

    ``on_stroke(mask, p_cap, actions)`` is called after each planned push.

    ``labeler``: a second planner (the look-ahead teacher) asked at every state the
    ``planner`` visits; its push is what ``res.actions`` records, the ``planner``'s is
    what is executed (DAgger: Ross, Gordon and Bagnell, AISTATS 2011).  When the labeler
    finds nothing to clean, the episode stops there.  A look-ahead teacher with
    ``coach_slack > 0`` is given the planner's push as its ``reference`` (coaching).
    """
    import time

    from pushwiper.proxy_scored import ProxyScoredPolicy
    from pushwiper.teacher import LookaheadTeacher

    env, info = task.make_env(sim_config)
    for p in (planner, labeler):
        if isinstance(p, LookaheadTeacher | ProxyScoredPolicy):  # it needs the proxy
            p.bind(env)
    res = EpisodeResult(
        task,
        initial_pixels=int(info["stain_pixels"]),
        p_cap=env.T_base_cap.copy(),
        frame=env.frame,
    )
    coached = isinstance(labeler, LookaheadTeacher) and labeler.config.coach_slack > 0
    q_th = env.config.q_th_px
    stop = "max_strokes"
    pixels = res.initial_pixels
    low = int(info["stop_pixels"])  # counted at the stop rule's resolution
    for _ in range(max_strokes):
        if low < q_th:
            stop = "q_th"
            break
        obs = env.observation()
        t0 = time.perf_counter()
        try:
            label = stroke = planner.plan(obs)
            if labeler is not None:  # DAgger: the planner's push is executed, the label kept
                t0 = time.perf_counter()  # plan_seconds counts the labeler alone
                label = labeler.plan(obs, reference=stroke) if coached else labeler.plan(obs)
        except NoPushFound:
            stop = "no_push"
            break
        except NothingToClean:
            stop = "nothing_to_clean"
            break
        res.plan_seconds.append(time.perf_counter() - t0)
        res.masks.append(obs.mask.copy())
        res.actions.append(np.array(label.actions))
        if on_stroke is not None:
            on_stroke(obs.mask, obs.T_base_cap, stroke.actions)
        _, _, terminated, truncated, info = env.step(stroke)
        pixels = int(info["stain_pixels"])
        low = int(info["stop_pixels"])
        if terminated:
            stop = "q_th"
            break
        if truncated:
            stop = "time_budget"
            break
    res.final_pixels = pixels
    res.cs = float(env.cleaning_score(pixels))
    res.stop_reason = stop
    return res
