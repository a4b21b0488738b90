"""Run folders: the on-disk layout the runner writes, and a reader that summarises them.

A run folder written by :func:`pushwiper.runner.clean` holds::

    run.json                 summary: executor, planner, settings, steps, result (format 1)
    masks/step_000.png       the observed mask before the first stroke (0/255 PNG)
    masks/step_NNN.png       the mask observed after stroke NNN and its scrape
    masks/post.png           the mask after the post-processing phase (if run)
    strokes/step_NNN.json    the planned stroke (Stroke.to_dict)
    reports/step_NNN.json    the execution report's scalars (fault, duration, message ...)
    reports/step_NNN.npz     the report's arrays (times, positions, forces, joints ...)
    pictures/*.png           mask strip and CS over time (``pushwiper report``, the demo)

``run.json``'s ``steps`` hold one entry per observation (``index``, ``stain_pixels``,
``time_s``; from step 1 on also the ``stroke`` and ``report`` links and the stroke's
``fault``).  A run that stopped on a fault ends with the faulted stroke's entry, which
has no observation and no mask (``"observed": false``, ``time_s`` the executor clock at
the fault, ``fault`` its reason, ``fault_primitive`` when the scrape after the stroke
faulted); the ``events`` list then ends with a ``"fault"`` event and ``status`` is
``"fault"``.  A post-processing phase a fault stopped has ``post.complete`` false and no
``masks/post.png``.

Every file is written atomically (:mod:`pushwiper._io`), ``run.json`` last after each
step, so a crashed run leaves a consistent folder.  :func:`load_run` reads it back,
:func:`summary_text` prints CS, time and strokes, and :func:`write_pictures` draws a
mask strip and a CS-over-time plot (matplotlib, imported there only).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pushwiper.errors import InvalidInputError

RUN_FORMAT = 1
RUN_FILE = "run.json"
MASK_DIR = "masks"
STROKE_DIR = "strokes"
REPORT_DIR = "reports"
PICTURE_DIR = "pictures"


def layout_label(layout: str | Path) -> str:
    """A file-name-safe label of a layout spec for run folder and video names.

    A layout kind (``"complex"``) is itself; a PNG path is its stem (``masks/my
    mask.png`` -> ``my_mask``); characters other than letters, digits, ``.``, ``-`` and
    ``_`` become ``_``, so the label never nests folders or leaves the output folder.
    """
    name = Path(str(layout)).stem  # a kind name has no folder and no suffix: itself
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._")
    return safe or "layout"


def new_run_dir(parent: str | Path, name: str) -> Path:
    """``parent / name``, or ``name-2``, ``name-3`` ... when a folder of that name
    exists already (two runs started in the same second share a time stamp): earlier
    runs are never overwritten and a new one never refused for its name."""
    parent = Path(parent)
    path, k = parent / name, 1
    while path.exists():
        k += 1
        path = parent / f"{name}-{k}"
    return path


def step_name(index: int) -> str:
    """File stem of step ``index``: ``step_000`` is the initial observation."""
    return f"step_{index:03d}"


@dataclass(frozen=True)
class RunRecord:
    """A run folder read back.

    Attributes:
        path: the folder.
        meta: the parsed ``run.json``.
        masks: bool masks of the observed steps (:attr:`observed_steps`), initial first.
        post_mask: mask after post-processing, or None.
    """

    path: Path
    meta: dict
    masks: list[np.ndarray]
    post_mask: np.ndarray | None

    @property
    def steps(self) -> list[dict]:
        """Every step entry, a faulted stroke's unobserved one included."""
        return list(self.meta.get("steps", []))

    @property
    def observed_steps(self) -> list[dict]:
        """The step entries with an observation (a mask, ``stain_pixels``)."""
        return [s for s in self.steps if _observed(s)]

    @property
    def stain_pixels(self) -> list[int]:
        return [int(s["stain_pixels"]) for s in self.observed_steps]

    @property
    def times_s(self) -> list[float]:
        return [float(s["time_s"]) for s in self.observed_steps]

    @property
    def result(self) -> dict:
        return dict(self.meta.get("result") or {})


def _read_mask(path: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InvalidInputError(f"could not read mask {path}")
    return img > 127


def _is_num(v: object) -> bool:
    """A JSON number a float can hold (an integer literal of 400 digits cannot)."""
    if not isinstance(v, (int, float)) or isinstance(v, bool):
        return False
    try:
        float(v)
    except OverflowError:
        return False
    return True


def _is_finite_num(v: object) -> bool:
    """:func:`_is_num` and finite (JSON readers take ``NaN`` and ``Infinity``)."""
    return _is_num(v) and math.isfinite(float(v))


def _observed(step: dict) -> bool:
    """False for a faulted stroke's entry written without an observation."""
    return step.get("observed", True) is not False


def _check_meta(meta: dict, f: Path) -> None:
    """Refuse a run.json whose steps or result do not have the written layout."""
    steps = meta.get("steps")
    if not isinstance(steps, list):
        raise InvalidInputError(f"{f}: 'steps' must be a list")
    for i, st in enumerate(steps):
        if not (
            isinstance(st, dict)
            and isinstance(st.get("index"), int)
            and not isinstance(st.get("index"), bool)
            and 0 <= st["index"] < 10**6
            and (
                _is_finite_num(st.get("stain_pixels")) and st["stain_pixels"] >= 0
                if _observed(st)
                else isinstance(st.get("fault"), str)
            )
            and _is_finite_num(st.get("time_s"))
        ):
            raise InvalidInputError(
                f"{f}: steps[{i}] must be an object with integer 'index', finite "
                "'stain_pixels' >= 0 (a string 'fault' when not observed) and finite 'time_s'"
            )
    result = meta.get("result")
    if result is not None and not isinstance(result, dict):
        raise InvalidInputError(f"{f}: 'result' must be an object")
    for key in ("cs_before_post", "cs_after_post", "sim_time_s", "gathering_time_s"):
        v = (result or {}).get(key)
        if v is not None and not _is_num(v):
            raise InvalidInputError(f"{f}: result.{key} must be a number, got {v!r}")
    for key in ("n_strokes", "post_pixels"):
        v = (result or {}).get(key)
        if v is not None and not (isinstance(v, int) and not isinstance(v, bool)):
            raise InvalidInputError(f"{f}: result.{key} must be an integer, got {v!r}")


def load_run(path: str | Path) -> RunRecord:
    """Read a run folder written by :func:`pushwiper.runner.clean`.

    Raises:
        InvalidInputError: the folder has no ``run.json`` or a format this version
        cannot read.
    """
    path = Path(path)
    f = path / RUN_FILE
    if not f.is_file():
        raise InvalidInputError(f"{path} is not a run folder: {RUN_FILE} is missing")
    try:
        meta = json.loads(f.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise InvalidInputError(f"{f} is not UTF-8 text (byte {exc.start})") from exc
    except (json.JSONDecodeError, RecursionError) as exc:
        raise InvalidInputError(f"{f} is not valid JSON: {exc}") from exc
    if not isinstance(meta, dict):
        raise InvalidInputError(f"{f} must hold a JSON object, got {type(meta).__name__}")
    if meta.get("format") != RUN_FORMAT:
        raise InvalidInputError(
            f"{f}: run format {meta.get('format')!r} is not supported (expected {RUN_FORMAT})"
        )
    _check_meta(meta, f)
    masks = [
        _read_mask(path / MASK_DIR / f"{step_name(s['index'])}.png")
        for s in meta["steps"]
        if _observed(s)
    ]
    post = path / MASK_DIR / "post.png"
    return RunRecord(path, meta, masks, _read_mask(post) if post.is_file() else None)


def cs_series(stain_pixels: list[int]) -> list[float]:
    """CS [%] after each step relative to the first entry (CS of step 0 is 0)."""
    n0 = stain_pixels[0] if stain_pixels else 0
    if n0 <= 0:
        return [math.nan] * len(stain_pixels)
    return [(1.0 - n / n0) * 100.0 for n in stain_pixels]


def summary_text(run: RunRecord) -> str:
    """Human-readable summary: executor, planner, CS before/after post-processing, time."""
    m, r = run.meta, run.result
    lines = [
        f"run          {run.path}",
        f"executor     {m.get('executor', '?')}",
        f"planner      {m.get('planner', '?')}",
        f"status       {m.get('status', '?')}"
        + (f" ({r['stop_reason']})" if "stop_reason" in r else ""),
        f"strokes      {r.get('n_strokes', len(run.steps) - 1)}",
    ]
    px = run.stain_pixels
    if px:
        lines.append(
            f"stain px     {px[0]} -> {px[-1]}"
            + (
                f" -> {r['post_pixels']} after post-processing"
                if r.get("post_pixels") is not None
                else ""
            )
        )
    if "cs_before_post" in r:
        lines.append(f"CS gathering {r['cs_before_post']:.2f}")
    if r.get("cs_after_post") is not None:
        lines.append(f"CS final     {r['cs_after_post']:.2f}")
    if "sim_time_s" in r:
        lines.append(
            f"time         {r['sim_time_s']:.1f} s (gathering {r.get('gathering_time_s', math.nan):.1f} s)"
        )
    faults = [
        f"step {s['index']}: {s['fault']}"
        + (f" ({s['fault_primitive']})" if s.get("fault_primitive") else "")
        for s in run.steps
        if s.get("fault")
    ]
    post = m.get("post") if isinstance(m.get("post"), dict) else {}
    faults += [
        f"post {p.get('kind', '?')}: {p['fault']}"
        for p in post.get("primitives", [])
        if isinstance(p, dict) and p.get("fault")
    ]
    if faults:
        lines.append("faults       " + ", ".join(faults))
    return "\n".join(lines)


def mask_strip(
    masks: list[np.ndarray],
    *,
    height_px: int = 120,
    labels: list[str] | None = None,
    per_row: int = 8,
) -> np.ndarray:
    """(H, W, 3) uint8 RGB picture of masks side by side (stain dark on white), labelled,
    wrapped into rows of at most ``per_row`` tiles."""
    import cv2

    if not masks:
        raise InvalidInputError("masks must hold at least one mask")
    if labels is not None and len(labels) != len(masks):
        raise InvalidInputError(f"labels must match masks: {len(labels)} != {len(masks)}")
    h0, w0 = masks[0].shape
    width = max(1, round(w0 * height_px / h0))
    tiles = []
    for i, m in enumerate(masks):
        img = np.where(m, 40, 255).astype(np.uint8)
        img = cv2.resize(img, (width, height_px), interpolation=cv2.INTER_AREA)
        rgb = np.repeat(img[:, :, None], 3, axis=2)
        if labels is not None:
            cv2.putText(rgb, labels[i], (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (200, 30, 30), 1)
        rgb[:, -2:] = (120, 120, 120)  # separators
        rgb[-2:, :] = (120, 120, 120)
        tiles.append(rgb)
    blank = np.full_like(tiles[0], 255)
    rows = []
    for r in range(0, len(tiles), per_row):
        row = tiles[r : r + per_row]
        row += [blank] * (min(per_row, len(tiles)) - len(row))
        rows.append(np.hstack(row))
    return np.vstack(rows)


def write_pictures(run: RunRecord, out_dir: str | Path | None = None) -> list[Path]:
    """Write ``mask_strip.png`` and ``cs_over_time.png`` (default into ``RUN/pictures``)."""
    from pushwiper._io import atomic_write_bytes, write_png

    out = Path(out_dir) if out_dir is not None else run.path / PICTURE_DIR
    masks = list(run.masks) + ([run.post_mask] if run.post_mask is not None else [])
    labels = [f"{i}: {int(m.sum())} px" for i, m in enumerate(run.masks)]
    if run.post_mask is not None:
        labels.append(f"post: {int(run.post_mask.sum())} px")
    paths = [write_png(out / "mask_strip.png", mask_strip(masks, labels=labels))]

    from pushwiper._deps import require

    mpl = require("matplotlib", extra="plot")
    mpl.use("Agg")
    import io

    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    t, cs = run.times_s, cs_series(run.stain_pixels)
    t0 = t[0] if t else 0.0
    ax.plot([x - t0 for x in t], cs, "o-", label="gathering")
    r = run.result
    if r.get("cs_after_post") is not None and r.get("sim_time_s") is not None:
        ax.plot(
            [r["sim_time_s"]],
            [r["cs_after_post"]],
            "s",
            color="green",
            label="after post-processing",
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("CS [%]")
    ax.set_title(f"{run.meta.get('planner', '?')} on {run.meta.get('executor', '?')}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    paths.append(atomic_write_bytes(out / "cs_over_time.png", buf.getvalue()))
    return paths


__all__ = [
    "RUN_FORMAT",
    "RunRecord",
    "cs_series",
    "load_run",
    "mask_strip",
    "new_run_dir",
    "step_name",
    "summary_text",
    "write_pictures",
]
