"""Paired-point rigid registration: weighted Horn / Umeyama closed form (in Rust, echovox._core)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import _core
from .._checks import as_float_array, as_weights
from .._repr import summarised
from .._checks import ArrayLike
from ..verdict import FAILED, WEAK, Verdict, grade, judge

#: the verdict's thresholds: the FRE relative to the targets' RMS spread about their centroid
#: above which a paired-point registration is weak, and above which it failed (points paired
#: wrongly, or not of one rigid body); the smallest spread across, relative to the largest,
#: below which the points are (nearly) collinear and the rotation about their line is not fixed
WEAK_FRE_RATIO, FAILED_FRE_RATIO = 0.05, 0.2
MIN_FLATNESS = 0.01

__all__ = ["rigid_register", "RigidRegistration"]


@summarised
@dataclass(frozen=True)
class RigidRegistration:
    """The result of :func:`rigid_register`.

    ``transform`` is the 4x4 SourceToTarget matrix (``target ~ transform @ source``; its
    upper-left 3x3 is ``scale * R`` with ``R`` a proper rotation), ``scale`` the uniform scale
    (1.0 unless asked for), ``fre`` the fiducial registration error (the weighted RMS distance
    between transformed source points and their targets, mm) and ``residuals`` each point's
    distance (N,)."""

    transform: np.ndarray
    scale: float
    fre: float
    residuals: np.ndarray
    #: ok / weak / failed with its reasons (FRE against the points' spread, collinear points)
    verdict: Verdict | None = None


def rigid_register(
    source: ArrayLike, target: ArrayLike, weights: ArrayLike | None = None, scale: bool = False
) -> RigidRegistration:
    """The rigid transform (rotation and translation, and a uniform scale when ``scale``) that
    best maps the (N, 3) ``source`` points onto their paired ``target`` points in the weighted
    least-squares sense (Horn / Umeyama closed form). Always a rotation, never a reflection,
    even when the points are coplanar or the best fit would mirror them.

    ``weights`` (N,) are non-negative; a point of weight 0 is ignored. At least three points of
    positive weight, not collinear, are needed in both sets; otherwise ValueError."""
    src = as_float_array(source, "source", ndim=2)
    dst = as_float_array(target, "target", ndim=2)
    if src.shape[1:] != (3,) or dst.shape[1:] != (3,):
        raise ValueError(f"source and target must have shape (N, 3), got {src.shape} and {dst.shape}")
    if src.shape != dst.shape:
        raise ValueError(f"source and target must pair up point by point, got {src.shape} and {dst.shape}")
    w = as_weights(weights, len(src))
    if not isinstance(scale, (bool, np.bool_)):
        raise TypeError(f"scale must be True or False, got {scale!r}")
    m, s, fre, residuals = _core.rigid_register(src, dst, w, bool(scale))
    return RigidRegistration(
        transform=m,
        scale=float(s),
        fre=float(fre),
        residuals=residuals,
        verdict=_verdict(dst if w is None else dst[np.asarray(w) > 0], float(fre)),
    )


def _verdict(target: np.ndarray, fre: float) -> Verdict:
    spread_axes = np.linalg.svd(target - target.mean(axis=0), compute_uv=False) / np.sqrt(max(len(target), 1))
    spread = float(np.sqrt(np.sum(spread_axes**2)))
    ratio = fre / spread if spread > 0 else np.inf
    flat = float(spread_axes[1] / spread_axes[0]) if spread_axes[0] > 0 else 0.0
    checks = []
    if flat < MIN_FLATNESS:
        checks.append(
            (
                FAILED,
                f"the points lie (nearly) on a line (spread across {flat:.3g} of along): the rotation about it is not "
                f"fixed",
            )
        )
    share = f"the FRE {fre:.3g} mm is {ratio:.2f} of the points' spread {spread:.3g} mm"
    checks += grade(
        ratio,
        FAILED_FRE_RATIO,
        WEAK_FRE_RATIO,
        f"{share} (more than {FAILED_FRE_RATIO:g}): the points are paired wrongly or do not belong to one rigid body",
        f"{share} (more than {WEAK_FRE_RATIO:g})",
        high_is_bad=True,
    )
    advice = {
        FAILED: "check the pairing of the points and that they are spread over the body in three dimensions",
        WEAK: "check the points with the largest residuals",
    }
    return judge(checks, advice, {"fre_mm": fre, "spread_mm": spread, "fre_ratio": ratio, "flatness": flat})
