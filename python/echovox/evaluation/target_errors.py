"""Target registration errors: measured target positions (e.g. fiducials triangulated in stereo
pairs and mapped through a registration) against their reference positions."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._checks import ArrayLike, as_float_array
from .._repr import summarised

__all__ = ["target_errors", "TargetErrors"]


@summarised
@dataclass(frozen=True)
class TargetErrors:
    """Per target: ``errors`` (N, 3) measured - reference and ``distances`` (N,) their norms
    (NaN for a target not measured). Over the measured targets: ``mean``, ``rms``, ``std``,
    ``median`` and ``max`` of the distances, and per axis (x, y, z) the ``axis_mean``,
    ``axis_std`` and ``axis_rms`` of the signed errors; ``count`` targets measured."""

    mean: float
    rms: float
    std: float
    median: float
    max: float
    count: int
    axis_mean: np.ndarray
    axis_std: np.ndarray
    axis_rms: np.ndarray
    errors: np.ndarray = field(repr=False)
    distances: np.ndarray = field(repr=False)


def target_errors(measured: ArrayLike, reference: ArrayLike) -> TargetErrors:
    """The errors of the (N, 3) ``measured`` target positions against the (N, 3) ``reference``
    ones (same frame and unit, row by row); rows of ``measured`` holding NaN are targets not
    found and are left out of the statistics (NaN when none is left)."""
    m = as_float_array(measured, "measured", ndim=2, finite=False)
    r = as_float_array(reference, "reference", ndim=2)
    if m.shape != r.shape or m.shape[1:] != (3,):
        raise ValueError(f"measured and reference must both be (N, 3) and pair up, got {m.shape} and {r.shape}")
    if np.isinf(m).any():
        raise ValueError("measured holds an infinite value (use NaN for a target not found)")
    errors = m - r
    distances = np.linalg.norm(errors, axis=1)
    ok = np.isfinite(distances)
    e, d = errors[ok], distances[ok]
    if len(d) == 0:
        nan3 = np.full(3, np.nan)
        return TargetErrors(
            np.nan, np.nan, np.nan, np.nan, np.nan, 0, nan3, nan3.copy(), nan3.copy(), errors, distances
        )
    return TargetErrors(
        mean=float(d.mean()),
        rms=float(np.sqrt(np.mean(d**2))),
        std=float(d.std(ddof=1)) if len(d) > 1 else 0.0,
        median=float(np.median(d)),
        max=float(d.max()),
        count=int(len(d)),
        axis_mean=e.mean(axis=0),
        axis_std=e.std(axis=0, ddof=1) if len(d) > 1 else np.zeros(3),
        axis_rms=np.sqrt(np.mean(e**2, axis=0)),
        errors=errors,
        distances=distances,
    )
