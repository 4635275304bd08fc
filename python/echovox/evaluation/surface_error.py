"""The visible-surface error of a measured depth map against one rendered from tracked models
(the VBSE of the RGB-D spine studies): the median absolute depth difference over the pixels
valid in both."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._checks import ArrayLike
from .._repr import summarised

__all__ = ["surface_error", "SurfaceError"]

PERCENTILES = (50.0, 75.0, 90.0, 95.0, 99.0)


@summarised
@dataclass(frozen=True)
class SurfaceError:
    """``vbse`` the median absolute difference (mm) over the pixels valid in both maps, ``mean``
    and ``rmse`` of the absolute differences there, ``percentiles`` {p: value} of them, ``bias``
    the median signed difference (measured - rendered), the counts of valid pixels in the
    measured map, the rendered map and both, and ``signed`` (H, W) float32 measured - rendered
    (NaN where either is missing)."""

    vbse: float
    mean: float
    rmse: float
    bias: float
    percentiles: dict = field(repr=False)
    valid_measured: int
    valid_rendered: int
    valid_both: int
    signed: np.ndarray = field(repr=False)


def _valid(d: np.ndarray) -> np.ndarray:
    return np.isfinite(d) & (d > 0)


def surface_error(measured: ArrayLike, rendered: ArrayLike, mask: ArrayLike | None = None, percentiles: tuple = PERCENTILES) -> SurfaceError:
    """The visible-surface error of the ``measured`` depth map (H, W) against the ``rendered``
    one (same shape and units, e.g. :func:`echovox.evaluation.render_depth` of the tracked
    models): NaN, infinite, zero or negative depths are missing (RGB-D sensors write 0); only
    pixels where ``mask`` (H, W bool) is True count when it is given. Statistics are NaN when no
    pixel is valid in both."""
    a, b = (np.asarray(x) for x in (measured, rendered))
    for name, x in (("measured", a), ("rendered", b)):
        if x.ndim != 2 or x.dtype.kind not in "fiu":
            raise TypeError(f"{name} must be an (H, W) depth map of numbers, got {x.dtype} {x.shape}")
    if a.shape != b.shape:
        raise ValueError(f"measured and rendered must have one shape, got {a.shape} and {b.shape}")
    a, b = a.astype(np.float64), b.astype(np.float64)
    va, vb = _valid(a), _valid(b)
    both = va & vb
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != a.shape or m.dtype != bool:
            raise ValueError(f"mask must be a boolean array of shape {a.shape}, got {m.dtype} {m.shape}")
        va, vb, both = va & m, vb & m, both & m
    try:
        ps = tuple(float(p) for p in percentiles)
    except (TypeError, ValueError):
        raise TypeError(f"percentiles must be numbers in [0, 100], got {percentiles!r}") from None
    if not all(0 <= p <= 100 for p in ps):
        raise ValueError(f"percentiles must be in [0, 100], got {percentiles!r}")
    signed = np.full(a.shape, np.nan)
    signed[both] = a[both] - b[both]
    diff = signed[both]
    absd = np.abs(diff)
    if len(diff):
        stats = dict(vbse=float(np.median(absd)), mean=float(absd.mean()), rmse=float(np.sqrt(np.mean(diff**2))), bias=float(np.median(diff)),
                     percentiles={p: float(np.percentile(absd, p)) for p in ps})
    else:
        stats = dict(vbse=np.nan, mean=np.nan, rmse=np.nan, bias=np.nan, percentiles={p: np.nan for p in ps})
    return SurfaceError(**stats, valid_measured=int(va.sum()), valid_rendered=int(vb.sum()), valid_both=int(both.sum()), signed=signed.astype(np.float32))
