"""Volume reconstruction from tracked 2D frames: the reconstructor (live ``insert`` and batch
``insert_many``), its grid, its options (fan, hole filling) and reconstruction exactly as a PLUS
configuration says (:func:`reconstruct`). The compounding runs in Rust (echovox._core)."""

from .from_config import reconstruct
from .grid import grid_from_frames
from .options import HOLE_FILLING_KINDS, Fan, HoleFilling
from .reconstructor import DEFAULT_MAX_BYTES, VolumeReconstructor

__all__ = [
    "VolumeReconstructor",
    "Fan",
    "HoleFilling",
    "HOLE_FILLING_KINDS",
    "grid_from_frames",
    "reconstruct",
    "DEFAULT_MAX_BYTES",
]
