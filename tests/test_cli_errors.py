"""The CLI error boundary: a matrix of bad paths and values over every subcommand.

Each bad invocation must exit with status 2 (130 for Ctrl-C) and print exactly one line
on stderr, never a traceback; an unexpected error prints one line naming ``--debug``
(status 1) and ``--debug`` shows the traceback.  Run in-process through ``main(argv)``
(fast); a few run in a real interpreter.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from pushwiper.cli import main
from pushwiper.run_report import RUN_FORMAT

pytest.importorskip("pymunk")


def run_cli(argv: list[str], capsys) -> tuple[int, str]:
    capsys.readouterr()
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse usage errors
        rc = exc.code
    return rc, capsys.readouterr().err


def assert_one_line(rc: int, err: str, want_rc: int = 2) -> None:
    assert rc == want_rc, err
    assert "Traceback" not in err, err
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith("pushwiper"), err


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    return build_files(tmp_path_factory.mktemp("cli_errors"))


def build_files(d: Path) -> dict[str, Path]:
    """The bad (and good) files the matrix refers to, created under ``d``."""
    from pushwiper.mask_synth import render_scene

    f = {"dir": d / "a_dir", "file": d / "plain.txt"}
    f["dir"].mkdir()
    f["file"].write_text("not an image\n")
    f["under_file"] = f["file"] / "out.png"
    f["image"] = d / "table.png"
    cv2.imwrite(str(f["image"]), render_scene(seed=3, light_seed=3).image_bgr)
    mask = np.zeros((48, 64), np.uint8)
    mask[10:30, 10:40] = 255
    f["mask"] = d / "mask.png"
    cv2.imwrite(str(f["mask"]), mask)
    f["non_utf8"] = d / "latin1.json"
    f["non_utf8"].write_bytes(b'{"rules": "\xff\xfe caf\xe9"}')
    f["bad_json"] = d / "bad.json"
    f["bad_json"].write_text("{not json")
    f["list_json"] = d / "list.json"
    f["list_json"].write_text("[]")
    f["missing"] = d / "does_not_exist.png"
    # run folders
    for name, text in {
        "run_corrupt": "{truncated",
        "run_list": "[]",
        "run_non_utf8": None,
        "run_bad_steps": json.dumps({"format": RUN_FORMAT, "steps": [{"index": "x"}]}),
        "run_bad_result": json.dumps(
            {"format": RUN_FORMAT, "steps": [], "result": {"cs_before_post": "high"}}
        ),
        "run_other_format": json.dumps({"format": 999, "steps": []}),
    }.items():
        p = d / name
        p.mkdir()
        if text is None:
            (p / "run.json").write_bytes(b"\xff\xfe\x00")
        else:
            (p / "run.json").write_text(text)
        f[name] = p
    f["run_dir_json"] = d / "run_dir_json"
    (f["run_dir_json"] / "run.json").mkdir(parents=True)
    # checkpoints
    for name, text in {"ckpt_corrupt": "{", "ckpt_list": "[]", "ckpt_non_utf8": None}.items():
        p = d / name
        p.mkdir()
        if text is None:
            (p / "config.json").write_bytes(b"\xff\xfe")
        else:
            (p / "config.json").write_text(text)
        f[name] = p
    # datasets: a real one, then damaged copies
    sys.path.insert(0, str(Path(__file__).parent))
    import shutil

    from test_policy_train import _demos

    good = _demos(d / "ds_good", n=4)
    f["ds_good"] = good
    for name in (
        "ds_info_corrupt",
        "ds_info_list",
        "ds_info_non_utf8",
        "ds_parquet",
        "ds_no_frame",
        "ds_episodes_parquet",
        "ds_tasks_parquet",
    ):
        shutil.copytree(good, d / name)
        f[name] = d / name
    (f["ds_info_corrupt"] / "meta" / "info.json").write_text("{")
    (f["ds_info_list"] / "meta" / "info.json").write_text("[]")
    (f["ds_info_non_utf8"] / "meta" / "info.json").write_bytes(b"\xff\xfe")
    own = json.loads((good / "meta" / "pushwiper.json").read_text())
    own.pop("capture_frame")  # the LeRobot v3 layout keeps the frame in pushwiper.json
    (f["ds_no_frame"] / "meta" / "pushwiper.json").write_text(json.dumps(own))
    for pq in (f["ds_episodes_parquet"] / "meta" / "episodes").rglob("*.parquet"):
        pq.write_bytes(b"garbage")
    (f["ds_tasks_parquet"] / "meta" / "tasks.parquet").write_bytes(b"PAR1\x00\x00PAR1")
    for pq in (f["ds_parquet"] / "data").rglob("*.parquet"):
        pq.write_bytes(b"PAR1 this is not parquet PAR1")
    f["state_corrupt"] = d / "state_corrupt"
    (f["state_corrupt"] / "last" / "training_state").mkdir(parents=True)
    (f["state_corrupt"] / "last" / "training_state" / "state.pt").write_bytes(b"garbage")
    return f


def _matrix() -> list[tuple[str, list[str]]]:
    """(id, argv) with {name} placeholders for the fixture files."""
    m: list[tuple[str, list[str]]] = []

    def add(name: str, *argv: str) -> None:
        m.append((name, list(argv)))

    # sim: values and paths
    for flag, value in [
        ("--seed", "-1"),
        ("--seed", "x"),
        ("--seed", str(2**40)),
        ("--strokes", "-1"),
        ("--strokes", "1000000000"),
        ("--budget_s", "-1"),
        ("--budget_s", "0"),
        ("--budget_s", "nan"),
        ("--budget_s", "inf"),
        ("--budget_s", "1e300"),
        ("--fps", "0"),
        ("--fps", "-3"),
    ]:
        add(f"sim{flag}={value}", "sim", flag, value)
    add("sim-layout-missing", "sim", "--layout", "{missing}")
    add("sim-layout-notimage", "sim", "--layout", "{file}")
    add("sim-layout-dir", "sim", "--layout", "{dir}")
    add("sim-material-unknown", "sim", "--material", "nosuch")
    add("sim-record-dir", "sim", "--strokes", "1", "--record", "{dir}")
    add("sim-record-under-file", "sim", "--strokes", "1", "--record", "{under_file}.gif")
    # demo
    for flag, value in [("--max_strokes", "-1"), ("--seed", "-1"), ("--fps", "0")]:
        add(f"demo{flag}={value}", "demo", flag, value)
    add("demo-policy-corrupt", "demo", "--policy.path", "{ckpt_corrupt}", "--video", "none")
    add("demo-policy-list", "demo", "--policy.path", "{ckpt_list}", "--video", "none")
    add("demo-policy-non-utf8", "demo", "--policy.path", "{ckpt_non_utf8}", "--video", "none")
    add("demo-policy-missing", "demo", "--policy.path", "{missing}", "--video", "none")
    add("demo-layout-unknown", "demo", "--layout", "nosuch", "--video", "none")
    add("demo-planner-unknown", "demo", "--planner", "nosuch", "--video", "none")
    add("demo-output-is-file", "demo", "--output_dir", "{file}", "--max_strokes", "0")
    # detect
    add("detect-missing", "detect", "{missing}")
    add("detect-dir", "detect", "{dir}")
    add("detect-notimage", "detect", "{file}")
    add("detect-config-non-utf8", "detect", "{image}", "--config", "{non_utf8}")
    add("detect-config-corrupt", "detect", "{image}", "--config", "{bad_json}")
    add("detect-config-list", "detect", "{image}", "--config", "{list_json}")
    add("detect-config-inline-bad", "detect", "{image}", "--config", "{{not json")
    add("detect-config-dir", "detect", "{image}", "--config", "{dir}")
    add("detect-output-dir", "detect", "{image}", "--output", "{dir}")
    add("detect-output-under-file", "detect", "{image}", "--output", "{under_file}")
    add(
        "detect-save-config-dir",
        "detect",
        "{image}",
        "--output",
        "{dir}/m.png",
        "--save_config",
        "{dir}",
    )
    add(
        "detect-width-negative",
        "detect",
        "{image}",
        "--frame.width_m",
        "-1",
        "--frame.height_m",
        "1",
    )
    add("detect-width-nan", "detect", "{image}", "--frame.width_m", "nan", "--frame.height_m", "1")
    add("detect-min-area-negative", "detect", "{image}", "--min_area", "-1")
    add("detect-clean-missing", "detect", "{image}", "--clean", "{missing}")
    # collect
    for flag, value in [("--tasks", "0"), ("--tasks", "-1"), ("--seed", "-1"), ("--jobs", "0")]:
        add(f"collect{flag}={value}", "collect", "--output_dir", "{dir}/c", flag, value)
    add("collect-max-strokes", "collect", "--output_dir", "{dir}/c", "--max_strokes", "-1")
    add(
        "collect-output-is-file",
        "collect",
        "--output_dir",
        "{file}",
        "--tasks",
        "1",
        "--no_progress",
    )
    add(
        "collect-info-corrupt",
        "collect",
        "--output_dir",
        "{ds_info_corrupt}",
        "--tasks",
        "1",
        "--no_progress",
    )
    for ds in ("ds_parquet", "ds_episodes_parquet", "ds_tasks_parquet"):
        add(
            f"collect-{ds}",
            "collect",
            "--output_dir",
            "{" + ds + "}",
            "--tasks",
            "1",
            "--no_progress",
        )
    add(
        "collect-info-list",
        "collect",
        "--output_dir",
        "{ds_info_list}",
        "--tasks",
        "1",
        "--no_progress",
    )
    # train
    base = ["train", "--output_dir", "{dir}/t", "--steps", "2", "--no_progress"]
    for flag, value in [
        ("--steps", "0"),
        ("--steps", "-5"),
        ("--batch_size", "0"),
        ("--lr", "0"),
        ("--lr", "nan"),
        ("--seed", "-1"),
        ("--augment", "0"),
        ("--num_threads", "-1"),
    ]:
        add(f"train{flag}={value}", *base, "--dataset.root", "{ds_good}", flag, value)
    for ds in (
        "missing",
        "file",
        "ds_info_corrupt",
        "ds_info_list",
        "ds_info_non_utf8",
        "ds_no_frame",
        "ds_parquet",
        "ds_episodes_parquet",
    ):  # (train does not read tasks.parquet: a damaged one is no error for it)
        add(f"train-dataset-{ds}", *base, "--dataset.root", "{" + ds + "}")
    add(
        "train-output-is-file",
        "train",
        "--dataset.root",
        "{ds_good}",
        "--output_dir",
        "{file}",
        "--steps",
        "2",
        "--no_progress",
    )
    add(
        "train-resume-corrupt-state",
        *base,
        "--dataset.root",
        "{ds_good}",
        "--policy.path",
        "{state_corrupt}",
    )
    add("train-resume-missing", *base, "--dataset.root", "{ds_good}", "--policy.path", "{missing}")
    # eval
    for flag, value in [
        ("--trials", "0"),
        ("--jobs", "0"),
        ("--seed", "-1"),
        ("--max_strokes", "0"),
    ]:
        add(f"eval{flag}={value}", "eval", "--quick", flag, value)
    add(
        "eval-output-is-file",
        "eval",
        "--quick",
        "--table",
        "unseen",
        "--push_wiper",
        "expert",
        "--output_dir",
        "{file}",
    )
    add("eval-resume-output-is-file", "eval", "--quick", "--resume", "--output_dir", "{under_file}")
    # report
    for run in (
        "missing",
        "file",
        "run_corrupt",
        "run_list",
        "run_non_utf8",
        "run_bad_steps",
        "run_bad_result",
        "run_other_format",
        "run_dir_json",
    ):
        add(f"report-{run}", "report", "{" + run + "}")
    # synth
    add("synth-missing", "synth", "{missing}")
    add("synth-notimage", "synth", "{file}")
    add("synth-output-dir", "synth", "{mask}", "--output", "{dir}")
    add("synth-work-area-negative", "synth", "{mask}", "--work_area", "-1", "1")
    add("synth-scale-zero", "synth", "{mask}", "--scale", "0")
    add("synth-lane-negative", "synth", "{mask}", "--lane_spacing", "-1")
    # sizes, counts and choices out of range
    add("sim-planner-unknown", "sim", "--planner", "nosuch")
    add("collect-jobs-huge", "collect", "--output_dir", "{dir}/c", "--jobs", "100000")
    add("collect-tasks-huge", "collect", "--output_dir", "{dir}/c", "--tasks", "1000000000")
    add("train-val-every-0", *base, "--dataset.root", "{ds_good}", "--val_every", "0")
    add("train-steps-huge", *base, "--dataset.root", "{ds_good}", "--steps", "1000000000000")
    add("train-batch-huge", *base, "--dataset.root", "{ds_good}", "--batch_size", "1000000000")
    add("eval-trials-huge", "eval", "--quick", "--trials", "1000000000")
    add("eval-table-unknown", "eval", "--table", "nosuch")
    add("eval-jobs-huge", "eval", "--quick", "--jobs", "1000000")
    add("demo-max-strokes-huge", "demo", "--max_strokes", "1000000")
    add("demo-video-unknown", "demo", "--video", "avi")
    add("synth-scale-huge", "synth", "{mask}", "--scale", "1e9")
    add("synth-work-area-nan", "synth", "{mask}", "--work_area", "nan", "1")
    add("detect-min-area-huge", "detect", "{image}", "--min_area", "100000000000")
    # unwritable places (/proc refuses new files, even for root)
    add("synth-output-unwritable", "synth", "{mask}", "--output", "/proc/pushwiper_plan.png")
    add("detect-output-unwritable", "detect", "{image}", "--output", "/proc/pushwiper_mask.png")
    add("sim-record-unwritable", "sim", "--strokes", "1", "--record", "/proc/pushwiper.gif")
    add("eval-output-unwritable", "eval", "--quick", "--output_dir", "/proc/pushwiper_eval")
    # top level
    add("unknown-command", "no-such-command")
    add("unknown-flag", "executors", "--bogus")
    return m


MATRIX = _matrix()


@pytest.mark.parametrize(("name", "argv"), MATRIX, ids=[n for n, _ in MATRIX])
def test_bad_invocation_is_one_line_exit_2(name, argv, files, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing lands in the repository
    names = {k: str(v) for k, v in files.items()}
    rc, err = run_cli([a.format(**names) for a in argv], capsys)
    assert_one_line(rc, err)


def test_matrix_is_broad():
    commands = {argv[0] for _, argv in MATRIX}
    assert {"sim", "demo", "detect", "collect", "train", "eval", "report", "synth"} <= commands
    assert len(MATRIX) >= 100


@pytest.mark.parametrize(
    ("command", "target"),
    [
        ("sim", "pushwiper.commands.sim.run"),
        ("collect", "pushwiper.policy.closed_loop.run_task"),
        ("train", "pushwiper.policy.train.train"),
        ("eval", "pushwiper.evaluation.evaluate"),
    ],
)
def test_ctrl_c_is_one_line_exit_130(command, target, files, capsys, tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(target, interrupted)
    if command == "sim":
        import pushwiper.cli

        monkeypatch.setattr(pushwiper.cli, "COMMANDS", dict(pushwiper.cli.COMMANDS))
    argv = {
        "sim": ["sim"],
        "collect": [
            "collect",
            "--output_dir",
            str(tmp_path / "c"),
            "--tasks",
            "1",
            "--no_progress",
        ],
        "train": [
            "train",
            "--dataset.root",
            str(files["ds_good"]),
            "--output_dir",
            str(tmp_path / "t"),
        ],
        "eval": ["eval", "--quick", "--output_dir", str(tmp_path / "e")],
    }[command]
    rc, err = run_cli(argv, capsys)
    assert_one_line(rc, err, want_rc=130)
    assert "interrupted" in err


def test_unexpected_error_names_debug_and_debug_shows_the_traceback(capsys, monkeypatch):
    def broken(args):
        return 1 / 0

    monkeypatch.setattr("pushwiper.commands.executors.run", broken)
    rc, err = run_cli(["executors"], capsys)
    assert_one_line(rc, err, want_rc=1)
    assert "ZeroDivisionError" in err and "--debug" in err
    with pytest.raises(ZeroDivisionError):
        main(["--debug", "executors"])
    with pytest.raises(ZeroDivisionError):
        main(["executors", "--debug"])


def test_demo_reports_the_real_error_not_the_video_writer(files, capsys, tmp_path, monkeypatch):
    """A failing run with a video writer open: the run's error is the one printed."""
    import pushwiper.runner

    def failing_clean(*args, **kwargs):
        raise pushwiper.runner.InvalidInputError("max_strokes must be ... (the real error)")

    monkeypatch.setattr(pushwiper.runner, "clean", failing_clean)
    rc, err = run_cli(
        ["demo", "--planner", "expert", "--output_dir", str(tmp_path), "--video", "gif"], capsys
    )
    assert_one_line(rc, err)
    assert "the real error" in err and "frames" not in err


def test_eval_max_strokes_below_one_is_a_usage_error_naming_the_flag(capsys, tmp_path):
    """EvalConfig needs max_strokes >= 1: argparse refuses 0 before any work, by flag."""
    rc, err = run_cli(
        ["eval", "--quick", "--max_strokes", "0", "--output_dir", str(tmp_path)], capsys
    )
    assert_one_line(rc, err)
    assert "argument --max_strokes: must be in [1, 1000], got 0" in err, err


@pytest.mark.parametrize(
    "argv",
    [["sim", "--strokes", "-1"], ["sim", "--budget_s", "-1"], ["report", "/nonexistent/run"]],
)
def test_subprocess_exit_status_and_one_line(argv):
    proc = subprocess.run(
        [sys.executable, "-m", "pushwiper.cli", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        env={"SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy", "PATH": "/usr/bin:/bin"},
    )
    assert_one_line(proc.returncode, proc.stderr)


def cli_audit() -> dict[str, int]:
    """Classify every matrix invocation: ``clean`` (exit 2, one line), ``traceback`` (an
    exception escaped main or a traceback was printed), ``accepted`` (exit 0: a bad value
    taken) or ``other`` (another exit status or several lines).  Run as a script:
    ``python tests/test_cli_errors.py``."""
    import contextlib
    import io
    import os
    import tempfile
    from collections import Counter

    counts: Counter = Counter()
    cwd = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp:
        os.chdir(tmp)  # nothing lands where the audit was started
        names = {k: str(v) for k, v in build_files(Path(tmp)).items()}
        for name, argv in MATRIX:
            err = io.StringIO()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                try:
                    rc = main([a.format(**names) for a in argv])
                except SystemExit as exc:
                    rc = exc.code
                except BaseException as exc:  # escaped main: a traceback for a user
                    rc = f"raised {type(exc).__name__}"
            text = err.getvalue()
            lines = text.strip("\n").split("\n") if text.strip() else []
            if isinstance(rc, str) or "Traceback" in text:
                kind = "traceback"
            elif rc == 0:
                kind = "accepted"
            elif rc == 2 and len(lines) == 1:
                kind = "clean"
            else:
                kind = "other"
            counts[kind] += 1
            if kind != "clean":
                print(f"{kind:9s} {name}: rc={rc} {text.strip()[-160:]!r}")
        os.chdir(cwd)
    return dict(counts)


if __name__ == "__main__":
    import os

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    print(f"{len(MATRIX)} CLI invocations:", cli_audit())
