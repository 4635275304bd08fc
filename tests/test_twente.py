"""The Twente lab's detection (``EchoDetector(method="twente")``) against the lab's own
detections on its published recordings (../shared/data/amode/twente), and against the lab's
steps written out with scipy on simulated RF."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss

import echovox as ev
from echovox.amode import read_lab_detections, read_window_table
from echovox.io.errors import FormatError

#: (folder, window table, detections, sound speed the lab used (m/s))
TRIALS = [
    ("test2_static", "static_windowUS.mat", "static_depth.mat", 1540.0),
    ("test2_dorsiflexion", "dorsiflexion_windowUS.mat", "dorsiflexion_depth.mat", 1540.0),
    ("mocap_testAmode2", "guillaume_test1_window.mat", "guillaume_test1_depth.mat", 1500.0),
]


@pytest.fixture(scope="module")
def twente(shared_data):
    d = shared_data / "amode" / "twente"
    if not d.is_dir():
        pytest.skip("the Twente lab's recordings are not in ../shared/data/amode/twente")
    return d


@pytest.mark.parametrize("folder, windows, detections, speed", TRIALS, ids=[t[0] for t in TRIALS])
def test_the_labs_detections_reproduced(twente, folder, windows, detections, speed):
    """Every depth the lab published for its recordings, to the sample (the issue asks 99% within
    one sample: all are equal), and its sharpness to rounding; the windows from its own table."""
    rec = ev.amode.read_recording(twente / folder)
    w = read_window_table(twente / folder / windows)
    lab, sharpness = read_lab_detections(twente / folder / detections)
    assert lab.shape == sharpness.shape == (len(rec), 30) and w.shape == (30, 2)
    det = ev.amode.EchoDetector(50e6, speed, "twente", windows=w)
    e = det.detect_many(rec.frames)
    step = det.depth_step
    err = np.abs(e.depth - lab)
    assert np.isfinite(lab).all() and e.valid.all()
    assert np.mean(err <= step * (1 + 1e-9)) >= 0.99
    assert np.mean(err < 1e-9) == 1.0, f"{np.sum(err >= 1e-9)} of {err.size} depths differ from the lab's"
    assert np.median(np.abs(e.sharpness - sharpness) / sharpness) < 1e-12
    # frame by frame gives the same as the batch
    one = det.detect(rec.frames[7])
    assert np.array_equal(one.depth, e.depth[7]) and np.array_equal(one.sharpness, e.sharpness[7])


def test_the_labs_window_tables_hold_their_detections(twente):
    """Both kinds of the lab's window table (bounds; and centre and width in its older tool)
    read, each holding the lab's detections made with it (on its samples, from the second to the
    second-to-last: a window's last sample can lie up to a step past its upper bound)."""
    for folder, windows, detections, speed in TRIALS:
        w = read_window_table(twente / folder / windows)
        lab, _ = read_lab_detections(twente / folder / detections)
        step = speed * 1e3 / 1e8
        assert np.all((lab >= w[:, 0] + 2 * step - 1e-9) & (lab < w[:, 1] + step)), folder
        k = (lab - w[:, 0]) / step
        assert np.abs(k - np.round(k)).max() < 1e-6, folder
    # the INI's windows are not the ones the test2 detections used (the tool's sliders moved some)
    ini = ev.amode.Brace.from_ini(twente / "test2_static" / "transducerconfig_default.ini")
    table = read_window_table(twente / "test2_static" / "static_windowUS.mat")
    assert not np.allclose(ini.windows, table) and np.allclose(ini.windows[:15], table[:15])


def _lab_steps(line: np.ndarray, lo: float, hi: float, step: float, rate: float) -> tuple[float, float]:
    """The lab's steps with scipy: its MATLAB designfilt / filtfilt (6 samples of odd padding for
    one section) / envelope(x, 30, 'rms') (14 before, 15 after, cut at the ends) / findpeaks."""
    bh, ah = ss.cheby1(2, 0.2, 3.5e6, btype="highpass", fs=rate)
    bl, al = ss.cheby1(2, 0.3, 10e6, btype="lowpass", fs=rate)
    a, b = int(np.floor(lo / step + 1)), int(np.floor(hi / step + 1))
    x = line[a - 1 : b].astype(float)
    h = ss.filtfilt(bh, ah, x, padtype="odd", padlen=6)
    m = h.mean()
    cs = np.concatenate([[0.0], np.cumsum((h - m) ** 2)])
    i = np.arange(len(x))
    s, e = np.maximum(i - 14, 0), np.minimum(i + 16, len(x))
    env = np.sqrt((cs[e] - cs[s]) / (e - s)) + m
    smooth = ss.filtfilt(bl, al, env, padtype="odd", padlen=6)
    peaks, _ = ss.find_peaks(smooth)
    if len(peaks) == 0:
        return np.nan, 0.0
    j = peaks[np.argmax(smooth[peaks])]
    return lo + (j + 1) * step, smooth[j]


def test_the_method_is_the_labs_steps_on_simulated_rf():
    """Without the lab's data: frames of noisy RF with pulses at random depths, the lab's steps
    written out with scipy give the same depths and sharpness, for windows of many lengths and
    offsets."""
    rng = np.random.default_rng(5)
    rate, step = 50e6, 1540e3 / (2 * 50e6)
    n, samples = 12, 1500
    frames = []
    t = np.arange(samples) / rate
    for _ in range(4):
        f = rng.normal(0, 40, (n, samples))
        for line in f:
            for _ in range(3):
                c, amp = rng.uniform(80, 1400) / rate, rng.uniform(200, 3000)
                line += amp * np.sin(2 * np.pi * 7.5e6 * (t - c)) * np.exp(-(((t - c) * 5e6) ** 2))
        frames.append(np.round(f).astype(np.int16))
    frames = np.stack(frames)
    lo = rng.uniform(0.5, 8.0, n)
    w = np.stack([lo, lo + rng.uniform(0.3, 9.0, n)], 1)
    e = ev.amode.EchoDetector(rate, 1540, "twente", windows=w).detect_many(frames)
    for k in range(len(frames)):
        for i in range(n):
            d, s = _lab_steps(frames[k, i], *w[i], step, rate)
            assert abs(e.depth[k, i] - d) < 1e-9 and abs(e.sharpness[k, i] - s) <= 1e-9 * abs(s), (k, i)


def test_bad_input_to_the_labs_method_is_refused_with_a_reason(tmp_path):
    w = np.array([[2.0, 5.0]] * 3)
    with pytest.raises(ValueError, match="needs the lab's windows"):
        ev.amode.EchoDetector(50e6, 1540, "twente")
    with pytest.raises(ValueError, match="tgc, threshold do not apply"):
        ev.amode.EchoDetector(50e6, 1540, "twente", windows=w, threshold=3.0, tgc=0.1)
    with pytest.raises(ValueError, match="finite windows"):
        ev.amode.EchoDetector(50e6, 1540, "twente", windows=[[2.0, np.inf]] * 3)
    with pytest.raises(ValueError, match="past the line"):
        ev.amode.EchoDetector(50e6, 1540, "twente", windows=w).detect(np.zeros((3, 200), np.int16))
    with pytest.raises(ValueError, match="more than 6"):
        ev.amode.EchoDetector(50e6, 1540, "twente", windows=[[2.0, 2.05]] * 3)
    with pytest.raises(ValueError, match="one line per window"):
        ev.amode.EchoDetector(50e6, 1540, "twente", windows=w).detect(np.zeros((4, 1500), np.int16))
    with pytest.raises(ValueError, match="above 20 MHz"):
        ev.amode.EchoDetector(15e6, 1540, "twente", windows=w)
    # the lab's files: damaged, or of another kind
    bad = tmp_path / "bad.mat"
    bad.write_bytes(b"MATLAB 5.0 MAT-file" + b"\0" * 300)
    with pytest.raises(FormatError):
        read_window_table(bad)
    with pytest.raises(FormatError):
        read_lab_detections(bad)
    import scipy.io

    plain = tmp_path / "plain.mat"
    scipy.io.savemat(plain, {"x": np.ones(3)})
    with pytest.raises(FormatError, match="no MATLAB object"):
        read_window_table(plain)
    with pytest.raises(FormatError, match="no allpeaks"):
        read_lab_detections(plain)


def test_the_mocap_trials_holder_table_holds_its_windows(twente):
    """The example code's holder table (transducerconfig.csv) carries the mocap trial's windows:
    centred on WindowPosition, WindowWidth wide, equal to the trial's window table, so the lab's
    detections of that trial come again from the brace alone."""
    d = twente / "mocap_testAmode2"
    brace = ev.amode.Brace.from_table(d / "transducerconfig.csv")
    assert brace.has_poses and len(brace) == 30
    assert np.allclose(brace.windows, read_window_table(d / "guillaume_test1_window.mat"), atol=1e-12)
    rec = ev.amode.read_recording(d)
    lab, _ = read_lab_detections(d / "guillaume_test1_depth.mat")
    e = ev.amode.EchoDetector(50e6, 1500.0, "twente", windows=brace.windows).detect_many(rec.frames[:50])
    assert np.abs(e.depth - lab[:50]).max() < 1e-9
