"""Pivot calibration: the tip of a tracked pointer (in the pointer's marker frame) and the point
it pivots about (in the tracker frame), from the pointer's poses while it pivots."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import ArrayLike, as_float_array
from .._repr import summarised
from ._poses import tracker_poses
from .sphere import fit_sphere
from ..verdict import FAILED, WEAK, Verdict, grade, judge

__all__ = ["PivotResult", "pivot"]

#: the smallest singular value, relative to the largest, of a solvable pivot system
_RANK_TOLERANCE = 1e-9
#: the verdict's thresholds: the largest angle between two poses' orientations (deg) below which
#: the tip is not determined (failed) or poorly (weak); the largest distance between two of the
#: tool's origins (mm) below which it hardly moved (failed); the RMS tip residual above which
#: the result is weak, and above which it failed (the tip slipped, or the poses are not of one
#: rigid tool): the larger of a distance (mm) and a fraction of the tip's distance from the
#: marker, since a hand-held pointer's scatter grows with its length (scikit-surgery's 395 mm
#: pointer scatters 3.2 mm RMS on its own recording)
MIN_ROTATION_DEG, GOOD_ROTATION_DEG = 10.0, 20.0
MIN_PATH_MM = 10.0
WEAK_RMS_MM, FAILED_RMS_MM = 1.0, 5.0
WEAK_RMS_FRACTION, FAILED_RMS_FRACTION = 0.01, 0.015


@summarised
@dataclass(frozen=True)
class PivotResult:
    """``tip`` (3,) in the tool frame and ``pivot`` (3,) in the tracker frame (mm); ``rms`` the 3D
    root mean square distance of the tip positions ``ToolToTracker @ tip`` from the pivot over
    the inliers (scikit-surgery's residual is this divided by the square root of 3); those
    distances for every pose (``residuals``, (N,)); ``inliers`` (N,) bool; ``condition`` the
    condition number of the least-squares system (large: too little rotation); ``verdict`` ok /
    weak / failed with its reasons (too little rotation about the tip, a tool that hardly
    moved, a large residual)."""

    tip: np.ndarray
    pivot: np.ndarray
    rms: float
    residuals: np.ndarray
    inliers: np.ndarray
    condition: float
    #: whether the poses determine the tip (see :func:`pivot_verdict`)
    verdict: Verdict | None = None


def _solve(r: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least squares for R_i tip + t_i = pivot over the poses: [R_i  -I] [tip; pivot] = -t_i."""
    n = len(r)
    a = np.concatenate([r, np.broadcast_to(-np.eye(3), (n, 3, 3))], axis=2).reshape(3 * n, 6)
    s = np.linalg.svd(a, compute_uv=False)
    condition = float(s[0] / s[-1]) if len(s) == 6 and s[-1] > 0 else np.inf
    if len(s) < 6 or s[-1] <= _RANK_TOLERANCE * s[0]:
        raise ValueError(
            f"the pivot system is rank deficient ({n} poses, condition {condition:.3g}): the tool must rotate "
            "about the pivot in at least two directions (and needs 2 or more poses)"
        )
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


def pivot(
    tool_to_tracker: ArrayLike,
    method: str = "algebraic",
    ransac_threshold: float | None = None,
    *,
    iterations: int = 200,
    seed: int = 0,
) -> PivotResult:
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
    rms = float(np.sqrt(np.mean(residuals[inliers] ** 2)))
    return PivotResult(
        tip,
        piv,
        rms,
        residuals,
        inliers,
        condition,
        pivot_verdict(r[inliers], t[inliers], rms, float(np.linalg.norm(tip))),
    )


def _largest_angle_deg(r: np.ndarray) -> float:
    """The largest angle between two of the rotations ``r`` (N, 3, 3), over at most 400 of them."""
    pick = r[np.linspace(0, len(r) - 1, min(len(r), 400)).astype(int)]
    cos = (np.einsum("aij,bij->ab", pick, pick) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(cos.min(), -1, 1))))


def _largest_distance(t: np.ndarray) -> float:
    pick = t[np.linspace(0, len(t) - 1, min(len(t), 400)).astype(int)]
    return float(np.sqrt(((pick[:, None] - pick[None]) ** 2).sum(-1).max()))


def pivot_verdict(r: np.ndarray, t: np.ndarray, rms: float, tip_length: float = 0.0) -> Verdict:
    """How far poses (rotations ``r``, origins ``t``) with this residual determine a pivot tip
    ``tip_length`` mm from the marker: failed below :data:`MIN_ROTATION_DEG` of rotation,
    :data:`MIN_PATH_MM` of travel or above the failed residual; weak below
    :data:`GOOD_ROTATION_DEG` or above the weak residual (see the thresholds above)."""
    angle, path = _largest_angle_deg(r), _largest_distance(t)
    weak_rms = max(WEAK_RMS_MM, WEAK_RMS_FRACTION * tip_length)
    failed_rms = max(FAILED_RMS_MM, FAILED_RMS_FRACTION * tip_length)
    checks = grade(
        angle,
        MIN_ROTATION_DEG,
        GOOD_ROTATION_DEG,
        f"the tool rotates {angle:.1f} deg about its tip; at least {MIN_ROTATION_DEG:g} deg (better "
        f"{GOOD_ROTATION_DEG:g}) "
        "in two directions is needed",
        f"the tool rotates {angle:.1f} deg about its tip; {GOOD_ROTATION_DEG:g} deg or more fixes the tip well",
    )
    if path < MIN_PATH_MM:
        checks.append(
            (
                FAILED,
                f"the tool's origin moves {path:.1f} mm in all; a pivoting tool moves tens of mm "
                f"(at least {MIN_PATH_MM:g}): this does not look like a pivot recording",
            )
        )
    scatter = f"the tip positions scatter {rms:.2f} mm RMS about the pivot"
    checks += grade(
        rms,
        failed_rms,
        weak_rms,
        f"{scatter} (more than {failed_rms:.3g} mm): the tip slipped or the poses are not of one rigid tool",
        f"{scatter} (more than {weak_rms:.3g} mm)",
        high_is_bad=True,
    )
    advice = {
        FAILED: "record again, pivoting the tool at least 20 degrees each way in two directions with the tip kept in "
        "the divot",
        WEAK: "check the result, or record again with more rotation and the tip kept still",
    }
    return judge(checks, advice, {"rotation_deg": angle, "path_mm": path, "rms_mm": rms})
