"""Paired-point rigid registration: weighted Horn / Umeyama closed form (in Rust, echovox._core)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import _core
from .._checks import as_float_array, as_weights
from .._repr import summarised
from .._checks import ArrayLike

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


def rigid_register(source: ArrayLike, target: ArrayLike, weights: ArrayLike | None = None, scale: bool = False) -> RigidRegistration:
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
    return RigidRegistration(transform=m, scale=float(s), fre=float(fre), residuals=residuals)
