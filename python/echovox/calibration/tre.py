"""The registration error a point-based registration should be expected to leave, from the
fiducial localisation error (Fitzpatrick, West and Maurer 1998, IEEE TMI 17(5))."""

from __future__ import annotations

import numpy as np

from .._checks import ArrayLike, as_float_array

__all__ = ["expected_fre", "expected_tre"]


def _fiducials(fiducials: ArrayLike) -> np.ndarray:
    f = as_float_array(fiducials, "fiducials", ndim=2)
    if f.shape[1] != 3 or len(f) < 3:
        raise ValueError(f"fiducials must be 3 or more points, shape (N, 3), got {f.shape}")
    return f


def _fle(fle_rms: float) -> float:
    if not (np.isfinite(fle_rms) and fle_rms >= 0):
        raise ValueError(f"fle_rms must be a distance >= 0 (mm), got {fle_rms}")
    return float(fle_rms)


def expected_tre(fiducials: ArrayLike, fle_rms: float, targets: ArrayLike) -> np.ndarray:
    """The expected RMS target registration error (mm) at each of ``targets`` ((M, 3) or (3,))
    of a rigid registration on ``fiducials`` (N, 3) localised with RMS error ``fle_rms`` (mm):
    TRE^2 = FLE^2 / N (1 + 1/3 sum_k d_k^2 / f_k^2), with d_k the target's distance from the
    fiducials' k-th principal axis and f_k the RMS distance of the fiducials from it. Same
    units and frame as the fiducials. ValueError for collinear fiducials (no registration)."""
    f, fle = _fiducials(fiducials), _fle(fle_rms)
    t = as_float_array(targets, "targets", ndim=(1, 2))
    single = t.ndim == 1
    t = np.atleast_2d(t)
    if t.shape[1] != 3:
        raise ValueError(f"targets must have shape (M, 3) or (3,), got {t.shape}")
    centre = f.mean(axis=0)
    p, r = f - centre, t - centre
    _, _, axes = np.linalg.svd(p, full_matrices=False)  # rows: principal axes
    if len(axes) < 3:
        raise ValueError("fiducials must be 3 or more points")
    # squared distance from axis k = |x|^2 - (x . e_k)^2
    f2 = ((p**2).sum(axis=1)[:, None] - (p @ axes.T) ** 2).mean(axis=0)
    if np.any(f2 <= 1e-12 * max(f2.max(), 1e-300)):
        raise ValueError("the fiducials are collinear: they fix no rotation about their line")
    d2 = (r**2).sum(axis=1)[:, None] - (r @ axes.T) ** 2
    tre = np.sqrt(fle**2 / len(f) * (1 + (d2 / f2).sum(axis=1) / 3))
    return tre[0] if single else tre


def expected_fre(n_fiducials: int, fle_rms: float) -> float:
    """The expected RMS fiducial registration error (mm) of a rigid registration on
    ``n_fiducials`` points localised with RMS error ``fle_rms``: FRE^2 = (1 - 2/N) FLE^2."""
    n = int(n_fiducials)
    if n < 3:
        raise ValueError(f"a rigid registration needs 3 or more fiducials, got {n}")
    return float(np.sqrt((1 - 2 / n) * _fle(fle_rms) ** 2))
