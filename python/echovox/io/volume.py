"""3D volumes: the Volume container and NRRD (via pynrrd) / MetaImage files.

Axes: ``data[k, j, i]`` is the voxel at index (i, j, k) = (x, y, z), as laid out in both file
formats (x fastest). The voxel's position is ``origin + direction @ (spacing * [i, j, k])``
in millimetres. NRRD files are written in the ``left-posterior-superior`` space, the
convention of MetaImage / ITK (whose AnatomicalOrientation "RAI" means the same), so 3D Slicer
places a volume identically whichever of the two formats it was saved in.
"""

from __future__ import annotations

import os
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import metaimage
from .errors import FormatError
from .._repr import summarised
from .._checks import PathLike

__all__ = ["Volume", "read_volume", "write_volume"]


@summarised
@dataclass
class Volume:
    """data (Z, Y, X[, C]); origin (3,) mm; spacing (3,) mm; direction (3, 3) whose columns are
    the x, y, z axis directions; accumulation: optional (Z, Y, X) weight array; info: a dict
    describing how it was made (not written to files)."""

    data: np.ndarray
    origin: np.ndarray
    spacing: np.ndarray
    direction: np.ndarray | None = None
    accumulation: np.ndarray | None = None
    #: how the volume was made (frames used, timings, ...); not written to files
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        self.data = np.asarray(self.data)
        if self.data.ndim not in (3, 4):
            raise ValueError(f"data must have shape (Z, Y, X) or (Z, Y, X, C), got {self.data.shape}")
        self.origin = np.asarray(self.origin, dtype=np.float64).reshape(-1)
        self.spacing = np.asarray(self.spacing, dtype=np.float64).reshape(-1)
        self.direction = np.eye(3) if self.direction is None else np.asarray(self.direction, dtype=np.float64)
        if self.origin.shape != (3,) or not np.all(np.isfinite(self.origin)):
            raise ValueError(f"origin must be 3 finite numbers, got {self.origin}")
        if self.spacing.shape != (3,) or not np.all(self.spacing > 0) or not np.all(np.isfinite(self.spacing)):
            raise ValueError(f"spacing must be 3 finite numbers > 0, got {self.spacing}")
        if self.direction.shape != (3, 3) or abs(abs(np.linalg.det(self.direction)) - 1) > 1e-3:
            raise ValueError("direction must be a 3x3 rotation (or reflection) matrix")
        if self.accumulation is not None:
            self.accumulation = np.asarray(self.accumulation)
            if self.accumulation.shape != self.data.shape[:3]:
                raise ValueError(f"accumulation must have shape {self.data.shape[:3]}, got {self.accumulation.shape}")

    @property
    def dimensions(self) -> tuple[int, int, int]:
        """(nx, ny, nz)."""
        z, y, x = self.data.shape[:3]
        return x, y, z

    @property
    def index_to_world(self) -> np.ndarray:
        """4x4 matrix mapping voxel index (i, j, k, 1) to millimetres."""
        m = np.eye(4)
        m[:3, :3] = self.direction * self.spacing
        m[:3, 3] = self.origin
        return m


def _kind(path: Path) -> str:
    name = path.name.lower()
    if name.endswith((".nrrd", ".nhdr")):
        return "nrrd"
    if name.endswith((".mha", ".mhd")):
        return "mha"
    raise ValueError(f"{path}: unknown volume file type (expected .nrrd, .mha or .mhd)")


def read_volume(path: PathLike, accumulation_path: PathLike | None = None) -> Volume:
    """Reads a 3D volume (NRRD or MetaImage); ``accumulation_path`` optionally names a second
    file with the weight volume on the same grid."""
    path = Path(os.fspath(path))
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        vol = _read_nrrd(path) if _kind(path) == "nrrd" else _read_mha(path)
    except FormatError:
        raise
    except (ValueError, TypeError, OverflowError, MemoryError) as exc:  # a check failing on the file's content
        raise FormatError(path, None, str(exc)) from None
    if accumulation_path is not None:
        acc = read_volume(accumulation_path)
        if (
            acc.data.shape != vol.data.shape[:3]
            or not np.allclose(acc.origin, vol.origin)
            or not np.allclose(acc.spacing, vol.spacing)
        ):
            raise FormatError(accumulation_path, None, "accumulation volume is not on the grid of the volume")
        vol.accumulation = acc.data
    return vol


def _read_nrrd(path: Path) -> Volume:
    import nrrd

    try:
        data, header = nrrd.read(str(path), index_order="C")
    except nrrd.NRRDError as exc:
        raise FormatError(path, None, str(exc)) from None
    except (OSError, ValueError, EOFError, zlib.error) as exc:
        raise FormatError(path, "data", f"unreadable data: {exc}") from None
    except Exception as exc:  # pynrrd raises KeyError, StopIteration, ... on malformed headers
        raise FormatError(path, None, f"malformed NRRD header ({type(exc).__name__}: {exc})") from None
    kinds = [str(k).lower() for k in header.get("kinds", ["domain"] * data.ndim)]
    if data.ndim not in (3, 4) or sum(k in ("domain", "space") for k in kinds) != 3:
        raise FormatError(path, "dimension", f"a volume has 3 domain axes, got kinds {kinds} and shape {data.shape}")
    # pynrrd with index_order="C" reverses the axes, so a leading component axis comes last
    if data.ndim == 4 and kinds[0] in ("domain", "space"):
        raise FormatError(path, "kinds", "the component axis of a volume must be the first (fastest) axis")
    dirs = header.get("space directions")
    if dirs is None:
        spacing = np.asarray(header.get("spacings", [1.0, 1.0, 1.0]), dtype=float)
        spacing = spacing[~np.isnan(spacing)]
        direction = np.eye(3)
    else:
        d = np.array([v for v in dirs if v is not None and not np.all(np.isnan(v))], dtype=float)
        if d.shape != (3, 3):
            raise FormatError(path, "space directions", f"expected three 3D vectors, got {dirs}")
        spacing = np.linalg.norm(d, axis=1)
        direction = (d / spacing[:, None]).T
    origin = np.asarray(header.get("space origin", [0.0, 0.0, 0.0]), dtype=float)
    space = str(header.get("space", "left-posterior-superior")).lower()
    if space in ("right-anterior-superior", "ras"):
        flip = np.diag([-1.0, -1.0, 1.0])  # store in LPS like MetaImage
        origin, direction = flip @ origin, flip @ direction
    try:
        return Volume(np.ascontiguousarray(data), origin, spacing, direction)
    except ValueError as exc:
        raise FormatError(path, "space directions", str(exc)) from None


def _read_mha(path: Path) -> Volume:
    header = metaimage.read_header(path)
    ndims = header.ints("NDims", 1)[0]
    if ndims != 3:
        raise FormatError(path, "NDims", f"a volume has 3 dimensions, got {ndims}")
    nx, ny, nz = header.ints("DimSize", 3)
    channels = header.ints("ElementNumberOfChannels", 1)[0] if header.get("ElementNumberOfChannels") else 1
    dtype = metaimage.element_dtype(header)
    data = metaimage.read_pixels(header, nx * ny * nz * channels, dtype)
    shape = (nz, ny, nx) + ((channels,) if channels > 1 else ())
    spacing = header.numbers("ElementSpacing", 3) if header.get("ElementSpacing") else [1.0, 1.0, 1.0]
    origin = (
        header.numbers("Offset", 3)
        if header.get("Offset")
        else (header.numbers("Origin", 3) if header.get("Origin") else [0.0] * 3)
    )
    tm = header.numbers("TransformMatrix", 9) if header.get("TransformMatrix") else [1, 0, 0, 0, 1, 0, 0, 0, 1]
    try:
        # MetaIO stores the axis direction vectors one after another: columns of `direction`
        return Volume(data.reshape(shape), origin, spacing, np.array(tm, dtype=float).reshape(3, 3).T)
    except ValueError as exc:
        raise FormatError(path, "TransformMatrix", str(exc)) from None


def write_volume(
    path: PathLike,
    volume: Volume,
    accumulation_path: PathLike | None = None,
    compress: bool = True,
    progress: Callable[[int, int], object] | None = None,
) -> None:
    """Writes ``volume`` as NRRD (gzip when ``compress``) or MetaImage (.mha / .mhd). Its
    accumulation array, if any, goes to ``accumulation_path`` when given (same grid). Each file
    is written under a temporary name and moved into place when complete (an interrupt leaves
    the previous file, or none); ``progress(done, total)`` follows the bytes written (a
    callback with ``step(name)`` is told which file)."""
    from .._progress import step

    if not isinstance(volume, Volume):
        raise TypeError(f"volume must be a Volume, got {type(volume).__name__}")
    path = Path(os.fspath(path))
    kind = _kind(path)
    if accumulation_path is not None:
        if volume.accumulation is None:
            raise ValueError("accumulation_path given but the volume has no accumulation array")
        if Path(os.fspath(accumulation_path)).resolve() == path.resolve():
            raise ValueError(f"the volume and its accumulation would both be written to {path}")
    step(progress, f"writing {path.name}", "MiB")
    scaled = None if progress is None else (lambda done, total: progress(done >> 20, max(total >> 20, 1)))
    if kind == "nrrd":
        _write_nrrd(path, volume.data, volume, compress, scaled)
    else:
        _write_mha(path, volume.data, volume, compress, scaled)
    if accumulation_path is not None:
        write_volume(
            accumulation_path,
            Volume(volume.accumulation, volume.origin, volume.spacing, volume.direction),
            compress=compress,
            progress=progress,
        )


_NRRD_TYPES = {
    "i1": "int8",
    "u1": "uint8",
    "i2": "int16",
    "u2": "uint16",
    "i4": "int32",
    "u4": "uint32",
    "i8": "int64",
    "u8": "uint64",
    "f4": "float",
    "f8": "double",
}


def _vector(v) -> str:
    return "(" + ",".join(format(float(x), ".17g") for x in v) + ")"


def _write_nrrd(path: Path, data: np.ndarray, volume: Volume, compress: bool, progress=None) -> None:
    from ._payload import compress as deflate
    from .atomic import atomic_path

    dirs = (volume.direction * volume.spacing).T  # rows: x, y, z axis vectors
    arr = np.ascontiguousarray(data)
    arr = arr.astype(arr.dtype.newbyteorder("<"), copy=False)
    key = arr.dtype.str[1:]
    if key not in _NRRD_TYPES:
        raise TypeError(f"pixel type {data.dtype} cannot be written to NRRD")
    sizes = list(arr.shape[::-1])
    lines = [
        "NRRD0004",
        f"type: {_NRRD_TYPES[key]}",
        f"dimension: {arr.ndim}",
        "space: left-posterior-superior",
        "sizes: " + " ".join(str(n) for n in sizes),
        "space directions: " + ("none " if arr.ndim == 4 else "") + " ".join(_vector(d) for d in dirs),
        "kinds: " + ("vector " if arr.ndim == 4 else "") + "domain domain domain",
        "endian: little",
        f"encoding: {'gzip' if compress else 'raw'}",
        f"space origin: {_vector(volume.origin)}",
    ]
    payload = (
        deflate(arr.reshape(-1).view(np.uint8), "gzip", level=1, progress=progress)
        if compress
        else arr.reshape(-1).view(np.uint8)
    )
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(("\n".join(lines) + "\n\n").encode("ascii"))
        fh.write(payload)
    if progress is not None and not compress:
        progress(arr.nbytes, arr.nbytes)


def _write_mha(path: Path, data: np.ndarray, volume: Volume, compress: bool, progress=None) -> None:
    from .tracked_sequence import fmt_list

    nz, ny, nx = data.shape[:3]
    fields = [
        ("NDims", "3"),
        ("AnatomicalOrientation", "RAI"),
        ("CenterOfRotation", "0 0 0"),
        ("DimSize", f"{nx} {ny} {nz}"),
        ("ElementSpacing", fmt_list(volume.spacing)),
        ("Offset", fmt_list(volume.origin)),
        ("TransformMatrix", fmt_list(volume.direction.T)),
    ]
    if data.ndim == 4:
        fields.append(("ElementNumberOfChannels", str(data.shape[3])))
    metaimage.write(path, fields, data, compress, progress=progress)
