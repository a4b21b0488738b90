"""Evaluation harness: time-budget protocol, seeding, determinism across job counts, outputs."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from pushwiper.errors import InvalidInputError, NothingToClean
from pushwiper.evaluation import (
    EvalConfig,
    build_cases,
    derive_seed,
    evaluate,
    markdown_tables,
    run_cases,
    run_episode,
    summarise,
)
from pushwiper.executor import ExecutionReport, Observation
from pushwiper.frames import CaptureFrame, default_capture_pose
from pushwiper.paper import PAPER, TABLE_I_MAIN
from pushwiper.stroke import Stroke


class ScriptedExecutor:
    """A stand-in executor whose stain pixel count and clock follow a script.

    ``script`` is a list of (duration_s, stain_px) per executed trajectory (the scrape
    that follows takes no time); masks are the first ``stain_px`` pixels in raster
    order, so CS is known exactly.
    """

    name = "scripted"
    surface = None
    stations = None

    def __init__(self, n0: int, script: list[tuple[float, int]]):
        self.frame = CaptureFrame.orthographic((48, 64), (0.5, 0.4))
        self.n, self.script = n0, list(script)
        self.t = 0.0
        self.primitives = []

    @property
    def elapsed_s(self) -> float:
        return self.t

    def observe(self):
        m = np.zeros(self.frame.image_shape, bool)
        m.flat[: self.n] = True
        return Observation(m, default_capture_pose(), self.frame, self.t)

    def execute(self, trajectory):
        dt, self.n = self.script.pop(0)
        self.t += dt
        return ExecutionReport(duration_s=dt)

    def run_primitive(self, primitive):
        self.primitives.append(primitive.kind)
        return ExecutionReport()

    def close(self) -> None:
        pass


class CountingPlanner:
    """Plans a short fixed stroke (its ASPI trajectory lasts well under a second)."""

    def __init__(self, fail_after=None):
        self.calls = 0
        self.fail_after = fail_after

    def plan(self, obs):
        if self.fail_after is not None and self.calls >= self.fail_after:
            raise NothingToClean("done")
        self.calls += 1
        return Stroke(np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]]))


def _ep(executor, planner, **kw):
    # the scripted masks count at full resolution; the horizon extension is tested apart
    kw = {"material": "ketchup", "q_th_shape": None, "horizon_s": 0.0, **kw}
    return run_episode(executor, planner, **kw)[0]


def test_push_wiper_mode_runs_until_below_q_th():
    env = ScriptedExecutor(1000, [(10.0, 600), (12.0, 300), (11.0, 99), (10.0, 50)])
    ep = _ep(env, CountingPlanner(), q_th_px=100)
    assert ep.strokes == 3 and ep.completed
    assert ep.time_s == pytest.approx(33.0)
    assert ep.cs == pytest.approx(100 * (1 - 99 / 1000))
    assert [c[2] for c in ep.curve] == [1000, 600, 300, 99]
    assert env.primitives == ["scrape"] * 3  # a scrape after every trajectory


def test_stroke_cap_and_nothing_to_clean_stop_the_loop():
    env = ScriptedExecutor(1000, [(10.0, 900)] * 10)
    ep = _ep(env, CountingPlanner(), max_strokes=4)
    assert ep.strokes == 4 and not ep.completed
    ep = _ep(ScriptedExecutor(1000, [(10.0, 900)] * 10), CountingPlanner(fail_after=2))
    assert ep.strokes == 2


def test_baseline_reports_best_cs_within_budget_and_drops_the_overrun():
    # CS per stopping point: 40 (t=20), 70 (t=40), 20 (t=60: smear), 90 (t=80 > budget)
    env = ScriptedExecutor(1000, [(20.0, 600), (20.0, 300), (20.0, 800), (20.0, 100), (20.0, 0)])
    ep = _ep(env, CountingPlanner(), budget_s=70.0, max_strokes=50)
    assert ep.strokes == 3  # the 4th trajectory ends at 80 s > 70 s: not a stopping point
    assert ep.cs == pytest.approx(70.0)  # best, not last
    assert ep.cs_final == pytest.approx(20.0)
    assert ep.time_s == pytest.approx(60.0)
    # exactly at the budget still counts
    env = ScriptedExecutor(1000, [(35.0, 600), (35.0, 500), (35.0, 0)])
    ep = _ep(env, CountingPlanner(), budget_s=70.0, max_strokes=50)
    assert ep.strokes == 2 and ep.cs == pytest.approx(50.0)


def test_negative_cs_is_kept():
    env = ScriptedExecutor(100, [(10.0, 150), (10.0, 180), (10.0, 0)])
    ep = _ep(env, CountingPlanner(), budget_s=25.0, max_strokes=50)
    assert ep.cs == pytest.approx(-50.0)  # smearing: best stopping point still negative


def test_first_trajectory_counts_even_if_it_overruns():
    env = ScriptedExecutor(1000, [(90.0, 500), (10.0, 100)])
    ep, info = run_episode(
        env, CountingPlanner(), material="ketchup", budget_s=60.0, max_strokes=50, horizon_s=0.0
    )
    assert ep.strokes == 1 and info["overrun_first"]
    assert ep.cs == pytest.approx(50.0)


def test_cs_at_the_130_s_horizon_runs_a_baseline_past_a_short_budget():
    # stopping points at 40, 80, 120, 160 s: CS 40, 70, 20, 90
    env = ScriptedExecutor(1000, [(40.0, 600), (40.0, 300), (40.0, 800), (40.0, 100)] * 2)
    ep = _ep(env, CountingPlanner(), budget_s=50.0, max_strokes=50, horizon_s=130.0)
    assert ep.cs == pytest.approx(40.0) and ep.strokes == 1  # matched budget: T = 50 s
    assert ep.cs_at_horizon == pytest.approx(70.0)  # best within 130 s
    env = ScriptedExecutor(1000, [(40.0, 600), (40.0, 300), (40.0, 800), (40.0, 100)])
    ep = _ep(env, CountingPlanner(), max_strokes=4, horizon_s=130.0)  # Push-Wiper mode
    assert ep.cs_at_horizon == pytest.approx(20.0)  # the last stopping point within 130 s
    assert ep.cs == pytest.approx(90.0)


def test_stop_rule_counts_at_the_policy_map_resolution():
    # 1,000 px = the first 15.6 rows of the 48 x 64 mask: 64 cells of a 12 x 16 map
    env = ScriptedExecutor(1000, [(10.0, 900)] * 3)
    ep = _ep(env, CountingPlanner(), q_th_px=100, q_th_shape=(12, 16))
    assert ep.strokes == 0 and ep.completed
    env = ScriptedExecutor(1000, [(10.0, 900)] * 3)
    ep = _ep(env, CountingPlanner(), q_th_px=100, max_strokes=3)
    assert ep.strokes == 3 and not ep.completed


class PiecesExecutor(ScriptedExecutor):
    """Solid pieces: ``script`` is (duration_s, regions) per trajectory; the pieces are
    7 x 7 px squares (49 px each, above the detector's 40 px minimum; 245 px for five),
    set apart (13 px between groups: more than the detector's closing bridges) or side by
    side (a merged pile of the same area)."""

    def __init__(self, regions0: int, script: list[tuple[float, int]], pieces: int = 5):
        super().__init__(0, script)
        self.regions, self.pieces = regions0, pieces

    def observe(self):
        m = np.zeros(self.frame.image_shape, bool)
        groups = np.array_split(np.arange(self.pieces), self.regions)
        for g_i, g in enumerate(groups):  # a group: squares side by side in one row
            r = 1 + 20 * g_i
            m[r : r + 7, 2 : 2 + 7 * len(g)] = True
        return Observation(m, default_capture_pose(), self.frame, self.t)

    def execute(self, trajectory):
        dt, self.regions = self.script.pop(0)
        self.t += dt
        return ExecutionReport(duration_s=dt)


def test_solid_score_is_one_region_or_nothing():
    env = PiecesExecutor(5, [(10.0, 1)])
    ep = _ep(env, CountingPlanner(), material="solid", max_strokes=1)
    assert ep.cs == 100.0 and ep.completed
    env = PiecesExecutor(5, [(10.0, 2)])
    ep = _ep(env, CountingPlanner(), material="solid", max_strokes=1)
    assert ep.cs == 0.0 and not ep.completed


def test_solid_gathering_stops_at_one_region_not_at_the_area_rule():
    # 245 px of pieces is below q_th = 300 from the start: the area rule would stop at once
    env = PiecesExecutor(5, [(10.0, 3), (10.0, 1), (10.0, 2), (10.0, 5)])
    ep, extra = run_episode(
        env, CountingPlanner(), material="solid", q_th_px=300, q_th_shape=None, horizon_s=0.0
    )
    assert extra["stop_reason"] == "gathered"
    assert ep.strokes == 2 and ep.cs == 100.0 and ep.completed
    # the same pieces as paste: the area rule stops before any stroke
    env = PiecesExecutor(5, [(10.0, 3)])
    ep = _ep(env, CountingPlanner(), q_th_px=300)
    assert ep.strokes == 0 and ep.completed and ep.cs == 0.0


def test_derive_seed_is_a_stable_hash_of_the_keys():
    want = (
        int.from_bytes(
            hashlib.sha256(repr((3, "main", "ketchup", "simple", "2")).encode()).digest()[:4],
            "little",
        )
        & 0x7FFFFFFF
    )
    assert derive_seed(3, "main", "ketchup", "simple", 2) == want
    seeds = {c.layout_seed for c in build_cases(EvalConfig(trials=10))}
    assert len(seeds) == len(build_cases(EvalConfig(trials=10)))  # distinct layouts


def test_cases_follow_the_paper_protocol():
    cases = build_cases(EvalConfig(trials=10))
    main = [c for c in cases if c.table == "main"]
    assert len(main) == 40  # 2 materials x 2 layouts x 10
    assert all(c.methods[0] == "push_wiper" for c in main)  # Push-Wiper sets the budget
    unseen = [c for c in cases if c.table == "unseen"]
    counts = {m: sum(c.material == m for c in unseen) for m in {c.material for c in unseen}}
    assert counts == {"solid": 10, "liquid": 10, "pepper_sauce": 5, "oyster_sauce": 5}
    assert all(c.layout == ("solid" if c.material == "solid" else "complex") for c in unseen)
    post = [c for c in cases if c.table == "post"]
    assert len(post) == 10 and all(c.post for c in post)  # 5 per material
    # a trial's seed does not depend on how many trials run
    few = {
        (c.table, c.material, c.layout, c.trial): c.layout_seed
        for c in build_cases(EvalConfig(trials=2))
    }
    many = {(c.table, c.material, c.layout, c.trial): c.layout_seed for c in cases}
    assert all(many[k] == v for k, v in few.items() if k in many)


def test_config_validation():
    with pytest.raises(InvalidInputError, match="tables"):
        EvalConfig(tables=("main", "nope"))
    with pytest.raises(InvalidInputError, match="trials"):
        EvalConfig(trials=0)
    with pytest.raises(InvalidInputError, match="jobs"):
        EvalConfig(jobs=0)
    with pytest.raises(InvalidInputError, match="push_wiper"):
        EvalConfig(push_wiper="oracle")
    with pytest.raises(InvalidInputError, match="po"):
        EvalConfig(po="fc")


def _fake_result(method_cs: dict, material="ketchup", layout="simple", trial=0):
    eps = {}
    for m, cs in method_cs.items():
        eps[m] = {
            "method": m,
            "cs": cs,
            "cs_final": cs,
            "time_s": 100.0,
            "strokes": 5,
            "completed": True,
            "budget_s": None,
            "curve": [(0.0, 0.0, 100), (100.0, cs, 10)],
            "wall_s": 0.1,
            "cs_post": None,
            "time_post_s": None,
        }
    return {
        "table": "main",
        "material": material,
        "layout": layout,
        "trial": trial,
        "episodes": eps,
    }


def test_summary_statistics_and_markdown_labels_paper_numbers():
    res = [
        _fake_result({"push_wiper": 90.0, "fc": 50.0, "po": 60.0}, trial=0),
        _fake_result({"push_wiper": 80.0, "fc": 30.0, "po": 40.0}, trial=1),
        _fake_result({"push_wiper": 70.0, "fc": 10.0, "po": 20.0}, layout="complex"),
    ]
    s = summarise(res)["main"]
    # the sample std (n - 1), as the paper's tables: 90 and 80 -> 50 ** 0.5
    assert s["push_wiper/ketchup/simple"]["cs"] == {"mean": 85.0, "std": 50**0.5, "n": 2}
    assert s["push_wiper/ketchup/avg"]["cs"]["mean"] == pytest.approx(80.0)
    assert s["push_wiper/ketchup/avg"]["cs"]["std"] == pytest.approx(10.0)  # 90, 80, 70
    assert s["fc/overall/avg"]["cs"]["n"] == 3
    md = markdown_tables({"main": s}, EvalConfig())
    assert "85.00 ± 7.07" in md
    assert "70.00 (n=1)" in md and "70.00 ± 0.00" not in md  # one trial: no spread shown
    mean, std = TABLE_I_MAIN[("push_wiper", "ketchup", "simple")]
    assert "(*paper, real robot*)" in md and f"{mean:.2f} ± {std:.2f}" in md
    assert PAPER["main"] is TABLE_I_MAIN


# -- end to end on the proxy ----------------------------------------------------------------
def _strip_wall(results):
    out = []
    for r in results:
        r = json.loads(
            json.dumps(
                {
                    **r,
                    "episodes": {
                        m: {k: v for k, v in e.items() if k not in ("wall_s", "masks_packed")}
                        for m, e in r["episodes"].items()
                    },
                }
            )
        )
        out.append(r)
    return out


@pytest.mark.slow  # 11-15 s; kept out of the default run for CI time
def test_jobs_1_and_2_give_identical_results():
    """Shipped policy and PO checkpoints (torch sampling) in one process and in two."""
    pytest.importorskip("pymunk")
    pytest.importorskip("torch")
    cfg = EvalConfig.quick(tables=("main",), trials=1, max_strokes=2, max_baseline_trajectories=2)
    assert (cfg.push_wiper, cfg.po) == ("policy", "po")
    cases = build_cases(cfg)[1:3]
    a = run_cases(cases, jobs=1, progress=False)
    b = run_cases(cases, jobs=2, progress=False)
    assert _strip_wall(a) == _strip_wall(b)
    assert {m for r in a for m in r["episodes"]} == {"push_wiper", "fc", "po"}


def _one_expert_trial(**kw) -> EvalConfig:
    """Table I, one trial a cell, the expert as Push-Wiper, two pushes: seconds."""
    return EvalConfig.quick(
        tables=("main",),
        trials=1,
        push_wiper="expert",
        po="po_synth",
        max_strokes=2,
        max_baseline_trajectories=2,
        **kw,
    )


def test_evaluate_writes_all_outputs(tmp_path):
    pytest.importorskip("pymunk")
    cfg = _one_expert_trial(strip_case=("ketchup", "simple", 0))
    rep = evaluate(cfg, tmp_path, progress=False)
    for name in (
        "results.json",
        "tables.md",
        "main.csv",
        "trials.csv",
        "cs_vs_time.png",
        "mask_strip.png",
    ):
        assert (tmp_path / name).is_file(), name
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["summary"]["main"]["push_wiper/ketchup/simple"]["cs"]["n"] == 1
    # every baseline trajectory counted ended within Push-Wiper's completion time
    for r in data["results"]:
        budget = r["episodes"]["push_wiper"]["time_s"]
        for m in ("fc", "po"):
            e = r["episodes"][m]
            assert e["budget_s"] == pytest.approx(budget)
            assert e["overrun_first"] or e["time_s"] <= budget + 1e-9
    assert "Table I" in rep["markdown"]


def test_evaluate_removes_an_earlier_runs_tables_it_did_not_write(tmp_path):
    """A folder that held an earlier run's unseen.csv / post.csv keeps none of them after
    a run of Table I alone; other files are left alone."""
    pytest.importorskip("pymunk")
    for name in ("unseen.csv", "post.csv", "notes.txt"):
        (tmp_path / name).write_text("earlier\n")
    evaluate(_one_expert_trial(), tmp_path, progress=False)
    assert (tmp_path / "main.csv").is_file()
    assert not (tmp_path / "unseen.csv").exists() and not (tmp_path / "post.csv").exists()
    assert (tmp_path / "notes.txt").read_text() == "earlier\n"


def test_eval_command_quick(tmp_path, capsys):
    pytest.importorskip("pymunk")
    from pushwiper.cli import main

    argv = ["eval", "--quick", "--table", "main", "--trials", "1", "--push_wiper", "expert"]
    argv += [
        "--po",
        "po_synth",
        "--max_strokes",
        "1",
        "--no_progress",
        "--output_dir",
        str(tmp_path),
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "Table I" in out and "PushAll-Onetime (PO) (proxy)" in out
    assert (tmp_path / "results.json").is_file()
    log = [json.loads(x) for x in (tmp_path / "eval.jsonl").read_text().splitlines()]
    cases = [r["data"] for r in log if r["logger"] == "pushwiper.evaluation"]
    results = json.loads((tmp_path / "results.json").read_text())["results"]
    assert [c["cs"]["push_wiper"] for c in cases] == [
        r["episodes"]["push_wiper"]["cs"] for r in results
    ]
    assert log[-1]["event"] == "end" and log[-1]["data"]["status"] == "ok"


def test_the_stop_rule_resolution_reaches_the_runner_and_the_cases_proxy():
    """``EvalConfig.q_th_shape`` sets where the stop rule counts, for the runner and for
    the case's proxy (the teacher's simulations stop by the same rule)."""
    from pushwiper.eval_cases import Case
    from pushwiper.eval_run import make_case_executor

    assert EvalConfig().q_th_shape == (96, 96)
    assert EvalConfig(q_th_shape=[48, 64]).q_th_shape == (48, 64)
    with pytest.raises(InvalidInputError, match="q_th_shape"):
        EvalConfig(q_th_shape=(0, 96))
    with pytest.raises(InvalidInputError, match="not through sim_overrides"):
        EvalConfig(sim_overrides=(("q_th_shape", None),))
    for shape in ((96, 96), None):
        case = Case(
            "main", "ketchup", "simple", 0, 11, ("push_wiper",), EvalConfig(q_th_shape=shape)
        )
        ex = make_case_executor(case)
        try:
            assert ex.env.config.q_th_shape == shape
        finally:
            ex.close()
    # the runner: 1,000 px stop the 12 x 16 count at once (64 cells), not the full one
    ep = _ep(
        ScriptedExecutor(1000, [(10.0, 900)] * 2), CountingPlanner(), q_th_shape=None, max_strokes=2
    )
    assert ep.strokes == 2 and not ep.completed


def test_markdown_names_the_stop_rule_resolution():
    res = [_fake_result({"fc": 10.0, "po": 20.0, "push_wiper": 30.0})]
    md = markdown_tables(summarise(res), EvalConfig(tables=("main",)))
    assert "stop rule < 100 px on the 96 x 96 map" in md
    md = markdown_tables(summarise(res), EvalConfig(tables=("main",), q_th_shape=None))
    assert "on the full-resolution mask" in md and "96 x 96" not in md
