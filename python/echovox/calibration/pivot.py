"""Pivot calibration: the tip of a tracked pointer (in the pointer's marker frame) and the point
it pivots about (in the tracker frame), from the pointer's poses while it pivots."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import ArrayLike, as_float_array
from .._repr import summarised
from ._poses import tracker_poses
from .sphere import fit_sphere

__all__ = ["PivotResult", "pivot"]

#: the smallest singular value, relative to the largest, of a solvable pivot system
_RANK_TOLERANCE = 1e-9


@summarised
@dataclass(frozen=True)
class PivotResult:
    """``tip`` (3,) in the tool frame and ``pivot`` (3,) in the tracker frame (mm); ``rms`` the 3D
    root mean square distance of the tip positions ``ToolToTracker @ tip`` from the pivot over
    the inliers (scikit-surgery's residual is this divided by the square root of 3); those
    distances for every pose (``residuals``, (N,)); ``inliers`` (N,) bool; ``condition`` the
    condition number of the least-squares system (large: too little rotation)."""

    tip: np.ndarray
    pivot: np.ndarray
    rms: float
    residuals: np.ndarray
    inliers: np.ndarray
    condition: float


def _solve(r: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least squares for R_i tip + t_i = pivot over the poses: [R_i  -I] [tip; pivot] = -t_i."""
    n = len(r)
    a = np.concatenate([r, np.broadcast_to(-np.eye(3), (n, 3, 3))], axis=2).reshape(3 * n, 6)
    s = np.linalg.svd(a, compute_uv=False)
    condition = float(s[0] / s[-1]) if len(s) == 6 and s[-1] > 0 else np.inf
    if len(s) < 6 or s[-1] <= _RANK_TOLERANCE * s[0]:
        raise ValueError(f"the pivot system is rank deficient ({n} poses, condition {condition:.3g}): the tool must rotate "
                         "about the pivot in at least two directions (and needs 2 or more poses)")
    x, *_ = np.linalg.lstsq(a, -t.reshape(-1), rcond=None)
    return x[:3], x[3:], condition


def _fit(r, t, method):
    if method == "algebraic":
        return _solve(r, t)
    # "sphere": the tool origins lie on a sphere about the pivot; the tip is where each pose
    # puts the pivot in the tool frame, averaged
    _, _, condition = _solve(r, t)
    centre = fit_sphere(t).centre
    tip = np.einsum("nji,nj->ni", r, centre - t).mean(axis=0)
    return tip, centre, condition


def pivot(tool_to_tracker: ArrayLike, method: str = "algebraic", ransac_threshold: float | None = None, *,
          iterations: int = 200, seed: int = 0) -> PivotResult:
    """The pointer's tip and its pivot from (N, 4, 4) ``ToolToTracker`` poses recorded while the
    tip rests in a divot. ``method``: ``"algebraic"`` (the least squares of all tip equations,
    as scikit-surgery and PLUS compute it) or ``"sphere"`` (a sphere fitted to the tool's
    origins). With ``ransac_threshold`` (mm) the poses whose tip lies farther than that from the
    pivot of the best of ``iterations`` random minimal sets (seeded: the same answer each run)
    are left out and the rest refitted. ValueError when the poses rotate too little to fix the
    tip (rank deficient), or are not rigid."""
    raw = as_float_array(tool_to_tracker, "tool_to_tracker", ndim=3)
    if raw.shape[1:] != (4, 4):
        raise ValueError(f"tool_to_tracker must have shape (N, 4, 4), got {raw.shape}")
    if method not in ("algebraic", "sphere"):
        raise ValueError(f"method must be 'algebraic' or 'sphere', got {method!r}")
    _solve(raw[:, :3, :3], raw[:, :3, 3])  # rank first: too few poses or too little rotation says so
    m = tracker_poses(raw, "tool_to_tracker")
    r, t = m[:, :3, :3], m[:, :3, 3]
    inliers = np.ones(len(m), dtype=bool)
    if ransac_threshold is not None:
        if not (np.isfinite(ransac_threshold) and ransac_threshold > 0):
            raise ValueError(f"ransac_threshold must be a positive distance (mm), got {ransac_threshold}")
        rng = np.random.default_rng(seed)
        best = None
        for _ in range(int(iterations)):
            pick = rng.choice(len(m), size=min(3, len(m)), replace=False)
            try:
                tip, piv, _ = _solve(r[pick], t[pick])
            except ValueError:
                continue
            near = np.linalg.norm(np.einsum("nij,j->ni", r, tip) + t - piv, axis=1) < ransac_threshold
            if best is None or near.sum() > best.sum():
                best = near
        if best is None or best.sum() < 3:
            raise ValueError(f"no pivot holds for 3 or more poses within {ransac_threshold} mm")
        inliers = best
    tip, piv, condition = _fit(r[inliers], t[inliers], method)
    residuals = np.linalg.norm(np.einsum("nij,j->ni", r, tip) + t - piv, axis=1)
    return PivotResult(tip, piv, float(np.sqrt(np.mean(residuals[inliers] ** 2))), residuals, inliers, condition)
