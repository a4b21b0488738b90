"""The cleaning runner: the paper's cycle, the same for every executor and planner.

::

    observe -> plan (Stroke) -> ASPI (PoseTrajectory) -> execute -> scrape -> observe ...

until the stain area is below ``q_th_px`` (the paper's 100 px), a stroke cap or a time
budget is reached; then the post-processing phase (dab, scrape, rinse, squeeze, final
wipe; :func:`pushwiper.postprocess.post_processing_sequence`).  A fault ends the run
where it happens: after a faulted stroke or primitive (a report with ``fault`` set, or an
:class:`~pushwiper.errors.ExecutionFault` raised) nothing else is sent to the executor,
and the run folder is closed with status ``"fault"``.  Every step can be
logged to a run folder (:mod:`pushwiper.run_report` describes the layout) that
``pushwiper report RUN`` summarises.

The runner only knows the :class:`~pushwiper.executor.Executor` protocol and the
``plan(obs) -> Stroke`` planner protocol; executors come from the registry.

Length (~810 lines), one module: the cycle, its post-processing phase and the run-folder
writer share one fault path (a faulted run ends, and is logged, one way); splitting them
would spread it over three files.
"""

from __future__ import annotations

import io
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pushwiper import stop_rule
from pushwiper._io import atomic_write_bytes, atomic_write_json, write_png
from pushwiper._validate import count, positive
from pushwiper.errors import (
    ExecutionFault,
    InvalidInputError,
    InvalidTypeError,
    NoPushFound,
    NothingToClean,
    TrajectoryRefused,
)
from pushwiper.executor import ExecutionReport, Executor, Observation, missing_members
from pushwiper.run_report import MASK_DIR, REPORT_DIR, RUN_FILE, RUN_FORMAT, STROKE_DIR, step_name
from pushwiper.stop_rule import Q_TH_PX, Q_TH_SHAPE
from pushwiper.stroke import Stroke

logger = logging.getLogger(__name__)

#: Most strokes one gathering phase may take.
MAX_STROKES = 10_000
#: Reasons the gathering phase stops.
STOP_REASONS = (
    "q_th",
    "gathered",
    "max_strokes",
    "time_budget",
    "nothing_to_clean",
    "no_push",
    "refused",
    "fault",
)


@dataclass
class CleaningResult:
    """Outcome of one :func:`clean` run.

    Attributes:
        cs_before_post: CS [%] at the end of the gathering phase.
        cs_after_post: CS [%] after post-processing (None if it did not run).
        n_strokes: strokes executed in the gathering phase.
        sim_time_s: executor time from the first observation to the end [s].
        gathering_time_s: executor time spent in the gathering phase [s].
        stain_pixels: stain pixels observed before the first stroke and after each one.
        stop_pixels: the same observations counted at the stop rule's resolution
            (:mod:`pushwiper.stop_rule`; equal to ``stain_pixels`` when it is None).
        times_s: executor clock [s] at each of those observations.
        strokes: the executed strokes.
        reports: the execution reports of the strokes (same order).
        stop_reason: one of :data:`STOP_REASONS`.
        initial_mask, gathered_mask: masks before the first and after the last stroke.
        post_mask: mask after post-processing (None if it did not run).
        post_pixels: stain pixels of ``post_mask`` (None if it did not run).
        refusals: trajectories the executor refused before moving: strokes (each was
            replanned) and, last, a refused primitive (which ended the run).
        run_dir: the run folder, if one was written.
        wall_time_s: wall-clock seconds the run took.
    """

    cs_before_post: float
    cs_after_post: float | None
    n_strokes: int
    sim_time_s: float
    gathering_time_s: float
    stain_pixels: list[int]
    times_s: list[float]
    strokes: list[Stroke]
    reports: list[ExecutionReport]
    stop_reason: str
    initial_mask: np.ndarray
    gathered_mask: np.ndarray
    post_mask: np.ndarray | None = None
    post_pixels: int | None = None
    refusals: list[str] = field(default_factory=list)
    run_dir: Path | None = None
    wall_time_s: float = 0.0
    stop_pixels: list[int] = field(default_factory=list)

    @property
    def cs(self) -> float:
        """The final CS [%]: after post-processing if it ran, else after gathering."""
        return self.cs_before_post if self.cs_after_post is None else self.cs_after_post

    def to_dict(self) -> dict:
        """JSON-ready summary (no masks, no reports)."""
        return {
            "cs_before_post": self.cs_before_post,
            "cs_after_post": self.cs_after_post,
            "n_strokes": self.n_strokes,
            "sim_time_s": self.sim_time_s,
            "gathering_time_s": self.gathering_time_s,
            "stain_pixels": list(self.stain_pixels),
            "stop_pixels": list(self.stop_pixels),
            "times_s": list(self.times_s),
            "stop_reason": self.stop_reason,
            "post_pixels": self.post_pixels,
            "refusals": list(self.refusals),
            "wall_time_s": self.wall_time_s,
        }


def default_score(before: np.ndarray, after: np.ndarray) -> float:
    """The paper's CS on stain pixels (:func:`pushwiper.mask.cleaning_score`)."""
    from pushwiper.mask import cleaning_score

    return cleaning_score(before, after)


# ---------------------------------------------------------------------------------------
# run folder writer
# ---------------------------------------------------------------------------------------
def _report_arrays(report: ExecutionReport) -> tuple[dict[str, np.ndarray], dict]:
    arrays = {
        "times": report.times,
        "achieved_positions": report.achieved_positions,
        "commanded_positions": report.commanded_positions,
        "force_z_n": report.force_z_n,
        "tracking_error_m": report.tracking_error_m,
        "force_error_n": report.force_error_n,
    }
    scalars: dict = {
        "duration_s": report.duration_s,
        "fault": report.fault,
        "message": report.message,
    }
    extra = {}
    for k, v in report.extra.items():
        if isinstance(v, np.ndarray) and v.dtype != object:
            arrays[f"extra_{k}"] = v
        elif isinstance(v, (str, int, float, bool, type(None))) or (
            isinstance(v, (list, tuple, dict)) and _jsonable(v)
        ):
            extra[k] = v
        elif isinstance(v, np.generic):
            extra[k] = v.item()
    scalars["extra"] = extra
    return {k: np.asarray(v) for k, v in arrays.items()}, scalars


def _jsonable(v: object) -> bool:
    import json

    try:
        json.dumps(v)
    except (TypeError, ValueError):
        return False
    return True


class _RunLog:
    """Writes the run folder step by step (atomic files, ``run.json`` rewritten last)."""

    def __init__(self, path: Path, meta: dict) -> None:
        self.path = path
        if (path / RUN_FILE).exists():
            raise InvalidInputError(
                f"run_dir {path} already holds a run ({RUN_FILE}); pick a new folder"
            )
        path.mkdir(parents=True, exist_ok=True)
        self.meta = {"format": RUN_FORMAT, "status": "running", **meta, "steps": [], "events": []}
        # the stroke and report links of the latest push, until its observation's entry
        self._pending: dict | None = None
        self._flush()

    def _flush(self) -> None:
        atomic_write_json(self.path / RUN_FILE, self.meta)

    def observation(self, index: int, obs: Observation, stain_pixels: int) -> None:
        write_png(self.path / MASK_DIR / f"{step_name(index)}.png", obs.mask)
        entry = {"index": index, "stain_pixels": stain_pixels, "time_s": float(obs.time_s)}
        if index == 0:
            entry["T_base_cap"] = np.asarray(obs.T_base_cap).tolist()
            entry["frame"] = obs.frame.to_dict()
        self.meta["steps"].append(entry)
        self._flush()

    def stroke(self, index: int, stroke: Stroke, report: ExecutionReport) -> None:
        name = step_name(index)
        atomic_write_json(self.path / STROKE_DIR / f"{name}.json", stroke.to_dict())
        arrays, scalars = _report_arrays(report)
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        atomic_write_bytes(self.path / REPORT_DIR / f"{name}.npz", buf.getvalue())
        atomic_write_json(self.path / REPORT_DIR / f"{name}.json", scalars)
        self._pending = {
            "stroke": f"{STROKE_DIR}/{name}.json",
            "report": f"{REPORT_DIR}/{name}",
            "fault": report.fault,
        }

    def attach_pending(self) -> None:
        if self._pending:
            self.meta["steps"][-1].update(self._pending)
            self._pending = None
            self._flush()

    def fault_step(
        self, index: int, time_s: float, reason: str, primitive: str | None = None
    ) -> None:
        """The step entry of stroke ``index`` that ended in a fault (the stroke's own, or
        that of the ``primitive`` run after it): its links, the fault, no observation."""
        entry = {"index": index, "time_s": float(time_s), "observed": False}
        entry.update(self._pending or {})
        entry["fault"] = reason
        if primitive is not None:
            entry["fault_primitive"] = primitive
        self._pending = None
        self.meta["steps"].append(entry)
        self._flush()

    def event(self, kind: str, **info) -> None:
        self.meta["events"].append({"kind": kind, **info})
        self._flush()

    def post(self, obs: Observation, primitives: list[dict]) -> None:
        write_png(self.path / MASK_DIR / "post.png", obs.mask)
        self.meta["post"] = {"primitives": primitives, "time_s": float(obs.time_s)}
        self._flush()

    def post_stopped(self, time_s: float, primitives: list[dict]) -> None:
        """The post entry of a post-processing phase a fault stopped: the primitives that
        ran (the faulted one last), no observation (no ``post.png``)."""
        self.meta["post"] = {"primitives": primitives, "time_s": float(time_s), "complete": False}
        self._flush()

    def finish(self, result: CleaningResult, status: str = "done") -> None:
        self.meta["status"] = status
        self.meta["result"] = result.to_dict()
        self._flush()


# ---------------------------------------------------------------------------------------
# the cycle
# ---------------------------------------------------------------------------------------
def _name_of(obj: object) -> str:
    n = getattr(obj, "name", None)
    return n if isinstance(n, str) else type(obj).__name__


def _scrape(obs: Observation, surface, stations=None) -> object:
    from pushwiper import postprocess

    return postprocess.scrape(obs.T_base_cap, surface=surface, stations=stations)


def residue_sites(
    obs: Observation, min_area_px: int = 10, max_sites: int = 24
) -> list[tuple[float, float]]:
    """Capture-plane dab sites [m] that cover the residue with the sponge face, largest
    residue first.

    Greedy cover: dab the centroid of the largest remaining stain region (or, if the
    centroid misses a ring-shaped region, its median pixel), strike every stain pixel
    under that sponge face (yaw 0) from the to-do set, repeat until no region of
    ``min_area_px`` pixels is left or ``max_sites`` sites are chosen.
    """
    import cv2

    from pushwiper.stroke import SPONGE

    todo = obs.mask.astype(np.uint8).copy()
    hu = SPONGE.length_m / 2.0 / obs.frame.sx  # half footprint along columns [px]
    hv = SPONGE.width_m / 2.0 / obs.frame.sy  # half footprint along rows [px]
    h, w = todo.shape
    sites: list[tuple[float, float]] = []
    while len(sites) < max_sites:
        n, labels, stats, centroids = cv2.connectedComponentsWithStats(todo, connectivity=8)
        if n <= 1:
            break
        k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        if stats[k, cv2.CC_STAT_AREA] < max(1, min_area_px):
            break
        u, v = centroids[k]
        if labels[round(v), round(u)] != k:  # centroid outside the region
            rows, cols = np.nonzero(labels == k)
            i = np.argsort(rows * w + cols)[rows.size // 2]
            u, v = float(cols[i]), float(rows[i])
        u0, u1 = int(max(0, np.floor(u - hu))), int(min(w, np.ceil(u + hu) + 1))
        v0, v1 = int(max(0, np.floor(v - hv))), int(min(h, np.ceil(v + hv) + 1))
        todo[v0:v1, u0:u1] = 0
        xy = obs.frame.pixels_to_metres(np.array([[u, v]]))[0]
        sites.append((float(xy[0]), float(xy[1])))
    return sites


class _RefusedPrimitive(Exception):
    """The executor refused a post-processing primitive before it moved."""

    def __init__(self, kind: str, refusal: TrajectoryRefused) -> None:
        super().__init__(str(refusal))
        self.kind = kind
        self.refusal = refusal


class _ReportedFault(Exception):
    """A primitive's report came back with ``fault`` set: the run stops there."""

    def __init__(self, kind: str, report: ExecutionReport) -> None:
        super().__init__(report.message or f"{kind} faulted: {report.fault}")
        self.kind = kind
        self.report = report


def _post_process(executor, obs, surface, dab_rounds, log) -> Observation:
    """The post-processing phase: dab the residue piles (scraping the sponge after each
    dab) for up to ``dab_rounds`` rounds while a round still lowers the stain area, then
    rinse, squeeze and the final full-coverage wipe with a clean sponge.

    The paper's primitive order is kept (dab, scrape, rinse, squeeze, final wipe); the dab
    and scrape pair is repeated per pile because a sponge lifts at most its capacity per
    dab, and a final wipe over an un-lifted pile smears it.

    A fault stops the phase at once: a primitive raising, or reporting a fault
    (:class:`_ReportedFault` is raised then), runs nothing more; the post entry of the
    run folder records the primitives that ran, the faulted one last.
    """
    from pushwiper import postprocess

    done: list[dict] = []
    kw = {"stations": executor.stations}

    def run(prim) -> None:
        try:
            rep = executor.run_primitive(prim)
        except BaseException as exc:
            reason = getattr(exc, "reason", type(exc).__name__)
            done.append({"kind": prim.kind, "duration_s": None, "fault": reason})
            if isinstance(exc, TrajectoryRefused):
                raise _RefusedPrimitive(prim.kind, exc) from exc
            raise
        done.append({"kind": prim.kind, "duration_s": rep.duration_s, "fault": rep.fault})
        if rep.fault is not None:
            raise _ReportedFault(prim.kind, rep)

    try:
        pixels = int(np.count_nonzero(obs.mask))
        for _ in range(dab_rounds):
            sites = residue_sites(obs)
            if not sites:
                break
            for xy in sites:
                run(postprocess.dab(xy, obs.T_base_cap, surface, **kw))
                run(postprocess.scrape(obs.T_base_cap, surface, **kw))
            obs = executor.observe()
            now = int(np.count_nonzero(obs.mask))
            if now > 0.95 * pixels:  # this round lifted (almost) nothing more
                break
            pixels = now
        run(postprocess.rinse(obs.T_base_cap, surface, **kw))
        run(postprocess.squeeze(obs.T_base_cap, surface, **kw))
        run(postprocess.final_wipe(obs.T_base_cap, obs.frame, surface, **kw))
        post_obs = executor.observe()
    except BaseException:
        if log is not None:
            try:
                log.post_stopped(float(executor.elapsed_s), done)
            except Exception as log_exc:  # the phase's own error is the one to raise
                logger.warning("could not record the post phase in %s: %s", log.path, log_exc)
        raise
    if log is not None:
        log.post(post_obs, done)
    return post_obs


def clean(
    executor: Executor,
    planner,
    *,
    q_th_px: int = Q_TH_PX,
    q_th_shape: tuple[int, int] | None = Q_TH_SHAPE,
    stop_regions: int | None = None,
    max_strokes: int = 30,
    time_budget_s: float | None = None,
    post_process: bool = True,
    dab_rounds: int = 3,
    run_dir: str | Path | None = None,
    aspi_config=None,
    surface=None,
    scrape_after_stroke: bool = True,
    max_refusals: int = 3,
    score: Callable[[np.ndarray, np.ndarray], float] | None = None,
    meta: dict | None = None,
) -> CleaningResult:
    """Run the Push-Wiper cycle on ``executor`` with ``planner`` until the stain is gathered.

    Args:
        executor: any :class:`~pushwiper.executor.Executor` (sim, pinocchio, ur7e, ...).
        planner: anything with ``plan(obs) -> Stroke`` (policy, expert, FC, PO).
        q_th_px: stop gathering once fewer stain pixels than this remain (paper: 100),
            counted on a map of ``q_th_shape``.
        q_th_shape: (H, W) the stop rule counts at (default the policy's 96 x 96 map;
            :mod:`pushwiper.stop_rule` gives the reasoning); None: the full mask.
        stop_regions: also stop gathering (reason ``"gathered"``) once the stain forms at
            most this many 8-connected regions of at least the detector's minimum area,
            counted after the detector's closing (:func:`pushwiper.stop_rule.gathered`);
            None: off.  For solid pieces, whose
            area a sponge cannot shrink, pass ``q_th_px=0, stop_regions=1``.
        max_strokes: stroke cap of the gathering phase.
        time_budget_s: executor seconds available to the gathering phase; a stroke whose
            trajectory would end past it is not started (the paper's matched budget).
        post_process: run the post-processing phase afterwards.
        dab_rounds: rounds of dabbing that cover the residue with the sponge face
            (:func:`residue_sites`; a scrape after each dab) before rinse, squeeze and
            the final wipe; a round that lowers the stain area by less than 5 % ends the
            dabbing.
        run_dir: folder to log every step into (must not hold a run yet); None = no log.
        aspi_config: :class:`pushwiper.aspi.ASPIConfig` for the stroke trajectories;
            None = the executor's ``aspi_config`` attribute if it has one (the UR7e
            executor limits the tool's turn rate below its own angular-speed check),
            else ASPI's defaults.
        surface: the surface ASPI maps strokes onto; None = the executor's ``surface``
            attribute if it has one, else the plane facing the camera.
        scrape_after_stroke: scrape the sponge after every stroke (paper protocol).
        max_refusals: consecutive refused trajectories tolerated (each is replanned).
        score: CS function ``(mask_before, mask_after) -> %``; default the paper's CS
            (pass :func:`pushwiper.mask.solid_cleaning_score`-based scoring for solids).
        meta: extra entries for ``run.json`` (layout, material, seed ...).

    Returns:
        :class:`CleaningResult`.  A stroke or primitive whose report holds a ``fault``
        ends the run there (``stop_reason`` ``"fault"``, no further motion, no
        post-processing or none after the faulted primitive, ``cs_after_post`` None);
        the run folder records the fault (a ``"fault"`` event and the faulted step) and
        is closed with status ``"fault"``.

    Raises:
        NothingToClean: the first observation holds no stain.
        ExecutionFault: the executor faulted (the run folder is closed with status
            ``"fault"`` first).
    """
    q_th_shape = stop_rule.check_shape(q_th_shape)
    if stop_regions is not None:
        count(stop_regions, "stop_regions", 1, 10**6)
    for name, value, hi in (
        ("q_th_px", q_th_px, 10**9),
        ("max_strokes", max_strokes, MAX_STROKES),
        ("dab_rounds", dab_rounds, 100),
        ("max_refusals", max_refusals, 1000),
    ):
        count(value, name, 0, hi)
    for name, value in (
        ("post_process", post_process),
        ("scrape_after_stroke", scrape_after_stroke),
    ):
        if not isinstance(value, (bool, np.bool_)):
            raise InvalidTypeError(f"{name} must be a bool (True or False), got {value!r}")
    if time_budget_s is not None:
        positive(time_budget_s, "time_budget_s")
    if score is not None and not callable(score):
        raise InvalidTypeError(f"score must be callable or None, got {type(score).__name__}")
    if meta is not None and not isinstance(meta, dict):
        raise InvalidTypeError(f"meta must be a dict or None, got {type(meta).__name__}")
    if not callable(getattr(planner, "plan", None)):
        raise InvalidTypeError(
            f"planner must have a plan(obs) method, got {type(planner).__name__}"
        )
    missing = missing_members(executor)
    if missing:
        raise InvalidTypeError(
            f"executor must implement the Executor protocol; {type(executor).__name__} "
            f"lacks {', '.join(missing)}"
        )
    settings = _Settings(
        q_th_px=int(q_th_px),
        q_th_shape=q_th_shape,
        stop_regions=stop_regions,
        max_strokes=int(max_strokes),
        time_budget_s=time_budget_s,
        post_process=bool(post_process),
        dab_rounds=int(dab_rounds),
        scrape_after_stroke=bool(scrape_after_stroke),
        max_refusals=int(max_refusals),
    )
    if surface is None:
        surface = executor.surface
    if aspi_config is None:
        aspi_config = getattr(executor, "aspi_config", None)
    cycle = _Cycle(
        executor,
        planner,
        settings,
        surface=surface,
        aspi_config=aspi_config,
        score=score or default_score,
    )
    return cycle.run(run_dir, meta)


@dataclass(frozen=True)
class _Settings:
    """:func:`clean`'s validated settings (documented there)."""

    q_th_px: int
    q_th_shape: tuple[int, int] | None
    stop_regions: int | None
    max_strokes: int
    time_budget_s: float | None
    post_process: bool
    dab_rounds: int
    scrape_after_stroke: bool
    max_refusals: int

    def to_dict(self) -> dict:
        """The ``settings`` entry of ``run.json``."""
        return {
            "q_th_px": self.q_th_px,
            "q_th_shape": None if self.q_th_shape is None else list(self.q_th_shape),
            "stop_regions": self.stop_regions,
            "max_strokes": self.max_strokes,
            "time_budget_s": self.time_budget_s,
            "post_process": self.post_process,
            "scrape_after_stroke": self.scrape_after_stroke,
        }


class _Cycle:
    """One :func:`clean` run: the gathering loop, the post-processing phase, and the one
    way a run ends on a fault or a refusal (:meth:`fail`, :meth:`stop_on_report`,
    :meth:`stop_on_refusal`).  Holds what the run has observed and executed so far."""

    def __init__(self, executor, planner, settings: _Settings, *, surface, aspi_config, score):
        from pushwiper.mask import DetectorConfig

        self.executor = executor
        self.planner = planner
        self.s = settings
        self.surface = surface
        self.aspi_config = aspi_config
        self.score = score
        self.min_region_px = DetectorConfig.min_area_px  # regions the detector would keep
        self.log: _RunLog | None = None
        self.strokes: list[Stroke] = []
        self.reports: list[ExecutionReport] = []
        self.refusals: list[str] = []
        self.t_gather: float | None = None  # executor clock at the end of the gathering
        self.ended: CleaningResult | None = None  # set when a fault or refusal ended it

    # -- the run ---------------------------------------------------------------------
    def run(self, run_dir: str | Path | None, meta: dict | None) -> CleaningResult:
        ex = self.executor
        self.wall0 = time.perf_counter()
        self.obs = ex.observe()
        self.initial = self.obs.mask.copy()
        n0 = int(np.count_nonzero(self.initial))
        if n0 == 0:
            raise NothingToClean("the first observation holds no stain pixel")
        self.t_start = float(ex.elapsed_s)
        if run_dir is not None:
            self.log = _RunLog(
                Path(run_dir),
                {
                    "executor": ex.name,
                    "planner": _name_of(self.planner),
                    "settings": self.s.to_dict(),
                    **(meta or {}),
                },
            )
            self.log.observation(0, self.obs, n0)
        self.pixels, self.times = [n0], [float(self.obs.time_s)]
        self.low = [stop_rule.stop_pixels(self.initial, self.s.q_th_shape)]

        try:
            stop = self._gather()
            if self.ended is not None:
                return self.ended
            self.t_gather = float(ex.elapsed_s)
            post_obs = None
            if self.s.post_process:
                try:
                    post_obs = _post_process(
                        ex, self.obs, self.surface, self.s.dab_rounds, self.log
                    )
                except _ReportedFault as exc:  # a primitive reported a fault: stop there
                    return self.stop_on_report(
                        exc.report, str(exc), phase="post", primitive=exc.kind
                    )
                except _RefusedPrimitive as exc:  # refused before moving: stop there
                    return self.stop_on_refusal(exc.refusal, phase="post", primitive=exc.kind)
        except BaseException as exc:  # observe(), planner, ASPI, executor, Ctrl-C ...
            self.fail(exc, phase="gathering" if self.t_gather is None else "post")
            raise
        result = self.result(stop, post_obs)
        if self.log is not None:
            self.log.finish(result)
        return result

    def _stop_reason(self) -> str | None:
        """Why the gathering stops before the next plan, or None to go on."""
        s = self.s
        if self.low[-1] < s.q_th_px:
            return "q_th"
        if s.stop_regions is not None and stop_rule.gathered(
            self.obs.mask, s.stop_regions, min_area=self.min_region_px
        ):
            return "gathered"
        if len(self.strokes) >= s.max_strokes:
            return "max_strokes"
        if s.time_budget_s is not None and self._elapsed() >= s.time_budget_s:
            return "time_budget"
        return None

    def _elapsed(self) -> float:
        return float(self.executor.elapsed_s) - self.t_start

    def _gather(self) -> str:
        """The gathering phase; returns its stop reason (:data:`STOP_REASONS`).  A faulted
        stroke or scrape, or a refused scrape, ends the run: :attr:`ended` is set then."""
        from pushwiper import aspi

        ex, s = self.executor, self.s
        consecutive_refusals = 0
        while True:
            stop = self._stop_reason()
            if stop is not None:
                return stop
            try:
                stroke = self.planner.plan(self.obs)
            except NoPushFound:  # stain left, but no push to make: on to post-processing
                return "no_push"
            except NothingToClean:
                return "nothing_to_clean"
            traj = aspi.interpolate(stroke, self.obs.T_base_cap, self.surface, self.aspi_config)
            if s.time_budget_s is not None and self._elapsed() + traj.duration > s.time_budget_s:
                return "time_budget"
            try:
                report = ex.execute(traj)
            except TrajectoryRefused as exc:  # nothing moved: plan again
                self.refusals.append(str(exc))
                consecutive_refusals += 1
                if self.log is not None:
                    self.log.event(
                        "refused", step=len(self.strokes) + 1, message=str(exc), index=exc.index
                    )
                if consecutive_refusals > s.max_refusals:
                    return "refused"
                continue
            consecutive_refusals = 0
            self.strokes.append(stroke)
            self.reports.append(report)
            n = len(self.strokes)
            if self.log is not None:
                self.log.stroke(n, stroke, report)
            if report.fault is not None:  # a faulted executor is not asked to scrape
                self.t_gather = float(ex.elapsed_s)
                self.ended = self.stop_on_report(report, f"stroke {n} faulted", step=n)
                return "fault"
            if s.scrape_after_stroke and not self._scrape(n):
                return self.ended.stop_reason
            self._observe(n)

    def _scrape(self, n: int) -> bool:
        """Scrape the sponge after stroke ``n``; False when that ended the run."""
        ex = self.executor
        try:
            rep = ex.run_primitive(_scrape(self.obs, self.surface, ex.stations))
        except TrajectoryRefused as exc:  # nothing moved; the sponge stays loaded
            self.t_gather = float(ex.elapsed_s)
            self.ended = self.stop_on_refusal(exc, phase="gathering", step=n, primitive="scrape")
            return False
        if rep.fault is not None:
            self.t_gather = float(ex.elapsed_s)
            self.ended = self.stop_on_report(
                rep, f"scrape after stroke {n} faulted", step=n, primitive="scrape"
            )
            return False
        return True

    def _observe(self, n: int) -> None:
        """Observe after stroke ``n`` (and its scrape) and record it."""
        self.obs = self.executor.observe()
        px = int(np.count_nonzero(self.obs.mask))
        self.pixels.append(px)
        self.low.append(stop_rule.stop_pixels(self.obs.mask, self.s.q_th_shape))
        self.times.append(float(self.obs.time_s))
        if self.log is not None:
            self.log.observation(n, self.obs, px)
            self.log.attach_pending()

    # -- how a run ends --------------------------------------------------------------
    def result(self, stop_reason: str, post_obs: Observation | None = None) -> CleaningResult:
        """The run so far as a :class:`CleaningResult` that stopped for ``stop_reason``."""
        t_now = float(self.executor.elapsed_s)
        t_gather = t_now if self.t_gather is None else self.t_gather
        gathered = self.obs.mask
        return CleaningResult(
            cs_before_post=self.score(self.initial, gathered),
            cs_after_post=None if post_obs is None else self.score(self.initial, post_obs.mask),
            n_strokes=len(self.strokes),
            sim_time_s=t_now - self.t_start,
            gathering_time_s=t_gather - self.t_start,
            stain_pixels=list(self.pixels),
            stop_pixels=list(self.low),
            times_s=list(self.times),
            strokes=list(self.strokes),
            reports=list(self.reports),
            stop_reason=stop_reason,
            initial_mask=self.initial,
            gathered_mask=gathered.copy(),
            post_mask=None if post_obs is None else post_obs.mask.copy(),
            post_pixels=None if post_obs is None else int(np.count_nonzero(post_obs.mask)),
            refusals=list(self.refusals),
            run_dir=None if self.log is None else self.log.path,
            wall_time_s=time.perf_counter() - self.wall0,
        )

    def fail(
        self, exc: BaseException, result: CleaningResult | None = None, **where: object
    ) -> None:
        """Close the run folder with status "fault" (once): a "fault" (or "interrupted")
        event naming ``exc`` and ``where`` it happened (step, primitive), and
        ``result`` (default: the run so far, stop reason "fault")."""
        log = self.log
        if log is None or log.meta["status"] != "running":
            return
        interrupted = isinstance(exc, KeyboardInterrupt)
        try:
            res = result if result is not None else self.result("fault")
            log.event(
                "interrupted" if interrupted else "fault",
                **where,
                message=str(exc) or type(exc).__name__,
                reason=getattr(exc, "reason", "interrupted" if interrupted else "error"),
                error=type(exc).__name__,
            )
            log.finish(res, status="fault")
        except Exception as log_exc:  # the run's own error is the one to raise
            logger.warning("could not close the run folder %s: %s", log.path, log_exc)

    def stop_on_report(
        self,
        report: ExecutionReport,
        message: str,
        *,
        phase: str = "gathering",
        step: int | None = None,
        primitive: str | None = None,
    ) -> CleaningResult:
        """End the run on a faulted report (nothing more moves): log the faulted step
        (of the gathering phase), close the run folder as "fault", return the result;
        ``message`` stands in for an empty ``report.message``."""
        fault = ExecutionFault(report.message or message, reason=str(report.fault))
        result = self.result("fault")
        log = self.log
        if log is not None and step is not None:
            try:
                log.fault_step(step, self.executor.elapsed_s, str(report.fault), primitive)
            except Exception as log_exc:
                logger.warning("could not log the faulted step in %s: %s", log.path, log_exc)
        where: dict = {"phase": phase}
        if step is not None:
            where["step"] = step
        if primitive is not None:
            where["primitive"] = primitive
        self.fail(fault, result, **where)
        logger.warning("run stopped on a fault: %s (%s)", fault, fault.reason)
        return result

    def stop_on_refusal(self, exc: TrajectoryRefused, **where: object) -> CleaningResult:
        """End the run on a primitive the executor refused before moving (a station it
        cannot reach): nothing more moves; stop reason "refused", a "refused" event naming
        ``where`` (phase, step, primitive), and the run folder closed as done."""
        self.refusals.append(str(exc))
        result = self.result("refused")
        log = self.log
        if log is not None:
            try:
                log.event("refused", **where, message=str(exc), index=exc.index)
                log.finish(result)
            except Exception as log_exc:
                logger.warning("could not close the run folder %s: %s", log.path, log_exc)
        logger.warning("run stopped: %s refused before moving: %s", where.get("primitive"), exc)
        return result


__all__ = ["STOP_REASONS", "CleaningResult", "clean", "default_score", "residue_sites"]
