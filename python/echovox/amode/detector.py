"""Echo detection in A-mode RF frames (the work runs in Rust, ``echovox._core``)."""

from __future__ import annotations

import copy

import numpy as np

from .. import _core
from .._checks import as_float_array, as_positive
from .._checks import ArrayLike

__all__ = ["EchoDetector", "Echoes", "METHODS", "gaussian_pulse", "barker_pulse"]

METHODS = ("onset", "peak", "matched", "twente")
ENVELOPES = ("rectified", "hilbert")


class Echoes:
    """The echo of each transducer (arrays of shape (n_transducers,), or (F, n_transducers)
    from :meth:`EchoDetector.detect_many`).

    ``depth``: mm from the transducer face, NaN where no echo was found (none in the window,
    one cut by the window's or the record's edge, or a stronger one outside the window);
    ``confidence``: the echo's envelope peak above the line's noise level over the noise
    envelope's spread (medians of the means and standard deviations of blocks of 96 samples:
    noise alone stays below about 4), 0 where no echo; ``sharpness``: the second-derivative peak
    of the envelope on the echo's rising slope over the noise's spread, per microsecond squared; ``valid``: an echo
    with at least the detector's
    threshold confidence (depth is still given for weaker ones).

    A plain record (slots, no checks: it is made once per frame in real-time loops)."""

    __slots__ = ("depth", "confidence", "sharpness", "valid")

    def __init__(self, depth: np.ndarray, confidence: np.ndarray, sharpness: np.ndarray, valid: np.ndarray):
        self.depth = depth
        self.confidence = confidence
        self.sharpness = sharpness
        self.valid = valid

    def __len__(self) -> int:
        return len(self.depth)

    def __repr__(self) -> str:
        from .._repr import summary

        return summary(self, ("depth", "confidence", "sharpness", "valid"))


_I16 = np.dtype(np.int16)
#: the settings ``method="twente"`` does not use, at their defaults (giving another is an error)
_DEFAULTS = dict(
    highpass=3.5e6,
    lowpass=1e6,
    tgc=0.0,
    ring_down=2.0,
    threshold=6.0,
    dominance=0.5,
    envelope="rectified",
    zero_phase=False,
    relative=0.5,
    history=16,
)


def _frames(frames, name: str = "frame") -> np.ndarray:
    a = np.asarray(frames)
    if a.dtype == object or not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise TypeError(f"{name} must be an array of RF samples (int16 or float), got dtype {a.dtype}")
    if a.dtype not in (np.int16, np.float32, np.float64):
        a = a.astype(np.float64)
    a = np.ascontiguousarray(a)
    if a.dtype != np.int16 and not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"{name} holds a non-finite sample at index {tuple(int(i) for i in bad)}")
    return a


class EchoDetector:
    """Finds the bone echo in every RF line of a frame (one line per transducer).

    ``sampling_rate`` (Hz) and ``speed_of_sound`` (m/s) give the depth of a sample,
    ``v t / 2``. Each line is high-passed (second-order Butterworth at ``highpass`` Hz, 0 to
    turn it off: the transducer's low-frequency drift), gain-compensated (``tgc`` dB per mm of
    depth) and its envelope taken (``envelope="rectified"``: fourth-order Butterworth low-pass
    at ``lowpass`` Hz of the rectified line; ``"hilbert"``: magnitude of the analytic signal).
    Depths up to ``ring_down`` mm (the transducer's near-field ring-down) are blanked. The echo
    is sought in the transducer's window (``windows``: (n_transducers, 2) depth bounds in mm,
    a far bound may be ``inf``; a row of NaN: a line without bone, as :func:`echovox.amode.find_windows`
    reports it, left out and reported as no echo; None: the whole line) beyond them:

    - ``method="onset"``: where the envelope's second derivative peaks on the echo's rising
      slope (the interface's arrival, least affected by the echo's length); it needs the
      smooth rectified envelope (with ``"hilbert"`` the slope's ripple loses about half the
      echoes at 20 dB SNR);
    - ``"peak"``: the envelope's maximum;
    - ``"matched"``: the envelope maximum of the line correlated with ``template`` (a pulse or a
      code such as :func:`barker_pulse`, in samples).

    An echo at the window's edge, one whose rise begins before it, and one weaker than
    ``dominance`` times the line's strongest envelope outside the window are "no echo" (depth
    NaN): the echo sought lies outside. Echoes below ``threshold`` confidence are not valid.

    Every method reports depths at a constant offset from the true interface for a given pulse
    and filter setting (the causal filters' delay; the onset lies before the pulse centre):
    ``offset`` mm is added to every depth; :meth:`calibrate_offset` measures it on echoes of
    known depth (e.g. from :func:`echovox.amode.simulate_rf`, or a water-tank target).

    Bone is the strongest reflector a brace's transducers see: in a line that misses it (the bone
    absent, or beyond the record) the strongest echo is a soft-tissue interface, far weaker than
    the recording's bone echoes yet often above ``threshold``. So an echo is valid only if its
    confidence is also at least ``relative`` (default 0.5; 0 turns it off) times the
    recording's own level over the last ``history`` frames: the lower of the frame level (the
    median over those frames of each frame's 75th percentile of confidence: a frame whose lines
    mostly see bone gives its bone echoes' level, and frames without bone do not pull it down
    while most recent frames had it) and the line's own level (the 75th percentile of that
    line's confidences over those frames: a beam that meets the bone obliquely keeps its weaker
    echoes). The detector is therefore stateful across frames, in the order they are given
    (:meth:`detect_many` as frame by frame; :meth:`reset_statistics` forgets them, and a new
    frame shape starts afresh); the first frame is judged against its own levels only.
    benches/RESULTS.md gives the rates on an independent tissue simulator and on
    :func:`simulate_rf`.

    - ``"twente"``: the University of Twente lab's own detection (its MATLAB toolbox,
      dennisaprilla/amodeUSprocess_toolbox, as it made its published detections), as
      ``plus_compatible`` is PLUS's arithmetic for reconstruction: each line's window alone
      high-passed (Chebyshev I, 3.5 MHz) forward and backward, its 30-sample RMS envelope
      low-passed (Chebyshev I, 10 MHz) forward and backward, the highest local maximum taken;
      depth = the window's lower bound + its 1-based position in the window x the depth step,
      as the lab reports it. ``windows`` are required (the lab's own:
      :func:`echovox.amode.read_window_table`); the lab used 1540 m/s at 50 MHz. It reproduces
      every one of the lab's depths on its two test2 recordings (benches/RESULTS.md). The
      lab's rule has no noise level, threshold or levels: ``confidence`` and ``sharpness`` are
      both its "sharpness" (the smoothed envelope's peak, in RF units), an echo is valid
      wherever the window has a local maximum, and the filter settings below do not apply
      (giving one is an error). Given ``noise_floor`` (one envelope level per line, as
      :func:`echovox.amode.find_windows` measures it in ``BoneWindows.floor``), an echo is valid
      only where its peak is at least ``min_level`` times its line's floor: a line that loses
      its bone echo (contact lost) shows only noise in its window.

    ``zero_phase=True`` filters each line forward and backward instead (both the high-pass and
    the envelope's low-pass, exactly as ``scipy.signal.sosfiltfilt`` with its default odd
    padding: the response is the filter's squared magnitude, with no delay), so the peak of a
    symmetric pulse lies at its centre and needs no offset; a frame's lines are complete before
    they are processed, so nothing waits for later samples. It costs more than the fused causal
    path (benches/RESULTS.md); lines must be longer than 15 samples."""

    def __init__(
        self,
        sampling_rate: float,
        speed_of_sound: float = 1590.0,
        method: str = "onset",
        windows: ArrayLike | None = None,
        *,
        envelope: str = "rectified",
        highpass: float = 3.5e6,
        lowpass: float = 1e6,
        tgc: float = 0.0,
        ring_down: float = 2.0,
        threshold: float = 6.0,
        dominance: float = 0.5,
        offset: float = 0.0,
        template: ArrayLike | None = None,
        zero_phase: bool = False,
        relative: float = 0.5,
        history: int = 16,
        noise_floor: ArrayLike | None = None,
        min_level: float = 3.0,
    ):
        if not (isinstance(relative, (int, float, np.floating)) and 0.0 <= relative < 1.0):
            raise ValueError(f"relative must be a fraction in [0, 1), got {relative!r}")
        if isinstance(history, bool) or not isinstance(history, (int, np.integer)) or history < 1:
            raise ValueError(f"history must be a whole number >= 1 (frames), got {history!r}")
        self.relative, self.history = float(relative), int(history)
        if not isinstance(zero_phase, (bool, np.bool_)):
            raise TypeError(f"zero_phase must be True or False, got {zero_phase!r}")
        self.zero_phase = bool(zero_phase)
        self.sampling_rate = as_positive(sampling_rate, "sampling_rate")
        self.speed_of_sound = as_positive(speed_of_sound, "speed_of_sound")
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if envelope not in ENVELOPES:
            raise ValueError(f"envelope must be one of {ENVELOPES}, got {envelope!r}")
        self.method, self.envelope = method, envelope
        if windows is not None:
            windows = as_float_array(windows, "windows", ndim=2, finite=False)
            if windows.shape[1] != 2:
                raise ValueError(f"windows must have shape (n_transducers, 2), got {windows.shape}")
            unused = np.isnan(windows).all(axis=1)
            if np.isnan(windows[~unused]).any():
                raise ValueError(
                    "windows must not hold NaN but in whole rows (a line without bone: find_windows); a far bound may "
                    "be inf"
                )
            if unused.all():
                raise ValueError("every window is NaN: no line to detect an echo on")
        else:
            unused = None
        self.windows = windows
        #: the lines detected (None: all); a row of NaN windows is a line without bone, reported as no echo
        self._used = None if unused is None or not unused.any() else np.flatnonzero(~unused)
        if method == "matched":
            if template is None:
                raise ValueError(
                    "method 'matched' needs a template (e.g. echovox.amode.gaussian_pulse or barker_pulse)"
                )
            template = as_float_array(template, "template", ndim=1)
        elif template is not None:
            raise ValueError(f"template is only used by method 'matched', not {method!r}")
        self.template = template
        self._settings = dict(
            highpass=float(highpass),
            lowpass=float(lowpass),
            tgc=float(tgc),
            ring_down=float(ring_down),
            threshold=float(threshold),
            dominance=float(dominance),
        )
        if method == "twente":
            given = dict(
                self._settings,
                envelope=envelope,
                zero_phase=self.zero_phase,
                relative=self.relative,
                history=self.history,
            )
            changed = sorted(k for k, v in given.items() if v != _DEFAULTS[k])
            if changed:
                raise ValueError(
                    f"method 'twente' uses the lab's own filters and peak rule: {', '.join(changed)} do not apply to it"
                )
            if windows is None:
                raise ValueError(
                    "method 'twente' needs the lab's windows (n_transducers, 2) mm (echovox.amode.read_window_table"
                    " reads the lab's window table, Brace.from_ini its rig INI)"
                )
            if not np.isfinite(windows[~unused]).all():
                raise ValueError("method 'twente' needs finite windows: the lab clips each line to its window")
        self._offset = float(offset)
        self._core = None
        self.noise_floor, self.min_level, self._least = None, float(min_level), None
        if noise_floor is not None:
            if method != "twente":
                raise ValueError(
                    "noise_floor is for method 'twente' (its peak is an envelope in the RF's units; the other methods "
                    "judge the line's noise themselves)"
                )
            floor = as_float_array(noise_floor, "noise_floor", ndim=1)
            if len(floor) != len(windows) or not (floor > 0).all():
                raise ValueError(f"noise_floor must hold one level > 0 per window ({len(windows)}), got {floor.shape}")
            if not (np.isfinite(min_level) and min_level > 0):
                raise ValueError(f"min_level must be > 0 (times the line's noise floor), got {min_level!r}")
            self.noise_floor = floor
            self._least = self.min_level * (floor if self._used is None else floor[self._used])
        if windows is not None:
            # checks every setting now rather than at the first frame (any line length will do;
            # the lab's method needs one that holds the windows)
            self._engine(
                len(windows),
                1500 if method != "twente" else int(np.floor(np.nanmax(windows[:, 1]) / self.depth_step + 1)) + 1,
            )
            self._core = None

    def _engine(self, lines: int, samples: int):
        if self._core is None or self._shape != (lines, samples):
            if self.windows is not None and len(self.windows) != lines:
                raise ValueError(f"a frame must hold one line per window ({len(self.windows)}), got {lines}")
            windows = self.windows if self._used is None else self.windows[self._used]
            detected = lines if self._used is None else len(self._used)
            if self.method == "twente":
                self._core = _core.TwenteDetector(
                    np.ascontiguousarray(windows), samples, self.sampling_rate, self.depth_step
                )
                self._shape = (lines, samples)
                return self._core
            s = self._settings
            self._core = _core.EchoDetector(
                detected,
                samples,
                self.sampling_rate,
                self.speed_of_sound,
                self.method,
                self.envelope,
                s["highpass"],
                s["lowpass"],
                s["tgc"],
                s["ring_down"],
                s["threshold"],
                s["dominance"],
                self._offset,
                self.template,
                windows,
                self.zero_phase,
                self.relative,
                self.history,
            )
            self._shape = (lines, samples)
        return self._core

    @property
    def offset(self) -> float:
        """mm added to every depth (see :meth:`calibrate_offset`)."""
        return self._offset

    @offset.setter
    def offset(self, value: float) -> None:
        v = float(value)
        if not np.isfinite(v):
            raise ValueError(f"offset must be finite, got {value!r}")
        self._offset = v
        if self._core is not None and self.method != "twente":
            self._core.offset = v

    @property
    def threshold(self) -> float:
        """The least confidence of a valid echo."""
        return self._settings["threshold"]

    @property
    def depth_step(self) -> float:
        """mm of depth per sample: ``speed_of_sound / (2 sampling_rate)``."""
        return self.speed_of_sound * 1e3 / (2.0 * self.sampling_rate)

    def detect(self, frame: ArrayLike) -> Echoes:
        """The echoes of one frame, (n_transducers, n_samples) int16 or float."""
        # a device's frame (an int16 array) goes straight to the engine (which reads it in place,
        # or copies a strided view): this is called once per frame in real-time loops, where
        # every microsecond of Python shows
        if type(frame) is np.ndarray and frame.dtype is _I16 and frame.ndim == 2:
            f = frame
        else:
            f = _frames(frame)
            if f.ndim != 2:
                raise ValueError(f"frame must have shape (n_transducers, n_samples), got {f.shape}")
        core = self._core
        if core is None or self._shape != f.shape:
            core = self._engine(*f.shape)
        if self._used is not None:  # lines without bone: the others detected, these reported as no echo
            e = self.detect_many(f[None])
            return Echoes(e.depth[0], e.confidence[0], e.sharpness[0], e.valid[0])
        if self.method == "twente":
            return self._lab(*core.detect(f))
        return Echoes(*core.detect(f))

    def _lab(self, depth: np.ndarray, sharpness: np.ndarray) -> Echoes:
        valid = np.isfinite(depth)
        if self._least is not None:  # the peak must stand min_level times the line's noise floor
            valid &= (sharpness.reshape(-1, len(self._least)) >= self._least).reshape(valid.shape)
        if self._offset:
            depth = depth + self._offset
        return Echoes(depth, sharpness, sharpness.copy(), valid)

    def reset_statistics(self) -> None:
        """Forgets the recording's levels (a new recording, another brace position)."""
        if self._core is not None and self.method != "twente":
            self._core.reset_levels()

    @property
    def bone_level(self) -> float | None:
        """The recording's frame level of confidence so far (see ``relative``), None before the
        first frame or with ``relative=0``."""
        return None if self._core is None or self.method == "twente" else self._core.frame_level

    def detect_many(self, frames: ArrayLike) -> Echoes:
        """The echoes of a recording, (F, n_transducers, n_samples): arrays of shape (F, n_transducers)."""
        f = _frames(frames, "frames")
        if f.ndim != 3:
            raise ValueError(f"frames must have shape (F, n_transducers, n_samples), got {f.shape}")
        core = self._engine(*f.shape[1:])
        used = self._used
        g = f if used is None else np.ascontiguousarray(f[:, used])
        out = core.detect(g)
        if self.method == "twente":
            e = self._lab(*out)
            out = (e.depth, e.confidence, e.sharpness, e.valid)
        out = [a.reshape(g.shape[:2]) for a in out]
        if used is None:
            return Echoes(*out)
        full = []
        for a, empty in zip(out, (np.nan, 0.0, 0.0, False)):
            b = np.full(f.shape[:2], empty, dtype=a.dtype)
            b[:, used] = a
            full.append(b)
        return Echoes(*full)

    def filtered(self, frame: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """The high-passed, gain-compensated lines of ``frame`` and their envelopes (for plots
        and for checking a setting). With ``method="twente"``: the lines as given and each
        window's envelope (zero outside the windows)."""
        f = as_float_array(frame, "frame", ndim=2)
        core = self._engine(*f.shape)
        g = f if self._used is None else np.ascontiguousarray(f[self._used])
        if self.method == "twente":
            # the lab's method filters each window alone: the lines as given, the envelope over the window
            lines, env = g.copy(), core.envelopes(np.ascontiguousarray(g))
        else:
            lines, env = core.filtered(g)
        if self._used is None:
            return lines, env
        full = np.zeros((2,) + f.shape)  # lines without bone: zero
        full[0, self._used], full[1, self._used] = lines, env
        return full[0], full[1]

    def calibrate_offset(self, frames: ArrayLike, true_depths: ArrayLike) -> float:
        """Sets :attr:`offset` so that the median depth error over the valid echoes of ``frames``
        ((F, n, samples) or one (n, samples) frame) against ``true_depths`` (same leading shape,
        mm; NaN where unknown) is zero, and returns it."""
        f = _frames(frames, "frames")
        many = f.ndim == 3
        truth = as_float_array(true_depths, "true_depths", finite=False)
        if truth.shape != f.shape[:-1]:
            raise ValueError(f"true_depths must have shape {f.shape[:-1]}, got {truth.shape}")
        # a copy without offset and with levels of its own: these frames do not enter the recording's
        probe = copy.copy(self)
        probe._core, probe._offset = None, 0.0
        e = probe.detect_many(f) if many else probe.detect(f)
        use = e.valid & np.isfinite(truth)
        if not use.any():
            raise ValueError("no valid echo of known depth to calibrate the offset on")
        self.offset = float(np.median(truth[use] - e.depth[use]))
        return self.offset


def gaussian_pulse(frequency: float, sampling_rate: float, bandwidth: float = 0.6, cycles: float = 3.0) -> np.ndarray:
    """A Gaussian-modulated cosine at ``frequency`` Hz with fractional -6 dB ``bandwidth``, sampled
    at ``sampling_rate`` Hz over ``cycles`` periods on either side of its centre (a matched-filter
    template; the simulator's pulse shape)."""
    f0, fs = as_positive(frequency, "frequency"), as_positive(sampling_rate, "sampling_rate")
    sigma = _pulse_sigma(f0, as_positive(bandwidth, "bandwidth"))
    half = int(np.ceil(max(cycles / f0, 3 * sigma) * fs))
    t = np.arange(-half, half + 1) / fs
    return np.exp(-0.5 * (t / sigma) ** 2) * np.cos(2 * np.pi * f0 * t)


def _pulse_sigma(f0: float, bandwidth: float) -> float:
    """The envelope's time sigma of a Gaussian pulse of fractional -6 dB bandwidth."""
    # spectrum exp(-(f - f0)^2 / (2 s_f^2)) falls by half at f0 +- bw f0 / 2
    s_f = bandwidth * f0 / 2 / np.sqrt(2 * np.log(2))
    return 1.0 / (2 * np.pi * s_f)


BARKER = {
    2: [1, -1],
    3: [1, 1, -1],
    4: [1, 1, -1, 1],
    5: [1, 1, 1, -1, 1],
    7: [1, 1, 1, -1, -1, 1, -1],
    11: [1, 1, 1, -1, -1, -1, 1, -1, -1, 1, -1],
    13: [1, 1, 1, 1, 1, -1, -1, 1, 1, -1, 1, -1, 1],
}


def barker_pulse(frequency: float, sampling_rate: float, length: int = 13, cycles_per_chip: int = 1) -> np.ndarray:
    """A Barker-coded pulse: ``length`` chips (2, 3, 4, 5, 7, 11 or 13) of ``cycles_per_chip``
    periods of a sine at ``frequency`` Hz each, sign-modulated by the code, sampled at
    ``sampling_rate`` Hz."""
    if length not in BARKER:
        raise ValueError(f"length must be one of {sorted(BARKER)}, got {length!r}")
    f0, fs = as_positive(frequency, "frequency"), as_positive(sampling_rate, "sampling_rate")
    chip = int(round(cycles_per_chip * fs / f0))
    if chip < 2:
        raise ValueError("a chip needs at least 2 samples: raise cycles_per_chip or the sampling rate")
    t = np.arange(chip) / fs
    carrier = np.sin(2 * np.pi * f0 * t)
    return np.concatenate([c * carrier for c in BARKER[length]])
