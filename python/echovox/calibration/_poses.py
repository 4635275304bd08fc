"""Tracked poses as the calibrations take them."""

from __future__ import annotations

import numpy as np

from .._checks import ArrayLike, as_float_array

__all__ = ["tracker_poses", "TRACKER_RIGIDITY"]

#: how far from orthonormal a tracker's rotation may be (trackers and their text files keep about
#: single precision: LSQRRecipes' poses are up to 5e-4 off) before it is refused
TRACKER_RIGIDITY = 1e-2


def tracker_poses(value: ArrayLike, name: str) -> np.ndarray:
    """(N, 4, 4) tracked poses with their rotations made exactly orthonormal (the nearest
    rotation); ValueError naming ``name`` for another shape or a matrix that is not rigid."""
    m = as_float_array(value, name, ndim=3)
    if m.shape[1:] != (4, 4):
        raise ValueError(f"{name} must have shape (N, 4, 4), got {m.shape}")
    r = m[:, :3, :3]
    err = np.abs(np.matmul(np.swapaxes(r, 1, 2), r) - np.eye(3)).max(axis=(1, 2))
    bottom = m[:, 3] - np.array([0.0, 0.0, 0.0, 1.0])
    u, _, vt = np.linalg.svd(r)
    d = np.linalg.det(u @ vt)  # the sign of det(R): a reflection is refused
    bad = (
        (err > TRACKER_RIGIDITY)
        | (np.abs(bottom).max(axis=1) > TRACKER_RIGIDITY)
        | (d < 0)
        | ~np.all(np.abs(bottom) <= 1e-8 + 1e-5 * np.array([0.0, 0.0, 0.0, 1.0]), axis=1)
    )
    if bad.any():
        raise ValueError(f"{name} must be rigid transforms; poses {np.flatnonzero(bad)[:10].tolist()} are not")
    out = m.copy()
    u[:, :, 2] *= d[:, None]  # a proper rotation, never a reflection
    out[:, :3, :3] = u @ vt
    return out
