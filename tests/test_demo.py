"""`pushwiper demo`: the README's main job, end to end on a short run."""

from __future__ import annotations

import json

import pytest

from pushwiper.cli import main


@pytest.mark.parametrize("video", ["mp4", "none"])
def test_demo_runs_the_cycle_and_writes_run_folder_and_video(tmp_path, capsys, video):
    rc = main(
        ["demo", "--output_dir", str(tmp_path), "--max_strokes", "1", "--no_post", "--video", video]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert "CS gathering" in out and "planner      policy" in out
    runs = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert len(runs) == 1
    meta = json.loads((runs[0] / "run.json").read_text())
    assert meta["status"] == "done"
    videos = list(tmp_path.glob("*.mp4"))
    if video == "mp4":
        assert len(videos) == 1 and videos[0].stem == runs[0].name
        assert videos[0].stat().st_size > 10_000
    else:
        assert videos == []


def _run_cli(argv: list[str], capsys) -> tuple[int, str, str]:
    capsys.readouterr()
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse usage errors
        rc = exc.code
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_demo_names_the_run_after_a_layout_png_stem(tmp_path, capsys):
    """A --layout PNG path names the run by its stem: no nested folders, video beside it."""
    import cv2
    import numpy as np

    mask = np.zeros((480, 640), np.uint8)
    mask[200:280, 260:380] = 255
    png = tmp_path / "my masks" / "my mask.png"
    png.parent.mkdir()
    cv2.imwrite(str(png), mask)
    out = tmp_path / "out"
    argv = ["demo", "--layout", str(png), "--output_dir", str(out), "--planner", "expert"]
    rc, _, err = _run_cli([*argv, "--max_strokes", "1", "--no_post"], capsys)
    assert rc == 0, err
    runs = [p for p in out.iterdir() if p.is_dir()]
    assert [p.name.startswith("run_ketchup_my_mask_0_") for p in runs] == [True]
    assert (runs[0] / "run.json").is_file()
    assert [v.stem for v in out.glob("*.mp4")] == [runs[0].name]
    assert json.loads((runs[0] / "run.json").read_text())["layout"] == str(png)


@pytest.mark.parametrize(
    "extra", [["--no_post"], ["--material", "solid", "--layout", "solid"]], ids=["no_post", "solid"]
)
def test_demo_without_motion_still_writes_a_one_frame_video(tmp_path, capsys, extra):
    """--max_strokes 0 and no post-processing: the summary, exit 0, the initial frame."""
    from pushwiper.sim.video import probe_codec

    argv = ["demo", "--output_dir", str(tmp_path), "--planner", "expert", "--max_strokes", "0"]
    rc, out, err = _run_cli([*argv, *extra], capsys)
    assert rc == 0, err
    assert "CS gathering" in out
    (video,) = tmp_path.glob("*.mp4")
    assert probe_codec(video)[1] >= 1


@pytest.mark.parametrize("planner", ["policy_proxy", "policy_guard"])
def test_demo_policy_path_reaches_every_checkpoint_planner(tmp_path, capsys, planner):
    missing = tmp_path / "no_such_checkpoint"
    argv = ["demo", "--planner", planner, "--policy.path", str(missing), "--video", "none"]
    rc, _, err = _run_cli([*argv, "--output_dir", str(tmp_path / "out")], capsys)
    assert rc == 2 and "no_such_checkpoint" in err, err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


@pytest.mark.parametrize("planner", ["expert", "fc", "po", "teacher"])
def test_demo_refuses_policy_path_for_planners_without_a_checkpoint(tmp_path, capsys, planner):
    argv = ["demo", "--planner", planner, "--policy.path", str(tmp_path), "--video", "none"]
    rc, _, err = _run_cli([*argv, "--output_dir", str(tmp_path / "out")], capsys)
    assert rc == 2, err
    assert "--policy.path" in err and repr(planner) in err and "policy_proxy" in err, err
    assert not (tmp_path / "out").exists()


def test_demo_without_matplotlib_keeps_the_run_and_skips_only_the_pictures(
    tmp_path, capsys, caplog, monkeypatch
):
    """With the sim extra but not plot, the cleaning and its run folder are the job: the
    report pictures are skipped with a warning naming the extra (it used to end with
    exit 2 after the whole run)."""
    import pushwiper._deps

    real = pushwiper._deps.is_available
    monkeypatch.setattr(pushwiper._deps, "is_available", lambda m: m != "matplotlib" and real(m))
    argv = ["demo", "--planner", "expert", "--max_strokes", "1", "--no_post", "--video", "none"]
    with caplog.at_level("WARNING"):
        assert main([*argv, "--output_dir", str(tmp_path)]) == 0
    assert "pushwiper[plot]" in caplog.text and "report pictures skipped" in caplog.text
    (run,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert json.loads((run / "run.json").read_text())["status"] == "done"
    assert not (run / "pictures").exists() and "wrote" not in capsys.readouterr().out
