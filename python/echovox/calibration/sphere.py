"""A sphere fitted to points: free, or with its radius fixed (a calibration ball of known size)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .._checks import ArrayLike, as_float_array
from .._repr import summarised

__all__ = ["SphereFit", "fit_sphere"]


@summarised
@dataclass(frozen=True)
class SphereFit:
    """A fitted sphere: ``centre`` (3,) and ``radius`` in the points' units (mm), ``rms`` the
    root mean square of the points' distances from the surface, ``residuals`` (N,) those signed
    distances (positive outside)."""

    centre: np.ndarray
    radius: float
    rms: float
    residuals: np.ndarray


def _algebraic_centre(p: np.ndarray) -> tuple[np.ndarray, float]:
    """The linear least-squares sphere |p|^2 = 2 c.p + (r^2 - |c|^2), the start of the fit."""
    a = np.hstack([2 * p, np.ones((len(p), 1))])
    sol, *_ = np.linalg.lstsq(a, (p**2).sum(axis=1), rcond=None)
    c = sol[:3]
    return c, float(np.sqrt(max(sol[3] + c @ c, 0.0)))


def fit_sphere(points: ArrayLike, radius: float | None = None) -> SphereFit:
    """The sphere nearest ``points`` (N, 3) in the geometric sense (the sum of squared distances
    from its surface is least), its radius free or fixed at ``radius``. Starts from the
    algebraic fit and refines by Levenberg-Marquardt. ValueError when the points cannot fix a
    sphere (fewer than 4, or 3 with a fixed radius, or all in one plane for a free fit)."""
    p = as_float_array(points, "points", ndim=2)
    if p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    need = 3 if radius is not None else 4
    if len(p) < need:
        raise ValueError(
            f"a sphere {'of fixed radius ' if radius is not None else ''}needs at least {need} points, got {len(p)}"
        )
    if radius is not None and not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a positive number (mm), got {radius}")
    spread = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    if radius is None and spread[2] <= 1e-9 * max(spread[0], 1e-300):
        raise ValueError("the points lie in one plane: their sphere is not determined (fix its radius)")
    c0, r0 = _algebraic_centre(p)
    if radius is None:
        fit = least_squares(
            lambda x: np.linalg.norm(p - x[:3], axis=1) - x[3], np.append(c0, r0), method="lm", xtol=1e-12, ftol=1e-12
        )
        centre, r = fit.x[:3], float(fit.x[3])
    else:
        fit = least_squares(lambda x: np.linalg.norm(p - x, axis=1) - radius, c0, method="lm", xtol=1e-12, ftol=1e-12)
        centre, r = fit.x, float(radius)
    residuals = np.linalg.norm(p - centre, axis=1) - r
    return SphereFit(centre.copy(), abs(r), float(np.sqrt(np.mean(residuals**2))), residuals)
