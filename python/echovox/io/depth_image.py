"""Depth images as RGB-D sensors and OpenCV write them: 16-bit greyscale PNG, one unsigned
integer per pixel in the sensor's depth unit (RealSense D400: 1 mm by default; L515: 0.25 mm),
0 where the sensor measured nothing."""

from __future__ import annotations

import numpy as np

from .._checks import ArrayLike, PathLike
from .errors import FormatError
from .png import read_png, write_png

__all__ = ["read_depth_png", "write_depth_png"]


def _scale(depth_scale) -> float:
    try:
        s = float(depth_scale)
    except (TypeError, ValueError):
        raise TypeError(f"depth_scale must be a number (mm per unit), got {depth_scale!r}") from None
    if not (s > 0 and np.isfinite(s)):
        raise ValueError(f"depth_scale must be finite and > 0 mm per unit, got {depth_scale!r}")
    return s


def read_depth_png(path: PathLike, depth_scale: float = 1.0) -> np.ndarray:
    """(H, W) float32 z-depth in mm of a 16-bit depth PNG, ``depth_scale`` mm per unit; NaN where
    the file holds 0 (no measurement)."""
    s = _scale(depth_scale)
    image = read_png(path)
    if image.dtype != np.uint16 or image.ndim != 2:
        raise FormatError(
            path, "IHDR", f"a depth image is 16-bit greyscale; this one is {image.dtype} with shape {image.shape}"
        )
    depth = image.astype(np.float32) * np.float32(s)
    depth[image == 0] = np.nan
    return depth


def write_depth_png(path: PathLike, depth: ArrayLike, depth_scale: float = 1.0) -> None:
    """Writes an (H, W) z-depth map in mm as a 16-bit depth PNG of ``depth_scale`` mm per unit
    (rounded to the nearest unit); NaN, zero and negative depths are written as 0 (none), and
    depths beyond the format's 65,535 units raise ValueError."""
    s = _scale(depth_scale)
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"depth must be an (H, W) map, got shape {d.shape}")
    units = np.where(np.isfinite(d) & (d > 0), np.rint(np.where(np.isfinite(d), d, 0.0) / s), 0.0)
    if units.max(initial=0) > 65535:
        raise ValueError(f"depth reaches {np.nanmax(d):.1f} mm, beyond 65,535 units of {s} mm")
    write_png(path, units.astype(np.uint16))
