"""A-mode RF recordings on disk: LabVIEW TDMS files, CSV exports and folders of per-frame
16-bit TIFF images, read into frames with timestamps and what was dropped."""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io.errors import FormatError
from .._repr import summarised
from .._checks import ArrayLike, PathLike

__all__ = ["Recording", "read_recording", "iter_recording", "write_tiff_folder", "write_tdms", "write_csv"]

TIFF_NAME = re.compile(r"^(?P<time>\d+(?:\.\d+)?)_(?P<index>\d+)\.tiff?$", re.IGNORECASE)
#: unix times above this are in milliseconds (as seconds they would lie past the year 5000)
MS_THRESHOLD = 1e11


@summarised
@dataclass(frozen=True)
class Recording:
    """RF frames with their times. ``frames`` (F, n_transducers, n_samples) int16 or float;
    ``timestamps`` (F,) s; ``indices`` (F,) the frames' numbers as recorded; ``dropped`` the
    numbers missing between the first and the last (gaps in ``indices``)."""

    frames: np.ndarray
    timestamps: np.ndarray
    indices: np.ndarray
    dropped: np.ndarray
    source: str
    format: str

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def rate(self) -> float:
        """Mean frame rate (frames/s) over the recording, dropped frames counted."""
        if len(self) < 2:
            return float("nan")
        return float((self.indices[-1] - self.indices[0]) / (self.timestamps[-1] - self.timestamps[0]))


#: the most dropped frames a recording's indices may imply before they are taken as damaged
MAX_DROPPED = 10_000_000


def _dropped(indices: np.ndarray, path=None) -> np.ndarray:
    """The frame indices missing between the first and the last (the dropped frames)."""
    if len(indices) < 2:
        return np.zeros(0, np.int64)
    seen = np.unique(indices)
    gaps = np.diff(seen) - 1
    if gaps.sum(dtype=np.float64) > MAX_DROPPED:
        raise FormatError(
            path,
            "Index",
            f"the frame indices leave {gaps.sum(dtype=np.float64):.0f} frames out: not a recording's indices",
        )
    starts = seen[:-1][gaps > 0] + 1
    return (
        np.concatenate([np.arange(a, a + g) for a, g in zip(starts, gaps[gaps > 0])])
        if len(starts)
        else np.zeros(0, np.int64)
    )


def _kind(path: Path) -> str:
    if not path.exists():
        raise FormatError(path, None, "no such file or folder")
    if path.is_dir():
        return "tiff"
    suffix = path.suffix.lower()
    if suffix == ".tdms":
        return "tdms"
    if suffix in (".csv", ".txt"):
        return "csv"
    raise FormatError(
        path,
        None,
        "unknown recording format: give a .tdms file, a .csv export or a folder of <unix_time>_<index>.tiff frames",
    )


def iter_recording(path: PathLike, chunk: int = 64, **options):
    """The frames of a recording one at a time, as (frame, timestamp, index), without holding the
    whole file in memory (TDMS is read ``chunk`` frames at a time; a TIFF folder one file at a
    time). ``options`` as for :func:`read_recording`."""
    path = Path(path)
    kind = _kind(path)
    if kind == "tiff":
        yield from _iter_tiff(path)
    elif kind == "tdms":
        yield from _iter_tdms(path, chunk, **options)
    else:
        rec = _read_csv(path)
        for f, t, i in zip(rec.frames, rec.timestamps, rec.indices):
            yield f, float(t), int(i)


def read_recording(path: PathLike, **options) -> Recording:
    """Reads an RF recording, choosing by what ``path`` is:

    - a folder of TIFF frames named ``<unix_time>_<index>.tiff`` (or ``.tif``), each
      n_transducers x n_samples of 16-bit samples reinterpreted as int16; ``unix_time`` in
      seconds (decimals allowed; values above 1e11 are taken as milliseconds); frames are
      ordered by index and gaps in the indices are the dropped frames;
    - a LabVIEW ``.tdms`` file: a group with one channel per transducer (channels named by
      transducer, in file order), each holding its lines of all frames one after another; the
      samples per line from the channel property ``samples_per_line`` (or the option of that
      name); times from a channel named ``Time``/``Timestamp`` (seconds or TDMS timestamps) in
      any group, else from the ``frame_rate`` option; frame numbers from a channel ``Index``
      when there is one (``group=`` picks the group when several hold RF channels);
    - a ``.csv`` export with one row per frame and transducer: ``time, transducer, sample 0, ...``
      (comma or semicolon separated; an optional header row), the rows of a frame together.

    FormatError names the file and the line, file or channel at fault."""
    path = Path(path)
    kind = _kind(path)
    if kind == "csv":
        return _read_csv(path)
    items = list(iter_recording(path, **options))
    if not items:
        raise FormatError(path, None, "no frames")
    frames = np.stack([f for f, _, _ in items])
    times = np.array([t for _, t, _ in items])
    idx = np.array([i for _, _, i in items], np.int64)
    return Recording(frames, times, idx, _dropped(idx, path), str(path), kind)


# --- TIFF folders ------------------------------------------------------------------------


def _tiff_files(folder: Path) -> list[tuple[int, float, Path]]:
    found = []
    for p in folder.iterdir():
        m = TIFF_NAME.match(p.name)
        if m:
            t = float(m["time"])
            found.append((int(m["index"]), t / 1000.0 if t > MS_THRESHOLD else t, p))
    if not found:
        raise FormatError(folder, None, "no <unix_time>_<index>.tiff frames in this folder")
    found.sort()
    idx = [f[0] for f in found]
    if len(set(idx)) != len(idx):
        dup = sorted({i for i in idx if idx.count(i) > 1})
        raise FormatError(folder, None, f"frame index {dup[0]} appears more than once")
    return found


def _iter_tiff(folder: Path):
    import cv2

    shape = None
    for index, t, p in _tiff_files(folder):
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # libtiff's warnings: the FormatError says it
        try:
            img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        finally:
            cv2.utils.logging.setLogLevel(level)
        if img is None:
            raise FormatError(p, None, "not a readable TIFF image")
        if img.dtype not in (np.uint16, np.int16) or img.ndim != 2:
            raise FormatError(p, None, f"expected one channel of 16-bit samples, got {img.dtype} of shape {img.shape}")
        if shape is None:
            shape = img.shape
        elif img.shape != shape:
            raise FormatError(p, None, f"frame shape {img.shape} differs from the first frame's {shape}")
        yield np.ascontiguousarray(img).view(np.int16), t, index


def write_tiff_folder(
    folder: PathLike, frames: ArrayLike, timestamps: ArrayLike, indices: ArrayLike | None = None
) -> list[Path]:
    """Writes int16 frames (F, n, s) as ``<unix_time>_<index>.tiff`` files (the samples' bits as
    uint16, as the rigs store them), times in milliseconds; returns the paths."""
    import cv2

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    frames = np.asarray(frames)
    if frames.dtype != np.int16 or frames.ndim != 3:
        raise ValueError(f"frames must be (F, n, s) int16, got {frames.dtype} of shape {frames.shape}")
    indices = np.arange(len(frames)) if indices is None else np.asarray(indices)
    out = []
    for f, t, i in zip(frames, np.asarray(timestamps, float), indices):
        p = folder / f"{int(round(t * 1000))}_{int(i)}.tiff"
        if not cv2.imwrite(str(p), np.ascontiguousarray(f).view(np.uint16)):
            raise OSError(f"could not write {p}")
        out.append(p)
    return out


# --- TDMS ------------------------------------------------------------------------------


TIME_NAMES = ("time", "timestamp", "timestamps")


def _tdms_layout(tdms, path, group=None, samples_per_line=None, frame_rate=None):
    groups = tdms.groups()
    candidates = []
    for g in groups:
        rf = [c for c in g.channels() if c.name.lower() not in TIME_NAMES + ("index",)]
        if rf:
            candidates.append((g, rf))
    if group is not None:
        candidates = [(g, rf) for g, rf in candidates if g.name == group]
        if not candidates:
            raise FormatError(path, f"group {group!r}", "no such group with RF channels")
    if not candidates:
        raise FormatError(path, None, "no group holds RF channels")
    if len(candidates) > 1:
        raise FormatError(path, None, f"several groups hold channels ({[g.name for g, _ in candidates]}): give group=")
    g, rf = candidates[0]
    size = Path(path).stat().st_size
    for c in [c for gg in groups for c in gg.channels()]:
        itemsize = getattr(getattr(c, "dtype", None), "itemsize", 1) or 1
        if len(c) * itemsize > size:
            raise FormatError(
                path, f"channel {c.name!r}", f"declares {len(c)} values, more than the file's {size} bytes can hold"
            )
    lengths = {len(c) for c in rf}
    if len(lengths) != 1:
        raise FormatError(path, f"group {g.name!r}", f"the RF channels differ in length ({sorted(lengths)})")
    total = lengths.pop()
    ns = samples_per_line or rf[0].properties.get("samples_per_line") or g.properties.get("samples_per_line")
    if not ns:
        raise FormatError(path, f"channel {rf[0].name!r}", "no samples_per_line property: give samples_per_line=")
    ns = int(ns)
    if ns <= 0 or total % ns:
        raise FormatError(path, f"channel {rf[0].name!r}", f"{total} samples are not whole lines of {ns}")
    n_frames = total // ns
    times = index = None
    for gg in groups:
        for c in gg.channels():
            if c.name.lower() in TIME_NAMES and times is None:
                times = c
            if c.name.lower() == "index" and index is None:
                index = c
    if times is not None:
        t = np.asarray(times[:])
        if np.issubdtype(t.dtype, np.datetime64):
            t = (t - np.datetime64(0, "s")) / np.timedelta64(1, "s")
        t = t.astype(np.float64)
        if len(t) != n_frames:
            raise FormatError(path, f"channel {times.name!r}", f"{len(t)} times for {n_frames} frames")
    elif frame_rate:
        t = np.arange(n_frames) / float(frame_rate)
    else:
        raise FormatError(path, None, "no Time channel: give frame_rate=")
    idx = np.asarray(index[:]).astype(np.int64) if index is not None else np.arange(n_frames)
    if len(idx) != n_frames:
        raise FormatError(path, f"channel {index.name!r}", f"{len(idx)} indices for {n_frames} frames")
    return rf, ns, n_frames, t, idx


def _iter_tdms(path: Path, chunk: int, group=None, samples_per_line=None, frame_rate=None):
    from nptdms import TdmsFile

    try:
        f = TdmsFile.open(path)
    except Exception as exc:  # npTDMS raises plain ValueError / struct errors on damaged files
        raise FormatError(path, None, f"not a readable TDMS file: {exc}") from None
    with f as tdms:
        try:
            rf, ns, n_frames, t, idx = _tdms_layout(tdms, path, group, samples_per_line, frame_rate)
        except FormatError:
            raise
        except Exception as exc:  # npTDMS's own errors on damaged metadata or data
            raise FormatError(path, None, f"not a readable TDMS file: {type(exc).__name__}: {exc}") from None
        for a in range(0, n_frames, chunk):
            b = min(a + chunk, n_frames)
            try:
                block = np.stack([np.asarray(c[a * ns : b * ns]).reshape(b - a, ns) for c in rf], axis=1)
            except Exception as exc:  # data cut short or damaged inside a segment
                raise FormatError(
                    path, f"frames {a}-{b - 1}", f"unreadable RF data: {type(exc).__name__}: {exc}"
                ) from None
            for k in range(b - a):
                yield block[k], float(t[a + k]), int(idx[a + k])


def write_tdms(path: PathLike, frames: ArrayLike, timestamps: ArrayLike, group: str = "RF") -> None:
    """Writes frames (F, n, s) as the TDMS layout :func:`read_recording` reads: one channel per
    transducer (``T01`` ...), a ``Time`` channel (s) and an ``Index`` channel."""
    from nptdms import ChannelObject, GroupObject, TdmsWriter

    frames = np.asarray(frames)
    ns = frames.shape[2]
    with TdmsWriter(path) as w:
        chans = [
            ChannelObject(
                group,
                f"T{i + 1:02d}",
                np.ascontiguousarray(frames[:, i, :]).ravel(),
                properties={"samples_per_line": ns},
            )
            for i in range(frames.shape[1])
        ]
        w.write_segment(
            [GroupObject(group)]
            + chans
            + [
                ChannelObject(group, "Time", np.asarray(timestamps, np.float64)),
                ChannelObject(group, "Index", np.arange(len(frames), dtype=np.int64)),
            ]
        )


# --- CSV -------------------------------------------------------------------------------


def _read_csv(path: Path) -> Recording:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise FormatError(path, None, f"cannot read as text: {exc}") from None
    first = text.split("\n", 1)[0]
    delim = ";" if first.count(";") > first.count(",") else ","
    rows = []
    for ln, cells in enumerate(csv.reader(text.splitlines(), delimiter=delim), start=1):
        if not cells or not "".join(cells).strip():
            continue
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if not rows and ln == 1:
                continue  # a header row
            raise FormatError(path, f"line {ln}", "a row must be numbers: time, transducer, samples...") from None
        if len(values) < 3:
            raise FormatError(path, f"line {ln}", "a row needs a time, a transducer and samples")
        rows.append((ln, values))
    if not rows:
        raise FormatError(path, None, "no data rows")
    ns = len(rows[0][1]) - 2
    frames, times, current, t_cur, seen = [], [], [], None, []
    for ln, v in rows:
        if len(v) - 2 != ns:
            raise FormatError(path, f"line {ln}", f"{len(v) - 2} samples, the first row has {ns}")
        if t_cur is None or v[0] != t_cur:
            if current:
                frames.append(current)
                times.append(t_cur)
            current, t_cur, seen = [], v[0], []
        if v[1] in seen:
            raise FormatError(path, f"line {ln}", f"transducer {v[1]:g} twice in the frame at time {v[0]}")
        seen.append(v[1])
        current.append(v[2:])
    frames.append(current)
    times.append(t_cur)
    n = len(frames[0])
    for k, f in enumerate(frames):
        if len(f) != n:
            raise FormatError(path, f"frame {k}", f"{len(f)} transducers, the first frame has {n}")
    a = np.array(frames)
    if np.all(a == np.round(a)) and a.min() >= -32768 and a.max() <= 32767:
        a = a.astype(np.int16)
    t = np.array(times)
    if np.any(np.diff(t) <= 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise FormatError(path, f"frame {k}", "times must increase from frame to frame")
    idx = np.arange(len(a))
    return Recording(a, t, idx, _dropped(idx, path), str(path), "csv")


def write_csv(path: PathLike, frames: ArrayLike, timestamps: ArrayLike) -> None:
    """Writes frames (F, n, s) as the CSV layout :func:`read_recording` reads (with a header)."""
    frames = np.asarray(frames)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", "transducer"] + [f"s{k}" for k in range(frames.shape[2])])
        for f, t in zip(frames, timestamps):
            for i, line in enumerate(f):
                w.writerow(
                    [repr(float(t)), i + 1] + [int(v) if frames.dtype.kind == "i" else repr(float(v)) for v in line]
                )
