"""The reconstruction grid that holds a sweep's frames, sized as PLUS sizes it."""

from __future__ import annotations

import math

import numpy as np

from .._checks import as_poses
from .._checks import ArrayLike

__all__ = ["grid_from_frames"]


def _clip_corners(frame_size, clip, plus_compatible):
    w, h = frame_size
    x0, x1, y0, y1 = 0.0, w - 1.0, 0.0, h - 1.0
    if clip is not None:
        cx, cy, sx, sy = clip
        if plus_compatible:  # PLUS: min(last pixel, origin + size), the upper bound inclusive
            x0, x1, y0, y1 = max(x0, cx), min(x1, cx + sx), max(y0, cy), min(y1, cy + sy)
        else:
            x0, x1 = max(x0, math.ceil(cx)), min(x1, math.ceil(cx + sx) - 1)
            y0, y1 = max(y0, math.ceil(cy)), min(y1, math.ceil(cy + sy) - 1)
    return np.array([[x0, y0, 0, 1], [x0, y1, 0, 1], [x1, y0, 0, 1], [x1, y1, 0, 1]], dtype=float).T


def grid_from_frames(
    image_to_reference: ArrayLike,
    frame_size: tuple[int, int],
    spacing: ArrayLike,
    clip_rectangle: ArrayLike | None = None,
    valid: ArrayLike | None = None,
    plus_compatible: bool = False,
    pixel_spacing: ArrayLike = (1.0, 1.0),
):
    """(origin, dimensions) of the grid that holds every valid frame, as PLUS sizes it: the
    origin is the minimum corner of the (clipped) frame corners in Reference, the extent
    round((max - min) / spacing) (PLUS) or ceil (the default path, so that no pixel falls off)."""
    mats, _ = as_poses(image_to_reference, "image_to_reference", finite=False)
    spacing = np.asarray(spacing, dtype=float)
    keep = np.all(np.isfinite(mats), axis=(1, 2))
    if valid is not None:
        keep &= np.asarray(valid, dtype=bool)
    if not keep.any():
        raise ValueError("no valid frame to size the volume from")
    corners = _clip_corners(frame_size, clip_rectangle, plus_compatible)
    corners[0] *= pixel_spacing[0]
    corners[1] *= pixel_spacing[1]
    pts = np.einsum("nij,jk->nik", mats[keep], corners)[:, :3, :]
    lo, hi = pts.min(axis=(0, 2)), pts.max(axis=(0, 2))
    ext = (hi - lo) / spacing
    ext = np.round(ext) if plus_compatible else np.ceil(ext - 1e-9)
    return lo, (ext.astype(np.int64) + 1)
