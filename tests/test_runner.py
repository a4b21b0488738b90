"""The cleaning runner: stopping rules, refusals, faults, run folders and the report."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pushwiper.errors import (
    ExecutionFault,
    InvalidInputError,
    InvalidTypeError,
    NothingToClean,
    PushWiperError,
    TrajectoryRefused,
)
from pushwiper.executor import ExecutionReport, Observation
from pushwiper.frames import CaptureFrame, default_capture_pose
from pushwiper.planar import PlanarPath
from pushwiper.run_report import cs_series, load_run, summary_text, write_pictures
from pushwiper.runner import clean
from pushwiper.stroke import Stroke


class WipeFake:
    """Stain = a bool grid; the sponge face (as a square) erases what it passes over.

    Time: trajectory duration per stroke, 1 s per primitive.
    """

    name = "wipe-fake"
    surface = None
    stations = None

    def __init__(self, mask, *, fault_at=None, raise_at=None, half_px=6):
        self.frame = CaptureFrame.orthographic(mask.shape, (0.5, 0.4))
        self.T_base_cap = default_capture_pose()
        self.mask = mask.copy()
        self.clock = 0.0
        self.executed = 0
        self.primitives = []
        self.fault_at, self.raise_at, self.half = fault_at, raise_at, half_px

    @property
    def elapsed_s(self):
        return self.clock

    def observe(self):
        return Observation(self.mask.copy(), self.T_base_cap.copy(), self.frame, self.clock)

    def execute(self, trajectory):
        path = PlanarPath.from_pose_trajectory(trajectory, self.T_base_cap)
        if not self.frame.contains(path.xy).all():
            raise TrajectoryRefused(
                "leaves the view", index=int(np.argmin(self.frame.contains(path.xy)))
            )
        self.executed += 1
        if self.raise_at == self.executed:
            raise ExecutionFault("connection lost", reason="connection_lost")
        h = self.half
        for u, v in np.round(self.frame.metres_to_pixels(path.xy)).astype(int):
            self.mask[max(v - h, 0) : v + h + 1, max(u - h, 0) : u + h + 1] = False
        self.clock += trajectory.duration
        n = len(trajectory)
        return ExecutionReport(
            times=trajectory.times - trajectory.times[0],
            achieved_positions=np.array(trajectory.positions),
            commanded_positions=np.array(trajectory.positions),
            force_z_n=np.full(n, 20.0),
            tracking_error_m=np.zeros(n),
            force_error_n=np.zeros(n),
            duration_s=trajectory.duration,
            fault="over_force" if self.fault_at == self.executed else None,
            extra={"q": np.zeros((n, 6)), "label": "fake"},
        )

    def run_primitive(self, primitive):
        self.primitives.append(primitive.kind)
        self.clock += 1.0
        return ExecutionReport(duration_s=1.0)

    def close(self):
        pass


class ColumnPlanner:
    """Sweeps the leftmost stained column band from top to bottom (deterministic)."""

    name = "columns"

    def __init__(self, offset_m=0.0):
        self.offset_m = offset_m
        self.calls = 0

    def plan(self, obs):
        self.calls += 1
        cols = np.nonzero(obs.mask.any(axis=0))[0]
        if cols.size == 0:
            raise NothingToClean("empty")
        rows = np.nonzero(obs.mask[:, cols[0]])[0]
        f = obs.frame
        x = (cols[0] + 3 - f.cx) * f.sx + self.offset_m
        y0, y1 = (rows.min() - f.cy) * f.sy, (rows.max() - f.cy) * f.sy + 1e-3
        ys = np.linspace(y0, y1, 16)
        return Stroke(np.column_stack((np.full(16, x), ys, np.zeros(16))))


def _square_mask(shape=(48, 64)):
    m = np.zeros(shape, dtype=bool)
    m[10:30, 20:44] = True
    return m


def test_runner_stops_below_q_th_and_logs_every_step(tmp_path):
    ex = WipeFake(_square_mask())
    res = clean(
        ex,
        ColumnPlanner(),
        q_th_px=1,
        post_process=False,
        scrape_after_stroke=False,
        run_dir=tmp_path / "run",
    )
    assert res.stop_reason == "q_th"
    assert res.stain_pixels[0] == 480 and res.stain_pixels[-1] == 0
    assert res.cs_before_post == 100.0 and res.cs_after_post is None
    assert res.n_strokes == len(res.strokes) == len(res.reports) == ex.executed
    assert res.stain_pixels == sorted(res.stain_pixels, reverse=True)
    assert res.sim_time_s == pytest.approx(sum(r.duration_s for r in res.reports))
    run = load_run(tmp_path / "run")
    assert run.meta["status"] == "done" and run.meta["executor"] == "wipe-fake"
    assert run.stain_pixels == res.stain_pixels
    assert len(run.masks) == res.n_strokes + 1
    np.testing.assert_array_equal(run.masks[0], _square_mask())
    np.testing.assert_array_equal(run.masks[-1], ex.mask)
    step1 = run.steps[1]
    stroke = Stroke.from_dict(json.loads((run.path / step1["stroke"]).read_text()))
    np.testing.assert_allclose(stroke.actions, res.strokes[0].actions)
    arrays = np.load(run.path / (step1["report"] + ".npz"))
    np.testing.assert_allclose(arrays["force_z_n"], 20.0)
    assert arrays["extra_q"].shape == (len(res.reports[0].times), 6)
    scalars = json.loads((run.path / (step1["report"] + ".json")).read_text())
    assert scalars["extra"] == {"label": "fake"} and scalars["fault"] is None
    assert cs_series(run.stain_pixels)[-1] == 100.0
    text = summary_text(run)
    assert "CS gathering 100.00" in text and f"strokes      {res.n_strokes}" in text
    pics = write_pictures(run)
    assert [p.name for p in pics] == ["mask_strip.png", "cs_over_time.png"]
    assert all(p.stat().st_size > 500 for p in pics)


def test_runner_honours_the_stroke_cap_and_the_time_budget():
    res = clean(
        WipeFake(_square_mask(), half_px=2),
        ColumnPlanner(),
        max_strokes=2,
        post_process=False,
        scrape_after_stroke=False,
    )
    assert res.stop_reason == "max_strokes" and res.n_strokes == 2
    one = clean(
        WipeFake(_square_mask(), half_px=2),
        ColumnPlanner(),
        max_strokes=1,
        post_process=False,
        scrape_after_stroke=False,
    )
    d = one.reports[0].duration_s
    # a budget for 2.5 strokes runs exactly 2 (the third would end past it)
    res = clean(
        WipeFake(_square_mask(), half_px=2),
        ColumnPlanner(),
        time_budget_s=2.5 * d,
        post_process=False,
        scrape_after_stroke=False,
    )
    assert res.stop_reason == "time_budget" and res.n_strokes == 2
    assert res.sim_time_s <= 2.5 * d


def test_refused_strokes_are_replanned_then_the_run_stops(tmp_path):
    ex = WipeFake(_square_mask())
    planner = ColumnPlanner(offset_m=1.0)  # every stroke lies 1 m outside the view
    res = clean(
        ex,
        planner,
        max_refusals=2,
        post_process=False,
        scrape_after_stroke=False,
        run_dir=tmp_path / "r",
    )
    assert res.stop_reason == "refused" and res.n_strokes == 0
    assert ex.executed == 0 and planner.calls == 3 and len(res.refusals) == 3
    assert res.cs_before_post == 0.0
    events = load_run(tmp_path / "r").meta["events"]
    assert [e["kind"] for e in events] == ["refused"] * 3


def test_a_faulted_stroke_ends_the_gathering_phase():
    res = clean(
        WipeFake(_square_mask(), fault_at=1),
        ColumnPlanner(),
        post_process=False,
        scrape_after_stroke=False,
    )
    assert (
        res.stop_reason == "fault" and res.n_strokes == 1 and res.reports[0].fault == "over_force"
    )


def test_a_faulted_executor_is_not_asked_to_scrape():
    ex = WipeFake(_square_mask(), fault_at=1)
    res = clean(ex, ColumnPlanner(), post_process=False, scrape_after_stroke=True)
    assert res.stop_reason == "fault" and ex.primitives == []


def test_an_execution_fault_is_raised_and_the_run_folder_closed(tmp_path):
    with pytest.raises(ExecutionFault):
        clean(
            WipeFake(_square_mask(), raise_at=2),
            ColumnPlanner(),
            post_process=False,
            scrape_after_stroke=False,
            run_dir=tmp_path / "f",
        )
    meta = json.loads((tmp_path / "f" / "run.json").read_text())
    assert meta["status"] == "fault" and meta["events"][-1]["reason"] == "connection_lost"


def test_an_executor_missing_a_protocol_member_is_named():
    class Bare:  # the three methods the runner once probed for, nothing else
        def observe(self): ...
        def execute(self, trajectory): ...
        def run_primitive(self, primitive): ...

    with pytest.raises(InvalidTypeError, match="Bare lacks name, surface, stations, elapsed_s"):
        clean(Bare(), ColumnPlanner(), post_process=False)


def test_bad_arguments_and_empty_stains_are_refused(tmp_path):
    with pytest.raises(NothingToClean):
        clean(WipeFake(np.zeros((48, 64), bool)), ColumnPlanner(), post_process=False)
    with pytest.raises(InvalidInputError, match="q_th_px"):
        clean(WipeFake(_square_mask()), ColumnPlanner(), q_th_px=-1)
    with pytest.raises(InvalidInputError, match="max_strokes"):
        clean(WipeFake(_square_mask()), ColumnPlanner(), max_strokes=1.5)
    clean(
        WipeFake(_square_mask()),
        ColumnPlanner(),
        max_strokes=1,
        post_process=False,
        scrape_after_stroke=False,
        run_dir=tmp_path / "x",
    )
    with pytest.raises(InvalidInputError, match="already holds a run"):
        clean(WipeFake(_square_mask()), ColumnPlanner(), post_process=False, run_dir=tmp_path / "x")


def test_report_command_prints_the_summary_and_writes_pictures(tmp_path, capsys):
    from pushwiper.cli import main

    clean(
        WipeFake(_square_mask()),
        ColumnPlanner(),
        q_th_px=1,
        post_process=False,
        scrape_after_stroke=False,
        run_dir=tmp_path / "run",
    )
    assert main(["report", str(tmp_path / "run")]) == 0
    out = capsys.readouterr().out
    assert "CS gathering 100.00" in out and "mask_strip.png" in out
    assert (tmp_path / "run" / "pictures" / "cs_over_time.png").is_file()
    assert main(["report", str(tmp_path / "nothing")]) == 2


# ---------------------------------------------------------------------------------------
# the real proxy behind the sim executor
# ---------------------------------------------------------------------------------------
def _sim_episode(run_dir=None, seed=4):
    pytest.importorskip("pymunk")
    from pushwiper.executors.sim import SimExecutor
    from pushwiper.expert import ExpertPlanner

    ex = SimExecutor(seed=seed, layout="simple", material="ketchup")
    # counted at full resolution, the 100 px stop is never reached in three strokes
    res = clean(ex, ExpertPlanner(seed=seed), max_strokes=3, run_dir=run_dir, q_th_shape=None)
    return ex, res


def test_seeded_sim_episode_is_deterministic_and_fully_logged(tmp_path):
    ex_a, a = _sim_episode(tmp_path / "a")
    _, b = _sim_episode(tmp_path / "b")
    assert a.stain_pixels == b.stain_pixels and a.times_s == b.times_s
    assert a.post_pixels == b.post_pixels and a.cs == b.cs
    for sa, sb in zip(a.strokes, b.strokes, strict=True):
        np.testing.assert_array_equal(sa.actions, sb.actions)
    np.testing.assert_array_equal(a.post_mask, b.post_mask)
    assert a.n_strokes == 3 and a.stop_reason == "max_strokes"
    # post-processing ran the paper's sequence after the gathering phase
    run = load_run(tmp_path / "a")
    kinds = [p["kind"] for p in run.meta["post"]["primitives"]]
    # (dab, scrape) per residue pile and round, then rinse, squeeze, final wipe
    assert kinds[-3:] == ["rinse", "squeeze", "final_wipe"]
    pairs = kinds[:-3]
    assert len(pairs) >= 2 and len(pairs) % 2 == 0
    assert pairs == ["dab", "scrape"] * (len(pairs) // 2)
    np.testing.assert_array_equal(run.post_mask, a.post_mask)
    assert a.cs_after_post == pytest.approx((1 - a.post_pixels / a.stain_pixels[0]) * 100)
    # the proxy's clock: every stroke, scrape and primitive is accounted
    assert a.sim_time_s == pytest.approx(ex_a.env.sim_time_s)
    assert a.gathering_time_s < a.sim_time_s
    # a different seed gives a different episode
    _, c = _sim_episode(seed=5)
    assert c.stain_pixels != a.stain_pixels


def test_dabbing_residue_piles_before_the_final_wipe_stops_it_smearing():
    """A final full-coverage wipe over un-lifted ketchup smears it (measured CS -233.9 on
    this case); dabbing the residue first (a scrape after each dab) lifts it (CS 100.0)."""
    from pushwiper.executors.sim import SimExecutor
    from pushwiper.planning import make_planner

    cs = {}
    for rounds in (0, 3):
        ex = SimExecutor(seed=1, layout="simple", material="ketchup")
        r = clean(ex, make_planner("expert", seed=1), max_strokes=0, dab_rounds=rounds)
        cs[rounds] = r.cs_after_post
    assert cs[0] < -100.0, cs
    assert cs[3] > 80.0, cs


def test_dab_rounds_is_validated():
    from pushwiper.executors.sim import SimExecutor
    from pushwiper.planning import make_planner

    ex = SimExecutor(seed=1, layout="simple", material="ketchup")
    with pytest.raises(ValueError, match="dab_rounds"):
        clean(ex, make_planner("expert", seed=1), dab_rounds=-1)


def test_residue_sites_cover_every_stain_region_with_the_sponge_face():
    from pushwiper.runner import residue_sites
    from pushwiper.stroke import sponge_corners

    frame = CaptureFrame.orthographic((480, 640), (0.5, 0.4))
    mask = np.zeros((480, 640), bool)
    mask[50:70, 60:90] = True  # a small region
    mask[300:420, 400:600] = True  # a pile larger than the sponge face (140 x 84 px)
    mask[200:203, 300:303] = True  # 9 px: below min_area_px, left alone
    obs = Observation(mask, default_capture_pose(), frame, 0.0)
    sites = residue_sites(obs, min_area_px=10)
    rows, cols = np.mgrid[0:480, 0:640]
    under = np.zeros_like(mask)
    for x, y in sites:  # brute force: rasterise every yaw-0 sponge face
        c = frame.metres_to_pixels(sponge_corners(x, y, 0.0))
        under |= (
            (cols >= c[:, 0].min() - 1)
            & (cols <= c[:, 0].max() + 1)
            & (rows >= c[:, 1].min() - 1)
            & (rows <= c[:, 1].max() + 1)
        )
    big = mask.copy()
    big[200:203, 300:303] = False
    assert np.all(under[big]), "a stain pixel of a dabbed region is left uncovered"
    assert not under[200:203, 300:303].any()
    assert 2 <= len(sites) <= 12, sites  # greedy: 10 measured (4 would tile the pile)


# ---------------------------------------------------------------------------------------
# any error closes the run folder as "fault"; flags are validated
# ---------------------------------------------------------------------------------------
class _ObserveFails(WipeFake):
    def __init__(self, mask, fail_on: int, exc: BaseException) -> None:
        super().__init__(mask)
        self.n, self.fail_on, self.exc = 0, fail_on, exc

    def observe(self):
        self.n += 1
        if self.n == self.fail_on:
            raise self.exc
        return super().observe()


class _PlannerFails(ColumnPlanner):
    def __init__(self, exc: BaseException, on_call: int = 2) -> None:
        super().__init__()
        self.exc, self.on_call = exc, on_call

    def plan(self, obs):
        if self.calls + 1 == self.on_call:
            self.calls += 1
            raise self.exc
        return super().plan(obs)


@pytest.mark.parametrize(
    ("make", "exc_type"),
    [
        (
            lambda: (
                _ObserveFails(_square_mask(), 2, ExecutionFault("camera", "camera")),
                ColumnPlanner(),
            ),
            ExecutionFault,
        ),
        (
            lambda: (
                _ObserveFails(_square_mask(), 2, RuntimeError("camera gone")),
                ColumnPlanner(),
            ),
            RuntimeError,
        ),
        (lambda: (WipeFake(_square_mask()), _PlannerFails(ValueError("planner bug"))), ValueError),
        (
            lambda: (WipeFake(_square_mask()), _PlannerFails(InvalidInputError("bad mask"))),
            InvalidInputError,
        ),
        (lambda: (WipeFake(_square_mask()), _PlannerFails(KeyboardInterrupt())), KeyboardInterrupt),
        # ASPI refuses a stroke whose sponge path has zero length (all actions equal)
        (
            lambda: (
                WipeFake(_square_mask()),
                type("Still", (), {"plan": lambda self, obs: Stroke(np.zeros((16, 3)))})(),
            ),
            Exception,
        ),
    ],
    ids=["observe-fault", "observe-raw", "planner-raw", "planner-input", "ctrl-c", "aspi"],
)
def test_any_error_mid_run_closes_run_json_as_fault(make, exc_type, tmp_path):
    ex, planner = make()
    with pytest.raises(exc_type):
        clean(ex, planner, run_dir=tmp_path / "run", post_process=False, max_strokes=5)
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["status"] == "fault", meta
    assert meta["events"][-1]["kind"] in ("fault", "interrupted")
    assert meta["result"]["stop_reason"] == "fault"
    assert "status       fault" in summary_text(load_run(tmp_path / "run"))


def test_post_processing_fault_closes_run_json_as_fault(tmp_path):
    class PostFails(WipeFake):
        def run_primitive(self, primitive):
            if primitive.kind == "rinse":
                raise ExecutionFault("pump", "rinse_failed")
            return super().run_primitive(primitive)

    with pytest.raises(ExecutionFault):
        clean(PostFails(_square_mask()), ColumnPlanner(), run_dir=tmp_path / "r")
    assert json.loads((tmp_path / "r" / "run.json").read_text())["status"] == "fault"


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"post_process": "no"}, "post_process"),
        ({"post_process": 0}, "post_process"),
        ({"post_process": None}, "post_process"),
        ({"scrape_after_stroke": "yes"}, "scrape_after_stroke"),
        ({"max_strokes": 10**9}, "max_strokes"),
        ({"dab_rounds": 10**6}, "dab_rounds"),
        ({"max_refusals": -1}, "max_refusals"),
        ({"max_refusals": "3"}, "max_refusals"),
        ({"score": "cs"}, "score"),
        ({"meta": [1]}, "meta"),
    ],
)
def test_clean_validates_every_flag_before_anything_moves(kw, match):
    ex = WipeFake(_square_mask())
    with pytest.raises(PushWiperError, match=match):
        clean(ex, ColumnPlanner(), **kw)
    assert ex.executed == 0 and ex.primitives == []


def test_stop_regions_ends_the_gathering_when_the_stain_is_one_region():
    from pushwiper.stop_rule import gathered

    two = np.zeros((48, 64), dtype=bool)
    two[5:25, 5:25] = True  # 400 px: a region the detector keeps
    two[30:40, 50:60] = True  # 100 px, apart
    assert not gathered(two) and gathered(two, 2)
    assert gathered(two, min_area=200)  # the smaller piece is below the detector's minimum
    assert not gathered(np.zeros((8, 8), dtype=bool))  # nothing left is not a pile
    # ColumnPlanner wipes the leftmost band first: after it the square is gone, the speck stays
    res = clean(
        WipeFake(two, half_px=12),
        ColumnPlanner(),
        q_th_px=0,
        stop_regions=1,
        post_process=False,
        scrape_after_stroke=False,
    )
    assert res.stop_reason == "gathered"
    with pytest.raises(InvalidInputError, match="stop_regions"):
        clean(WipeFake(two), ColumnPlanner(), stop_regions=0, post_process=False)


def test_clean_kwargs_give_solids_the_region_rule_and_their_score():
    """Anything a sponge can shrink keeps the area rule and the paper's CS; rigid pieces
    get the region rule, and their CS is 100 only for one region
    as the detector counts it (a 3-px gap closed, a wide one not)."""
    from pushwiper.sim import get_material
    from pushwiper.stop_rule import clean_kwargs, solid_score

    for name in ("ketchup", "peanut_butter", "liquid", "pepper_sauce", "oyster_sauce"):
        assert clean_kwargs(get_material(name).rigid) == {}
    kw = clean_kwargs(get_material("solid").rigid)
    assert kw["q_th_px"] == 0 and kw["stop_regions"] == 1 and kw["score"] is solid_score
    pieces = np.zeros((60, 80), dtype=bool)
    pieces[10:30, 10:30] = True
    pieces[10:30, 33:53] = True  # 3 empty px between: one region to the detector
    assert solid_score(pieces, pieces) == 100.0
    pieces[10:30, 33:53] = False
    pieces[40:58, 60:78] = True  # far apart: two regions
    assert solid_score(pieces, pieces) == 0.0
    with pytest.raises(InvalidTypeError, match="rigid"):
        clean_kwargs("solid")


# ---------------------------------------------------------------------------------------
# a faulted report (stroke or primitive) ends the run: nothing more moves, closed "fault"
# ---------------------------------------------------------------------------------------
class _PrimitiveFaults(WipeFake):
    """Primitives of ``kind`` report ``over_force`` (the executor stops them itself)."""

    def __init__(self, mask, kind, **kw):
        super().__init__(mask, **kw)
        self.faulty = kind

    def run_primitive(self, primitive):
        rep = super().run_primitive(primitive)
        if primitive.kind == self.faulty:
            return ExecutionReport(duration_s=1.0, fault="over_force", message="edge over force")
        return rep


def test_a_faulted_stroke_runs_no_post_processing_and_closes_run_json_as_fault(tmp_path):
    ex = WipeFake(_square_mask(), fault_at=1)
    res = clean(ex, ColumnPlanner(), run_dir=tmp_path / "r")  # post_process on
    assert ex.primitives == [] and ex.executed == 1  # nothing moved after the fault
    assert res.stop_reason == "fault" and res.cs_after_post is None and res.post_mask is None
    assert res.cs_before_post == 0.0  # the stroke's effect was never observed
    meta = json.loads((tmp_path / "r" / "run.json").read_text())
    assert meta["status"] == "fault" and "post" not in meta
    assert meta["result"]["stop_reason"] == "fault" and meta["result"]["cs_after_post"] is None
    (event,) = meta["events"]
    assert event["kind"] == "fault" and event["step"] == 1 and event["reason"] == "over_force"
    assert event["message"]


def test_the_faulted_stroke_is_a_step_of_run_json_and_the_summary_lists_it(tmp_path):
    ex = WipeFake(_square_mask(), fault_at=2)
    res = clean(ex, ColumnPlanner(), post_process=False, run_dir=tmp_path / "r")
    assert res.n_strokes == 2
    run = load_run(tmp_path / "r")
    last = run.steps[-1]
    assert last["index"] == 2 and last["fault"] == "over_force" and last["observed"] is False
    assert last["stroke"] == "strokes/step_002.json" and last["report"] == "reports/step_002"
    assert (tmp_path / "r" / "strokes" / "step_002.json").is_file()
    assert len(run.masks) == len(run.stain_pixels) == len(run.times_s) == 2  # observed ones
    text = summary_text(run)
    assert "faults       step 2: over_force" in text and "status       fault" in text
    write_pictures(run)  # the unobserved step does not break the pictures


@pytest.mark.parametrize("kind", ["scrape", "rinse", "final_wipe"])
def test_a_faulted_primitive_report_stops_the_run(kind, tmp_path):
    ex = _PrimitiveFaults(_square_mask(), kind)
    res = clean(ex, ColumnPlanner(), q_th_px=1, run_dir=tmp_path / "r")
    assert ex.primitives[-1] == kind and ex.primitives.count(kind) == 1  # nothing after it
    assert res.stop_reason == "fault" and res.cs_after_post is None
    meta = json.loads((tmp_path / "r" / "run.json").read_text())
    assert meta["status"] == "fault" and meta["events"][-1]["kind"] == "fault"
    assert meta["events"][-1]["primitive"] == kind
    assert meta["events"][-1]["reason"] == "over_force"
    text = summary_text(load_run(tmp_path / "r"))
    if kind == "scrape":  # after the first stroke: no second stroke, no post phase
        assert ex.executed == 1 and "post" not in meta
        assert meta["steps"][-1]["fault_primitive"] == "scrape"
        assert "faults       step 1: over_force (scrape)" in text
    else:
        prims = meta["post"]["primitives"]
        assert meta["post"]["complete"] is False and prims[-1]["kind"] == kind
        assert prims[-1]["fault"] == "over_force"
        assert f"post {kind}: over_force" in text
        assert res.gathering_time_s < res.sim_time_s


def test_a_post_processing_exception_keeps_the_post_record_and_the_gathering_time(tmp_path):
    class WipeFails(WipeFake):
        def run_primitive(self, primitive):
            if primitive.kind == "final_wipe":
                raise ExecutionFault("force sensor lost", reason="stale_measurement")
            return super().run_primitive(primitive)

    ex = WipeFails(_square_mask())
    with pytest.raises(ExecutionFault):
        clean(ex, ColumnPlanner(), q_th_px=1, run_dir=tmp_path / "r")
    meta = json.loads((tmp_path / "r" / "run.json").read_text())
    assert meta["status"] == "fault" and meta["events"][-1]["phase"] == "post"
    prims = meta["post"]["primitives"]
    ran = ex.primitives[ex.primitives.index("rinse") :]
    assert [p["kind"] for p in prims] == [*ran, "final_wipe"]
    assert prims[-1]["fault"] == "stale_measurement" and meta["post"]["complete"] is False
    r = meta["result"]
    gather_end = meta["steps"][-1]["time_s"] + 0.0  # last gathering observation
    assert r["gathering_time_s"] == pytest.approx(gather_end - meta["steps"][0]["time_s"])
    assert r["sim_time_s"] == pytest.approx(r["gathering_time_s"] + len(ran))  # 1 s each
    assert not (tmp_path / "r" / "masks" / "post.png").exists()
    load_run(tmp_path / "r")  # still a readable run folder


def test_strokes_are_timed_with_the_executors_aspi_config_unless_one_is_given(monkeypatch):
    """An executor may say how its strokes must be timed (the UR7e limits the turn rate
    below its angular-speed check); an explicit aspi_config wins."""
    from pushwiper import aspi

    seen = []
    real = aspi.interpolate

    def spy(stroke, T, surface=None, config=None):
        seen.append(config)
        return real(stroke, T, surface, config)

    monkeypatch.setattr(aspi, "interpolate", spy)
    own = aspi.ASPIConfig(max_turn_rate_radps=0.7)
    ex = WipeFake(_square_mask())
    ex.aspi_config = own
    clean(ex, ColumnPlanner(), max_strokes=1, post_process=False, scrape_after_stroke=False)
    assert seen and all(c is own for c in seen)
    seen.clear()
    given = aspi.ASPIConfig(v_max_mps=0.05)
    ex = WipeFake(_square_mask())
    ex.aspi_config = own
    clean(ex, ColumnPlanner(), max_strokes=1, post_process=False, scrape_after_stroke=False,
          aspi_config=given)  # fmt: skip
    assert seen and all(c is given for c in seen)
    seen.clear()
    clean(WipeFake(_square_mask()), ColumnPlanner(), max_strokes=1, post_process=False,
          scrape_after_stroke=False)  # fmt: skip
    assert seen == [None]


class _RefusesPrimitive(WipeFake):
    """Refuses one primitive kind before moving (a station it cannot reach)."""

    def __init__(self, mask, kind, **kw):
        super().__init__(mask, **kw)
        self.refuse_kind = kind

    def run_primitive(self, primitive):
        if primitive.kind == self.refuse_kind:
            self.primitives.append(primitive.kind)
            raise TrajectoryRefused(
                "joint wrist_3 out of its limits", index=0, reason="joint_limit"
            )
        return super().run_primitive(primitive)


def test_a_refused_scrape_ends_the_run_without_moving_again(tmp_path):
    """The scrape after a stroke refused before moving (e.g. its station needs a joint
    past its limit): the run ends there, stop reason "refused", nothing more moves, no
    post-processing, and the run folder says what was refused."""
    ex = _RefusesPrimitive(_square_mask(), "scrape")
    res = clean(ex, ColumnPlanner(), max_strokes=5, run_dir=tmp_path / "r")
    assert res.stop_reason == "refused" and res.n_strokes == 1
    assert ex.executed == 1 and ex.primitives == ["scrape"]  # the refused one, nothing after
    assert res.cs_after_post is None and "wrist_3" in res.refusals[-1]
    meta = load_run(tmp_path / "r").meta
    assert meta["status"] == "done" and meta["result"]["stop_reason"] == "refused"
    last = meta["events"][-1]
    assert last["kind"] == "refused" and last["primitive"] == "scrape"
    assert last["phase"] == "gathering" and last["step"] == 1


def test_a_refused_post_processing_primitive_ends_the_post_phase(tmp_path):
    ex = _RefusesPrimitive(_square_mask(), "rinse")
    res = clean(ex, ColumnPlanner(), max_strokes=3, run_dir=tmp_path / "r")
    assert res.stop_reason == "refused" and res.n_strokes >= 1 and res.cs_after_post is None
    assert ex.primitives[-1] == "rinse" and "squeeze" not in ex.primitives
    meta = load_run(tmp_path / "r").meta
    assert meta["status"] == "done"
    assert meta["events"][-1]["kind"] == "refused" and meta["events"][-1]["phase"] == "post"
