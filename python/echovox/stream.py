"""Device I/O for tracking: a camera or video source with timestamps, and a recorder that
writes frames, poses and statuses to a PLUS sequence as they come, so that a crash loses at
most the frame being written."""

from __future__ import annotations

import csv
import os
import time
from pathlib import Path

import numpy as np

from .io import TrackedSequence, write_sequence

__all__ = ["CameraSource", "Recorder"]


class CameraSource:
    """Frames from a camera (``source`` a device index) or a video file, as (image, timestamp)
    pairs. A live camera's timestamps are the monotonic clock (s) when each frame arrived; a
    file's are its frame times, index / frame rate (the container's, or ``fps``). ``fps`` and ``size``
    (width, height) are requested from a camera; a file that cannot be opened raises
    FileNotFoundError / OSError."""

    def __init__(self, source, fps: float | None = None, size: tuple[int, int] | None = None):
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

    def read(self):
        """The next (image, timestamp), or None at the end of a file."""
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
        self._cap.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class Recorder:
    """Writes a tracked recording to ``path`` (a PLUS sequence: .mha, .mhd or .nrrd) frame by
    frame: each frame's pixels are appended to ``<path>.frames`` and its timestamp, statuses and
    transforms to ``<path>.journal.csv``, both flushed at once; :meth:`close` writes the sequence
    (to a temporary name, then renamed) and removes the two. After a crash,
    :meth:`recover` writes the sequence from what the two files hold (a frame cut short is left
    out). ``transforms`` names the transforms each frame carries (PLUS names without the
    "Transform" suffix, e.g. "ProbeToCamera"); ``images=False`` records the poses alone. Colour
    frames are taken as OpenCV gives them (BGR) and stored as RGB."""

    def __init__(self, path, transforms, images: bool = True):
        self.path = Path(path)
        self.names = list(transforms)
        if not self.names:
            raise ValueError("a recording needs at least one transform name")
        self.images = bool(images)
        self._frames_path = Path(str(self.path) + ".frames")
        self._journal_path = Path(str(self.path) + ".journal.csv")
        self._frames = open(self._frames_path, "wb") if self.images else None
        self._journal = open(self._journal_path, "w", newline="")
        self._writer = csv.writer(self._journal)
        self._writer.writerow(["timestamp", "shape", "dtype"] + [f"{n}.{k}" for n in self.names for k in ["valid"] + [f"m{i}" for i in range(16)]])
        self._journal.flush()
        self._shape = None
        self.count = 0

    def write(self, timestamp: float, poses: dict, image=None) -> None:
        """One frame: ``poses`` {transform name: 4x4 or None (not tracked)}, and its image."""
        unknown = set(poses) - set(self.names)
        if unknown:
            raise ValueError(f"transforms {sorted(unknown)} were not named when the recording began ({self.names})")
        shape, dtype = "", ""
        if self.images:
            a = np.ascontiguousarray(image)
            if a.ndim not in (2, 3) or a.dtype not in (np.uint8, np.uint16):
                raise ValueError(f"image must be a (H, W[, C]) uint8/uint16 frame, got {a.dtype} of shape {a.shape}")
            if self._shape is None:
                self._shape = (a.shape, a.dtype.str)
            elif (a.shape, a.dtype.str) != self._shape:
                raise ValueError(f"frame {self.count} is {a.shape} {a.dtype}, the first was {self._shape}")
            self._frames.write(a.tobytes())
            self._frames.flush()
            shape, dtype = "x".join(map(str, a.shape)), a.dtype.str
        row = [repr(float(timestamp)), shape, dtype]
        for n in self.names:
            m = poses.get(n)
            ok = m is not None and np.isfinite(np.asarray(m, float)).all()
            row += [int(ok)] + [repr(float(v)) for v in (np.asarray(m, float).ravel() if ok else np.eye(4).ravel())]
        self._writer.writerow(row)
        self._journal.flush()
        self.count += 1

    def close(self) -> Path:
        """Finishes the recording: writes the sequence and removes the working files."""
        if self._frames:
            self._frames.close()
        self._journal.close()
        out = self.recover(self.path, self.images)
        return out

    @staticmethod
    def recover(path, images: bool = True) -> Path:
        """Writes the sequence ``path`` from its working files (after a crash, or from
        :meth:`close`), then removes them."""
        path = Path(path)
        frames_path, journal_path = Path(str(path) + ".frames"), Path(str(path) + ".journal.csv")
        with open(journal_path, newline="") as fh:
            rows = list(csv.reader(fh))
        header, rows = rows[0], [r for r in rows[1:] if len(r) == len(rows[0])]
        names = [h[:-6] for h in header[3:] if h.endswith(".valid")]
        n = len(rows)
        if images and n:
            shape = tuple(int(v) for v in rows[0][1].split("x"))
            dtype = np.dtype(rows[0][2])
            per = int(np.prod(shape)) * dtype.itemsize
            size = frames_path.stat().st_size if frames_path.exists() else 0
            n = min(n, size // per)
            imgs = np.fromfile(frames_path, dtype=dtype, count=n * int(np.prod(shape))).reshape((n,) + shape)
            if imgs.ndim == 4 and imgs.shape[3] == 1:
                imgs = imgs[..., 0]
        else:
            imgs = np.zeros((n, 0, 0), np.uint8)
        rows = rows[:n]
        t = np.array([float(r[0]) for r in rows])
        transforms, valid = {}, {}
        for k, name in enumerate(names):
            base = 3 + 17 * k
            valid[name] = np.array([r[base] == "1" for r in rows], bool)
            transforms[name] = np.array([[float(v) for v in r[base + 1:base + 17]] for r in rows]).reshape(n, 4, 4) if n else np.zeros((0, 4, 4))
        if imgs.ndim == 4 and imgs.shape[3] == 3:
            imgs = np.ascontiguousarray(imgs[..., ::-1])  # OpenCV's BGR frames stored as RGB
        seq = TrackedSequence(images=imgs, timestamps=t, transforms=transforms, transform_valid=valid)
        write_sequence(path, seq)
        for p in (frames_path, journal_path):
            if p.exists():
                os.remove(p)
        return path
