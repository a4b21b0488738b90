"""A look-ahead teacher: beam search over pushes simulated in copies of the proxy.

The scripted expert (:mod:`pushwiper.expert`) ranks pushes on a mask-space prediction
and never looks at the physics.  The teacher does: at every step it proposes candidate
pushes, simulates each one (push + scrape) in a :meth:`pushwiper.sim.StainEnv.clone` of
the current episode, keeps the ``width`` best states, expands them again down to
``depth`` pushes, and plays the first push of the best line.  When no line improves the
state it raises :class:`~pushwiper.errors.NoPushFound`, so the runner moves on to
post-processing instead of pushing on.

Candidates (all gathering strokes start with the sponge lowered on clean table behind
the material, as a person pushes; touching down on the stain is post-processing's dab):

* the expert's best ``expert_candidates`` pushes (by its predicted cost);
* for every region of at least ``min_region_px`` pixels, broadside pushes from
  ``sides`` directions that compact it into its centroid, and one push that carries it
  toward the mass centre of the whole stain;
* ``policy_samples`` strokes of the shipped diffusion policy (one sample per seed), if
  torch is installed (default 0: the demonstrations of ``pushwiper collect --teacher
  lookahead`` must not depend on an earlier checkpoint).

Score of a simulated state: ``(stain_px / stain_px_now + j_weight * J / J_now) / (1 +
j_weight)`` (J = D + lambda K of :mod:`pushwiper.objective` with K counted as the
detector would), lower is better and 1 for an unchanged state; a line is an improvement
when its score is below ``1 - min_gain``.  (Solid pieces keep their pixels: for them
only J moves the score.)  A state in
which the stop rule holds (fewer than ``q_th_px`` stain pixels at ``q_th_shape``, as
the runner counts them) ends its line: the runner stops gathering there, so it is scored
as it stands and not expanded; the teacher values a line by the state at the stop, and
prefers one more push that leaves a smaller pile to crossing the threshold early with a
larger one.  For solid pieces (a rigid material) the stop is the one for solids
(:func:`pushwiper.stop_rule.gathered`: the pieces form one region).

Cost: one step simulates about ``n_candidates x (1 + (depth - 1) x width)`` strokes,
each a clone plus a push + scrape.  Measured at the defaults (width 3, depth 2, no
policy samples) on the 2-core machine, median over 16 held-out cases: see
docs/policy.md ("The look-ahead teacher"): about 1-2 s per step, a demonstrator for
data collection and evaluation, not a real-time planner.

It plans in the proxy only: bind it to the episode it plans for with :meth:`bind` (the
evaluation harness does this with the sim executor's environment).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from pushwiper._validate import positive, seed_value
from pushwiper.errors import InvalidInputError, InvalidTypeError, NoPushFound, NothingToClean
from pushwiper.maskops import _start_overlap
from pushwiper.objective import _cost
from pushwiper.stop_rule import gathered
from pushwiper.stroke import (
    N_ACTIONS,
    SPONGE,
    Stroke,
    canonical_yaw,
    centre_limits,
    straight_stroke,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TeacherConfig:
    """Settings of :class:`LookaheadTeacher` (lengths in metres).

    Attributes:
        width: beam width (states kept per level), >= 1.
        depth: pushes looked ahead (each a push + scrape), >= 1.
        expert_candidates: the expert's best pushes proposed per state.
        sides: directions (evenly spaced) from which each sizeable region is compacted.
        min_region_px: regions smaller than this [px of the observation] get no pushes
            of their own and do not count in K (the detector's minimum, 40 px).
        policy_samples: diffusion-policy samples proposed per state at the root (0: none;
            needs torch and the shipped checkpoint).
        j_weight: weight of the relative change of J in the score.
        min_gain: a line must lower the score by at least this fraction to be played.
        lead_gap_m: gap between the material and the sponge's leading edge at the start.
        max_start_overlap: pushes whose first sponge face covers more than this fraction
            of stain are dropped (they would touch down on the stain).
        margin_m: the sponge face stays this far inside the work area.
        coach_slack: coaching (He, Daume and Eisner, NIPS 2012), for DAgger labels:
            when :meth:`LookaheadTeacher.plan` is given the learner's push as
            ``reference``, that push is simulated as one more candidate and the teacher
            plays, among the first pushes whose line keeps at least ``1 - coach_slack``
            of the best line's gain (gain = 1 - score), the one nearest the reference
            (mean distance of the sponge-centre paths).  A first push the beam did not
            keep is valued by its one-push state, so the choice is conservative.  0:
            the best line, always.
    """

    width: int = 3
    depth: int = 2
    expert_candidates: int = 8
    sides: int = 4
    min_region_px: int = 40
    policy_samples: int = 0
    j_weight: float = 0.25
    min_gain: float = 0.01
    lead_gap_m: float = 0.01
    max_start_overlap: float = 0.05
    margin_m: float = 0.005
    coach_slack: float = 0.0

    def __post_init__(self) -> None:
        for name, lo, hi in (
            ("width", 1, 16),
            ("depth", 1, 4),
            ("expert_candidates", 0, 64),
            ("sides", 0, 16),
            ("min_region_px", 1, 10**6),
            ("policy_samples", 0, 64),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise InvalidInputError(f"{name} must be an integer in [{lo}, {hi}], got {v!r}")
        positive(self.j_weight, "j_weight", allow_zero=True)
        if not 0 <= positive(self.min_gain, "min_gain", allow_zero=True) < 1:
            raise InvalidInputError(f"min_gain must be in [0, 1), got {self.min_gain}")
        positive(self.lead_gap_m, "lead_gap_m", allow_zero=True)
        if not 0 <= positive(self.max_start_overlap, "max_start_overlap", allow_zero=True) <= 1:
            raise InvalidInputError(
                f"max_start_overlap must be in [0, 1], got {self.max_start_overlap}"
            )
        positive(self.margin_m, "margin_m", allow_zero=True)
        if not 0 <= positive(self.coach_slack, "coach_slack", allow_zero=True) < 1:
            raise InvalidInputError(f"coach_slack must be in [0, 1), got {self.coach_slack}")
        if self.expert_candidates + self.sides + self.policy_samples == 0:
            raise InvalidInputError("the teacher needs at least one candidate source")


@dataclass
class _Node:
    env: object
    first: Stroke | None
    score: float
    terminal: bool = False  # the stop rule ends the gathering here: not expanded


class LookaheadTeacher:
    """Beam-search planner over simulated pushes: ``plan(obs) -> Stroke``.

    Args:
        env: the :class:`pushwiper.sim.StainEnv` whose episode is being planned (or bind
            it later with :meth:`bind`); the teacher never steps it, only its clones.
        config: :class:`TeacherConfig`.
        seed: seeds the expert's tie-breaking and the policy samples.
    """

    name = "teacher"

    def __init__(self, env=None, config: TeacherConfig | None = None, seed: int | None = None):
        if config is not None and not isinstance(config, TeacherConfig):
            raise InvalidTypeError(f"config must be a TeacherConfig, got {type(config).__name__}")
        self.config = config or TeacherConfig()
        self.rng = np.random.default_rng(seed_value(seed))
        self.env = None
        self.stats = {"steps": 0, "simulated_strokes": 0}
        self._policy = None
        if env is not None:
            self.bind(env)

    def bind(self, env) -> LookaheadTeacher:
        """Plan for the episode of ``env`` (a StainEnv, or an executor holding one as ``.env``)."""
        from pushwiper.sim import StainEnv

        env = getattr(env, "env", env) if not isinstance(env, StainEnv) else env
        if not isinstance(env, StainEnv):
            raise InvalidTypeError(
                f"env must be a StainEnv or a sim executor, got {type(env).__name__}"
            )
        self.env = env
        return self

    # -- the planner protocol ----------------------------------------------------------
    def plan(self, obs=None, *, reference: Stroke | None = None) -> Stroke:
        """The first push of the best simulated line from the bound episode's state.

        ``obs`` is accepted for the planner protocol; the state comes from the bound
        environment (its observation is the same mask).  ``reference``: the learner's
        push at this state (a DAgger rollout); with ``config.coach_slack > 0`` the
        teacher coaches toward it (see :class:`TeacherConfig`), otherwise it is only
        one more candidate.  Raises NothingToClean when the stain is gone, its
        subclass NoPushFound when no candidate line improves the state.
        """
        if self.env is None:
            raise InvalidInputError("bind(env) the teacher to a StainEnv before planning")
        if reference is not None and not isinstance(reference, Stroke):
            raise InvalidTypeError(f"reference must be a Stroke, got {type(reference).__name__}")
        root = self.env
        mask = root.mask()
        if not mask.any():
            raise NothingToClean("the mask holds no stain pixel")
        ref = self._reference(mask)
        cfg = self.config
        beam = [_Node(root, None, 1.0)]
        best: _Node | None = None
        coaching = reference is not None and cfg.coach_slack > 0
        lines: dict[int, tuple[Stroke, float]] = {}  # coaching: first push -> line's best score
        for level in range(cfg.depth):
            children: list[_Node] = []
            for node in beam:
                cands = self.candidates(node.env, policy=level == 0)
                if level == 0 and reference is not None:
                    if _start_overlap(mask, reference.actions, root.frame) <= cfg.max_start_overlap:
                        cands = [reference, *cands]
                for stroke in cands:
                    child = self._simulate(node.env, stroke, ref)
                    if child is None:
                        continue
                    child.first = node.first or stroke
                    children.append(child)
                    key = id(child.first)
                    if coaching and (key not in lines or child.score < lines[key][1]):
                        lines[key] = (child.first, child.score)
            if not children:
                break
            children.sort(key=lambda n: n.score)
            if best is None or children[0].score < best.score:
                best = children[0]
            # a line that reaches the stop rule ends there: the runner stops gathering,
            # so what counts is the state at the stop, not what further pushes would do
            beam = [c for c in children if not c.terminal][: cfg.width]
            if not beam:
                break
        self.stats["steps"] += 1
        if best is None or best.score >= 1.0 - cfg.min_gain:  # improving: below it
            raise NoPushFound(
                "no candidate push improves the state "
                f"(best score {best.score if best else float('nan'):.3f} of 1)"
            )
        out, score = best.first, best.score
        if coaching:
            out, score = coached_choice(
                list(lines.values()), best.score, reference, cfg.coach_slack
            )
        log.debug("teacher step %d: score %.3f", self.stats["steps"], score)
        return Stroke(
            out.actions,
            out.bounds_m,
            {**out.meta, "teacher_score": score, "teacher_best_score": best.score},
        )

    # -- candidates --------------------------------------------------------------------
    def candidates(self, env, *, policy: bool = True) -> list[Stroke]:
        """Candidate gathering pushes for the state of ``env`` (capture frame)."""
        from pushwiper.expert import ExpertPlanner

        cfg = self.config
        obs = env.observation()
        mask, frame = obs.mask, obs.frame
        if not mask.any():
            return []
        out: list[Stroke] = []
        if cfg.expert_candidates:
            ex = ExpertPlanner(seed=int(self.rng.integers(2**31)))
            cands = ex.candidates(mask, frame)
            cands = [c for c in cands if c.meta["start_overlap"] <= cfg.max_start_overlap]
            cands.sort(key=lambda c: c.meta["cost"])
            out += cands[: cfg.expert_candidates]
        if cfg.sides:
            out += self._region_pushes(mask, frame)
        if policy and cfg.policy_samples:
            out += self._policy_samples(obs)
        return _dedupe(out)

    def _region_pushes(self, mask: np.ndarray, frame) -> list[Stroke]:
        import cv2

        cfg = self.config
        hw = SPONGE.width_m / 2.0
        n, labels, stats, cents = cv2.connectedComponentsWithStats(
            mask.view(np.uint8), connectivity=8
        )
        big = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= cfg.min_region_px]
        if not big:
            return []
        pts_all = frame._mask_points_m(mask)
        g = pts_all.mean(axis=0)
        out = []
        for i in big:
            rows, cols = np.nonzero(labels == i)
            pts = frame.pixels_to_metres(np.column_stack((cols, rows)).astype(float))
            c = frame.pixels_to_metres(cents[i][None])[0]
            dirs = [2 * math.pi * k / cfg.sides for k in range(cfg.sides)]
            targets = [(a, c) for a in dirs]
            if np.hypot(*(g - c)) > 0.03:  # carry the region toward the mass centre
                targets.append((math.atan2(g[1] - c[1], g[0] - c[0]), g))
            for ang, goal in targets:
                d = np.array([math.cos(ang), math.sin(ang)])
                behind = float(np.max((c - pts) @ d))  # extent of the region behind c
                start = c - d * (behind + hw + cfg.lead_gap_m)
                end = goal - d * hw
                if float((end - start) @ d) < 0.02:
                    continue
                yaw = canonical_yaw(ang - math.pi / 2.0)
                x0, x1, y0, y1 = centre_limits(frame.bounds_m, yaw, margin_m=cfg.margin_m)
                if x0 > x1 or y0 > y1:
                    continue
                lo, hi = np.array([x0, y0]), np.array([x1, y1])
                s, e = np.clip(start, lo, hi), np.clip(end, lo, hi)
                if float((e - s) @ d) < 0.02:
                    continue
                stroke = straight_stroke(s, e, n=N_ACTIONS, bounds_m=frame.bounds_m, yaw=yaw)
                if _start_overlap(mask, stroke.actions, frame) <= cfg.max_start_overlap:
                    out.append(
                        Stroke(
                            stroke.actions,
                            frame.bounds_m,
                            {"planner": "teacher", "source": "region"},
                        )
                    )
        return out

    def _policy_samples(self, obs) -> list[Stroke]:
        if self._policy is None:
            try:
                from pushwiper.policy.planner import default_planner

                self._policy = default_planner()
            except ImportError:  # torch missing: the policy is an optional source
                log.info("teacher: no torch, policy samples skipped")
                self._policy = False
        if self._policy is False:
            return []
        out = []
        for _ in range(self.config.policy_samples):
            s = self._policy.plan_mask(
                obs.mask, obs.T_base_cap, obs.frame, seed=int(self.rng.integers(2**31))
            )
            if _start_overlap(obs.mask, s.actions, obs.frame) <= self.config.max_start_overlap:
                out.append(s)
        return out

    # -- simulation --------------------------------------------------------------------
    def _reference(self, mask: np.ndarray) -> tuple[int, float]:
        j = _cost(mask, None, self.env.frame, self.config.min_region_px, 8)
        return int(mask.sum()), max(float(j), 1e-9)

    def _simulate(self, env, stroke: Stroke, ref: tuple[int, float]) -> _Node | None:
        out = simulate_push(
            env, stroke, ref, min_region_px=self.config.min_region_px, j_weight=self.config.j_weight
        )
        if out is None:
            return None
        self.stats["simulated_strokes"] += 1
        twin, score, terminal = out
        return _Node(twin, None, score, terminal)


def simulate_push(
    env, stroke: Stroke, ref: tuple[int, float], *, min_region_px: int, j_weight: float
) -> tuple[object, float, bool] | None:
    """Push ``stroke`` (+ scrape) in a clone of the StainEnv ``env``: ``(twin, score,
    terminal)``, or None when the proxy refuses the stroke (it leaves the work area).

    ``ref`` = (stain pixels, J [m]) at the plan's start; ``score`` is :func:`state_score`
    with regions under ``min_region_px`` left out of K; ``terminal`` says the runner's
    stop rule holds in the twin: fewer than ``q_th_px`` stain pixels at the stop rule's
    resolution, or, for solid pieces (a rigid material, which keep their area), the
    pieces form one region (:func:`pushwiper.stop_rule.gathered`).  The one simulate
    step of the look-ahead teacher and of :class:`~pushwiper.proxy_scored.ProxyScoredPolicy`.
    """
    from pushwiper.errors import TrajectoryRefused

    twin = env.clone()
    try:
        _, _, _, _, info = twin.step(stroke)
    except TrajectoryRefused:
        return None
    m = twin.mask()
    n = int(info["stain_pixels"])
    j = _cost(m, None, twin.frame, min_region_px, 8) if n else 0.0
    if twin.material.rigid:  # solid pieces keep their area: done when they are one
        terminal = gathered(m, 1, min_area=min_region_px)
    else:
        terminal = n == 0 or bool(info["stop_pixels"] < twin.config.q_th_px)
    return twin, state_score(n, j, ref[0], ref[1], j_weight), terminal


def coached_choice(
    lines: list[tuple[Stroke, float]], best_score: float, reference: Stroke, slack: float
) -> tuple[Stroke, float]:
    """Among ``lines`` (first push, its line's best score), the push nearest
    ``reference`` (mean distance of the sponge-centre paths, action by action) whose
    gain ``1 - score`` is at least ``(1 - slack)`` times the best gain ``1 -
    best_score``; ties go to the better score.  Returns (push, its line's score)."""
    need = (1.0 - slack) * (1.0 - best_score)
    r = np.asarray(reference.actions, dtype=float)[:, :2]
    ok = [(s, sc) for s, sc in lines if sc <= best_score or 1.0 - sc >= need - 1e-12]
    if not ok:
        raise InvalidInputError("coached_choice needs the best line among lines")

    def dist(s: Stroke) -> float:
        return float(np.linalg.norm(np.asarray(s.actions)[:, :2] - r, axis=1).mean())

    return min(ok, key=lambda t: (dist(t[0]), t[1]))


def state_score(n: int, j: float, n0: int, j0: float, j_weight: float) -> float:
    """The teacher's score of a state: ``(n / n0 + j_weight J / J0) / (1 + j_weight)``
    with ``n`` stain pixels and ``j`` = J [m] now and ``n0``, ``j0`` at the plan's start;
    1 for an unchanged state, lower is better."""
    return (n / max(n0, 1) + j_weight * j / j0) / (1.0 + j_weight)


def _dedupe(strokes: list[Stroke]) -> list[Stroke]:
    seen, out = set(), []
    for s in strokes:
        key = tuple(np.round(np.asarray(s.actions)[[0, -1], :2].ravel(), 3))
        if key not in seen:
            seen.add(key)
            out.append(s)
    return out
