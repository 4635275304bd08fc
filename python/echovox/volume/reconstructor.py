"""Volume reconstruction from tracked 2D frames (the compounding runs in Rust, echovox._core).

Two arithmetic paths:

- the default double-precision path: every pixel inside the frame mask goes through
  ImagePixelToVolumeVoxel = inverse(grid) * ImageToReference * pixel spacing in float64 and
  lands in the nearest voxel (round half up) or is splatted trilinearly into the neighbours
  that lie inside the volume; MEAN keeps float sums and weights (no saturation), and the clip
  rectangle and fan are exact geometric masks;
- ``plus_compatible=True``: PLUS's default "FULL" arithmetic, bit for bit: positions in 32-bit
  fixed point with 14 fractional bits, PLUS's row extent search and tolerant rounding, the
  inclusive clip-rectangle upper bound, the one-pixel fan inset, and the uint16 accumulation
  buffer (256 per full-weight hit, saturating at 65535; nearest-neighbour MEAN stops averaging
  above 65279 and truncates its integer means). It reproduces PLUS's own test volumes exactly.

The two differ where fixed point moves a position across a voxel boundary, at the masks'
edges, in MEAN's rounding (the clean path rounds, PLUS truncates) and where PLUS drops a
trilinear pixel whose eight neighbours are not all inside the volume.
"""

from __future__ import annotations

import numpy as np

from .. import _core
from .._checks import as_float_array, as_int, as_poses
from ..io.volume import Volume
from .grid import grid_from_frames
from .options import COMPOUNDINGS, INTERPOLATIONS, Fan, HoleFilling, option_name
from .._checks import ArrayLike
from collections.abc import Callable, Iterable

__all__ = ["VolumeReconstructor", "DEFAULT_MAX_BYTES"]

#: Default memory budget of a reconstruction: 4 GiB (the machines we run on have 24).
DEFAULT_MAX_BYTES = 4 << 30

_DTYPES = ("uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64")


class VolumeReconstructor:
    """Compounds tracked 2D frames into a volume, live (``insert``) or in batches
    (``insert_many``).

    spacing: voxel size (mm), a number or three. origin (mm) and dimensions (nx, ny, nz) fix the
    grid; without them the grid is sized from the first batch given to ``insert_many`` or by
    ``fit_grid``. interpolation: "nearest" | "linear" (or PLUS's NEAREST_NEIGHBOR | LINEAR);
    compounding: "mean" | "max" | "latest" | "importance" (or PLUS's MEAN | MAXIMUM | LATEST |
    IMPORTANCE_MASK; any letter case), importance needing ``importance_mask``, one uint8 weight per
    pixel. The volume's arrays are (z, y, x), as SimpleITK's (pynrrd gives (x, y, z)). clip_rectangle:
    (x, y, width, height) in pixels; fan: a :class:`Fan` (or a dict of its fields);
    pixel_rejection_threshold: pixels darker than this (mean over components) are not
    inserted. plus_compatible: PLUS's fixed-point arithmetic (see the module docs).
    threads: worker threads (default: all cores); the result does not depend on it.
    max_bytes: memory budget (default 4 GiB), checked before anything is allocated.
    pixel_spacing: image pixel size (mm) when ImageToReference maps millimetres; PLUS sequences
    map pixels and keep the default (1, 1).
    """

    def __init__(
        self,
        spacing: ArrayLike,
        origin: ArrayLike | None = None,
        dimensions: ArrayLike | None = None,
        interpolation: str = "nearest",
        compounding: str = "mean",
        clip_rectangle: ArrayLike | None = None,
        fan: Fan | dict | None = None,
        importance_mask: ArrayLike | None = None,
        pixel_rejection_threshold: float | None = None,
        plus_compatible: bool = False,
        threads: int | None = None,
        max_bytes: int | None = None,
        pixel_spacing: ArrayLike = (1.0, 1.0),
    ):
        sp = as_float_array(spacing, "spacing", ndim=(0, 1)).reshape(-1)
        if sp.size == 1:
            sp = np.repeat(sp, 3)
        if sp.shape != (3,) or np.any(sp <= 0):
            raise ValueError(f"spacing must be one or three numbers > 0, got {spacing!r}")
        self.spacing = sp
        if (origin is None) != (dimensions is None):
            raise ValueError("give both origin and dimensions, or neither (the grid is then sized from the frames)")
        self.origin = None if origin is None else as_float_array(origin, "origin", ndim=1)
        self.dimensions = None
        if dimensions is not None:
            dims = np.asarray(dimensions)
            if dims.shape != (3,) or not np.issubdtype(dims.dtype, np.integer) or np.any(dims < 1):
                raise ValueError(f"dimensions must be three integers >= 1, got {dimensions!r}")
            self.dimensions = dims.astype(np.int64)
            if self.origin.shape != (3,):
                raise ValueError(f"origin must be three numbers, got {origin!r}")
        interpolation = option_name(interpolation, INTERPOLATIONS, "interpolation")
        compounding = option_name(compounding, COMPOUNDINGS, "compounding")
        self.interpolation, self.compounding = interpolation, compounding
        if clip_rectangle is not None:
            clip = as_float_array(clip_rectangle, "clip_rectangle", ndim=1)
            if clip.shape != (4,) or clip[2] <= 0 or clip[3] <= 0:
                raise ValueError(
                    f"clip_rectangle must be (x, y, width, height) with a positive size, got {clip_rectangle!r}"
                )
            clip_rectangle = tuple(float(v) for v in clip)
        self.clip_rectangle = clip_rectangle
        if isinstance(fan, dict):
            fan = Fan(**fan)
        if fan is not None and not isinstance(fan, Fan):
            raise TypeError(f"fan must be a Fan or a dict of its fields, got {type(fan).__name__}")
        self.fan = fan
        if importance_mask is not None:
            importance_mask = np.asarray(importance_mask)
            if importance_mask.dtype != np.uint8 or importance_mask.ndim != 2:
                raise TypeError("importance_mask must be a 2D uint8 array (one weight per pixel)")
            importance_mask = np.ascontiguousarray(importance_mask)
        elif compounding == "importance":
            raise ValueError("compounding='importance' needs an importance_mask")
        self.importance_mask = importance_mask
        self.pixel_rejection_threshold = None if pixel_rejection_threshold is None else float(pixel_rejection_threshold)
        self.plus_compatible = bool(plus_compatible)
        self.threads = None if threads is None else as_int(threads, "threads", minimum=1)
        self.max_bytes = DEFAULT_MAX_BYTES if max_bytes is None else as_int(max_bytes, "max_bytes", minimum=1)
        ps = as_float_array(pixel_spacing, "pixel_spacing", ndim=1)
        if ps.shape != (2,) or np.any(ps <= 0):
            raise ValueError(f"pixel_spacing must be two numbers > 0, got {pixel_spacing!r}")
        self.pixel_spacing = ps
        self._core = None
        self._frame = None  # (height, width, components, dtype)
        self.frames_skipped = 0

    # -- grid --------------------------------------------------------------------------------
    def fit_grid(self, image_to_reference: ArrayLike, frame_size: tuple[int, int], valid: ArrayLike | None = None):
        """Sizes the grid to hold every valid frame (see :func:`grid_from_frames`); returns
        (origin, dimensions). Must come before the first insertion."""
        if self._core is not None:
            raise RuntimeError("the grid is fixed once frames have been inserted")
        self.origin, self.dimensions = grid_from_frames(
            image_to_reference,
            frame_size,
            self.spacing,
            self.clip_rectangle,
            valid,
            self.plus_compatible,
            self.pixel_spacing,
        )
        return self.origin, self.dimensions

    def _ensure(self, image: np.ndarray):
        if image.ndim not in (2, 3):
            raise ValueError(f"an image must have shape (H, W) or (H, W, C), got {image.shape}")
        h, w = image.shape[:2]
        c = 1 if image.ndim == 2 else image.shape[2]
        key = (h, w, c, image.dtype.name)
        if self._core is not None:
            if key != self._frame:
                raise ValueError(
                    f"frames must all be {self._frame[1]} x {self._frame[0]} x {self._frame[2]} "
                    f"{self._frame[3]}, got {w} x {h} x {c} {image.dtype.name}"
                )
            return
        if image.dtype.name not in _DTYPES:
            raise TypeError(f"pixel type {image.dtype} is not supported (use one of {', '.join(_DTYPES)})")
        if self.origin is None:
            raise ValueError("the grid is not set: give origin and dimensions, call fit_grid, or use insert_many")
        if self.importance_mask is not None and self.importance_mask.shape != (h, w):
            raise ValueError(f"importance_mask must have shape ({h}, {w}), got {self.importance_mask.shape}")
        self._core = _core.Reconstructor(
            image.dtype.name,
            [float(v) for v in self.origin],
            [float(v) for v in self.spacing],
            [int(v) for v in self.dimensions],
            w,
            h,
            c,
            self.interpolation,
            self.compounding,
            None if self.clip_rectangle is None else list(self.clip_rectangle),
            None if self.fan is None else self.fan.as_tuple(),
            self.pixel_rejection_threshold,
            self.plus_compatible,
            [float(v) for v in self.pixel_spacing],
            self.importance_mask,
            self.threads,
            self.max_bytes,
        )
        self._frame = key

    # -- inserting ---------------------------------------------------------------------------
    @staticmethod
    def _usable(m: np.ndarray) -> bool:
        if not np.all(np.isfinite(m)) or np.any(m[3] != [0, 0, 0, 1]):
            return False
        return abs(np.linalg.det(m[:3, :3])) > 1e-9 * np.prod(np.linalg.norm(m[:3, :3], axis=0))

    def insert(self, image: ArrayLike, image_to_reference: ArrayLike) -> bool:
        """Inserts one frame (live use; the work releases the GIL). A frame whose transform is
        non-finite, not affine or singular is skipped and counted in ``frames_skipped``;
        returns whether the frame went in. Wrong image shapes or types raise."""
        image = np.ascontiguousarray(image)
        self._ensure(image)
        m = np.asarray(image_to_reference, dtype=np.float64)
        if m.shape != (4, 4):
            raise ValueError(f"image_to_reference must have shape (4, 4), got {m.shape}")
        if not self._usable(m):
            self.frames_skipped += 1
            return False
        return self._core.insert_many(image[None], np.ascontiguousarray(m[None]), np.ones(1, bool)) == 1

    def insert_many(
        self,
        images: ArrayLike,
        image_to_reference: ArrayLike,
        valid: ArrayLike | None = None,
        progress: Callable[[int], object] | None = None,
    ) -> int:
        """Inserts a batch of frames in order. ``valid`` (N,) excludes frames (e.g. an invalid
        transform chain); frames with unusable transforms are skipped too. Sizes the grid from
        the batch if it is not set. ``progress``: a callable taking the number of frames done,
        called between chunks. Returns the number of frames inserted."""
        images = np.ascontiguousarray(images)
        if images.ndim not in (3, 4):
            raise ValueError(f"images must have shape (N, H, W) or (N, H, W, C), got {images.shape}")
        mats, _ = as_poses(image_to_reference, "image_to_reference", finite=False)
        n = len(images)
        if len(mats) != n:
            raise ValueError(f"got {n} images but {len(mats)} transforms")
        ok = np.ones(n, bool) if valid is None else np.asarray(valid, dtype=bool)
        if ok.shape != (n,):
            raise ValueError(f"valid must have shape ({n},), got {ok.shape}")
        usable = np.array([self._usable(m) for m in mats], dtype=bool) if n else np.zeros(0, bool)
        self.frames_skipped += int(np.sum(ok & ~usable))
        ok &= usable
        if n == 0:
            return 0
        if self._core is None and self.origin is None:
            if not ok.any():
                raise ValueError("no frame with a valid transform to size the volume from")
            self.fit_grid(mats, (images.shape[2], images.shape[1]), ok)
        self._ensure(images[0])
        mats = np.ascontiguousarray(np.where(ok[:, None, None], mats, np.eye(4)))
        done = inserted = 0
        chunk = 8 if progress is not None else n
        while done < n:
            stop = min(n, done + chunk)
            inserted += self._core.insert_many(images[done:stop], mats[done:stop], np.ascontiguousarray(ok[done:stop]))
            done = stop
            if progress is not None:
                progress(done)
        return inserted

    # -- results -----------------------------------------------------------------------------
    @property
    def frames_inserted(self) -> int:
        """Frames inserted so far."""
        return 0 if self._core is None else self._core.frames_inserted

    @property
    def saturated_voxels(self) -> int:
        """Voxels whose PLUS accumulation buffer saturated (plus_compatible only)."""
        return 0 if self._core is None else self._core.overflow

    def _volume(self, data, acc) -> Volume:
        return Volume(data, self.origin, self.spacing, np.eye(3), accumulation=acc)

    def volume(self, accumulation: bool = True) -> Volume:
        """A snapshot of the volume (values and, unless ``accumulation`` is False, the
        accumulation: a copy as large again, for a live view or a volume written without it);
        inserting may go on."""
        if self._core is None:
            raise ValueError("no frame has been inserted yet")
        if not accumulation:
            return self._volume(self._core.values(), None)
        data, acc = self._core.snapshot()
        return self._volume(data, acc)

    def fill_holes(
        self,
        methods: Iterable[HoleFilling | dict] = (HoleFilling("stick"),),
        progress: Callable[[int, int], object] | None = None,
    ) -> Volume:
        """The volume with its holes (voxels no pixel reached) filled by the first method of
        ``methods`` that succeeds for each (PLUS's order of HoleFillingElements); reads only
        the unfilled volume. ``info["holes_left"]`` on the result counts the holes still empty.
        ``progress(done, total)`` follows the z planes filled (an interrupt stops it)."""
        if self._core is None:
            raise ValueError("no frame has been inserted yet")
        methods = [m if isinstance(m, HoleFilling) else HoleFilling(**m) for m in methods]
        if not methods:
            raise ValueError("give at least one hole-filling method")
        from .._progress import engine_step

        with engine_step(progress, "filling holes", "plane"):
            data, left = self._core.fill_holes([m.as_tuple() for m in methods])
        acc = self._core.accumulation()
        vol = self._volume(data, acc)
        vol.info["holes_left"] = int(left)
        return vol
