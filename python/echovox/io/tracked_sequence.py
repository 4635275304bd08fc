"""TrackedSequence: frames, timestamps and named transforms of a tracked recording, and the
per-frame field layout shared by PLUS's MetaImage and NRRD sequence files."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from .errors import FormatError
from .metaimage import parse_numbers
from .orientation import check_orientation
from .._repr import summarised

__all__ = ["TrackedSequence"]

FRAME_FIELD = re.compile(r"^Seq_Frame(\d+)_(.+)$")
STATUS_OK = "OK"


def fmt(value: float) -> str:
    """Shortest text that reads back to the same float64 (integers without '.0')."""
    r = repr(float(value))
    return r[:-2] if r.endswith(".0") else r


def fmt_list(values) -> str:
    return " ".join(fmt(v) for v in np.ravel(values))


@summarised
@dataclass
class TrackedSequence:
    """A tracked recording.

    images : (N, H, W) or (N, H, W, C) in the file's pixel type, always in MF orientation in
        memory (see :mod:`echovox.io.orientation`); (N, 0, 0) for tracking-only files.
    timestamps : (N,) seconds (NaN where a frame has none).
    transforms : {PLUS name without the "Transform" suffix, e.g. "ProbeToTracker": (N, 4, 4)}.
    transform_valid : {name: (N,) bool} from the ``...TransformStatus`` fields (a missing
        status means OK; a frame without the transform is invalid and holds the identity).
    image_valid : (N,) bool from ``ImageStatus`` (``Status`` in NRRD files); INVALID frames
        are stored as zeros.
    unfiltered_timestamps : (N,) seconds or None; frame_numbers : (N,) int64 or None (-1 where
        a frame has none).
    frame_fields : other per-frame fields, verbatim text ({name: [str or None per frame]}).
    orientation : the file's ``UltrasoundImageOrientation`` (what a write uses by default).
    image_type : ``UltrasoundImageType`` (e.g. "BRIGHTNESS") or None.
    fields : other global header fields, verbatim text.
    """

    images: np.ndarray
    timestamps: np.ndarray
    transforms: dict[str, np.ndarray] = field(default_factory=dict)
    transform_valid: dict[str, np.ndarray] = field(default_factory=dict)
    image_valid: np.ndarray | None = None
    unfiltered_timestamps: np.ndarray | None = None
    frame_numbers: np.ndarray | None = None
    frame_fields: dict[str, list] = field(default_factory=dict)
    orientation: str = "MF"
    image_type: str | None = None
    fields: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Checks shapes and types; raises ValueError / TypeError naming the attribute."""
        self.images = np.asarray(self.images)
        if self.images.ndim not in (3, 4):
            raise ValueError(f"images must have shape (N, H, W) or (N, H, W, C), got {self.images.shape}")
        if self.images.dtype.kind not in "uif" or self.images.dtype.itemsize > 8:
            raise TypeError(f"images has unsupported pixel type {self.images.dtype}")
        n = len(self.images)
        self.timestamps = np.asarray(self.timestamps, dtype=np.float64)
        if self.timestamps.shape != (n,):
            raise ValueError(f"timestamps must have shape ({n},), got {self.timestamps.shape}")
        if self.image_valid is None:
            self.image_valid = np.ones(n, bool)
        self.image_valid = np.asarray(self.image_valid, dtype=bool)
        if self.image_valid.shape != (n,):
            raise ValueError(f"image_valid must have shape ({n},), got {self.image_valid.shape}")
        for name in list(self.transforms):
            if name.endswith("Transform"):
                raise ValueError(f"transform names are kept without the 'Transform' suffix, got {name!r}")
            t = np.asarray(self.transforms[name], dtype=np.float64)
            if t.shape != (n, 4, 4):
                raise ValueError(f"transforms[{name!r}] must have shape ({n}, 4, 4), got {t.shape}")
            self.transforms[name] = t
            v = np.asarray(self.transform_valid.get(name, np.ones(n, bool)), dtype=bool)
            if v.shape != (n,):
                raise ValueError(f"transform_valid[{name!r}] must have shape ({n},), got {v.shape}")
            self.transform_valid[name] = v
        extra = set(self.transform_valid) - set(self.transforms)
        if extra:
            raise ValueError(f"transform_valid names transforms that are not in transforms: {sorted(extra)}")
        if self.unfiltered_timestamps is not None:
            self.unfiltered_timestamps = np.asarray(self.unfiltered_timestamps, dtype=np.float64)
            if self.unfiltered_timestamps.shape != (n,):
                raise ValueError(f"unfiltered_timestamps must have shape ({n},)")
        if self.frame_numbers is not None:
            self.frame_numbers = np.asarray(self.frame_numbers, dtype=np.int64)
            if self.frame_numbers.shape != (n,):
                raise ValueError(f"frame_numbers must have shape ({n},)")
        for name, values in self.frame_fields.items():
            if len(values) != n:
                raise ValueError(f"frame_fields[{name!r}] must hold {n} values, got {len(values)}")
        self.orientation = check_orientation(self.orientation)

    def __len__(self) -> int:
        return len(self.images)

    @property
    def frame_size(self) -> tuple[int, int]:
        """(width, height) in pixels, in MF orientation."""
        return int(self.images.shape[2]), int(self.images.shape[1])

    @property
    def components(self) -> int:
        """Components per pixel (1 for grey, 3 for RGB)."""
        return 1 if self.images.ndim == 3 else int(self.images.shape[3])

    @property
    def tracking_only(self) -> bool:
        """Whether the frames hold no pixels (a tracker recording)."""
        return self.images.shape[1] * self.images.shape[2] == 0

    @property
    def spacing(self) -> np.ndarray:
        """Pixel spacing (x, y) from ``ElementSpacing`` (1, 1 when absent; PLUS keeps images in
        pixels and puts the scale into ImageToProbe)."""
        raw = self.fields.get("ElementSpacing")
        return np.array(parse_numbers(None, "ElementSpacing", raw)[:2] if raw else [1.0, 1.0])

    def summary(self) -> str:
        """A few lines for people: frames, size, time span, transforms and their validity."""
        n = len(self)
        lines = [
            f"{n} frames"
            + (
                " (tracking only)"
                if self.tracking_only
                else f" of {self.frame_size[0]} x {self.frame_size[1]} px x {self.components} component(s), "
                f"{self.images.dtype}"
            )
        ]
        ts = self.timestamps[np.isfinite(self.timestamps)]
        if len(ts):
            span = ts[-1] - ts[0]
            rate = (len(ts) - 1) / span if span > 0 else float("nan")
            lines.append(f"time {ts[0]:.6f} .. {ts[-1]:.6f} s ({span:.3f} s, {rate:.2f} frames/s)")
        if len(ts) < n:
            lines.append(f"{n - len(ts)} frame(s) without a timestamp")
        lines.append(
            f"orientation {self.orientation or 'none'}, image type {self.image_type or 'none'}, "
            f"{int(np.sum(~self.image_valid))} invalid image(s)"
        )
        for name in self.transforms:
            v = self.transform_valid[name]
            lines.append(f"{name}: {int(v.sum())}/{n} valid")
        if self.frame_fields:
            lines.append("other frame fields: " + ", ".join(self.frame_fields))
        return "\n".join(lines)


# -- per-frame fields ---------------------------------------------------------------------------
def split_frame_fields(path, fields: dict[str, str]) -> tuple[dict[str, str], dict[int, dict[str, str]]]:
    """Separates ``Seq_FrameNNNN_Name`` fields (by frame index) from the global ones."""
    glob: dict[str, str] = {}
    frames: dict[int, dict[str, str]] = {}
    for key, value in fields.items():
        m = FRAME_FIELD.match(key)
        if m:
            frames.setdefault(int(m.group(1)), {})[m.group(2)] = value
        else:
            glob[key] = value
    return glob, frames


def _matrix(path, key: str, raw: str) -> np.ndarray:
    values = parse_numbers(path, key, raw)
    if len(values) == 12:
        values = values + [0.0, 0.0, 0.0, 1.0]
    if len(values) != 16:
        raise FormatError(path, key, f"expected a 4x4 matrix (16 numbers), got {len(values)}")
    return np.array(values).reshape(4, 4)


def decode_frames(path, n: int, frames: dict[int, dict[str, str]]) -> dict:
    """Per-frame fields -> the TrackedSequence attributes (timestamps, transforms, ...)."""
    if frames and max(frames) >= n:
        raise FormatError(path, f"Seq_Frame{max(frames):04d}", f"frame index beyond the {n} frames the data holds")
    timestamps = np.full(n, np.nan)
    unfiltered = np.full(n, np.nan)
    frame_numbers = np.full(n, -1, dtype=np.int64)
    image_valid = np.ones(n, bool)
    transforms: dict[str, np.ndarray] = {}
    present: dict[str, np.ndarray] = {}
    status: dict[str, np.ndarray] = {}
    custom: dict[str, list] = {}
    has_unfiltered = has_numbers = False
    names = sorted({k[: -len("Transform")] for f in frames.values() for k in f if k.endswith("Transform")})
    for name in names:
        transforms[name] = np.tile(np.eye(4), (n, 1, 1))
        present[name] = np.zeros(n, bool)
        status[name] = np.ones(n, bool)
    for i, f in frames.items():
        for key, raw in f.items():
            full = f"Seq_Frame{i:04d}_{key}"
            if key == "Timestamp":
                timestamps[i] = parse_numbers(path, full, raw, 1)[0]
            elif key == "UnfilteredTimestamp":
                unfiltered[i] = parse_numbers(path, full, raw, 1)[0]
                has_unfiltered = True
            elif key == "FrameNumber":
                frame_numbers[i] = parse_numbers(path, full, raw, 1, int)[0]
                has_numbers = True
            elif key in ("ImageStatus", "Status"):
                image_valid[i] = raw.strip().upper() == STATUS_OK
            elif key.endswith("TransformStatus") and key[: -len("Status")][: -len("Transform")] in transforms:
                status[key[: -len("TransformStatus")]][i] = raw.strip().upper() == STATUS_OK
            elif key.endswith("Transform"):
                name = key[: -len("Transform")]
                m = _matrix(path, full, raw)
                if np.all(np.isfinite(m)):  # a NaN matrix counts as missing
                    transforms[name][i] = m
                    present[name][i] = True
            else:
                custom.setdefault(key, [None] * n)[i] = raw
    return dict(
        timestamps=timestamps,
        transforms=transforms,
        transform_valid={k: present[k] & status[k] for k in transforms},
        image_valid=image_valid,
        unfiltered_timestamps=unfiltered if has_unfiltered else None,
        frame_numbers=frame_numbers if has_numbers else None,
        frame_fields=custom,
    )


def encode_frames(seq: TrackedSequence, status_key: str) -> list[tuple[str, str]]:
    """The TrackedSequence's per-frame data as ``Seq_FrameNNNN_Name`` fields."""
    out: list[tuple[str, str]] = []
    for i in range(len(seq)):
        p = f"Seq_Frame{i:04d}_"
        for name, t in seq.transforms.items():
            out.append((f"{p}{name}Transform", fmt_list(t[i])))
            out.append((f"{p}{name}TransformStatus", "OK" if seq.transform_valid[name][i] else "INVALID"))
        if np.isfinite(seq.timestamps[i]):
            out.append((f"{p}Timestamp", fmt(seq.timestamps[i])))
        if seq.unfiltered_timestamps is not None and np.isfinite(seq.unfiltered_timestamps[i]):
            out.append((f"{p}UnfilteredTimestamp", fmt(seq.unfiltered_timestamps[i])))
        if seq.frame_numbers is not None and seq.frame_numbers[i] >= 0:
            out.append((f"{p}FrameNumber", str(int(seq.frame_numbers[i]))))
        out.append((f"{p}{status_key}", "OK" if seq.image_valid[i] else "INVALID"))
        for key, values in seq.frame_fields.items():
            if values[i] is not None:
                out.append((f"{p}{key}", str(values[i])))
    return out
