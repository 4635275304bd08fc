"""Smoothing tracked poses: Savitzky-Golay on the translation, never across a gap (a lost
frame or a jump in time), offline or live."""

from __future__ import annotations

import numpy as np

from .._checks import as_float_array, as_poses
from ..filter import SavgolStream, savgol
from .._checks import ArrayLike

__all__ = ["smooth_translations", "PoseSmoother"]


def _segments(times: np.ndarray, valid: np.ndarray, max_gap: float) -> list[tuple[int, int]]:
    """Runs [a, b) of valid frames with no step in time over ``max_gap``."""
    out, a = [], None
    for i in range(len(times)):
        if not valid[i]:
            if a is not None:
                out.append((a, i))
            a = None
            continue
        if a is None:
            a = i
        elif times[i] - times[i - 1] > max_gap:
            out.append((a, i))
            a = i
    if a is not None:
        out.append((a, len(times)))
    return out


def smooth_translations(
    times: ArrayLike,
    poses: ArrayLike,
    valid: ArrayLike | None = None,
    window: int = 9,
    polyorder: int = 2,
    max_gap: float = 0.1,
) -> np.ndarray:
    """The poses (N, 4, 4) with their translation Savitzky-Golay filtered (:func:`echovox.savgol`)
    over each run of valid frames separated by at most ``max_gap`` s; a run shorter than the
    window is filtered with the largest odd window it holds (order lowered to fit), and the
    rotations are left as they are. Invalid frames come back unchanged."""
    t = as_float_array(times, "times", ndim=1)
    p, _ = as_poses(poses, "poses", finite=False)
    if len(p) != len(t):
        raise ValueError(f"poses must hold one pose per time ({len(t)}), got {len(p)}")
    v = np.isfinite(p).all(axis=(1, 2)) if valid is None else np.asarray(valid, bool) & np.isfinite(p).all(axis=(1, 2))
    out = p.copy()
    for a, b in _segments(t, v, float(max_gap)):
        n = b - a
        w = min(int(window), n if n % 2 else n - 1)
        if w < 3:
            continue
        out[a:b, :3, 3] = savgol(p[a:b, :3, 3], w, min(int(polyorder), w - 1), axis=0)
    return out


class PoseSmoother:
    """Live smoothing of tracked translations (:class:`echovox.SavgolStream`), restarted across a
    lost frame or a step in time over ``max_gap`` s, so that no fit spans a gap."""

    def __init__(self, window: int = 9, polyorder: int = 2, max_gap: float = 0.1):
        self._stream = SavgolStream(window, polyorder, dim=3)
        self.max_gap = float(max_gap)
        self._last = None

    def push(self, timestamp: float, pose: ArrayLike, valid: bool = True) -> np.ndarray:
        """The smoothed pose at ``timestamp`` (an invalid or non-finite pose restarts the filter and
        comes back as given)."""
        m = np.array(pose, float)
        if not valid or not np.isfinite(m).all():
            self._stream.reset()
            self._last = None
            return m
        if self._last is not None and timestamp - self._last > self.max_gap:
            self._stream.reset()
        self._last = float(timestamp)
        m[:3, 3] = self._stream.push(m[:3, 3])
        return m
