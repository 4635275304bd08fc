"""Resampling of pose streams (the work runs in Rust, echovox._core)."""

from __future__ import annotations

import numpy as np

from . import _core
from ._checks import as_float_array, as_poses, as_positive
from ._checks import ArrayLike
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # names used in annotations only
    from .io.tracked_sequence import TrackedSequence

__all__ = ["resample_poses", "nearest_indices", "resample_sequence_transform", "Trajectory"]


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


class Trajectory:
    """A pose stream that grows as samples arrive (a live tracker's), for resampling at any
    time at once: ``times`` (N,) strictly increasing seconds and ``poses`` (N, 4, 4) rigid (both
    may be empty), checked once; :meth:`append` adds a sample (a time not after the last one,
    or a pose that is not rigid, is refused and nothing changes); :meth:`at` resamples (SLERP
    for rotation, linear for translation) with a binary search and one interpolation per query,
    whatever the length, giving the same bits as :func:`resample_poses` over the samples so far
    with the same ``max_gap``."""

    def __init__(self, times: ArrayLike = (), poses: ArrayLike | None = None, max_gap: float = 0.5):
        t = _times(times, "times")
        p = np.zeros((0, 4, 4)) if poses is None and len(t) == 0 else as_poses(poses, "poses", finite=False)[0]
        if len(p) != len(t):
            raise ValueError(f"poses must have shape ({len(t)}, 4, 4) to match times, got {p.shape}")
        self.max_gap = as_positive(max_gap, "max_gap")
        self._core = _core.Trajectory(t, np.ascontiguousarray(p))

    def __len__(self) -> int:
        return len(self._core)

    def __repr__(self) -> str:
        last = self._core.last_time
        at = "" if last is None else f", last at {last:.6g} s"
        return f"Trajectory({len(self)} samples{at}, max_gap={self.max_gap:g})"

    @property
    def last_time(self) -> float | None:
        """The last sample's time (s), or None before the first."""
        return self._core.last_time

    def append(self, time: float, pose: ArrayLike) -> None:
        """Adds the sample ``pose`` (4x4, rigid) at ``time`` (s, after the last sample's)."""
        try:
            self._core.append(time, pose)
        except TypeError:
            m, single = as_poses(pose, "pose")
            if not single:
                raise ValueError(f"pose must be one 4x4 matrix, got shape {m.shape}") from None
            self._core.append(float(time), np.ascontiguousarray(m[0]))

    def at(self, query_times: ArrayLike | float) -> tuple[np.ndarray, np.ndarray | bool]:
        """(poses (M, 4, 4), valid (M,)) at the (M,) ``query_times`` (s, any order), or (4x4,
        bool) for one time: as :func:`resample_poses` says of ends and gaps."""
        if isinstance(query_times, (float, int)) and not isinstance(query_times, bool):
            poses, valid = self._core.at(np.array([query_times], dtype=np.float64), self.max_gap)
            return poses[0], bool(valid[0])
        try:
            return self._core.at(query_times, self.max_gap)
        except TypeError:
            return self._core.at(_times(query_times, "query_times"), self.max_gap)
