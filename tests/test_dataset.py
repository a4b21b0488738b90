"""Demonstration dataset: round trip, LeRobot v3-style layout, resume and crash safety."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("pyarrow")

from pushwiper.errors import InvalidInputError
from pushwiper.expert import resize_mask
from pushwiper.frames import CaptureFrame, default_capture_pose, pose_to_vector
from pushwiper.policy.dataset import DatasetError, DemoDataset, DemoWriter

FRAME = CaptureFrame.orthographic((120, 160))


def _push(rng):
    m = np.zeros((120, 160), bool)
    r0, c0 = rng.integers(10, 80), rng.integers(10, 120)
    m[r0 : r0 + 25, c0 : c0 + 30] = True
    a = rng.uniform(-0.1, 0.1, (16, 3))
    return m, a


def test_round_trip_and_layout(tmp_path):
    rng = np.random.default_rng(0)
    written = []
    with DemoWriter(tmp_path, frame=FRAME, robot_type="test") as w:
        for ep in range(3):
            w.begin_episode(
                f"task{ep}", material="ketchup" if ep < 2 else "peanut_butter", layout="simple"
            )
            for _ in range(ep + 1):
                m, a = _push(rng)
                w.add(m, default_capture_pose(), a)
                written.append((ep, m, a))
            w.end_episode(cs=float(ep))
    info = json.loads((tmp_path / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["total_episodes"] == 3 and info["total_frames"] == 6 and info["total_tasks"] == 2
    assert info["features"]["observation.mask"]["shape"] == [96, 96, 1]
    assert info["features"]["action"]["shape"] == [48]
    for p in (
        "meta/episodes/chunk-000/file-000.parquet",
        "meta/tasks.parquet",
        "data/chunk-000/file-002.parquet",
    ):
        assert (tmp_path / p).is_file()
    assert not list(tmp_path.rglob("*.tmp"))

    ds = DemoDataset(tmp_path)
    arr = ds.arrays()
    assert len(arr) == 6 and ds.frame == FRAME
    for i, (ep, m, a) in enumerate(written):
        assert arr.episode_index[i] == ep
        np.testing.assert_array_equal(arr.masks[i], resize_mask(m, (96, 96)))  # lossless
        np.testing.assert_array_equal(arr.actions[i], a.astype(np.float32))
        np.testing.assert_allclose(arr.states[i], pose_to_vector(default_capture_pose()), atol=1e-6)
    assert arr.material.tolist() == ["ketchup"] * 3 + ["peanut_butter"] * 3
    assert [json.loads(e["meta"])["cs"] for e in ds.episodes] == [0.0, 1.0, 2.0]


def test_resume_skips_finished_episodes(tmp_path):
    rng = np.random.default_rng(1)
    with DemoWriter(tmp_path, frame=FRAME) as w:
        w.begin_episode("a", material="ketchup")
        w.add(*_push(rng)[:1], pose_to_vector(default_capture_pose()), _push(rng)[1])
        w.end_episode()
    w2 = DemoWriter(tmp_path)  # frame read from info.json
    assert w2.has_episode("a") and not w2.has_episode("b")
    with pytest.raises(InvalidInputError, match="already exists"):
        w2.begin_episode("a")
    w2.begin_episode("b")
    m, a = _push(rng)
    w2.add(m, default_capture_pose(), a)
    w2.end_episode()
    assert len(DemoDataset(tmp_path)) == 2
    assert DemoDataset(tmp_path).arrays().episode_index.tolist() == [0, 1]
    with pytest.raises(InvalidInputError, match="differs"):
        DemoWriter(tmp_path, frame=CaptureFrame.orthographic((480, 640)))


@pytest.mark.parametrize("on_partial", ["keep", "discard"])
def test_an_interrupted_episode_keeps_every_finished_push(tmp_path, on_partial):
    rng = np.random.default_rng(2)
    w = DemoWriter(tmp_path, frame=FRAME)
    w.begin_episode("done")
    w.add(*_push(rng)[:1], default_capture_pose(), np.zeros((16, 3)))
    w.end_episode()
    w.begin_episode("crashed", material="ketchup")
    pushes = [_push(rng) for _ in range(2)]
    for m, a in pushes:
        w.add(m, default_capture_pose(), a)
    del w  # the process dies: no end_episode, no close
    w2 = DemoWriter(tmp_path, on_partial=on_partial)
    ds = DemoDataset(tmp_path)
    if on_partial == "keep":
        assert w2.has_episode("crashed")
        assert ds.episodes[1]["interrupted"] and ds.episodes[1]["length"] == 2
        np.testing.assert_array_equal(
            ds.arrays().actions[1:], np.stack([a for _, a in pushes]).astype(np.float32)
        )
    else:
        assert not w2.has_episode("crashed") and len(ds) == 1


def test_bad_input(tmp_path):
    with pytest.raises(InvalidInputError, match="frame is required"):
        DemoWriter(tmp_path)
    w = DemoWriter(tmp_path, frame=FRAME)
    with pytest.raises(InvalidInputError, match="no open episode"):
        w.add(np.zeros((120, 160), bool), default_capture_pose(), np.zeros((16, 3)))
    w.begin_episode("x")
    with pytest.raises(InvalidInputError, match="does not match"):
        w.add(np.zeros((10, 10), bool), default_capture_pose(), np.zeros((16, 3)))
    with pytest.raises(InvalidInputError, match="actions must have shape"):
        w.add(np.zeros((120, 160), bool), default_capture_pose(), np.zeros((8, 3)))
    with pytest.raises(DatasetError, match="not a dataset"):
        DemoDataset(tmp_path / "nowhere")
