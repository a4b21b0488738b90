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
