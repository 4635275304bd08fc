"""Temporal calibration: PLUS's water-tank recordings (TrackerLagSec -0.0648266 s, tolerance
5 ms; the per-frame lines of LineSegmentationResultsBaseline.xml) and rendered sweeps with a
known lag, clean and with speckle, reverberation and dropped frames."""

import re

import cv2
import numpy as np
import pytest

import echovox.io as io
from echovox import transforms as tf
from echovox.calibration import find_line, temporal
from echovox.io import TrackedSequence


@pytest.fixture(scope="module")
def water_tank(plus_images):
    return {
        "video": io.read_sequence(plus_images / "WaterTankBottomTranslationVideoBuffer.igs.mha"),
        "tracker": io.read_sequence(plus_images / "WaterTankBottomTranslationTrackerBuffer.igs.mha"),
        "trimmed": io.read_sequence(plus_images / "WaterTankBottomTranslationTrackerBuffer-trimmed.igs.mha"),
        "baseline": (plus_images / "TemporalCalibrationResultsBaseline.xml").read_text(),
        "lines": (plus_images / "LineSegmentationResultsBaseline.xml").read_text(),
    }


def test_plus_water_tank_gives_plus_tracker_lag(water_tank):
    plus_lag = float(re.search(r'TrackerLagSec="([^"]+)"', water_tank["baseline"]).group(1))
    assert plus_lag == pytest.approx(-0.0648266)
    for tracker in ("tracker", "trimmed"):
        r = temporal(water_tank[tracker], water_tank["video"])
        assert abs(r.lag - plus_lag) < 0.005  # PLUS's own tolerance
        assert r.error_mm < 2.0 and r.max_error_mm < 6.0
        assert np.isfinite(r.lines[:, 0]).all() and len(r.video_signal) == len(water_tank["video"])
        assert (
            len(r.lags) == len(r.metric) and -0.1 < r.metric.max() < 0
        )  # normalised mean squared difference at the lag


def test_reflector_lines_match_plus_line_segmentation(water_tank):
    rows = re.findall(
        r'Index="(\d+)" SegmentationStatus="OK" LineOriginPointPx="([^"]*)" LineDirectionVectorPx="([^"]*)"',
        water_tank["lines"],
    )
    assert len(rows) == 201
    dy, da = [], []
    for index, origin, direction in rows:
        o, d = np.array(origin.split(), float), np.array(direction.split(), float)
        line = find_line(water_tank["video"].images[int(index)], (225, 40, 350, 510))  # PLUS's test's rectangle
        x = 400.0
        dy.append(line[1] + (x - line[0]) / line[2] * line[3] - (o[1] + (x - o[0]) / d[0] * d[1]))
        da.append(np.degrees(np.arctan2(line[3], line[2]) - np.arctan2(d[1], d[0])))
    dy, da = np.abs(dy), np.abs(da)
    assert np.median(dy) < 1.0 and np.percentile(dy, 95) < 2.5 and dy.max() < 4.0
    assert np.median(da) < 0.5 and da.max() < 2.5


def sweep(lag, seed=0, hard=False, n_video=180, video_rate=12.0, tracker_rate=50.0):
    """A probe moved up and down over a tank bottom (a sum of slow sinusoids, 10-25 mm peak to
    peak), the tracker sample stamped t + lag holding the pose the image stamped t shows.
    ``hard`` adds timestamp jitter, blur, speckle, a reverberation and invalid frames."""
    rng = np.random.default_rng(seed)
    freqs, amps, phases = rng.uniform(0.15, 0.6, 3), rng.uniform(3, 7, 3), rng.uniform(0, 2 * np.pi, 3)

    def depth(t):  # mm of the probe above the bottom
        return 30 + sum(a * np.sin(2 * np.pi * f * t + p) for f, a, p in zip(freqs, amps, phases))

    tv = 100.0 + np.arange(n_video) / video_rate + (rng.normal(0, 0.002, n_video) if hard else 0)
    tt = 99.0 + np.arange(int((n_video / video_rate + 2) * tracker_rate)) / tracker_rate
    axis = np.array([0.3, -0.2, 0.93])
    axis /= np.linalg.norm(axis)
    probe = np.stack(
        [tf.from_rotvec([0.1, 0.2, 0.3], [10, 20, 30] + depth(t - lag) * axis + rng.normal(0, 0.05, 3)) for t in tt]
    )
    h, w = 300, 400
    images = np.zeros((n_video, h, w), np.uint8)
    valid = np.ones(n_video, bool)
    xx = np.arange(w)
    for i, t in enumerate(tv):
        y = depth(t) / 0.12 - 150 + 0.05 * (xx - w / 2)  # 0.12 mm/px, the bottom slightly tilted
        yy = np.arange(h)[:, None]
        img = 220 * np.exp(-0.5 * ((yy - y[None]) / 2.0) ** 2)
        if hard:
            img += 60 * np.exp(-0.5 * ((yy - 2 * y[None] + 60) / 3.0) ** 2)  # a weaker reverberation below
            img = cv2.GaussianBlur(img, (0, 0), 1.0) * rng.rayleigh(0.8, img.shape) + rng.rayleigh(8, img.shape)
            if i % 25 == 7:
                valid[i] = False
                img[:] = 0
        images[i] = np.clip(img, 0, 255).astype(np.uint8)
    video = TrackedSequence(images=images, timestamps=tv, image_valid=valid)
    tracker = TrackedSequence(
        images=np.zeros((len(tt), 0, 0), np.uint8),
        timestamps=tt,
        transforms={"ProbeToTracker": probe, "ReferenceToTracker": np.broadcast_to(np.eye(4), (len(tt), 4, 4)).copy()},
    )
    return tracker, video


@pytest.mark.parametrize("lag", [-0.0648, 0.0, 0.137])
def test_rendered_sweeps_give_their_lag(lag):
    tracker, video = sweep(lag, seed=1)
    r = temporal(tracker, video)
    assert abs(r.lag - lag) < 0.002
    tracker, video = sweep(lag, seed=2, hard=True)
    r = temporal(tracker, video)
    assert abs(r.lag - lag) < 0.004
    assert np.isnan(r.lines[7, 0]) and np.isfinite(r.lines[8, 0])  # the invalid frame is left out


def test_temporal_refuses_bad_input():
    tracker, video = sweep(0.0, n_video=40)
    with pytest.raises(TypeError, match="tracker_sequence"):
        temporal(np.zeros(3), video)
    with pytest.raises(ValueError, match="max_lag"):
        temporal(tracker, video, max_lag=0)
    with pytest.raises(ValueError, match="resolution must be at least"):
        temporal(tracker, video, resolution=1e-7)
    with pytest.raises(ValueError, match="holds no images"):
        temporal(tracker, tracker)
    with pytest.raises(ValueError, match="cannot resolve ProbeToReference"):
        temporal(video, video)
    late = TrackedSequence(images=tracker.images, timestamps=tracker.timestamps + 1000, transforms=tracker.transforms)
    with pytest.raises(ValueError, match="overlap"):
        temporal(late, video)
    still = TrackedSequence(
        images=tracker.images,
        timestamps=tracker.timestamps,
        transforms={
            "ProbeToTracker": np.broadcast_to(np.eye(4), tracker.transforms["ProbeToTracker"].shape).copy(),
            "ReferenceToTracker": tracker.transforms["ReferenceToTracker"],
        },
    )
    with pytest.raises(ValueError, match="moves 0.00 mm"):
        temporal(still, video)
    dark = TrackedSequence(images=np.zeros_like(video.images), timestamps=video.timestamps)
    with pytest.raises(ValueError, match="line was found in 0 of"):
        temporal(tracker, dark)
    with pytest.raises(ValueError, match="leaves no image"):
        find_line(video.images[0], (1000, 0, 10, 10))
