"""Write RGB frames to an mp4 (OpenCV ``VideoWriter``, codec mp4v) or an animated GIF.

Frames are (H, W, 3) uint8 RGB arrays (what :meth:`StainEnv.render` returns).  The
file is written to a temporary name in the same folder and renamed when complete, so a
crash never leaves a truncated video behind.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pushwiper.errors import InvalidInputError

#: Supported output suffixes.
VIDEO_SUFFIXES = (".mp4", ".gif")


class VideoWriter:
    """Collect frames, then :meth:`close` writes ``path`` (.mp4 or .gif) atomically.

    Usable as a frame sink: ``env.start_recording(writer.add, fps=10)``.
    """

    def __init__(self, path: str | os.PathLike, fps: float = 10.0) -> None:
        self.path = Path(path)
        if self.path.suffix.lower() not in VIDEO_SUFFIXES:
            raise InvalidInputError(
                f"video path must end in one of {VIDEO_SUFFIXES}, got {self.path.name!r}"
            )
        if not fps > 0:
            raise InvalidInputError(f"fps must be > 0, got {fps}")
        self.fps = float(fps)
        self.frames: list[np.ndarray] = []

    def add(self, frame: np.ndarray) -> None:
        """Append one RGB uint8 (H, W, 3) frame (all frames must share one size)."""
        f = np.asarray(frame)
        if f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3:
            raise InvalidInputError(f"frame must be uint8 (H, W, 3), got {f.dtype} {f.shape}")
        if self.frames and f.shape != self.frames[0].shape:
            raise InvalidInputError(f"frame shape {f.shape} differs from {self.frames[0].shape}")
        self.frames.append(f.copy())

    def close(self) -> Path:
        """Encode and write the file; returns its path."""
        import cv2

        if not self.frames:
            raise InvalidInputError("no frames to write")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.stem}.tmp{self.path.suffix}")
        try:
            if self.path.suffix.lower() == ".mp4":
                h, w = self.frames[0].shape[:2]
                vw = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
                if not vw.isOpened():
                    raise OSError(f"OpenCV could not open an mp4 writer for {tmp}")
                for f in self.frames:
                    vw.write(np.ascontiguousarray(f[:, :, ::-1]))
                vw.release()
            else:
                anim = cv2.Animation()
                anim.frames = [np.ascontiguousarray(f[:, :, ::-1]) for f in self.frames]
                anim.durations = [max(20, round(1000.0 / self.fps))] * len(self.frames)
                anim.loop_count = 0
                if not cv2.imwriteanimation(str(tmp), anim):
                    raise OSError(f"OpenCV could not write the GIF {tmp}")
            os.replace(tmp, self.path)
        finally:
            if tmp.exists():
                tmp.unlink()
        return self.path


def write_video(path: str | os.PathLike, frames: list[np.ndarray], fps: float = 10.0) -> Path:
    """Write RGB frames to ``path`` (.mp4 or .gif)."""
    w = VideoWriter(path, fps)
    for f in frames:
        w.add(f)
    return w.close()
