"""Probe calibration on a multi-N-wire phantom, PLUS fCal's method: where each N's diagonal
wire crosses the image follows from its position between the two side wires, which fixes one
point of the phantom per N and frame; ImageToProbe is their linear least squares fit."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._checks import ArrayLike, PathLike, as_float_array
from .._repr import summarised
from ..io.plus_config import PlusConfig, read_plus_config
from ..io.plus_phantom import NWirePhantom
from ..io.tracked_sequence import TrackedSequence
from ..repository import TransformRepository
from .probe import ProbeCalibration, probe_verdict
from .nwire_geometry import intersections
from .wire_segmentation import WireSegmentation, segment_wires

__all__ = ["NWireCalibration", "NWireValidation", "nwire", "nwire_validate"]

MIN_FRAMES = 10  # fCal refuses fewer segmented frames
OUTLIER_SIGMAS = 3.0  # fCal's least-squares outlier rejection
ERROR_FRACTION = 0.95  # fCal's error statistics keep the best 95 % of the errors


@summarised
@dataclass(frozen=True)
class NWireValidation:
    """Errors of an ImageToProbe on N-wire frames, as PLUS fCal reports them.
    ``reprojection_3d`` (N, P) mm, each middle wire's distance between where the calibration
    puts its image point and where the phantom says it is (NaN for frames not segmented);
    ``reprojection_3d_mean`` / ``reprojection_3d_std`` over the best 95 % of them (fCal's
    statistic); ``reprojection_2d`` (N, 3P, 2) px, each segmented wire dot minus where the
    calibrated image plane meets that wire; ``wire_mean_px`` / ``wire_std_px`` (3P, 2) their
    per-wire mean and standard deviation; ``wire_names`` (3P,); ``segmented`` (N,) the frames
    used; ``points_px`` (N, 3P, 2) the dots (NaN where not segmented)."""

    reprojection_3d: np.ndarray
    reprojection_3d_mean: float
    reprojection_3d_std: float
    reprojection_2d: np.ndarray
    wire_mean_px: np.ndarray
    wire_std_px: np.ndarray
    wire_names: tuple
    segmented: np.ndarray
    points_px: np.ndarray


@summarised
@dataclass(frozen=True)
class NWireCalibration(ProbeCalibration):
    """An N-wire probe calibration (see :class:`ProbeCalibration`). Here ``residuals`` (N, P)
    are the middle wires' 3D reprojection errors, mm (NaN for frames not segmented), ``inliers``
    (N, P) the middle-wire points the least squares kept, ``rms`` their root mean square over
    the inliers and ``reprojection_3d_mean`` fCal's calibration error (mean of the best 95 %
    over all segmented points); ``target`` is None. ``errors`` holds the calibration set's
    :class:`NWireValidation` (2D errors per wire); ``segmented`` (N,) the frames whose pattern
    was found and ``points_px`` (N, 3P, 2) the dots (NaN elsewhere)."""

    errors: NWireValidation | None = None
    segmented: np.ndarray | None = None
    points_px: np.ndarray | None = None


def _config(config) -> PlusConfig:
    if isinstance(config, PlusConfig):
        return config
    if isinstance(config, (str, os.PathLike)):
        return read_plus_config(config)
    raise TypeError(
        f"config must be a PLUS configuration path or an echovox.io.PlusConfig, got {type(config).__name__}"
    )


def _phantom(cfg: PlusConfig) -> tuple[NWirePhantom, np.ndarray]:
    if cfg.phantom is None:
        raise ValueError(f"{cfg.path}: the configuration has no PhantomDefinition with N-wire patterns")
    if "PhantomToReference" not in cfg.transforms:
        raise ValueError(
            f"{cfg.path}: the configuration has no PhantomToReference transform (register the phantom first)"
        )
    return cfg.phantom, cfg.transforms["PhantomToReference"]


def _probe_to_phantom(
    sequence: TrackedSequence, cfg: PlusConfig, probe_to_reference: str
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4, 4) ProbeToPhantom per frame and (N,) its validity."""
    repo = TransformRepository()
    for name, m in cfg.transforms.items():
        repo.set(name, m)
    for name, traj in sequence.transforms.items():
        if name not in cfg.transforms:
            repo.set(name, traj, sequence.transform_valid[name])
    probe, ref = probe_to_reference.split("To", 1) if "To" in probe_to_reference else (None, None)
    if not probe or not ref:
        raise ValueError(
            f"probe_to_reference must name a transform like 'ProbeToReference', got {probe_to_reference!r}"
        )
    try:
        mats, valid = repo.get(f"{probe}ToPhantom")
    except KeyError as exc:
        raise ValueError(
            f"cannot resolve {probe}ToPhantom from the sequence and the configuration: {exc.args[0]}"
        ) from None
    n = len(sequence)
    if np.ndim(valid) == 0:
        mats, valid = np.broadcast_to(mats, (n, 4, 4)).copy(), np.full(n, bool(valid))
    return mats, valid


def _points(
    points_px: ArrayLike | None,
    sequence: TrackedSequence,
    phantom: NWirePhantom,
    settings: WireSegmentation,
    use: np.ndarray,
    progress,
) -> np.ndarray:
    n, k = len(sequence), 3 * phantom.patterns
    if points_px is not None:
        pts = as_float_array(points_px, "points_px", finite=False)
        if pts.shape != (n, k, 2):
            raise ValueError(f"points_px must be (frames, 3 x patterns, 2) = ({n}, {k}, 2), got {pts.shape}")
        pts = pts.copy()
        pts[~use] = np.nan
        return pts
    if sequence.tracking_only:
        raise ValueError("the sequence holds no images; give the segmented wire points as points_px")
    pts = np.full((n, k, 2), np.nan)
    frames = np.flatnonzero(use)
    for done, i in enumerate(frames):
        found = segment_wires(sequence.images[i], phantom, settings)
        if found is not None:
            pts[i] = found
        if progress is not None:
            progress(done + 1, len(frames))
    return pts


def _middle_wires(pts: np.ndarray, phantom: NWirePhantom, probe_to_phantom: np.ndarray) -> np.ndarray:
    """(N, P, 3): each pattern's diagonal-wire crossing in the probe frame, from the ratio of
    the image distances side-diagonal and side-side (NaN where not segmented)."""
    w12, w32 = intersections(phantom)
    p1, p2, p3 = pts[:, 0::3], pts[:, 1::3], pts[:, 2::3]
    with np.errstate(invalid="ignore", divide="ignore"):
        alpha = np.linalg.norm(p2 - p1, axis=2) / np.linalg.norm(p3 - p1, axis=2)
    in_phantom = w12[None] + alpha[..., None] * (w32 - w12)[None]
    phantom_to_probe = np.linalg.inv(probe_to_phantom)
    return np.einsum("nij,npj->npi", phantom_to_probe[:, :3, :3], in_phantom) + phantom_to_probe[:, None, :3, 3]


def _fit(uv: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ImageToProbe from middle-wire pixels (M, 2) and probe points (M, 3): each row of the
    matrix by linear least squares, dropping equations more than 3 standard deviations from
    the mean residual until none is (fCal's procedure); the third column is the unit normal of
    the first two scaled to their mean length. Returns the 4x4 and the (M,) inliers."""
    a = np.column_stack([uv, np.ones(len(uv))])
    out = np.eye(4)
    inliers = np.ones(len(uv), dtype=bool)
    for row in range(3):
        keep = np.arange(len(uv))
        while True:
            x, *_ = np.linalg.lstsq(a[keep], target[keep, row], rcond=None)
            d = a[keep] @ x - target[keep, row]
            ok = np.abs(d - d.mean()) < OUTLIER_SIGMAS * d.std()
            if ok.all() or ok.sum() <= 3:
                break
            keep = keep[ok]
        out[row, [0, 1, 3]] = x
        mask = np.zeros(len(uv), dtype=bool)
        mask[keep] = True
        inliers &= mask
    z = np.cross(out[:3, 0], out[:3, 1])
    norm = np.linalg.norm(z)
    if not norm > 0:
        raise ValueError("the fitted image axes are parallel: the middle-wire points do not span the image")
    out[:3, 2] = z / norm * (np.linalg.norm(out[:3, 0]) + np.linalg.norm(out[:3, 1])) / 2
    return out, inliers


def _best_mean(errors: np.ndarray) -> tuple[float, float]:
    e = np.sort(errors[np.isfinite(errors)])
    if len(e) == 0:
        return float("nan"), float("nan")
    e = e[: max(1, int(np.floor(len(e) * ERROR_FRACTION + 0.5)))]
    return float(e.mean()), float(e.std())


def _errors(
    image_to_probe: np.ndarray,
    pts: np.ndarray,
    middle: np.ndarray,
    probe_to_phantom: np.ndarray,
    phantom: NWirePhantom,
    names: tuple,
    segmented: np.ndarray,
) -> NWireValidation:
    uv = pts[:, 1::3]
    local = uv[..., 0:1] * image_to_probe[:3, 0] + uv[..., 1:2] * image_to_probe[:3, 1] + image_to_probe[:3, 3]
    e3 = np.linalg.norm(local - middle, axis=2)
    e3[~segmented] = np.nan
    mean3, std3 = _best_mean(e3.reshape(-1))
    # 2D: each wire meets the calibrated image plane (z = 0 of the Image frame) somewhere
    phantom_to_image = np.linalg.inv(image_to_probe)[None] @ np.linalg.inv(probe_to_phantom)
    front = phantom.front.reshape(-1, 3)
    back = phantom.back.reshape(-1, 3)
    f = np.einsum("nij,wj->nwi", phantom_to_image[:, :3, :3], front) + phantom_to_image[:, None, :3, 3]
    b = np.einsum("nij,wj->nwi", phantom_to_image[:, :3, :3], back) + phantom_to_image[:, None, :3, 3]
    with np.errstate(invalid="ignore", divide="ignore"):
        t = f[..., 2] / (f[..., 2] - b[..., 2])
    computed = f[..., :2] + t[..., None] * (b[..., :2] - f[..., :2])
    e2 = pts - computed
    e2[~segmented] = np.nan
    rows = e2[segmented]
    if len(rows):
        mean2, std2 = rows.mean(axis=0), rows.std(axis=0)
    else:
        mean2 = std2 = np.full((len(names), 2), np.nan)
    return NWireValidation(e3, mean3, std3, e2, mean2, std2, names, segmented.copy(), pts)


def _prepare(sequence, config, points_px, probe_to_reference, segmentation, progress):
    if not isinstance(sequence, TrackedSequence):
        raise TypeError(f"sequence must be an echovox.io.TrackedSequence, got {type(sequence).__name__}")
    cfg = _config(config)
    phantom, _ = _phantom(cfg)
    if segmentation is None:
        segmentation = WireSegmentation.from_plus(cfg.segmentation)
    elif not isinstance(segmentation, WireSegmentation):
        raise TypeError(f"segmentation must be a WireSegmentation, got {type(segmentation).__name__}")
    probe_to_phantom, valid = _probe_to_phantom(sequence, cfg, probe_to_reference)
    use = valid & np.asarray(sequence.image_valid, dtype=bool)
    pts = _points(points_px, sequence, phantom, segmentation, use, progress)
    segmented = use & np.all(np.isfinite(pts), axis=(1, 2))
    pts[~segmented] = np.nan
    middle = _middle_wires(pts, phantom, probe_to_phantom)
    return phantom, probe_to_phantom, pts, segmented, middle


def _why_unsegmented(sequence: TrackedSequence, config, phantom: NWirePhantom, settings, segmented: np.ndarray) -> str:
    """What the frames that failed show: the dots and the lines of three found against the
    phantom definition's wires, and the likely cause."""
    from .wire_segmentation import _dots, _lines

    if sequence.tracking_only:
        return ""
    s = settings if settings is not None else WireSegmentation.from_plus(_config(config).segmentation)
    failed = np.flatnonzero(~segmented)[:: max(1, int(np.sum(~segmented)) // 12)][:12]
    dots, lines = [], []
    for i in failed:
        d = _dots(np.asarray(sequence.images[i]), s)
        dots.append(len(d))
        lines.append(len(_lines(d[:12], s)) if len(d) >= 3 else 0)
    if not dots:
        return ""
    need, have = 3 * phantom.patterns, int(np.median(dots))
    wires = ", ".join(phantom.wire_names[:need]) if hasattr(phantom, "wire_names") else f"{need} wires"
    where = config if isinstance(config, (str, os.PathLike)) else getattr(config, "path", None) or "the configuration"
    if have < need:
        return (
            f"; the frames that failed show a median of {have} dots where the phantom definition has {need} wires "
            f"({wires}): "
            "the wires are missing from the images (out of view, too faint for the Segmentation threshold), or the "
            f"phantom definition in {where} is not the phantom recorded"
        )
    return (
        f"; the frames that failed show {have} dots (median) and {int(np.median(lines))} lines of three, but no "
        f"arrangement "
        f"that fits the phantom definition's {phantom.patterns} N-wires ({wires}): the phantom definition in {where} "
        "may not match the recording (check its PhantomDefinition and Segmentation elements)"
    )


def nwire(
    sequence: TrackedSequence,
    config: PathLike | PlusConfig,
    *,
    points_px: ArrayLike | None = None,
    probe_to_reference: str = "ProbeToReference",
    segmentation: WireSegmentation | None = None,
    progress: Callable[[int, int], object] | None = None,
) -> NWireCalibration:
    """ImageToProbe from a tracked recording of a multi-N-wire phantom, PLUS fCal's method.

    ``config`` is the fCal configuration (a path or :class:`~echovox.io.PlusConfig`): its
    ``PhantomDefinition`` gives the wires, its ``PhantomToReference`` the phantom's
    registration and its ``Segmentation`` element the dot-finding settings (``segmentation``
    overrides them). The probe's pose comes from the sequence's transforms (e.g. ProbeToTracker
    and ReferenceToTracker) chained to ``probe_to_reference``; frames whose pose or image is
    invalid are left out. Each frame's wires are found with :func:`segment_wires`, or taken
    from ``points_px`` (N, 3P, 2) pixels in the phantom's wire order, NaN for a frame without
    them (e.g. the points PLUS segmented). ``progress(done, total)`` is called per frame.

    ValueError when fewer than 10 frames are segmented (fCal's minimum), naming how many were."""
    phantom, probe_to_phantom, pts, segmented, middle = _prepare(
        sequence, config, points_px, probe_to_reference, segmentation, progress
    )
    if segmented.sum() < MIN_FRAMES:
        raise ValueError(
            f"N-wire calibration needs at least {MIN_FRAMES} frames with the wire pattern found; "
            f"{int(segmented.sum())} of {len(sequence)} frames have it"
            + _why_unsegmented(sequence, config, phantom, segmentation, segmented)
        )
    uv = pts[segmented][:, 1::3].reshape(-1, 2)
    target = middle[segmented].reshape(-1, 3)
    image_to_probe, kept = _fit(uv, target)
    errors = _errors(image_to_probe, pts, middle, probe_to_phantom, phantom, phantom.wire_names, segmented)
    inliers = np.zeros(middle.shape[:2], dtype=bool)
    inliers[segmented] = kept.reshape(-1, phantom.patterns)
    used = errors.reprojection_3d[inliers]
    scales = np.linalg.norm(image_to_probe[:3, :2], axis=0)
    rms = float(np.sqrt(np.mean(used**2)))
    verdict = probe_verdict(rms, int(segmented.sum()), int(len(sequence)), minimum=MIN_FRAMES)
    return NWireCalibration(
        image_to_probe,
        scales,
        None,
        errors.reprojection_3d,
        rms,
        errors.reprojection_3d_mean,
        inliers,
        verdict=verdict,
        errors=errors,
        segmented=segmented,
        points_px=pts,
    )


def nwire_validate(
    sequence: TrackedSequence,
    config: PathLike | PlusConfig,
    result: ProbeCalibration | ArrayLike,
    *,
    points_px: ArrayLike | None = None,
    probe_to_reference: str = "ProbeToReference",
    segmentation: WireSegmentation | None = None,
    progress: Callable[[int, int], object] | None = None,
) -> NWireValidation:
    """The 3D (mm) and per-wire 2D (px) reprojection errors of a calibration (``result``, a
    :class:`ProbeCalibration` or a 4x4 ImageToProbe) on a second recording of the phantom, as
    fCal's validation reports them; the other arguments as for :func:`nwire`."""
    if isinstance(result, ProbeCalibration):
        image_to_probe = result.image_to_probe
    else:
        image_to_probe = as_float_array(result, "result")
        if image_to_probe.shape != (4, 4):
            raise ValueError(
                f"result must be a ProbeCalibration or a 4x4 ImageToProbe, got shape {image_to_probe.shape}"
            )
    if abs(np.linalg.det(image_to_probe[:3, :3])) < 1e-12:
        raise ValueError("the ImageToProbe is singular (its third column must be set, as fCal sets it)")
    phantom, probe_to_phantom, pts, segmented, middle = _prepare(
        sequence, config, points_px, probe_to_reference, segmentation, progress
    )
    if not segmented.any():
        raise ValueError(f"no frame of the {len(sequence)} has the wire pattern; nothing to validate")
    return _errors(image_to_probe, pts, middle, probe_to_phantom, phantom, phantom.wire_names, segmented)
