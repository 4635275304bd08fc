"""Each transducer's bone window found from a few seconds of recording, without the operator
(seed 004: setting the windows by hand "takes multiple hours")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import ArrayLike, as_positive
from .._repr import summarised

__all__ = ["BoneWindows", "find_windows"]


@summarised
@dataclass(frozen=True)
class BoneWindows:
    """What :func:`find_windows` found, one row per transducer.

    ``windows``: (n, 2) depth bounds in mm, both NaN where the line holds no bone echo (an
    :class:`~echovox.amode.EchoDetector` given such a row reports no echo on that line);
    ``depth``: (n,) the bone echo's median depth over the frames (NaN where none); ``level``:
    (n,) that echo's envelope over the line's noise floor (0 where none); ``found``: (n,) bool;
    ``floor``: (n,) each line's noise floor, in the envelope's (the RF's) units, for
    ``EchoDetector(method="twente", noise_floor=...)``."""

    windows: np.ndarray
    depth: np.ndarray
    level: np.ndarray
    found: np.ndarray
    floor: np.ndarray

    def __len__(self) -> int:
        return len(self.windows)


def envelopes(lines: np.ndarray, sampling_rate: float) -> np.ndarray:
    """The smoothed RMS envelope of RF lines (..., samples), as the Twente lab takes it over a
    whole line: a second-order Chebyshev high-pass at 3.5 MHz forward and backward, a 0.6 µs
    moving RMS, a second-order Chebyshev low-pass at 10 MHz (at most 0.4 of the sampling rate)
    forward and backward. Not the lab method's own envelope (the engine's, per window), which adds
    the window's mean back and is cut at the window's ends: over a whole line, ring-down included,
    that lifts the quiet part and found fewer windows on the lab's recordings (9, 14 and 12 of 15
    held; 13 of 15 unused lines without a window), measured."""
    import scipy.signal as ss

    x = np.asarray(lines, dtype=float)
    bh, ah = ss.cheby1(2, 0.2, 3.5e6, btype="highpass", fs=sampling_rate)
    bl, al = ss.cheby1(2, 0.3, min(10e6, 0.4 * sampling_rate), btype="lowpass", fs=sampling_rate)
    h = ss.filtfilt(bh, ah, x, axis=-1, padtype="odd", padlen=6)
    k = max(1, int(round(0.6e-6 * sampling_rate)))
    c = np.concatenate([np.zeros(h.shape[:-1] + (1,)), np.cumsum(h * h, axis=-1)], axis=-1)
    n = h.shape[-1]
    i = np.arange(n)
    s, e = np.maximum(i - k // 2, 0), np.minimum(i + k - k // 2, n)
    rms = np.sqrt(np.maximum(c[..., e] - c[..., s], 0.0) / (e - s))
    return ss.filtfilt(bl, al, rms, axis=-1, padtype="odd", padlen=6)


def _follow(env: np.ndarray, peak: int, search: int, follow: int, first: int) -> np.ndarray:
    """The echo's sample in each frame: from the frame where the envelope within ``search``
    samples of ``peak`` is highest, the envelope's maximum within ``follow`` samples of the
    previous frame's, forward and backward, never before sample ``first`` (the ring-down)."""
    n = env.shape[1]
    lo, hi = max(peak - search, first), min(peak + search + 1, n)
    start = int(np.argmax(env[:, lo:hi].max(axis=1)))
    out = np.empty(len(env), dtype=np.int64)
    out[start] = lo + int(np.argmax(env[start, lo:hi]))
    for order in (range(start + 1, len(env)), range(start - 1, -1, -1)):
        at = out[start]
        for k in order:
            a, b = max(at - follow, first), min(at + follow + 1, n)
            at = a + int(np.argmax(env[k, a:b]))
            out[k] = at
    return out


def find_windows(
    frames: ArrayLike,
    sampling_rate: float,
    speed_of_sound: float = 1540.0,
    *,
    ring_down: float = 1.5,
    width: float = 3.0,
    search: float = 1.5,
    follow: float = 0.3,
    prominence: float = 10.0,
) -> BoneWindows:
    """Each transducer's bone window from ``frames`` ((F, n_transducers, n_samples) RF, a few
    seconds of a recording: e.g. 140 frames, 3 s of the Twente rig's).

    Per line: the 90th percentile over the frames of the RMS envelope (:func:`envelopes`: where a
    moving echo sits in at least a tenth of the frames); its noise floor, the 20th percentile of
    that envelope beyond ``ring_down`` mm (the quiet part of a line: the shadow behind bone); the
    envelope's peaks beyond ``ring_down`` that stand out of their surroundings by at least
    ``prominence`` times that floor. A line with none holds no bone echo (no window: the
    transducer lost contact, sees only its ring-down, or is not connected); a line that meets only
    soft tissue can still get a window at a tissue interface (benches/RESULTS.md, "A third
    simulator": the model gate, ``Pipeline(gate=)``, tells those apart). Bone is the strong
    reflector with shadow behind it: of the peaks, the one with the largest ``amplitude *
    sqrt(amplitude / mean envelope 0.5-3 mm behind it)`` is the bone. It is followed through
    the frames (from the frame where it is strongest within ``search`` mm, each frame's
    envelope maximum within ``follow`` mm of the frame before, forward and backward); its
    window spans where it was (2nd to 98th percentile, 0.5 mm of margin each side), at least
    ``width`` mm, centred on that span but starting no nearer than ``ring_down - 0.5`` mm (the
    ring-down's own peaks stay out of it).

    The rule and its defaults were chosen on the Twente lab's three published recordings
    (benches/RESULTS.md, "Automatic windows"): not a held-out test. There the bone echoes stand
    at least 13 times their line's floor and the ring-down's tail at most 8 times; on RF as noisy
    as :func:`echovox.amode.simulate_rf`'s default 20 dB (bone at 1-4 times the floor) no line
    passes, and no lower ``prominence`` separates bone from tissue there."""
    from .detector import _frames

    f = _frames(frames, "frames")
    if f.ndim != 3 or f.shape[0] < 1 or f.shape[2] < 32:
        raise ValueError(f"frames must have shape (F >= 1, n_transducers, n_samples >= 32), got {f.shape}")
    rate = as_positive(sampling_rate, "sampling_rate")
    if rate <= 8e6:
        raise ValueError(f"sampling_rate must be above 8 MHz for the 3.5 MHz high-pass, got {rate:g} Hz")
    step = as_positive(speed_of_sound, "speed_of_sound") * 1e3 / (2.0 * rate)
    checked = (("ring_down", ring_down), ("width", width), ("search", search), ("follow", follow))
    for name, v in checked + (("prominence", prominence),):
        if not (isinstance(v, (int, float, np.floating)) and np.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    if not (width > 0 and search > 0 and follow > 0 and prominence > 0):
        raise ValueError("width, search, follow and prominence must be > 0")
    import scipy.signal as ss

    n, samples = f.shape[1], f.shape[2]
    d = (np.arange(samples) + 1) * step  # the lab's depth of a sample (its 1-based position)
    out_w = np.full((n, 2), np.nan)
    depth, level, floors = np.full(n, np.nan), np.zeros(n), np.zeros(n)
    for i in range(n):
        env = envelopes(f[:, i], rate)
        m = np.percentile(env, 90, axis=0)
        beyond = m[d > ring_down]
        floor = floors[i] = max(float(np.percentile(beyond if len(beyond) else m, 20)), 1e-12)
        peaks, _ = ss.find_peaks(m, prominence=prominence * floor)
        peaks = peaks[(d[peaks] > ring_down) & (d[peaks] < d[-1] - 0.5)]
        if len(peaks) == 0:
            continue
        score = []
        for p in peaks:
            behind = m[(d > d[p] + 0.5) & (d < d[p] + 3.0)]
            shadow = m[p] / max(float(behind.mean()), floor) if len(behind) else m[p] / floor
            score.append(m[p] * np.sqrt(shadow))
        p = peaks[int(np.argmax(score))]
        near = (d > max(d[p] - search, ring_down)) & (d < d[p] + search)
        around = d[near][np.argmax(env[:, near], axis=1)]  # each frame's strongest near the peak
        first = int(np.searchsorted(d, ring_down, side="right"))
        where = d[_follow(env, p, max(1, int(round(search / step))), max(1, int(round(follow / step))), first)]
        lo, hi = np.percentile(np.stack([where, around]), [2, 98], axis=1)
        lo, hi = lo.min(), hi.max()
        centre, span = (lo + hi) / 2, max(hi - lo + 1.0, width)
        a = max(centre - span / 2, ring_down - 0.5, step)  # not into the ring-down (the lab: from 1 mm)
        out_w[i] = (a, min(a + span, d[-1]))
        depth[i], level[i] = float(np.median(where)), float(m[p] / floor)
    return BoneWindows(out_w, depth, level, np.isfinite(out_w[:, 0]), floors)
