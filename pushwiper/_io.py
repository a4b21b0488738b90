"""Atomic file writes: write to a temporary file in the same folder, fsync, rename.

A crash mid-write never leaves a truncated file behind: readers see the old file or the
new one.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np


def _default_mode() -> int:
    """Permission bits a plain ``open()`` would give a new file (0o666 minus the umask)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (parent folders are created).

    The file gets the permissions ``open()`` would give it (``mkstemp`` alone makes 0600).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _default_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def _json_default(obj: object) -> object:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def atomic_write_json(path: str | os.PathLike, obj: object, indent: int = 2) -> Path:
    """Write ``obj`` as JSON (numpy arrays and scalars allowed) to ``path`` atomically."""
    return atomic_write_text(path, json.dumps(obj, indent=indent, default=_json_default) + "\n")


def write_png(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write an image atomically as PNG. bool masks are written as 0/255; RGB is (H, W, 3)."""
    import cv2

    img = np.asarray(image)
    if img.dtype == np.bool_:
        img = img.astype(np.uint8) * 255
    elif img.ndim == 3 and img.shape[2] == 3:
        img = np.ascontiguousarray(img[:, :, ::-1])  # RGB -> BGR for OpenCV
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise OSError(f"could not encode {path} as PNG")
    return atomic_write_bytes(path, buf.tobytes())


def json_default(obj: object) -> object:
    """``json.dumps``' ``default``: numpy scalars as Python numbers, arrays as lists;
    anything else raises TypeError as ``json`` does."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"Object of type {type(obj).__name__} is not JSON serializable")


def read_json_object(path: str | os.PathLike, error: type[Exception], what: str = "") -> dict:
    """Read a JSON file that must hold an object; any failure raises ``error`` naming it.

    ``what`` prefixes the message (e.g. ``"--config "``); the path is always named.
    """
    import json

    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        # RecursionError: arrays nested deeper than the decoder's recursion limit
        raise error(f"{what}{p} is not readable JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise error(f"{what}{p} must hold a JSON object, got {type(data).__name__}")
    return data


def refuse_overwriting_inputs(
    output: str | os.PathLike, flag: str, inputs: dict[str, str | os.PathLike | None]
) -> Path:
    """``output`` as a Path, or InvalidInputError naming ``flag`` when it is one of the
    ``inputs`` (``{flag or argument name: path}``; None entries skipped): a command must
    not replace the file it reads."""
    from pushwiper.errors import InvalidInputError

    out = Path(output)
    for name, src in inputs.items():
        if src is None:
            continue
        same = out.resolve() == Path(src).resolve()
        if not same and out.exists():
            try:
                same = out.samefile(src)
            except OSError:
                same = False
        if same:
            raise InvalidInputError(
                f"{flag} {str(output)!r} is the {name} file itself; writing it would replace "
                "the input: give another path"
            )
    return out
