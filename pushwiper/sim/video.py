"""Write RGB frames to an H.264 MP4 (streamed, with PyAV) or an animated GIF.

Frames are (H, W, 3) uint8 RGB arrays (what :meth:`StainEnv.render` returns).  MP4:
every frame is encoded as it arrives (libx264, yuv420p, browser-playable), so memory
stays flat however long the episode; odd frame sizes are padded by one pixel.  GIF
(``.gif``, or ``.mp4`` when PyAV is missing -- the fallback logs a warning and writes
``<name>.gif``): frames are kept until :meth:`VideoWriter.close` (GIF encoders need them
all; use MP4 for long runs).  The file is written to a temporary name in the same
folder and renamed when complete, so a crash never leaves a truncated video behind.
"""

from __future__ import annotations

import logging
import os
from fractions import Fraction
from pathlib import Path

import numpy as np

from pushwiper._deps import is_available
from pushwiper.errors import InvalidInputError

logger = logging.getLogger(__name__)

#: Frame rates a video may have [frames/s]: a GIF stores a frame's delay in 1/100 s in
#: 16 bits (at most 655 s a frame), and 1000 fps is a 1 ms delay.
MIN_FPS = 0.01
MAX_FPS = 1000.0
#: Supported output suffixes.
VIDEO_SUFFIXES = (".mp4", ".gif")
#: x264 constant rate factor (lower = better, 23 = x264 default; 20 keeps thin outlines).
MP4_CRF = 20


class VideoWriter:
    """Stream frames into ``path`` (.mp4 or .gif); :meth:`close` finishes it atomically.

    Usable as a frame sink: ``env.start_recording(writer.add, fps=10)``.  ``path`` is
    the file actually written (``.gif`` after a fallback); ``frame_count`` the frames
    added so far.
    """

    def __init__(self, path: str | os.PathLike, fps: float = 10.0) -> None:
        self.path = Path(path)
        if self.path.suffix.lower() not in VIDEO_SUFFIXES:
            raise InvalidInputError(
                f"video path must end in one of {VIDEO_SUFFIXES}, got {self.path.name!r}"
            )
        if (
            isinstance(fps, bool)
            or not isinstance(fps, int | float)
            or not MIN_FPS <= fps <= MAX_FPS
        ):
            raise InvalidInputError(f"fps must be in [{MIN_FPS}, {MAX_FPS}], got {fps!r}")
        self.fps = float(fps)
        if self.path.suffix.lower() == ".mp4" and not is_available("av"):
            gif = self.path.with_suffix(".gif")
            logger.warning("PyAV is not installed: writing %s instead of an MP4", gif.name)
            self.path = gif
        self.codec = "h264" if self.path.suffix.lower() == ".mp4" else "gif"
        self.frame_count = 0
        self._shape: tuple[int, ...] | None = None
        self._tmp = self.path.with_name(f".{self.path.stem}.tmp{self.path.suffix}")
        self._container = None
        self._stream = None
        self._gif_frames: list[np.ndarray] = []
        self._closed = False

    def add(self, frame: np.ndarray) -> None:
        """Append one RGB uint8 (H, W, 3) frame (all frames must share one size)."""
        if self._closed:
            raise InvalidInputError("the video is closed")
        f = np.asarray(frame)
        if f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3:
            raise InvalidInputError(f"frame must be uint8 (H, W, 3), got {f.dtype} {f.shape}")
        if self._shape is not None and f.shape != self._shape:
            raise InvalidInputError(f"frame shape {f.shape} differs from {self._shape}")
        if self._shape is None:
            self._shape = f.shape
            if self.codec == "h264":
                self._open_mp4(f.shape[0], f.shape[1])
        if self.codec == "h264":
            self._encode(f)
        else:
            self._gif_frames.append(f.copy())
        self.frame_count += 1

    def _open_mp4(self, h: int, w: int) -> None:
        import av

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._container = av.open(str(self._tmp), mode="w", format="mp4")
        rate = Fraction(self.fps).limit_denominator(1000)
        stream = self._container.add_stream("libx264", rate=rate)
        stream.width, stream.height = w + w % 2, h + h % 2  # yuv420p needs even sizes
        stream.pix_fmt = "yuv420p"
        # zerolatency: no lookahead queue of frames, one thread: flat, small memory
        stream.options = {
            "crf": str(MP4_CRF),
            "preset": "veryfast",
            "tune": "zerolatency",
            "threads": "1",
        }
        self._stream = stream

    def _encode(self, f: np.ndarray) -> None:
        import av

        h, w = f.shape[:2]
        if h % 2 or w % 2:
            f = np.pad(f, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(f), format="rgb24")
        for packet in self._stream.encode(vf):
            self._container.mux(packet)

    def close(self) -> Path:
        """Finish the file; returns its path.  Raises if no frame was added."""
        if self._closed:
            return self.path
        self._closed = True
        try:
            if self.frame_count == 0:
                raise InvalidInputError("no frames to write")
            if self.codec == "h264":
                for packet in self._stream.encode(None):  # flush the encoder
                    self._container.mux(packet)
                self._container.close()
                self._container = None
            else:
                self._write_gif()
            os.replace(self._tmp, self.path)
        finally:
            self.abort()
        return self.path

    def abort(self) -> None:
        """Drop the unfinished file (nothing is written); safe to call twice."""
        self._closed = True
        if self._container is not None:
            try:
                self._container.close()
            except Exception:  # the stream may be unusable after an error
                logger.debug("closing an aborted video container failed", exc_info=True)
            self._container = None
        self._gif_frames = []
        if self._tmp.exists():
            self._tmp.unlink()

    def _write_gif(self) -> None:
        import cv2

        self.path.parent.mkdir(parents=True, exist_ok=True)
        anim = cv2.Animation()
        anim.frames = [np.ascontiguousarray(f[:, :, ::-1]) for f in self._gif_frames]
        anim.durations = [max(20, round(1000.0 / self.fps))] * len(self._gif_frames)
        anim.loop_count = 0
        if not cv2.imwriteanimation(str(self._tmp), anim):
            raise OSError(f"OpenCV could not write the GIF {self._tmp}")

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_video(path: str | os.PathLike, frames, fps: float = 10.0) -> Path:
    """Write an iterable of RGB frames to ``path`` (.mp4 or .gif); returns the path."""
    w = VideoWriter(path, fps)
    try:
        for f in frames:
            w.add(f)
    except BaseException:
        w.abort()
        raise
    return w.close()


def probe_codec(path: str | os.PathLike) -> tuple[str, int]:
    """(codec name, number of frames) of the first video stream of ``path`` (PyAV)."""
    import av

    with av.open(str(path)) as c:
        stream = c.streams.video[0]
        n = sum(1 for _ in c.decode(stream))
        return stream.codec_context.name, n
