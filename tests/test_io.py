"""pushwiper._io: atomic writes leave the old file or the new one, never a partial one."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from pushwiper._io import (
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    write_png,
)


def leftovers(folder: Path, keep: str) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name != keep)


def test_write_bytes_creates_parents_and_leaves_no_temp(tmp_path: Path) -> None:
    path = tmp_path / "a" / "b" / "data.bin"
    assert atomic_write_bytes(path, b"\x00\x01abc") == path
    assert path.read_bytes() == b"\x00\x01abc"
    assert leftovers(path.parent, "data.bin") == []


def test_overwrite_replaces_content(tmp_path: Path) -> None:
    path = tmp_path / "note.txt"
    atomic_write_text(path, "old")
    atomic_write_text(str(path), "new ünïcode")
    assert path.read_text(encoding="utf-8") == "new ünïcode"


def test_failed_replace_keeps_old_file_and_removes_temp(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "cfg.json"
    atomic_write_text(path, "old")

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_text(path, "new")
    assert path.read_text() == "old"
    assert leftovers(tmp_path, "cfg.json") == []


def test_failed_write_keeps_old_file(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "x.bin"
    atomic_write_bytes(path, b"old")

    def boom(fd):
        raise KeyboardInterrupt  # an interrupt mid-write is cleaned up too

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_bytes(path, b"new")
    assert path.read_bytes() == b"old"
    assert leftovers(tmp_path, "x.bin") == []


def test_json_with_numpy_values(tmp_path: Path) -> None:
    path = tmp_path / "r.json"
    atomic_write_json(
        path, {"a": np.arange(3), "b": np.float32(1.5), "c": np.int64(7), "p": Path("/x")}
    )
    assert json.loads(path.read_text()) == {"a": [0, 1, 2], "b": 1.5, "c": 7, "p": "/x"}
    assert path.read_text().endswith("\n")
    with pytest.raises(TypeError, match="set is not JSON serialisable"):
        atomic_write_json(tmp_path / "bad.json", {"s": {1, 2}})
    assert not (tmp_path / "bad.json").exists()


def test_write_png_bool_mask_and_rgb(tmp_path: Path) -> None:
    mask = np.zeros((7, 9), bool)
    mask[2:5, 3] = True
    write_png(tmp_path / "m.png", mask)
    back = cv2.imread(str(tmp_path / "m.png"), cv2.IMREAD_UNCHANGED)
    assert back.dtype == np.uint8 and back.shape == (7, 9)
    assert np.array_equal(back, mask.astype(np.uint8) * 255)
    rgb = np.random.default_rng(0).integers(0, 256, (5, 6, 3), dtype=np.uint8)
    write_png(tmp_path / "c.png", rgb)
    bgr = cv2.imread(str(tmp_path / "c.png"), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(bgr[:, :, ::-1], rgb)  # written as RGB, stored as PNG colour
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.png", "m.png"]
