"""Temporal calibration, PLUS's method: move the probe up and down over a flat reflector (the
bottom of a water tank); the tracker sees the probe's position along the motion, the video
sees the reflector's line rise and fall; the lag between the two is the time shift that makes
the normalised signals agree best."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._checks import as_positive
from .._repr import summarised
from ..io.tracked_sequence import TrackedSequence
from ..repository import TransformRepository
from ..verdict import FAILED, WEAK, Verdict, grade, judge

__all__ = ["TemporalCalibration", "find_line", "temporal"]

SCANLINES = 40  # vertical scan lines per frame, as PLUS samples them
MIN_SCANLINES = 5  # fewer valid scan lines: no line in the frame
PEAK_FRACTION = 0.5  # a scan line's echo: the samples above half its peak
MIN_TRACKER_SWING_MM = 8.0  # PLUS's minimum peak-to-peak motion
MIN_VIDEO_SWING_PX = 30.0
#: the verdict's thresholds: a lag within this many video frames of the search's limit is not
#: a minimum the search found (failed); fewer samples than this on either stream (failed); the
#: RMS difference of the aligned normalised signals (1 = the signals' own spread) above which
#: the fit is weak, and above which the two streams do not show one motion (failed)
EDGE_FRAMES = 3
MIN_SAMPLES = 20
WEAK_FIT, FAILED_FIT = 0.35, 0.7


@summarised
@dataclass(frozen=True)
class TemporalCalibration:
    """The lag between a tracker and a video stream. ``lag`` (s) has the sign of PLUS's
    TrackerLagSec: the tracker sample stamped t + lag shows the position that the image
    stamped t shows, so a negative lag means the tracker stamps an event earlier than the
    video does; subtracting ``lag`` from the tracker's timestamps aligns the two.
    ``error_mm`` the RMS difference of the aligned signals in tracker millimetres and
    ``max_error_mm`` their largest difference; ``lags`` / ``metric`` the coarse and fine
    search (negative mean squared difference of the normalised signals at each lag);
    ``tracker_times`` / ``tracker_signal`` (mm along the motion's principal axis) and
    ``video_times`` / ``video_signal`` (px, the line's depth at the middle of the search
    rectangle) the two position signals; ``lines`` (N, 4) each video frame's line as origin
    (x, y) and unit direction (dx, dy) in pixels, NaN where none was found; ``inverted``
    whether the tracker signal had to be mirrored (the probe's axis points the other way)."""

    lag: float
    error_mm: float
    max_error_mm: float
    lags: np.ndarray
    metric: np.ndarray
    tracker_times: np.ndarray
    tracker_signal: np.ndarray
    video_times: np.ndarray
    video_signal: np.ndarray
    lines: np.ndarray
    inverted: bool
    #: whether the streams determine the lag (see :func:`temporal`)
    verdict: Verdict | None = None


def _scanline_peak(profile: np.ndarray) -> float | None:
    """The centre of gravity of the strongest echo on one scan line (the run of samples above
    half the line's peak with the most intensity), None for a dark line."""
    top = profile.max()
    if top <= 0:
        return None
    above = profile >= PEAK_FRACTION * top
    edges = np.flatnonzero(np.diff(np.concatenate([[0], above.astype(np.int8), [0]])))
    starts, stops = edges[0::2], edges[1::2]
    c = np.concatenate([[0.0], np.cumsum(profile, dtype=np.float64)])
    area = c[stops] - c[starts]
    k = int(np.argmax(area))
    seg = profile[starts[k] : stops[k]].astype(np.float64)
    return float(starts[k] + (seg @ np.arange(len(seg))) / seg.sum())


def find_line(image: np.ndarray, clip_rectangle: tuple | None = None, threshold_px: float = 3.0) -> np.ndarray | None:
    """The bright straight reflector in one MF B-mode ``image`` (H, W): 40 vertical scan lines
    across ``clip_rectangle`` (x, y, width, height; the whole image by default), the centre of
    gravity of each one's strongest echo, a straight line through them fitted robustly
    (candidate lines through pairs of points, the one with most points within
    ``threshold_px``, refitted to those by total least squares). Returns (4,) origin (x, y)
    and unit direction (dx >= 0, dy), or None with fewer than 5 usable scan lines or a line
    steeper than 89.4 degrees."""
    img = np.asarray(image)
    if img.ndim != 2:
        raise ValueError(f"image must be (H, W), got shape {img.shape}")
    h, w = img.shape
    x0, y0, cw, ch = (0, 0, w, h) if clip_rectangle is None else (int(v) for v in clip_rectangle)
    x1, y1 = min(w, x0 + cw), min(h, y0 + ch)
    x0, y0 = max(0, x0), max(0, y0)
    if x1 - x0 < 2 or y1 - y0 < 2:
        raise ValueError(f"clip_rectangle {clip_rectangle} leaves no image to search")
    xs = np.round(x0 + np.arange(SCANLINES) * (x1 - 1 - x0) / (SCANLINES - 1)).astype(int)
    pts = []
    for x in xs:
        y = _scanline_peak(img[y0:y1, x])
        if y is not None:
            pts.append((float(x), y0 + y))
    if len(pts) < MIN_SCANLINES:
        return None
    p = np.array(pts)
    best = None
    for i in range(len(p)):
        for j in range(i + 1, len(p)):
            d = p[j] - p[i]
            n = np.array([-d[1], d[0]]) / np.hypot(*d)
            inl = np.abs((p - p[i]) @ n) <= threshold_px
            if best is None or inl.sum() > best.sum():
                best = inl
    q = p[best]
    if len(q) < MIN_SCANLINES:
        return None
    c = q.mean(axis=0)
    _, _, vt = np.linalg.svd(q - c)
    d = vt[0] if vt[0, 0] >= 0 else -vt[0]
    if d[0] < 0.01:
        return None
    return np.array([c[0], c[1], d[0], d[1]])


def _tracker_signal(seq: TrackedSequence, probe_to_reference: str) -> tuple[np.ndarray, np.ndarray]:
    repo = TransformRepository()
    repo.set_from_sequence(seq)
    try:
        mats, valid = repo.get(probe_to_reference)
    except KeyError as exc:
        raise ValueError(f"cannot resolve {probe_to_reference} from the tracker sequence: {exc.args[0]}") from None
    n = len(seq)
    if np.ndim(valid) == 0:
        mats, valid = np.broadcast_to(mats, (n, 4, 4)), np.full(n, bool(valid))
    ok = valid & np.isfinite(seq.timestamps)
    return seq.timestamps[ok], mats[ok, :3, 3]


def _principal(positions: np.ndarray) -> np.ndarray:
    c = positions.mean(axis=0)
    _, _, vt = np.linalg.svd(positions - c, full_matrices=False)
    return (positions - c) @ vt[0]


def _normalised(x: np.ndarray) -> tuple[np.ndarray, float]:
    s = x.std(ddof=1)
    return (x - x.mean()) / s, s


def _metric(
    lag: float, tt: np.ndarray, ts: np.ndarray, vt: np.ndarray, vs: np.ndarray
) -> tuple[float, float, np.ndarray]:
    """-(mean squared difference) of the normalised signals with the tracker shifted by lag,
    over the video samples whose shifted time the tracker covers; the tracker's scale (mm per
    unit) and the per-sample differences."""
    t = vt + lag
    inside = (t >= tt[0]) & (t <= tt[-1])
    if inside.sum() < 3:
        return -np.inf, 1.0, np.zeros(0)
    a, _ = _normalised(vs[inside])
    b, scale = _normalised(np.interp(t[inside], tt, ts))
    d = a - b
    return -float(np.mean(d * d)), scale, d


def _search(tt, ts, vt, vs, max_lag: float, step: float, resolution: float):
    coarse = np.arange(-max_lag, max_lag + step * 1e-6, step)
    cm = np.array([_metric(g, tt, ts, vt, vs)[0] for g in coarse])
    best = coarse[int(np.argmax(cm))]
    fine = np.arange(best - 3 * step, best + 3 * step + resolution * 1e-6, resolution)
    fine = fine[(fine >= -max_lag - 1e-12) & (fine <= max_lag + 1e-12)]
    fm = np.array([_metric(g, tt, ts, vt, vs)[0] for g in fine])
    k = int(np.argmax(fm))
    lags = np.concatenate([coarse, fine])
    metric = np.concatenate([cm, fm])
    order = np.argsort(lags, kind="stable")
    return float(fine[k]), float(fm[k]), lags[order], metric[order]


def temporal(
    tracker_sequence: TrackedSequence,
    video_sequence: TrackedSequence,
    *,
    probe_to_reference: str = "ProbeToReference",
    max_lag: float = 0.5,
    resolution: float = 0.001,
    clip_rectangle: tuple | None = None,
    progress: Callable[[int, int], object] | None = None,
) -> TemporalCalibration:
    """The tracker's lag behind the video (PLUS's TrackerLagSec) from a recording of the probe
    moved up and down over a flat reflector. ``tracker_sequence`` supplies the probe's poses
    (``probe_to_reference``, chained from its transforms, e.g. ProbeToTracker and
    ReferenceToTracker) and ``video_sequence`` the images; each with its own timestamps.

    The tracker signal is the probe's position projected on the principal axis of its motion
    over the time both streams cover, less ``max_lag`` at each end; the video signal the
    reflector's depth (:func:`find_line`, in ``clip_rectangle``) at the middle of the image.
    Both are normalised (zero mean, unit standard deviation over the samples compared) and the
    lag within +-``max_lag`` s that minimises their mean squared difference is searched in
    steps of one video frame, then refined in steps of ``resolution`` s; the tracker signal is
    tried mirrored too and the better fit kept. ``progress(done, total)`` is called per video
    frame. ValueError when the streams do not overlap by more than 2 x max_lag, or when either
    signal moves too little (8 mm, 30 px peak to peak: PLUS's limits)."""
    for name, seq in (("tracker_sequence", tracker_sequence), ("video_sequence", video_sequence)):
        if not isinstance(seq, TrackedSequence):
            raise TypeError(f"{name} must be an echovox.io.TrackedSequence, got {type(seq).__name__}")
    max_lag = as_positive(max_lag, "max_lag")
    resolution = as_positive(resolution, "resolution")
    if resolution < 1e-5:
        raise ValueError(f"resolution must be at least 1e-5 s, got {resolution}")
    if video_sequence.tracking_only:
        raise ValueError("video_sequence holds no images")
    tt, positions = _tracker_signal(tracker_sequence, probe_to_reference)
    vtimes = np.asarray(video_sequence.timestamps, dtype=np.float64)
    vok = np.asarray(video_sequence.image_valid, dtype=bool) & np.isfinite(vtimes)
    if len(tt) < 2 or vok.sum() < 2:
        raise ValueError(
            f"need timestamps on both streams: {len(tt)} tracker samples and {int(vok.sum())} video frames usable"
        )
    lo = max(tt.min(), vtimes[vok].min())
    hi = min(tt.max(), vtimes[vok].max())
    if lo + max_lag >= hi - max_lag:
        raise ValueError(
            f"the streams overlap over {max(0.0, hi - lo):.3f} s ({tt.min():.3f}-{tt.max():.3f} s tracker, "
            f"{vtimes[vok].min():.3f}-{vtimes[vok].max():.3f} s video); more than 2 x max_lag = {2 * max_lag} s is "
            f"needed"
        )
    order = np.argsort(tt, kind="stable")
    tt, positions = tt[order], positions[order]
    keep = (tt >= lo + max_lag) & (tt <= hi - max_lag)
    tt, ts = tt[keep], _principal(positions[keep])
    if np.ptp(ts) < MIN_TRACKER_SWING_MM:
        raise ValueError(
            f"the probe moves {np.ptp(ts):.2f} mm along its main axis; at least {MIN_TRACKER_SWING_MM} mm is needed"
        )

    n = len(video_sequence)
    lines = np.full((n, 4), np.nan)
    frames = np.flatnonzero(vok & (vtimes >= lo) & (vtimes <= hi))
    for done, i in enumerate(frames):
        found = find_line(video_sequence.images[i], clip_rectangle)
        if found is not None:
            lines[i] = found
        if progress is not None:
            progress(done + 1, len(frames))
    got = frames[np.isfinite(lines[frames, 0])]
    if len(got) < 3:
        raise ValueError(
            f"the reflector's line was found in {len(got)} of {len(frames)} video frames; at least 3 are needed"
        )
    h, w = video_sequence.frame_size[1], video_sequence.frame_size[0]
    x0, _, cw, _ = (0, 0, w, h) if clip_rectangle is None else clip_rectangle
    mid = x0 + 0.5 * cw
    seen = lines[got]
    vs = np.abs(seen[:, 1] + (mid - seen[:, 0]) / seen[:, 2] * seen[:, 3])
    vt = vtimes[got]
    if np.ptp(vs) < MIN_VIDEO_SWING_PX:
        raise ValueError(f"the reflector's line moves {np.ptp(vs):.1f} px; at least {MIN_VIDEO_SWING_PX} px is needed")
    step = (vt[-1] - vt[0]) / (len(vt) - 1)
    best = None
    for inverted in (False, True):
        lag, m, lags, metric = _search(tt, -ts if inverted else ts, vt, vs, max_lag, step, resolution)
        if best is None or m > best[1]:
            best = (lag, m, lags, metric, inverted)
    lag, _, lags, metric, inverted = best
    signal = -ts if inverted else ts
    _, scale, d = _metric(lag, tt, signal, vt, vs)
    verdict = _verdict(lag, max_lag, step, len(tt), len(vt), float(np.sqrt(np.mean(d * d))))
    return TemporalCalibration(
        lag,
        float(np.sqrt(np.mean(d * d)) * scale),
        float(np.abs(d).max() * scale),
        lags,
        metric,
        tt,
        signal,
        vt,
        vs,
        lines,
        inverted,
        verdict,
    )


def _verdict(lag: float, max_lag: float, step: float, tracker_samples: int, video_samples: int, fit: float) -> Verdict:
    checks = []
    edge = max_lag - abs(lag)
    if edge <= EDGE_FRAMES * step:
        checks.append(
            (
                FAILED,
                f"the lag {lag:+.4f} s is at the limit of the search (+-{max_lag:g} s, {edge / step:.1f} video frames "
                "from it): no minimum was found inside it",
            )
        )
    if min(tracker_samples, video_samples) < MIN_SAMPLES:
        checks.append(
            (
                FAILED,
                f"{tracker_samples} tracker samples and {video_samples} video samples were compared; at least "
                f"{MIN_SAMPLES} of each are needed",
            )
        )
    differ = f"the aligned signals differ by {fit:.2f} of their spread"
    checks += grade(
        fit,
        FAILED_FIT,
        WEAK_FIT,
        f"{differ} (RMS; more than {FAILED_FIT:g}): the two recordings do not show the same motion",
        f"{differ} (RMS; more than {WEAK_FIT:g})",
        high_is_bad=True,
    )
    advice = {
        FAILED: "check that the files are the tracker and the video of one recording of the probe moved up and down "
        "over the reflector, several times; give a larger --max-lag if the lag can be larger",
        WEAK: "check the signals' plot, or record again with slower, larger up-and-down motion",
    }
    return judge(
        checks,
        advice,
        {
            "lag_s": lag,
            "edge_frames": edge / step,
            "tracker_samples": tracker_samples,
            "video_samples": video_samples,
            "fit": fit,
        },
    )
