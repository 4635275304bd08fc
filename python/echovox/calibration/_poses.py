"""Tracked poses as the calibrations take them."""

from __future__ import annotations

import numpy as np

from .. import transforms as tf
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
    error = tf.rigidity_error(m)
    if np.any(error > TRACKER_RIGIDITY) or not np.allclose(m[:, 3], [0, 0, 0, 1]):
        bad = np.flatnonzero((error > TRACKER_RIGIDITY) | ~np.all(np.isclose(m[:, 3], [0, 0, 0, 1]), axis=1))
        raise ValueError(f"{name} must be rigid transforms; poses {bad[:10].tolist()} are not")
    u, _, vt = np.linalg.svd(m[:, :3, :3])
    d = np.linalg.det(u @ vt)
    out = m.copy()
    flip = np.ones((len(m), 3))
    flip[:, 2] = d  # a proper rotation, never a reflection
    out[:, :3, :3] = (u * flip[:, None, :]) @ vt
    return out
