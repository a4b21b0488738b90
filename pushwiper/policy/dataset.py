"""Demonstration datasets as genuine LeRobotDataset v3.0 folders, written with pyarrow.

Length (~980 lines), one module: the writer and the readers of one on-disk format.  The
layout constants, the schema, the statistics and the crash-safe commit order below are
shared by :class:`DemoWriter`, :class:`DemoArrays` and :class:`DemoDataset` and must change
together; split, one format would live in several files.

**What a row is.**  One row (a LeRobot *frame*) is one action of one segmented push:
``action`` = ``(x [m], y [m], dtheta [rad])`` of waypoint ``action_index`` (0..15) of
push ``push_index``, in the capture frame (float32[3]).  A push is 16 consecutive rows
that share the mask it was planned from and ``p_cap``; the horizon runs across rows, as
LeRobot's diffusion policy expects (``delta_timestamps={"action": [i / fps for i in
range(16)]}`` at a row with ``action_index == 0`` returns the whole stroke).  One
*episode* is one cleaning task (all its pushes).  ``timestamp = frame_index / fps`` is a
nominal clock: ``fps`` (default 16) = one push per nominal second, not robot time.

Layout under ``root`` (LeRobot v3.0)::

    meta/info.json                              codebase_version "v3.0", fps, features
                                                (dtype, shape, names), totals, path templates
    meta/stats.json                             per feature min / max / mean / std / count
                                                (images per channel in [0, 1])
    meta/tasks.parquet                          pandas frame indexed by ``task`` (the string),
                                                column ``task_index``
    meta/episodes/chunk-000/file-000.parquet    one row per episode: episode_index, tasks,
                                                length, dataset_from_index / to_index,
                                                data/chunk_index, data/file_index, ...
    data/chunk-{c:03d}/file-{f:03d}.parquet     the rows (one file per episode here)
    meta/pushwiper.json                         this library's own: format, capture frame
    meta/pushwiper_collect.json                 ``pushwiper collect``'s flags per seed block
    data/.staging/                              the episode being recorded (crash safety)

Frame columns: ``observation.mask`` (image: a lossless PNG of the 96x96 policy mask,
255 = stain, stored as the HF ``{bytes, path}`` image struct), optionally
``observation.mask_full`` (PNG of the mask at the executor's resolution, as planned
from), ``observation.state`` (p_cap as (x, y, z, qx, qy, qz, qw), float32[7], metres),
``action`` (float32[3]), ``push_index``, ``action_index``, ``timestamp``,
``frame_index``, ``episode_index``, ``index``, ``task_index``.  Episode rows also carry
``key`` (a stable name used to resume), ``pushes``, ``material``, ``layout``, ``seed``,
``interrupted`` and a JSON ``meta`` string (the episode's results).

The older layout (``pushwiper_format`` 1 in ``info.json``: one row per push with
``action`` float32[48], no stats) is still read by :class:`DemoDataset`.

Crash safety: every :meth:`DemoWriter.add` rewrites the open episode's staging file
atomically, so every finished push survives an interruption.
:meth:`DemoWriter.end_episode` first stages the episode's results (so a kill during the
commit loses nothing), writes the data file, then the episode row (the commit point),
then ``info.json`` and ``stats.json``.  Reopening a root resumes it: an episode staged
with its results is committed as it was; a staged, unfinished episode is kept as
``interrupted`` (``on_partial="keep"``, the default, e.g. for a real-robot recorder) or
dropped (``on_partial="discard"``, for a deterministic re-run such as ``pushwiper
collect``), and :meth:`DemoWriter.has_episode` tells a collector which keys are done.

Developer note for recorders (real robot): open ``DemoWriter(root, frame=..., robot_type=...)``,
then per task ``begin_episode(key, material=..., layout=...)``, ``add(mask, p_cap, actions)``
after each planned push and ``end_episode(**meta)``; ``close()`` at the end.
"""

from __future__ import annotations

import io
import json
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pushwiper._io import atomic_write_bytes, atomic_write_json, json_default, read_json_object
from pushwiper._validate import as_array, as_mask
from pushwiper.errors import InvalidInputError, PushWiperError
from pushwiper.frames import CaptureFrame, capture_state, map_actions
from pushwiper.stroke import N_ACTIONS

logger = logging.getLogger(__name__)

CODEBASE_VERSION = "v3.0"
#: Version of this library's use of the layout (bump on incompatible changes).
#: 1: one row per push (action float32[48]); 2: one row per action (LeRobot v3 proper).
PUSHWIPER_DATASET_FORMAT = 2
LEGACY_FORMAT = 1
#: Nominal rows per second: 16 actions = one push per nominal second.
DEFAULT_FPS = N_ACTIONS
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
TASKS_PATH = "meta/tasks.parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
PUSHWIPER_PATH = "meta/pushwiper.json"
STAGING_DIR = "data/.staging"
STATE_NAMES = ["x", "y", "z", "qx", "qy", "qz", "qw"]
ACTION_NAMES = ["x", "y", "dtheta"]
#: LeRobot's frame bookkeeping columns (``lerobot.utils.constants.DEFAULT_FEATURES``).
DEFAULT_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
#: Episode-row columns, in order (LeRobot's first, then this library's).
EPISODE_COLUMNS = [
    "episode_index",
    "tasks",
    "length",
    "data/chunk_index",
    "data/file_index",
    "dataset_from_index",
    "dataset_to_index",
    "meta/episodes/chunk_index",
    "meta/episodes/file_index",
    "task_index",
    "key",
    "pushes",
    "material",
    "layout",
    "seed",
    "interrupted",
    "meta",
]
#: LeRobot's quantiles (``compute_stats.DEFAULT_QUANTILES``) and their stats.json keys.
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)
#: Numeric (non-image) frame columns.
LOWDIM_KEYS = (
    "observation.state",
    "action",
    "push_index",
    "action_index",
    "timestamp",
    "frame_index",
    "episode_index",
    "index",
    "task_index",
)


class DatasetError(PushWiperError):
    """A dataset folder is malformed, of another format, or inconsistent."""


def encode_png(mask: np.ndarray) -> bytes:
    """Lossless PNG bytes of a bool mask (255 = stain)."""
    import cv2

    ok, buf = cv2.imencode(".png", mask.astype(np.uint8) * 255)
    if not ok:  # pragma: no cover - cv2 failure
        raise DatasetError("could not encode mask as PNG")
    return buf.tobytes()


def decode_png(data: bytes) -> np.ndarray:
    """bool mask from PNG bytes written by :func:`encode_png`."""
    import cv2

    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise DatasetError("a stored mask is not a readable PNG")
    return img > 127


def _write_parquet(path: Path, table) -> None:
    import pyarrow.parquet as pq

    sink = io.BytesIO()
    pq.write_table(table, sink, compression="zstd")
    atomic_write_bytes(path, sink.getvalue())


def _read_parquet(path: Path):
    import pyarrow.parquet as pq

    return pq.read_table(path)


def _read_json(path: Path) -> dict:
    return read_json_object(path, DatasetError)


def _image_schema_type():
    import pyarrow as pa

    return pa.struct([("bytes", pa.binary()), ("path", pa.string())])


def _frame_schema(full_shape: tuple[int, int] | None):
    import pyarrow as pa

    image = _image_schema_type()
    fields = [pa.field("observation.mask", image)]
    if full_shape is not None:
        fields.append(pa.field("observation.mask_full", image))
    fields += [
        pa.field("observation.state", pa.list_(pa.float32(), 7)),
        pa.field("action", pa.list_(pa.float32(), 3)),
        pa.field("push_index", pa.int64()),
        pa.field("action_index", pa.int64()),
        pa.field("timestamp", pa.float32()),
        pa.field("frame_index", pa.int64()),
        pa.field("episode_index", pa.int64()),
        pa.field("index", pa.int64()),
        pa.field("task_index", pa.int64()),
    ]
    return pa.schema(fields)


def _image_feature(h: int, w: int) -> dict:
    return {
        "dtype": "image",
        "shape": [h, w, 1],
        "names": ["height", "width", "channels"],
        "info": {"encoding": "png", "stain": 255, "lossless": True},
    }


def _features(image_shape, full_shape) -> dict:
    f = {"observation.mask": _image_feature(*image_shape)}
    if full_shape is not None:
        f["observation.mask_full"] = _image_feature(*full_shape)
    f["observation.state"] = {
        "dtype": "float32",
        "shape": [7],
        "names": STATE_NAMES,
        "info": {"meaning": "p_cap = T_base_cap", "units": "m (position), unit quaternion"},
    }
    f["action"] = {
        "dtype": "float32",
        "shape": [3],
        "names": ACTION_NAMES,
        "info": {
            "frame": "capture",
            "units": ["m", "m", "rad"],
            "actions_per_push": N_ACTIONS,
            "row": "one action (waypoint action_index) of push push_index",
        },
    }
    f["push_index"] = {"dtype": "int64", "shape": [1], "names": None}
    f["action_index"] = {"dtype": "int64", "shape": [1], "names": None}
    f.update({k: dict(v) for k, v in DEFAULT_FEATURES.items()})
    return f


def _tasks_table(tasks: list[str]):
    """``meta/tasks.parquet`` as pandas writes a frame indexed by ``task``."""
    import pyarrow as pa

    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": "task",
                "field_name": "task",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    schema = pa.schema(
        [pa.field("task_index", pa.int64()), pa.field("task", pa.string())],
        metadata={b"pandas": json.dumps(pandas_meta).encode()},
    )
    return pa.table({"task_index": list(range(len(tasks))), "task": list(tasks)}, schema=schema)


def _feature_stats(x: np.ndarray) -> dict[str, list]:
    """min / max / mean / std / count over axis 0 of (N, D) values (D kept)."""
    x = np.asarray(x, dtype=np.float64)
    return {
        "min": x.min(axis=0).tolist(),
        "max": x.max(axis=0).tolist(),
        "mean": x.mean(axis=0).tolist(),
        "std": x.std(axis=0).tolist(),
        "count": [int(x.shape[0])],
    }


def _aggregate_stats(parts: list[dict[str, list]]) -> dict[str, list]:
    """Exact pooled min / max / mean / std / count of per-episode stats."""
    n = np.array([p["count"][0] for p in parts], dtype=np.float64)
    means = np.array([p["mean"] for p in parts], dtype=np.float64)
    stds = np.array([p["std"] for p in parts], dtype=np.float64)
    total = n.sum()
    mean = (n[:, None] * means).sum(axis=0) / total
    second = (n[:, None] * (stds**2 + means**2)).sum(axis=0) / total
    return {
        "min": np.min([p["min"] for p in parts], axis=0).tolist(),
        "max": np.max([p["max"] for p in parts], axis=0).tolist(),
        "mean": mean.tolist(),
        "std": np.sqrt(np.maximum(second - mean**2, 0.0)).tolist(),
        "count": [int(total)],
    }


def _image_stat_shape(stats: dict[str, list]) -> dict[str, list]:
    """Per-channel image stats as LeRobot stores them: shape (C, 1, 1)."""
    return {k: (v if k == "count" else [[[float(c)]] for c in v]) for k, v in stats.items()}


class DemoWriter:
    """Append episodes of segmented pushes to a dataset root (resumable, crash-safe).

    Args:
        root: dataset folder (created if missing; resumed if it holds a dataset).
        frame: capture frame of the masks given to :meth:`add` (the actions' frame);
            required for a new dataset, checked against the stored one on resume.
        fps: nominal rows per second stored in ``info.json`` (integer, LeRobot's type;
            default 16 = one push per nominal second).
        robot_type: free text stored in ``info.json`` ("pushwiper_proxy", "ur7e" ...).
        image_shape: policy mask size (H, W) stored in ``observation.mask``.
        store_full_mask: also store the mask at its given resolution.
        on_partial: "keep" (finish a staged, unfinished episode as interrupted) or
            "discard" (drop it, so that a deterministic collector re-collects it).
    """

    def __init__(
        self,
        root: str | os.PathLike,
        *,
        frame: CaptureFrame | None = None,
        fps: int = DEFAULT_FPS,
        robot_type: str = "pushwiper_proxy",
        image_shape: tuple[int, int] = (96, 96),
        store_full_mask: bool = True,
        on_partial: str = "keep",
    ) -> None:
        if on_partial not in ("keep", "discard"):
            raise InvalidInputError(f"on_partial must be 'keep' or 'discard', got {on_partial!r}")
        if isinstance(fps, bool) or int(fps) != fps or fps < 1:
            raise InvalidInputError(f"fps must be an integer >= 1, got {fps!r}")
        self.root = Path(root)
        self.image_shape = (int(image_shape[0]), int(image_shape[1]))
        info_path = self.root / INFO_PATH
        if info_path.exists():
            info = _read_json(info_path)
            if info.get("pushwiper_format") == LEGACY_FORMAT:
                raise DatasetError(
                    f"{self.root} is in the older pushwiper_format {LEGACY_FORMAT} layout, which "
                    "is read-only: write new episodes to a new folder"
                )
            own = self._read_own()
            stored = CaptureFrame.from_dict(own["capture_frame"])
            if frame is not None and frame != stored:
                raise InvalidInputError(
                    f"frame {frame} differs from the dataset's capture frame {stored}"
                )
            self.frame = stored
            self.fps = int(info["fps"])
            self.robot_type = str(info["robot_type"])
            self.image_shape = tuple(info["features"]["observation.mask"]["shape"][:2])
            full = info["features"].get("observation.mask_full")
            self.full_shape = tuple(full["shape"][:2]) if full else None
        else:
            if frame is None:
                raise InvalidInputError("frame is required to create a new dataset")
            self.frame = frame
            self.fps = int(fps)
            self.robot_type = str(robot_type)
            self.full_shape = frame.image_shape if store_full_mask else None
        self._episodes: list[dict] = self._load_episodes()
        self._lowdim: list[dict[str, np.ndarray]] | None = None  # loaded when first needed
        self._tasks: list[str] = self._load_tasks()
        self._open: dict | None = None
        self._rows: list[dict] = []
        recovered = self._recover(on_partial)
        if recovered or not info_path.exists() or self._meta_is_stale(info_path):
            self._write_meta()

    def _meta_is_stale(self, info_path: Path) -> bool:
        """True if ``info.json`` lags the committed episodes (a kill after the commit point)."""
        info = _read_json(info_path)
        return (info.get("total_episodes"), info.get("total_frames")) != (
            self.num_episodes,
            self.num_frames,
        )

    def _read_own(self) -> dict:
        own_path = self.root / PUSHWIPER_PATH
        if not own_path.exists():
            raise DatasetError(f"{self.root} is not a pushwiper dataset: {PUSHWIPER_PATH} missing")
        own = _read_json(own_path)
        if own.get("pushwiper_format") != PUSHWIPER_DATASET_FORMAT:
            raise DatasetError(
                f"{own_path} has pushwiper_format {own.get('pushwiper_format')}, "
                f"expected {PUSHWIPER_DATASET_FORMAT}"
            )
        return own

    # -- queries ------------------------------------------------------------------------
    @property
    def num_episodes(self) -> int:
        return len(self._episodes)

    @property
    def num_frames(self) -> int:
        """Rows (LeRobot frames) committed: 16 per push."""
        return sum(e["length"] for e in self._episodes)

    @property
    def num_pushes(self) -> int:
        """Pushes committed."""
        return sum(e["pushes"] for e in self._episodes)

    def has_episode(self, key: str) -> bool:
        """True if an episode with this key is finished (also an interrupted one)."""
        return any(e["key"] == key for e in self._episodes)

    # -- writing ------------------------------------------------------------------------
    def begin_episode(
        self,
        key: str,
        *,
        material: str = "",
        layout: str = "",
        task: str | None = None,
        seed: int | None = None,
    ) -> int:
        """Open a new episode; returns its index.  ``key`` must be new."""
        if self._open is not None:
            raise InvalidInputError(
                f"episode {self._open['key']!r} is still open; call end_episode() first"
            )
        if not isinstance(key, str) or not key:
            raise InvalidInputError(f"key must be a non-empty string, got {key!r}")
        if self.has_episode(key):
            raise InvalidInputError(f"episode key {key!r} already exists in {self.root}")
        task = task or (f"gather the {material} stain" if material else "gather the stain")
        self._open = {
            "episode_index": len(self._episodes),
            "key": key,
            "material": str(material),
            "layout": str(layout),
            "seed": -1 if seed is None else int(seed),
            "task": task,
        }
        self._rows = []
        return self._open["episode_index"]

    def add(
        self,
        mask: np.ndarray,
        p_cap: np.ndarray,
        actions: np.ndarray,
        frame: CaptureFrame | None = None,
    ) -> int:
        """Record one push: the mask it was planned from, p_cap and the (16, 3) stroke.

        Args:
            mask: bool (H, W) of the writer's frame shape, True = stain.
            p_cap: (4, 4) ``T_base_cap`` or its (7,) ``(x, y, z, qx, qy, qz, qw)``.
            actions: (16, 3) x [m], y [m], dtheta [rad] in the capture frame.
            frame: the frame ``actions`` are in when it is not the dataset's (a capture
                pose seen from another height): they are stored at the same pixels in
                metres of the dataset's frame (:func:`pushwiper.frames.map_actions`);
                the scale comes back from p_cap when the policy plans.

        Returns the push index within the episode.  The push is on disk (16 rows) when
        it returns.
        """
        if self._open is None:
            raise InvalidInputError("no open episode: call begin_episode(key, ...) first")
        from pushwiper.maskops import _resize

        m = as_mask(mask)
        if m.shape != self.frame.image_shape:
            raise InvalidInputError(
                f"mask shape {m.shape} does not match the dataset frame {self.frame.image_shape}"
            )
        a = as_array(actions, "actions", shape=(N_ACTIONS, 3))
        if frame is not None:
            if not isinstance(frame, CaptureFrame):
                raise InvalidInputError(f"frame must be a CaptureFrame, got {type(frame).__name__}")
            a = map_actions(a, frame, self.frame)
        a = a.astype(np.float32)
        state = capture_state(p_cap).astype(np.float32).tolist()
        push = len(self._rows) // N_ACTIONS
        small = {"bytes": encode_png(_resize(m, self.image_shape)), "path": None}
        full = {"bytes": encode_png(m), "path": None} if self.full_shape is not None else None
        for j in range(N_ACTIONS):
            fi = len(self._rows)
            row = {
                "observation.mask": small,
                "observation.state": state,
                "action": a[j].tolist(),
                "push_index": push,
                "action_index": j,
                "timestamp": float(np.float32(fi / self.fps)),
                "frame_index": fi,
                "episode_index": self._open["episode_index"],
                "index": -1,  # numbered at commit
                "task_index": -1,
            }
            if full is not None:
                row["observation.mask_full"] = full
            self._rows.append(row)
        self._write_staging()
        return push

    def end_episode(self, *, interrupted: bool = False, **meta) -> int:
        """Finish the open episode (``meta``: JSON-serialisable results); returns its index.

        An episode without pushes is dropped (returns -1) unless ``meta`` is given, in
        which case it is stored with length 0 so that a resumed collector skips it.
        """
        if self._open is None:
            raise InvalidInputError("no open episode to end")
        ep, rows = self._open, self._rows
        if not rows and not meta:
            self._open, self._rows = None, []
            self._clear_staging()
            return -1
        # stage the results first: a kill during the commit below loses nothing
        ep = {
            **ep,
            "ended": True,
            "interrupted": bool(interrupted),
            "meta": json.dumps(meta, default=json_default),
        }
        self._open = ep
        self._write_staging()
        self._commit(ep, rows)
        self._open, self._rows = None, []
        self._clear_staging()
        return ep["episode_index"]

    def discard_episode(self) -> None:
        """Drop the open episode and its staged pushes (nothing of it is kept)."""
        self._open, self._rows = None, []
        self._clear_staging()

    def close(self) -> None:
        """Finish an open episode as interrupted (its pushes are kept)."""
        if self._open is not None:
            if self._rows:
                self.end_episode(interrupted=True)
            else:
                self._open = None
                self._clear_staging()

    def __enter__(self) -> DemoWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------
    def _table(self, rows: list[dict]):
        import pyarrow as pa

        schema = _frame_schema(self.full_shape)
        cols = {name: [r[name] for r in rows] for name in schema.names}
        return pa.table(cols, schema=schema)

    def _task_index(self, task: str) -> int:
        if task not in self._tasks:
            self._tasks.append(task)
            _write_parquet(self.root / TASKS_PATH, _tasks_table(self._tasks))
        return self._tasks.index(task)

    def _commit(self, ep: dict, rows: list[dict]) -> None:
        idx = len(self._episodes)
        chunk, file = divmod(idx, CHUNKS_SIZE)
        start = self.num_frames
        task_index = self._task_index(ep["task"])
        for i, r in enumerate(rows):  # recovered rows may come from an older numbering
            r["index"] = start + i
            r["episode_index"] = idx
            r["task_index"] = task_index
        stats = None
        if rows:
            table = self._table(rows)
            _write_parquet(self.root / DATA_PATH.format(chunk_index=chunk, file_index=file), table)
            stats = json.dumps(_table_stats(table, self.full_shape is not None))
            if self._lowdim is not None:
                self._lowdim.append(_lowdim_of(table))
        self._episodes.append(
            {
                "episode_index": idx,
                "tasks": [ep["task"]],
                "length": len(rows),
                "data/chunk_index": chunk,
                "data/file_index": file,
                "dataset_from_index": start,
                "dataset_to_index": start + len(rows),
                "meta/episodes/chunk_index": 0,
                "meta/episodes/file_index": 0,
                "task_index": task_index,
                "key": ep["key"],
                "pushes": len(rows) // N_ACTIONS,
                "material": ep["material"],
                "layout": ep["layout"],
                "seed": ep["seed"],
                "interrupted": bool(ep["interrupted"]),
                "meta": ep["meta"],
                "pushwiper/stats": stats,
            }
        )
        self._write_episodes()  # the commit point
        self._write_meta()

    def _write_episodes(self) -> None:
        import pyarrow as pa

        names = [*EPISODE_COLUMNS, "pushwiper/stats"]
        schema = pa.schema(
            [
                pa.field("episode_index", pa.int64()),
                pa.field("tasks", pa.list_(pa.string())),
                pa.field("length", pa.int64()),
                pa.field("data/chunk_index", pa.int64()),
                pa.field("data/file_index", pa.int64()),
                pa.field("dataset_from_index", pa.int64()),
                pa.field("dataset_to_index", pa.int64()),
                pa.field("meta/episodes/chunk_index", pa.int64()),
                pa.field("meta/episodes/file_index", pa.int64()),
                pa.field("task_index", pa.int64()),
                pa.field("key", pa.string()),
                pa.field("pushes", pa.int64()),
                pa.field("material", pa.string()),
                pa.field("layout", pa.string()),
                pa.field("seed", pa.int64()),
                pa.field("interrupted", pa.bool_()),
                pa.field("meta", pa.string()),
                pa.field("pushwiper/stats", pa.string()),
            ]
        )
        _write_parquet(
            self.root / EPISODES_PATH,
            pa.table({n: [e[n] for e in self._episodes] for n in names}, schema=schema),
        )

    def _write_meta(self) -> None:
        """``pushwiper.json``, ``stats.json`` and ``info.json`` (last) from the episodes."""
        atomic_write_json(
            self.root / PUSHWIPER_PATH,
            {
                "pushwiper_format": PUSHWIPER_DATASET_FORMAT,
                "capture_frame": self.frame.to_dict(),
                "actions_per_push": N_ACTIONS,
                "row": "one action of one push; 16 rows per push share its mask and p_cap",
            },
        )
        parts = [json.loads(e["pushwiper/stats"]) for e in self._episodes if e["pushwiper/stats"]]
        stats = {}
        if parts:
            lowdim = self._lowdim_rows()
            for key in parts[0]:
                stats[key] = _aggregate_stats([p[key] for p in parts])
                if key in lowdim:  # exact quantiles over every row
                    q = np.quantile(lowdim[key], QUANTILES, axis=0)
                    stats[key].update(zip(QUANTILE_KEYS, q.tolist(), strict=True))
                else:  # a 0/1 mask: the q-quantile is 0 while q <= the share of zeros
                    zeros = 1.0 - stats[key]["mean"][0]
                    stats[key].update(
                        {
                            k: [float(q > zeros)]
                            for k, q in zip(QUANTILE_KEYS, QUANTILES, strict=True)
                        }
                    )
                if key.startswith("observation.mask"):
                    stats[key] = _image_stat_shape(stats[key])
        atomic_write_json(self.root / STATS_PATH, stats)
        atomic_write_json(
            self.root / INFO_PATH,
            {
                "codebase_version": CODEBASE_VERSION,
                "robot_type": self.robot_type,
                "fps": self.fps,
                "total_episodes": self.num_episodes,
                "total_frames": self.num_frames,
                "total_tasks": len(self._tasks),
                "chunks_size": CHUNKS_SIZE,
                "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
                "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
                "data_path": DATA_PATH,
                "video_path": None,
                "splits": {"train": f"0:{self.num_episodes}"},
                "features": _features(self.image_shape, self.full_shape),
            },
        )

    def _lowdim_rows(self) -> dict[str, np.ndarray]:
        """(rows, dims) float64 of every numeric column over all committed episodes
        (read once from the data files, then kept up to date by each commit)."""
        if self._lowdim is None:
            self._lowdim = []
            for e in self._episodes:
                if e["length"]:
                    path = self.root / DATA_PATH.format(
                        chunk_index=e["data/chunk_index"], file_index=e["data/file_index"]
                    )
                    self._lowdim.append(_lowdim_of(_read_parquet_columns(path, LOWDIM_KEYS)))
        return (
            {k: np.concatenate([part[k] for part in self._lowdim]) for k in LOWDIM_KEYS}
            if self._lowdim
            else {}
        )

    def _load_episodes(self) -> list[dict]:
        path = self.root / EPISODES_PATH
        if not path.exists():
            return []
        eps = _read_parquet(path).to_pylist()
        for i, e in enumerate(eps):
            if e["episode_index"] != i:
                raise DatasetError(f"{path}: episode_index {e['episode_index']} at row {i}")
        return eps

    def _load_tasks(self) -> list[str]:
        path = self.root / TASKS_PATH
        return _read_parquet(path).column("task").to_pylist() if path.exists() else []

    def _staging_paths(self) -> tuple[Path, Path]:
        d = self.root / STAGING_DIR
        return d / "episode.parquet", d / "episode.json"

    def _write_staging(self) -> None:
        data, head = self._staging_paths()
        if self._rows:
            _write_parquet(data, self._table(self._rows))
        atomic_write_json(head, self._open)

    def _clear_staging(self) -> None:
        for p in self._staging_paths():
            if p.exists():
                p.unlink()

    def _recover(self, on_partial: str) -> bool:
        """Finish or drop a staged episode; True if the dataset's files were touched."""
        data, head = self._staging_paths()
        if not head.exists():
            self._clear_staging()
            return False
        ep = json.loads(head.read_text(encoding="utf-8"))
        done = self.has_episode(ep["key"])
        rows = _read_parquet(data).to_pylist() if data.exists() and not done else []
        touched = False
        if not done and ep.get("ended"):
            # killed during its commit: the results were staged, commit them as they were
            logger.info("recovering episode %r (killed during its commit)", ep["key"])
            self._commit(ep, rows)
            touched = True
        elif not done and on_partial == "keep" and rows:
            logger.info("keeping the interrupted episode %r (%d rows)", ep["key"], len(rows))
            self._commit({**ep, "interrupted": True, "meta": json.dumps({"recovered": True})}, rows)
            touched = True
        elif not done and rows:
            logger.info(
                "discarding the unfinished episode %r; it will be recorded again", ep["key"]
            )
        touched = touched or done  # a commit may have stopped before info.json / stats.json
        self._clear_staging()
        return touched


def _read_parquet_columns(path: Path, columns):
    import pyarrow.parquet as pq

    return pq.read_table(path, columns=list(columns))


def _lowdim_of(table) -> dict[str, np.ndarray]:
    """(rows, dims) float64 arrays of the numeric columns of a frame table."""
    out = {}
    for key in LOWDIM_KEYS:
        col = table.column(key).to_pylist()
        out[key] = np.asarray(col, dtype=np.float64).reshape(len(col), -1)
    return out


def _table_stats(table, has_full: bool) -> dict[str, dict[str, list]]:
    """Per-feature stats of one episode's rows (images per channel, scaled to [0, 1])."""
    stats: dict[str, dict[str, list]] = {}
    for key in ("observation.mask", "observation.mask_full") if has_full else ("observation.mask",):
        cells = table.column(key).to_pylist()
        uniq = {}
        for c in cells:
            uniq.setdefault(c["bytes"], decode_png(c["bytes"]))
        px = np.concatenate([uniq[c["bytes"]].ravel() for c in cells]).astype(np.float64)
        stats[key] = _feature_stats(px[:, None])
        stats[key]["count"] = [len(cells)]  # LeRobot counts images, not pixels
    for key in LOWDIM_KEYS:
        col = table.column(key).to_pylist()
        x = np.asarray(col, dtype=np.float64)
        stats[key] = _feature_stats(x.reshape(len(col), -1))
    return stats


@dataclass(frozen=True)
class DemoArrays:
    """All pushes of a dataset as numpy arrays (N = number of pushes).

    Attributes:
        masks: (N, H, W) bool policy masks, True = stain.
        states: (N, 7) float32 p_cap (x, y, z, qx, qy, qz, qw).
        actions: (N, 16, 3) float32 strokes (x [m], y [m], dtheta [rad]), capture frame.
        episode_index: (N,) int64.
        frame_index: (N,) int64: the push's index within its episode.
        material: (N,) str.
        layout: (N,) str.
    """

    masks: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    episode_index: np.ndarray
    frame_index: np.ndarray
    material: np.ndarray
    layout: np.ndarray

    def __len__(self) -> int:
        return int(self.masks.shape[0])

    def subset(self, idx: np.ndarray) -> DemoArrays:
        return DemoArrays(
            *(getattr(self, f)[idx] for f in self.__dataclass_fields__)  # type: ignore[attr-defined]
        )


class DemoDataset:
    """Read a dataset written by :class:`DemoWriter`, of either layout.

    ``arrays()`` decodes every push into a :class:`DemoArrays`; ``episodes`` lists the
    episode rows (dicts); ``frame`` is the capture frame of the actions; ``format`` is
    2 (LeRobot v3, one row per action) or 1 (older, one row per push).
    """

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)
        info_path = self.root / INFO_PATH
        if not info_path.exists():
            raise DatasetError(f"{self.root} is not a dataset: {INFO_PATH} is missing")
        self.info = _read_json(info_path)
        if self.info.get("pushwiper_format") == LEGACY_FORMAT:
            self.format = LEGACY_FORMAT
            frame = self.info.get("capture_frame")
        else:
            own_path = self.root / PUSHWIPER_PATH
            own = _read_json(own_path) if own_path.exists() else {}
            if own.get("pushwiper_format") != PUSHWIPER_DATASET_FORMAT:
                raise DatasetError(
                    f"{self.root}: unknown pushwiper_format "
                    f"{own.get('pushwiper_format', self.info.get('pushwiper_format'))}; "
                    f"readable: {LEGACY_FORMAT}, {PUSHWIPER_DATASET_FORMAT}"
                )
            self.format = PUSHWIPER_DATASET_FORMAT
            frame = own.get("capture_frame")
        if not isinstance(frame, dict):
            raise DatasetError(f"{self.root}: the dataset records no capture_frame")
        self.frame = CaptureFrame.from_dict(frame)
        ep_path = self.root / EPISODES_PATH
        self.episodes: list[dict] = _read_parquet(ep_path).to_pylist() if ep_path.exists() else []
        self._arrays: DemoArrays | None = None

    def _pushes(self, e: dict) -> int:
        return e["length"] if self.format == LEGACY_FORMAT else e["pushes"]

    def __len__(self) -> int:
        """Number of pushes."""
        return sum(self._pushes(e) for e in self.episodes)

    @property
    def image_shape(self) -> tuple[int, int]:
        return tuple(self.info["features"]["observation.mask"]["shape"][:2])

    def _episode_table(self, e: dict):
        """(table, rows) of one episode, rows in frame order."""
        path = self.root / DATA_PATH.format(
            chunk_index=e["data/chunk_index"], file_index=e["data/file_index"]
        )
        if not path.exists():
            raise DatasetError(f"episode {e['episode_index']}: data file {path} is missing")
        t = _read_parquet(path)
        sel = np.asarray(t.column("episode_index").to_numpy()) == e["episode_index"]
        rows = np.nonzero(sel)[0]
        if rows.size != e["length"]:
            raise DatasetError(
                f"episode {e['episode_index']}: {rows.size} frames in {path}, "
                f"expected {e['length']}"
            )
        order = np.argsort(np.asarray(t.column("frame_index").to_numpy())[rows], kind="stable")
        return t, rows[order]

    def _push_rows(self, e: dict, t, rows: np.ndarray) -> np.ndarray:
        """Row of each push's first action (format 2; every row in format 1)."""
        if self.format == LEGACY_FORMAT:
            return rows
        pi = np.asarray(t.column("push_index").to_numpy())[rows]
        ai = np.asarray(t.column("action_index").to_numpy())[rows]
        n = e["pushes"]
        if rows.size != n * N_ACTIONS or not (
            np.array_equal(pi, np.repeat(np.arange(n), N_ACTIONS))
            and np.array_equal(ai, np.tile(np.arange(N_ACTIONS), n))
        ):
            raise DatasetError(
                f"episode {e['episode_index']}: rows are not {n} pushes of {N_ACTIONS} actions"
            )
        return rows[::N_ACTIONS]

    def full_masks(self, episode_index: int) -> tuple[list[np.ndarray], np.ndarray]:
        """The masks at full resolution (else the policy masks) and p_cap (N, 7) of one
        episode's pushes, in push order."""
        e = self.episodes[episode_index]
        if e["length"] == 0:
            return [], np.zeros((0, 7))
        t, rows = self._episode_table(e)
        first = self._push_rows(e, t, rows)
        col = "observation.mask_full" if "observation.mask_full" in t.column_names else None
        cells = t.column(col or "observation.mask").to_pylist()
        states = np.asarray(t.column("observation.state").to_pylist(), dtype=float)[first]
        return [decode_png(cells[r]["bytes"]) for r in first], states

    def arrays(self, episodes: Sequence[int] | None = None) -> DemoArrays:
        """Decode the pushes of ``episodes`` (default: all) into numpy arrays."""
        if episodes is None and self._arrays is not None:
            return self._arrays
        eps = self.episodes if episodes is None else [self.episodes[i] for i in episodes]
        masks, states, actions, epi, fi, mat, lay = [], [], [], [], [], [], []
        h, w = self.image_shape
        for e in eps:
            if e["length"] == 0:
                continue
            t, rows = self._episode_table(e)
            first = self._push_rows(e, t, rows)
            col_m = t.column("observation.mask").to_pylist()
            st = np.asarray(t.column("observation.state").to_pylist(), dtype=np.float32)
            ac = np.asarray(t.column("action").to_pylist(), dtype=np.float32)
            for r in first:
                m = decode_png(col_m[r]["bytes"])
                if m.shape != (h, w):
                    raise DatasetError(f"episode {e['episode_index']}: mask shape {m.shape}")
                masks.append(m)
            states.append(st[first])
            actions.append(ac[rows].reshape(-1, N_ACTIONS, 3))
            epi.append(np.full(first.size, e["episode_index"], np.int64))
            fi.append(np.arange(first.size, dtype=np.int64))
            mat += [e["material"]] * first.size
            lay += [e["layout"]] * first.size
        if not masks:
            raise DatasetError(f"{self.root} holds no frames")
        out = DemoArrays(
            np.stack(masks),
            np.concatenate(states),
            np.concatenate(actions),
            np.concatenate(epi),
            np.concatenate(fi),
            np.asarray(mat),
            np.asarray(lay),
        )
        if episodes is None:
            self._arrays = out
        return out
