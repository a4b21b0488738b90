"""Demonstration dataset: round trip, the LeRobotDataset v3.0 spec, both layouts, crash safety."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyarrow")

from pushwiper.errors import InvalidInputError
from pushwiper.frames import CaptureFrame, default_capture_pose, pose_to_vector
from pushwiper.maskops import resize_mask
from pushwiper.policy.dataset import DatasetError, DemoDataset, DemoWriter, decode_png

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
    assert info["total_episodes"] == 3 and info["total_frames"] == 6 * 16
    assert info["total_tasks"] == 2
    assert info["features"]["observation.mask"]["shape"] == [96, 96, 1]
    assert info["features"]["action"]["shape"] == [3]  # one action per row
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
        assert ds.episodes[1]["interrupted"] and ds.episodes[1]["pushes"] == 2
        assert ds.episodes[1]["length"] == 2 * 16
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


# -- the older layout (pushwiper_format 1) ---------------------------------------------
LEGACY = Path(__file__).parent / "data" / "legacy_v1_demos"


def _legacy_pushes():
    """What tests/data/legacy_v1_demos holds: written by pushwiper 0.1.0's format-1
    writer (one row per push, action float32[48]) with exactly this recipe."""
    rng = np.random.default_rng(7)
    out = []
    for ep, n in enumerate((2, 1)):
        for k in range(n):
            m = np.zeros((120, 160), bool)
            r, c = 20 + 30 * k + 10 * ep, 30 + 20 * k
            m[r : r + 25, c : c + 30] = True
            out.append((ep, m, np.round(rng.uniform(-0.1, 0.1, (16, 3)), 4)))
    return out


def test_the_older_layout_is_still_read(tmp_path):
    ds = DemoDataset(LEGACY)
    assert ds.format == 1 and len(ds) == 3 and ds.frame == FRAME
    arr = ds.arrays()
    for i, (ep, m, a) in enumerate(_legacy_pushes()):
        assert arr.episode_index[i] == ep
        np.testing.assert_array_equal(arr.masks[i], resize_mask(m, (96, 96)))
        np.testing.assert_array_equal(arr.actions[i], a.astype(np.float32))
    masks, states = ds.full_masks(0)
    np.testing.assert_array_equal(masks[1], _legacy_pushes()[1][1])
    assert states.shape == (2, 7)
    with pytest.raises(DatasetError, match="read-only"):
        DemoWriter(LEGACY)


def test_training_arrays_are_the_same_from_either_layout(tmp_path):
    """Re-write the legacy pushes in the new layout: arrays() must not see a difference."""
    old = DemoDataset(LEGACY)
    with DemoWriter(tmp_path, frame=old.frame) as w:
        for e in old.episodes:
            w.begin_episode(e["key"], material=e["material"], layout=e["layout"])
            masks, states = old.full_masks(e["episode_index"])
            sel = old.arrays().episode_index == e["episode_index"]
            for m, s, a in zip(masks, states, old.arrays().actions[sel], strict=True):
                w.add(m, s, a)
            w.end_episode(**json.loads(e["meta"]))
    a, b = old.arrays(), DemoDataset(tmp_path).arrays()
    for f in ("masks", "states", "actions", "episode_index", "frame_index", "material"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


# -- the LeRobotDataset v3.0 spec ------------------------------------------------------
# Encoded from LeRobot's own code (datasets/utils.py DatasetInfo, io_utils.load_tasks,
# utils/constants.DEFAULT_FEATURES, tests/fixtures/dataset_factories.episodes_factory).
V3_INFO_KEYS = {
    "codebase_version": str,
    "fps": int,
    "features": dict,
    "total_episodes": int,
    "total_frames": int,
    "total_tasks": int,
    "chunks_size": int,
    "data_files_size_in_mb": int,
    "video_files_size_in_mb": int,
    "data_path": str,
    "splits": dict,
}
V3_DEFAULT_FEATURES = {
    "timestamp": "float32",
    "frame_index": "int64",
    "episode_index": "int64",
    "index": "int64",
    "task_index": "int64",
}
V3_EPISODE_COLUMNS = {
    "episode_index",
    "tasks",
    "length",
    "data/chunk_index",
    "data/file_index",
    "dataset_from_index",
    "dataset_to_index",
    "meta/episodes/chunk_index",
    "meta/episodes/file_index",
}


def check_v3(root: Path) -> dict:
    """Assert that ``root`` is a LeRobotDataset v3.0; returns the rows by column."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    info = json.loads((root / "meta/info.json").read_text())
    for k, t in V3_INFO_KEYS.items():
        assert isinstance(info[k], t) and not isinstance(info[k], bool), k
    assert info["codebase_version"] == "v3.0" and info["fps"] > 0
    unknown = set(info) - set(V3_INFO_KEYS) - {"robot_type", "video_path", "tools"}
    assert not unknown, f"LeRobot would warn about and drop {unknown}"
    feats = info["features"]
    for k, dtype in V3_DEFAULT_FEATURES.items():
        assert feats[k]["dtype"] == dtype and feats[k]["shape"] == [1], k
    for k, f in feats.items():
        assert f["dtype"] in {"image", "float32", "float64", "int64", "bool", "string"}, k
        assert all(isinstance(s, int) and s > 0 for s in f["shape"]), k
        if f["dtype"] == "image":
            assert len(f["shape"]) == 3 and f["names"] == ["height", "width", "channels"]
        elif f["names"] is not None:
            assert len(f["names"]) == f["shape"][0], k
    assert "video" not in {f["dtype"] for f in feats.values()} and not info.get("video_path")

    # episodes
    eps = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet")
    assert V3_EPISODE_COLUMNS <= set(eps.column_names)
    assert eps.schema.field("tasks").type == pa.list_(pa.string())
    ep = eps.to_pylist()
    assert [e["episode_index"] for e in ep] == list(range(info["total_episodes"]))
    # tasks: a pandas frame indexed by the task string
    tasks_t = pq.read_table(root / "meta/tasks.parquet")
    pmeta = json.loads(tasks_t.schema.metadata[b"pandas"])
    assert pmeta["index_columns"] == ["task"] and "task_index" in tasks_t.column_names
    task_of = dict(
        zip(
            tasks_t.column("task_index").to_pylist(),
            tasks_t.column("task").to_pylist(),
            strict=True,
        )
    )
    assert sorted(task_of) == list(range(info["total_tasks"]))

    # data: every feature is a column of the declared type, rows numbered globally
    rows = {k: [] for k in feats}
    end = 0
    for e in ep:
        assert e["dataset_from_index"] == end and e["dataset_to_index"] - end == e["length"]
        end = e["dataset_to_index"]
        path = root / info["data_path"].format(
            chunk_index=e["data/chunk_index"], file_index=e["data/file_index"]
        )
        t = pq.read_table(path)
        assert set(t.column_names) == set(feats)
        for k, f in feats.items():
            typ = t.schema.field(k).type
            if f["dtype"] == "image":
                assert typ == pa.struct([("bytes", pa.binary()), ("path", pa.string())]), k
            elif f["shape"] == [1]:
                assert typ == pa.from_numpy_dtype(np.dtype(f["dtype"])), k
            else:
                assert typ == pa.list_(pa.from_numpy_dtype(np.dtype(f["dtype"])), f["shape"][0])
        d = t.to_pydict()
        sel = [i for i, x in enumerate(d["episode_index"]) if x == e["episode_index"]]
        assert len(sel) == e["length"]
        assert [d["frame_index"][i] for i in sel] == list(range(e["length"]))
        np.testing.assert_allclose(
            [d["timestamp"][i] for i in sel], np.arange(e["length"]) / info["fps"], atol=1e-4
        )
        assert {task_of[d["task_index"][i]] for i in sel} <= set(e["tasks"])
        for k in feats:
            rows[k] += [d[k][i] for i in sel]
    assert end == info["total_frames"]
    assert rows["index"] == list(range(info["total_frames"]))

    # stats: per feature, equal to numpy over all rows (images per channel in [0, 1])
    stats = json.loads((root / "meta/stats.json").read_text())
    assert set(stats) == set(feats)
    for k in feats:
        assert set(stats[k]) == {"min", "max", "mean", "std", "count"} | {
            f"q{q:02d}" for q in (1, 10, 50, 90, 99)
        }, k
    for k, f in feats.items():
        if f["dtype"] == "image":
            x = np.concatenate([decode_png(c["bytes"]).ravel() for c in rows[k]]).astype(float)
            want = {"min": x.min(), "max": x.max(), "mean": x.mean(), "std": x.std()}
            for q in (0.01, 0.10, 0.50, 0.90, 0.99):
                want[f"q{round(q * 100):02d}"] = np.quantile(x, q, method="inverted_cdf")
            for s, v in want.items():
                assert np.asarray(stats[k][s]).shape == (1, 1, 1)
                assert np.asarray(stats[k][s]).item() == pytest.approx(v, abs=1e-9), (k, s)
        else:
            x = np.asarray(rows[k], dtype=float).reshape(len(rows[k]), -1)
            for s, fn in (("min", np.min), ("max", np.max), ("mean", np.mean), ("std", np.std)):
                np.testing.assert_allclose(stats[k][s], fn(x, axis=0), atol=1e-6, err_msg=k)
            for q in (0.01, 0.10, 0.50, 0.90, 0.99):
                np.testing.assert_allclose(
                    stats[k][f"q{round(q * 100):02d}"], np.quantile(x, q, axis=0), atol=1e-6
                )
        assert stats[k]["count"] == [info["total_frames"]]
    return rows


def test_a_freshly_collected_dataset_is_lerobot_v3(tmp_path):
    from pushwiper.commands.collect import collect

    totals = collect(tmp_path, tasks=3, max_strokes=2, progress=False)
    rows = check_v3(tmp_path)
    assert totals["frames"] == len(rows["index"]) == 16 * totals["pushes"]
    # the horizon across rows: 16 rows of one push hold its stroke, in order
    arr = DemoDataset(tmp_path).arrays()
    acts = np.asarray(rows["action"], np.float32).reshape(-1, 16, 3)
    np.testing.assert_array_equal(acts, arr.actions)
    assert rows["action_index"] == list(range(16)) * totals["pushes"]


def test_pandas_reads_the_task_index_as_lerobot_does(tmp_path):
    pd = pytest.importorskip("pandas")
    rng = np.random.default_rng(3)
    with DemoWriter(tmp_path, frame=FRAME) as w:
        for i, mat in enumerate(("ketchup", "peanut_butter")):
            w.begin_episode(f"t{i}", material=mat)
            w.add(*_push(rng)[:1], default_capture_pose(), _push(rng)[1])
            w.end_episode()
    tasks = pd.read_parquet(tmp_path / "meta/tasks.parquet")
    assert tasks.index.name == "task"
    assert tasks.iloc[1].name == "gather the peanut_butter stain"
    assert int(tasks.loc["gather the ketchup stain"].task_index) == 0


def test_hf_datasets_loads_it_as_lerobot_does(tmp_path):
    """LeRobot's loader: ``Dataset.from_parquet(files, features=<from info.json>)``."""
    datasets = pytest.importorskip("datasets")
    rng = np.random.default_rng(4)
    with DemoWriter(tmp_path, frame=FRAME) as w:
        w.begin_episode("t0", material="ketchup")
        pushes = [_push(rng) for _ in range(2)]
        for m, a in pushes:
            w.add(m, default_capture_pose(), a)
        w.end_episode()
    info = json.loads((tmp_path / "meta/info.json").read_text())
    feats = {}
    for k, f in info["features"].items():  # lerobot's get_hf_features_from_features
        if f["dtype"] == "image":
            feats[k] = datasets.Image()
        elif f["shape"] == [1]:
            feats[k] = datasets.Value(f["dtype"])
        else:
            feats[k] = datasets.Sequence(length=f["shape"][0], feature=datasets.Value(f["dtype"]))
    files = sorted(str(p) for p in (tmp_path / "data").glob("*/*.parquet"))
    hf = datasets.Dataset.from_parquet(files, features=datasets.Features(feats))
    assert len(hf) == 32
    row = hf[17]  # push 1, action 1
    np.testing.assert_allclose(row["action"], pushes[1][1][1].astype(np.float32))
    img = np.asarray(row["observation.mask"])
    np.testing.assert_array_equal(img > 127, resize_mask(pushes[1][0], (96, 96)))


def test_lerobot_loads_it_and_iterates_a_batch(tmp_path):
    lerobot_dataset = pytest.importorskip("lerobot.datasets.lerobot_dataset")
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(5)
    with DemoWriter(tmp_path, frame=FRAME) as w:
        for i in range(2):
            w.begin_episode(f"t{i}", material="ketchup")
            for _ in range(2):
                m, a = _push(rng)
                w.add(m, default_capture_pose(), a)
            w.end_episode()
    ds = lerobot_dataset.LeRobotDataset(
        "local/pushwiper",
        root=tmp_path,
        delta_timestamps={"action": [i / 16 for i in range(16)]},
    )
    assert ds.num_episodes == 2 and ds.num_frames == 64
    want = DemoDataset(tmp_path).arrays().actions
    item = ds[16]  # episode 0, push 1, action 0: the whole stroke
    np.testing.assert_allclose(item["action"].numpy(), want[1], atol=1e-6)
    assert item["task"] == "gather the ketchup stain"
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=8)))
    assert batch["action"].shape == (8, 16, 3)
    assert batch["observation.mask"].shape == (8, 1, 96, 96)


# -- crash safety: a child process killed by PID ---------------------------------------
CHILD = """
import signal, sys, time
from pathlib import Path
# Ctrl-C as in a terminal, even when the test run itself was started in the background
# of a non-interactive shell (which starts it with SIGINT ignored)
signal.signal(signal.SIGINT, signal.default_int_handler)
from pushwiper.policy import dataset as D
mode, ready = sys.argv[2], Path(sys.argv[3])

def hang():
    ready.write_text("x")
    time.sleep(120)

if mode == "between_pushes":  # after the first push of the second episode
    add = D.DemoWriter.add
    def patched(self, *a, **k):
        out = add(self, *a, **k)
        if self._open["episode_index"] == 1:
            hang()
        return out
    D.DemoWriter.add = patched
elif mode == "during_commit":  # data file written, episode row not yet
    write = D.DemoWriter._write_episodes
    def patched(self):
        if len(self._episodes) == 2:
            hang()
        write(self)
    D.DemoWriter._write_episodes = patched
from pushwiper.commands.collect import collect
collect(sys.argv[1], tasks=3, max_strokes=3, progress=False)
"""


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    from pushwiper.commands.collect import collect

    root = tmp_path_factory.mktemp("reference")
    collect(root, tasks=3, max_strokes=3, progress=False)
    ds = DemoDataset(root)
    assert ds.episodes[1]["pushes"] >= 2  # else "between two pushes" tests nothing
    return ds


@pytest.mark.parametrize(
    ("mode", "sig"),
    [("between_pushes", "SIGKILL"), ("between_pushes", "SIGINT"), ("during_commit", "SIGKILL")],
)
def test_collect_killed_by_pid_resumes_to_the_uninterrupted_dataset(tmp_path, reference, mode, sig):
    import os
    import signal
    import subprocess
    import sys
    import time

    from pushwiper.commands.collect import collect

    root, ready = tmp_path / "demos", tmp_path / "ready"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(root), mode, str(ready)])
    try:
        t0 = time.monotonic()
        while not ready.exists():
            assert child.poll() is None, "the child finished before it could be killed"
            assert time.monotonic() - t0 < 120, "the child never reached the kill point"
            time.sleep(0.02)
        os.kill(child.pid, getattr(signal, sig))
        child.wait(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode != 0
    partial = DemoDataset(root) if (root / "meta/info.json").exists() else None
    if mode == "between_pushes" and partial is not None:
        assert not any(e["key"] == reference.episodes[1]["key"] for e in partial.episodes)
    collect(root, tasks=3, max_strokes=3, progress=False)
    got = DemoDataset(root)
    assert len(got) == len(reference)  # every push, none lost, none doubled
    for e, r in zip(got.episodes, reference.episodes, strict=True):
        assert (e["key"], e["pushes"], e["interrupted"]) == (r["key"], r["pushes"], False)
        assert json.loads(e["meta"]) == json.loads(r["meta"])  # results kept
    a, b = got.arrays(), reference.arrays()
    np.testing.assert_array_equal(a.masks, b.masks)
    np.testing.assert_array_equal(a.actions, b.actions)
    check_v3(root)


class _Killed(BaseException):
    pass


@pytest.mark.parametrize("on_partial", ["keep", "discard"])
def test_an_episode_killed_during_its_commit_keeps_its_results(tmp_path, monkeypatch, on_partial):
    rng = np.random.default_rng(6)
    w = DemoWriter(tmp_path, frame=FRAME)
    w.begin_episode("first")
    w.add(*_push(rng)[:1], default_capture_pose(), np.zeros((16, 3)))
    w.end_episode(cs=1.0)
    w.begin_episode("second", material="ketchup")
    pushes = [_push(rng) for _ in range(2)]
    for m, a in pushes:
        w.add(m, default_capture_pose(), a)

    def killed(self):
        raise _Killed  # the process dies after the data file, before the episode row

    monkeypatch.setattr(DemoWriter, "_write_episodes", killed)
    with pytest.raises(_Killed):
        w.end_episode(cs=42.5, stop_reason="clean")
    monkeypatch.undo()
    del w
    DemoWriter(tmp_path, on_partial=on_partial)
    ds = DemoDataset(tmp_path)
    e = ds.episodes[1]
    assert e["key"] == "second" and not e["interrupted"] and e["pushes"] == 2
    assert json.loads(e["meta"]) == {"cs": 42.5, "stop_reason": "clean"}
    np.testing.assert_array_equal(
        ds.arrays().actions[1:], np.stack([a for _, a in pushes]).astype(np.float32)
    )
    check_v3(tmp_path)


def test_collect_counts_the_stop_rule_where_it_is_told(tmp_path):
    """``q_th_shape`` reaches the episodes: on an 8 x 8 map every stain is below 100 px
    from the start, so the episodes end before a push; on the default map they push."""
    import json

    from pushwiper.commands.collect import collect

    tiny = collect(tmp_path / "tiny", tasks=2, max_strokes=2, progress=False, q_th_shape=(8, 8))
    assert tiny["episodes"] == 2 and tiny["pushes"] == 0
    reasons = [
        json.loads(e["meta"])["stop_reason"] for e in DemoDataset(tmp_path / "tiny").episodes
    ]
    assert reasons == ["q_th", "q_th"]
    assert collect(tmp_path / "default", tasks=2, max_strokes=2, progress=False)["pushes"] > 0
    with pytest.raises(InvalidInputError, match="q_th_shape"):
        collect(tmp_path / "bad", tasks=1, progress=False, q_th_shape=(0, 8))


def test_collect_refuses_a_resume_with_other_settings(tmp_path):
    """A seed block's tasks (material, layout, capture pose by index) and its pushes
    follow the flags, so resuming it with other flags would mix two datasets: refused,
    naming the flag.  Another seed block joins the same folder; the same flags resume."""
    import json

    from pushwiper.commands.collect import RUNS_PATH, collect

    root = tmp_path / "demos"
    first = collect(root, tasks=1, max_strokes=1, progress=False)
    assert first["new_tasks"] == 1
    for kw, flag in (
        ({"tasks": 2, "max_strokes": 1}, "--tasks 1"),
        ({"tasks": 1, "max_strokes": 2}, "--max_strokes 1"),
        ({"tasks": 1, "max_strokes": 1, "capture": "fixed"}, "--capture 'varied'"),
        ({"tasks": 1, "max_strokes": 1, "q_th_shape": (192, 192)}, "--q_th_shape"),
    ):
        with pytest.raises(InvalidInputError, match=flag):
            collect(root, progress=False, **kw)
    assert collect(root, tasks=1, max_strokes=1, progress=False)["new_tasks"] == 0
    other = collect(root, tasks=1, max_strokes=1, seed=1, progress=False)
    assert other["new_tasks"] == 1 and other["episodes"] == 2
    runs = json.loads((root / RUNS_PATH).read_text())
    assert sorted(runs) == ["s0", "s1"] and runs["s0"]["teacher"] == "expert"
    check_v3(root)


def test_collect_checks_its_checkpoints_before_creating_the_dataset(tmp_path):
    from pushwiper.commands.collect import collect

    not_a_checkpoint = tmp_path / "photo"
    not_a_checkpoint.mkdir()
    for kw, match in (
        ({"dagger": not_a_checkpoint}, "dagger is not a policy checkpoint"),
        ({"dagger": tmp_path / "missing"}, "dagger checkpoint .* does not exist"),
        ({"teacher": "policy_proxy", "policy": not_a_checkpoint}, "policy is not a policy"),
    ):
        with pytest.raises(InvalidInputError, match=match):
            collect(tmp_path / "new", tasks=1, progress=False, **kw)
        assert not (tmp_path / "new").exists()
