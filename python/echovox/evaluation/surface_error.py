"""The visible-surface error of a measured depth map against one rendered from tracked models
(the VBSE of the RGB-D spine studies): the median absolute depth difference over the pixels
valid in both."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._checks import ArrayLike
from .._repr import summarised
from ._checks import percentile_list

__all__ = ["surface_error", "SurfaceError", "recording_errors", "RecordingErrors"]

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


def surface_error(
    measured: ArrayLike, rendered: ArrayLike, mask: ArrayLike | None = None, percentiles: tuple = PERCENTILES
) -> SurfaceError:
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
    ps = percentile_list(percentiles)
    signed = np.full(a.shape, np.nan)
    signed[both] = a[both] - b[both]
    diff = signed[both]
    absd = np.abs(diff)
    if len(diff):
        stats = dict(
            vbse=float(np.median(absd)),
            mean=float(absd.mean()),
            rmse=float(np.sqrt(np.mean(diff**2))),
            bias=float(np.median(diff)),
            percentiles={p: float(np.percentile(absd, p)) for p in ps},
        )
    else:
        stats = dict(vbse=np.nan, mean=np.nan, rmse=np.nan, bias=np.nan, percentiles={p: np.nan for p in ps})
    return SurfaceError(
        **stats,
        valid_measured=int(va.sum()),
        valid_rendered=int(vb.sum()),
        valid_both=int(both.sum()),
        signed=signed.astype(np.float32),
    )


@summarised
@dataclass(frozen=True)
class RecordingErrors:
    """Per recording (by name): the VBSE of each of its first frames (``frames``) and their
    median (``vbse``); over all recordings, the median of their medians (``median``) and the
    mean (``mean``) and standard deviation (``std``) of them (seed 003's table)."""

    vbse: dict
    median: float
    mean: float
    std: float
    frames: dict = field(repr=False)


def recording_errors(recordings: dict, first: int | None = None, mask: ArrayLike | None = None) -> RecordingErrors:
    """Seed 003's protocol: ``recordings`` maps a name to its (measured, rendered) depth-map
    sequences (two lists or (N, H, W) arrays, frame by frame); the VBSE of each of the
    ``first`` frames of each (all when None) by :func:`surface_error`, each recording's median,
    and the statistics over the recordings. Frames without a pixel valid in both count as
    missing (NaN, left out of the medians)."""
    if not isinstance(recordings, dict) or not recordings:
        raise TypeError("recordings must be a non-empty dict of name -> (measured frames, rendered frames)")
    if first is not None and (isinstance(first, bool) or not isinstance(first, (int, np.integer)) or first < 1):
        raise ValueError(f"first must be a whole number of frames >= 1 (or None), got {first!r}")
    per, frames = {}, {}
    for name, pair in recordings.items():
        try:
            measured, rendered = pair
        except (TypeError, ValueError):
            raise TypeError(f"recordings[{name!r}] must be a (measured frames, rendered frames) pair") from None
        if len(measured) != len(rendered):
            raise ValueError(
                f"recordings[{name!r}] pairs {len(measured)} measured frames with {len(rendered)} rendered ones"
            )
        n = len(measured) if first is None else min(first, len(measured))
        values = np.array([surface_error(measured[i], rendered[i], mask=mask).vbse for i in range(n)])
        frames[name] = values
        per[name] = float(np.nanmedian(values)) if np.isfinite(values).any() else float("nan")
    medians = np.array([v for v in per.values() if np.isfinite(v)])
    if len(medians) == 0:
        return RecordingErrors(per, float("nan"), float("nan"), float("nan"), frames)
    return RecordingErrors(
        per,
        float(np.median(medians)),
        float(medians.mean()),
        float(medians.std(ddof=1)) if len(medians) > 1 else 0.0,
        frames,
    )
