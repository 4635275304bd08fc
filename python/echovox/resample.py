"""Resampling of pose streams (the work runs in Rust, echovox._core)."""

from __future__ import annotations

import numpy as np

from . import _core
from ._checks import as_float_array, as_poses, as_positive
from ._checks import ArrayLike
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # names used in annotations only
    from .io.tracked_sequence import TrackedSequence

__all__ = ["resample_poses", "nearest_indices", "resample_sequence_transform"]


def _times(value, name: str) -> np.ndarray:
    return as_float_array(value, name, ndim=1, finite=False)


def resample_poses(times: ArrayLike, poses: ArrayLike, query_times: ArrayLike, max_gap: float = 0.5):
    """Poses of a stream at other times: SLERP (shortest arc) for rotation, linear for
    translation.

    Parameters
    ----------
    times : (N,) strictly increasing seconds.
    poses : (N, 4, 4) rigid transforms sampled at ``times``.
    query_times : (M,) seconds, in any order.
    max_gap : a query whose two neighbouring samples are more than ``max_gap`` seconds apart is
        marked invalid.

    Returns
    -------
    (poses_at_query (M, 4, 4), valid (M,) bool). A query equal to a sample time returns that
    sample bit for bit. A query outside ``[times[0], times[-1]]`` returns the nearest end pose
    and is invalid; a query inside a gap returns the interpolated pose and is invalid.
    Interpolated rotations are exactly orthonormal.

    Raises ValueError for non-increasing or non-finite times, non-finite query times, a
    non-rigid pose (naming its index), or ``max_gap <= 0``.
    """
    t = _times(times, "times")
    p, _ = as_poses(poses, "poses", finite=False)
    q = _times(query_times, "query_times")
    if len(p) != len(t):
        raise ValueError(f"poses must have shape ({len(t)}, 4, 4) to match times, got {p.shape}")
    return _core.resample_poses(t, p, q, as_positive(max_gap, "max_gap"))


def nearest_indices(times: ArrayLike, query_times: ArrayLike):
    """For each query time, the index of the nearest sample of ``times`` (strictly increasing;
    ties go to the earlier sample) and the signed difference ``times[index] - query``.
    Returns ``(indices (M,) int64, dt (M,) float64)``."""
    return _core.nearest_indices(_times(times, "times"), _times(query_times, "query_times"))


def resample_sequence_transform(sequence: TrackedSequence, name: str, query_times: ArrayLike, max_gap: float = 0.5):
    """Resamples the transform ``name`` of a TrackedSequence onto ``query_times`` (e.g. a 200 Hz
    tracker stream onto 60 Hz video timestamps). Frames whose transform is invalid, or whose
    timestamp is missing, are left out of the interpolation, so a query next to them is
    interpolated across them only if the remaining neighbours are within ``max_gap``.
    Returns ``(poses (M, 4, 4), valid (M,))``."""
    if name not in sequence.transforms:
        raise KeyError(f"{name} is not in the sequence (it has: {', '.join(sequence.transforms) or 'none'})")
    keep = sequence.transform_valid[name] & np.isfinite(sequence.timestamps)
    if not np.any(keep):
        raise ValueError(f"{name} has no valid frame with a timestamp")
    return resample_poses(sequence.timestamps[keep], sequence.transforms[name][keep], query_times, max_gap)
