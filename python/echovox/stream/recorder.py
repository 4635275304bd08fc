"""A recorder of tracked frames to a PLUS sequence that keeps up with a camera and survives a
crash: frames are compressed by a background writer as they come, so that finishing the
recording only wraps what is already on disk."""

from __future__ import annotations

import csv
import os
import queue
import threading
import time
import zlib
from pathlib import Path

import numpy as np

from .. import _core
from ..io import TrackedSequence, write_sequence
from ..io import sequence_mha
from .._checks import ArrayLike, PathLike
from collections.abc import Sequence

__all__ = ["Recorder"]

_SUFFIXES = (".mha", ".mhd", ".nrrd")
_ZLIB_HEADER = b"\x78\x01"  # deflate, 32 KiB window, fastest level
_FINAL_BLOCK = b"\x03\x00"  # an empty final fixed-Huffman block: ends the deflate stream
_STOP = object()


class _Stream:
    """The zlib stream of a recording's frames: the header, the deflate chunks on disk up to
    ``end`` (byte-aligned by full flushes), the final block and the Adler-32 of the pixels."""

    def __init__(self, chunks: Path, end: int, adler: int):
        self.chunks, self.end, self.adler = chunks, end, adler
        self.size = len(_ZLIB_HEADER) + end + len(_FINAL_BLOCK) + 4

    def copy_to(self, fh) -> None:
        fh.write(_ZLIB_HEADER)
        with open(self.chunks, "rb") as src:
            left = self.end
            while left > 0:
                block = src.read(min(left, 1 << 22))
                if not block:
                    raise OSError(f"{self.chunks} ends before the journal's last frame")
                fh.write(block)
                left -= len(block)
        fh.write(_FINAL_BLOCK + self.adler.to_bytes(4, "big"))


class Recorder:
    """Writes a tracked recording to ``path`` (a PLUS sequence: .mha, .mhd or .nrrd).

    :meth:`write` hands each frame (its timestamp, ``{transform name: 4x4 or None}`` and its
    image) to a background writer and returns at once; the writer compresses the pixels losslessly
    (deflate at its fastest level, in the engine, ``threads`` strips at once, the GIL released)
    into ``<path>.frames.z`` and
    then journals the frame (timestamp, poses, where its pixels end) in ``<path>.journal.csv``,
    flushing both, so a crash loses at most the frames still queued. When the queue holds
    ``queue_frames`` frames, :meth:`write` waits: nothing is dropped. :meth:`close` waits for the
    writer and writes the sequence (to a temporary name, then renamed) around the chunks already
    compressed, in about the time it takes to copy them; :meth:`recover` does the same from the
    working files after a crash. (``.nrrd`` recordings are recompressed at the end.)

    ``transforms`` names the transforms each frame carries (PLUS names without the "Transform"
    suffix, e.g. "ProbeToCamera"); ``images=False`` records the poses alone. Colour frames are
    taken as OpenCV gives them (BGR) and stored as RGB. ``frames_written``, ``write_seconds``
    (the writer's busy time) and :attr:`write_rate` say how fast the writer goes, apart from the
    caller's own rate; ``wait_seconds`` is the time :meth:`write` spent waiting for room."""

    def __init__(
        self, path: PathLike, transforms: Sequence[str], images: bool = True, queue_frames: int = 32, threads: int = 2
    ):
        self.path = Path(path)
        if not self.path.name.lower().endswith(_SUFFIXES):
            raise ValueError(f"a recording is a PLUS sequence file ({', '.join(_SUFFIXES)}), got {self.path.name!r}")
        if not self.path.parent.is_dir():
            raise FileNotFoundError(f"the folder of the recording {self.path} does not exist")
        self.names = list(transforms)
        if not self.names:
            raise ValueError("a recording needs at least one transform name")
        if int(queue_frames) < 1 or int(threads) < 1:
            raise ValueError(f"queue_frames and threads must be at least 1, got {queue_frames} and {threads}")
        self.images = bool(images)
        from .._stages import mark

        mark(f"recording {self.path.name}")
        from ..interrupt import deferred

        self._closed = True
        try:  # an interrupt while the working files are being set up leaves none behind
            with deferred():
                self._chunks_path, self._journal_path = _working_files(self.path)
                self._chunks = open(self._chunks_path, "wb")
                self._journal = open(self._journal_path, "w", newline="")
                self._csv = csv.writer(self._journal)
                self._csv.writerow(
                    ["timestamp", "shape", "dtype", "end", "adler32"]
                    + [f"{n}.{k}" for n in self.names for k in ["valid"] + [f"m{i}" for i in range(16)]]
                )
                self._journal.flush()
                self._shape = None
                self.count = 0
                self.frames_written = 0
                self.write_seconds = 0.0
                self.wait_seconds = 0.0
                self._end, self._adler = 0, 1
                self._error: BaseException | None = None
                self._threads = int(threads)
                self._queue: queue.Queue = queue.Queue(int(queue_frames))
                self._writer = threading.Thread(target=self._run, name="echovox-recorder", daemon=True)
                self._writer.start()
                self._closed = False
        except BaseException:
            self._discard()
            raise

    def _discard(self) -> None:
        """Ends the writer and removes the working files (a recording that never began)."""
        writer = getattr(self, "_writer", None)
        if writer is not None and writer.is_alive():
            self._queue.put(_STOP)
            writer.join()
        for name in ("_chunks", "_journal"):
            fh = getattr(self, name, None)
            if fh is not None:
                fh.close()
        for p in _working_files(self.path):
            if p.exists():
                os.remove(p)

    @property
    def write_rate(self) -> float:
        """Frames the writer compresses and stores per second of its own time."""
        return self.frames_written / self.write_seconds if self.write_seconds > 0 else float("nan")

    def write(self, timestamp: float, poses: dict, image: ArrayLike | None = None) -> None:
        """Queues one frame: ``poses`` {transform name: 4x4 or None (not tracked)}, and its
        image (kept by reference until written: do not change it afterwards)."""
        if self._closed:
            raise ValueError("the recording is closed")
        if self._error is not None:
            raise OSError(f"the recorder's writer failed: {self._error}") from self._error
        unknown = set(poses) - set(self.names)
        if unknown:
            raise ValueError(f"transforms {sorted(unknown)} were not named when the recording began ({self.names})")
        a = None
        if self.images:
            a = np.asarray(image)
            if a.ndim not in (2, 3) or a.dtype not in (np.uint8, np.uint16):
                raise ValueError(f"image must be a (H, W[, C]) uint8/uint16 frame, got {a.dtype} of shape {a.shape}")
            if self._shape is None:
                self._shape = (a.shape, a.dtype.str)
            elif (a.shape, a.dtype.str) != self._shape:
                raise ValueError(f"frame {self.count} is {a.shape} {a.dtype}, the first was {self._shape}")
        row = [repr(float(timestamp))]
        for n in self.names:
            m = poses.get(n)
            ok = m is not None and np.isfinite(np.asarray(m, float)).all()
            row += [int(ok)] + [repr(float(v)) for v in (np.asarray(m, float).ravel() if ok else np.eye(4).ravel())]
        start = time.perf_counter()
        self._queue.put((row, a))
        self.wait_seconds += time.perf_counter() - start
        self.count += 1

    def _compress(self, a: np.ndarray) -> bytes:
        """The frame's pixels as stored (BGR colour as RGB, little endian) in byte-aligned
        deflate strips, compressed in the engine on ``threads`` cores, the GIL released."""
        a = np.ascontiguousarray(a)
        if a.dtype.byteorder == ">":
            a = a.astype(a.dtype.newbyteorder("<"))
        rgb = a.ndim == 3 and a.shape[2] == 3 and a.dtype == np.uint8
        if a.ndim == 3 and a.shape[2] == 3 and not rgb:  # 16-bit colour: reorder in numpy
            a = np.ascontiguousarray(a[..., ::-1])
        chunk, self._adler = _core.deflate_frame(a.reshape(-1).view(np.uint8), self._threads, 1, rgb, self._adler)
        return chunk

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            if self._error is not None:
                continue  # keep draining so that write() never blocks forever
            row, a = item
            start = time.perf_counter()
            try:
                shape, dtype = "", ""
                if a is not None:
                    chunk = self._compress(a)
                    self._chunks.write(chunk)
                    self._chunks.flush()
                    self._end += len(chunk)
                    shape, dtype = "x".join(map(str, a.shape)), a.dtype.str
                self._csv.writerow([row[0], shape, dtype, self._end, self._adler] + row[1:])
                self._journal.flush()
                self.frames_written += 1
            except BaseException as exc:  # a full disk: said by the next write() and by close()
                self._error = exc
            self.write_seconds += time.perf_counter() - start

    def close(self) -> Path:
        """Waits for the writer, writes the sequence and removes the working files. A recording
        that was given no frame (stopped before its first one) writes no file: there is nothing
        in it to keep."""
        if self._closed:
            return self.path
        from ..interrupt import deferred

        self._closed = True
        with deferred():  # an interrupt now would leave the working files: it waits until the file is whole
            self._queue.put(_STOP)
            self._writer.join()
            self._chunks.close()
            self._journal.close()
            if self._error is not None:
                raise OSError(
                    f"the recorder's writer failed after {self.frames_written} frames: {self._error}; "
                    f"`echovox recover {self.path}` writes what was stored"
                ) from self._error
            if self.count == 0:
                for p in _working_files(self.path):
                    if p.exists():
                        os.remove(p)
                return self.path
            return self.recover(self.path, self.images)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @staticmethod
    def recover(path: PathLike, images: bool = True) -> Path:
        """Writes the sequence ``path`` from its working files (after a crash, or from
        :meth:`close`), then removes them. Frames whose pixels are not wholly on disk are left out."""
        path = Path(path)
        chunks_path, journal_path = _working_files(path)
        if not journal_path.is_file():
            raise FileNotFoundError(f"no recording to recover at {path}: {journal_path.name} does not exist")
        with open(journal_path, newline="") as fh:
            rows = list(csv.reader(fh))
        header, rows = rows[0], [r for r in rows[1:] if len(r) == len(rows[0])]
        names = [h[:-6] for h in header[5:] if h.endswith(".valid")]
        on_disk = chunks_path.stat().st_size if chunks_path.exists() else 0
        if images:
            rows = [r for r in rows if int(r[3]) <= on_disk]
        n = len(rows)
        t = np.array([float(r[0]) for r in rows])
        transforms, valid = {}, {}
        for k, name in enumerate(names):
            base = 5 + 17 * k
            valid[name] = np.array([r[base] == "1" for r in rows], bool)
            transforms[name] = (
                np.array([[float(v) for v in r[base + 1 : base + 17]] for r in rows]).reshape(n, 4, 4)
                if n
                else np.zeros((0, 4, 4))
            )
        stream = None
        if images and n:
            shape = tuple(int(v) for v in rows[0][1].split("x"))
            dtype = np.dtype(rows[0][2])
            if len(shape) == 3 and shape[2] == 1:
                shape = shape[:2]
            frames = np.broadcast_to(
                np.zeros((), dtype.newbyteorder("=")), (n,) + shape
            )  # shapes only: the pixels are in the chunks
            stream = _Stream(chunks_path, int(rows[-1][3]), int(rows[-1][4]))
        else:
            frames = np.zeros((n, 0, 0), np.uint8)
        seq = TrackedSequence(images=frames, timestamps=t, transforms=transforms, transform_valid=valid)
        if stream is not None and path.name.lower().endswith((".mha", ".mhd")):
            sequence_mha.write(path, seq, "MF", True, stream=stream)
        elif stream is not None:  # NRRD: decompress the chunks and write as usual
            with open(chunks_path, "rb") as fh:
                buf = zlib.decompress(
                    _ZLIB_HEADER + fh.read(stream.end) + _FINAL_BLOCK + stream.adler.to_bytes(4, "big")
                )
            pixels = np.frombuffer(buf, dtype=dtype.newbyteorder("<")).reshape((n,) + shape)
            write_sequence(
                path, TrackedSequence(images=pixels, timestamps=t, transforms=transforms, transform_valid=valid)
            )
        else:
            write_sequence(path, seq)
        for p in (chunks_path, journal_path):
            if p.exists():
                os.remove(p)
        return path


def _working_files(path: Path) -> tuple[Path, Path]:
    return Path(str(path) + ".frames.z"), Path(str(path) + ".journal.csv")
