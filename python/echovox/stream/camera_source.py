"""Frames from a camera or a video file, with timestamps."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
from .._checks import PathLike

__all__ = ["CameraSource"]


class CameraSource:
    """Frames from a camera (``source`` a device index) or a video file, as (image, timestamp)
    pairs. A live camera's timestamps are the monotonic clock (s) when each frame arrived; a
    file's are its frame times, index / frame rate (the container's, or ``fps``). ``fps`` and ``size``
    (width, height) are requested from a camera; a file that cannot be opened raises
    FileNotFoundError / OSError."""

    def __init__(self, source: int | PathLike, fps: float | None = None, size: tuple[int, int] | None = None):
        import cv2

        self.live = isinstance(source, (int, np.integer))
        if not self.live:
            p = Path(source)
            if not p.is_file():
                raise FileNotFoundError(f"no such video file: {p}")
            source = str(p)
        self._cap = cv2.VideoCapture(source)
        if not self._cap.isOpened():
            raise OSError(f"cannot open {'camera' if self.live else 'video'} {source!r}")
        if self.live:
            if fps:
                self._cap.set(cv2.CAP_PROP_FPS, float(fps))
            if size:
                self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, int(size[0]))
                self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, int(size[1]))
        self.fps = float(fps or self._cap.get(cv2.CAP_PROP_FPS) or 30.0)
        self._index = 0
        # a read and the release never overlap (one thread may read while another closes, as
        # when an interrupt ends a live session: releasing FFmpeg's decoder mid-read corrupts memory)
        self._lock = threading.Lock()
        self._closed = False

    def read(self):
        """The next (image, timestamp), or None at the end of a file (or once closed)."""
        with self._lock:
            if self._closed:
                return None
            ok, img = self._cap.read()
        if not ok:
            return None
        t = time.monotonic() if self.live else self._index / self.fps
        self._index += 1
        return img, float(t)

    def __iter__(self):
        while True:
            item = self.read()
            if item is None:
                return
            yield item

    def close(self) -> None:
        """Releases the camera or file (after a read under way in another thread)."""
        with self._lock:
            self._closed = True
            self._cap.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
