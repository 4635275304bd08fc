"""Echo validity from the registered bone model (``Pipeline(gate=)``): beams that miss the bone
and lines that lose their bone echo mid-recording are dropped, the bone echoes kept."""

from __future__ import annotations

from dataclasses import replace

import echovox as ev
import numpy as np
import pytest
from echovox import transforms as tf
from echovox.demo.amode import swing
from echovox.demo.samples import sample_bone


def brace_with_beams_away(on_bone: int = 26, away: int = 2):
    """The sample bone's model, a brace of ``on_bone`` beams on it (brace_on_bone, seed 2) and
    ``away`` more (copies of the first ones) turned away from it, which never meet bone; and the
    bone's resting pose in the brace."""
    model = ev.SurfaceModel(*sample_bone())
    brace, rest = ev.amode.brace_on_bone(model, n=on_bone, tilt=3.0, window=4.0, seed=2)
    turned = [
        replace(t, id=100 + t.id, local_to_brace=t.local_to_brace @ tf.from_rotvec([np.pi, 0, 0]))
        for t in brace.transducers[:away]
    ]
    return model, ev.amode.Brace(brace.transducers + turned, "brace", brace.frequency), rest


# validity led by the model: the gate decides (0.5 mm), a low threshold, no recording levels
# and no dominance rule (a strong echo outside the window does not void the one in it)
# (benches/RESULTS.md, "Echo validity from the registered bone model": the rule for noisy RF)
MODEL_LED = (dict(threshold=3.0, relative=0.0, dominance=0.0), 0.5)


def recording(frames=60, loss=25, snr=20.0, seed=0):
    """simulate_rf's swinging sample bone, 26 beams on it plus 2 turned away from it (never
    bone), and 3 lines whose bone echo is gone from frame ``loss`` on (tissue RF: the bone moved
    300 mm away for them); ``seed`` picks the frames' noise."""
    return recording_with_snr(frames, loss, snr, seed)[:7]


def recording_with_snr(frames=60, loss=25, snr=20.0, seed=0):
    """``recording``'s seven and each line's bone echo over the noise in each frame (the echo's
    peak amplitude over the noise RMS, simulate_rf's truth; NaN where the line has no bone)."""
    model, brace, rest = brace_with_beams_away()
    _, poses = swing(rest, frames)
    lost = [5, 12, 19]
    rf, truth, echo = [], [], []
    for i, p in enumerate(poses):
        s = ev.amode.simulate_rf(brace, model, p, seed=seed * 100_000 + i, snr=snr)
        f, d = s.frame.copy(), s.depth.copy()
        if i >= loss:
            f[lost] = ev.amode.simulate_rf(
                brace, model, tf.from_rotvec([0, 0, 0], [0, 0, 300.0]) @ p, seed=seed * 100_000 + 10_000 + i, snr=snr
            ).frame[lost]
            d[lost] = np.nan
        rf.append(f)
        truth.append(d)
        echo.append(np.where(np.isfinite(d), s.amplitude / s.noise, np.nan))
    return model, brace, rest, poses, np.stack(rf), np.array(truth), lost, np.array(echo)


def test_the_model_gate_drops_lines_without_bone_and_keeps_the_bone_echoes():
    model, brace, rest, poses, rf, truth, lost = recording()
    has = np.isfinite(truth)
    assert np.isnan(truth[:, 26:]).all() and np.isnan(truth[25:, lost]).all()
    t = np.arange(len(rf)) / 100.0
    out = {}
    for gate in (None, 2.0):
        det = ev.amode.EchoDetector(50e6, windows=brace.windows)
        det.calibrate_offset(rf[:10], truth[:10])
        det.reset_statistics()
        pipe = ev.amode.Pipeline(
            brace, det, ev.BoneTracker(model, tf.invert(rest), kernel="tukey", kernel_scale=2.0), gate=gate
        )
        out[gate] = pipe.process_many(rf, t)
    gated, plain = out[2.0], out[None]
    v = gated.echoes.valid
    assert not v[:, 26:].any() and not v[30:, lost].any()  # never bone, and lost for 5 frames or more: all invalid
    bone = lambda r: r.echoes.valid & has & (np.abs(r.echoes.depth - truth) < 1.0)  # noqa: E731
    assert bone(gated).sum() >= 0.99 * bone(plain).sum()
    assert gated.states.statuses.count("tracked") == len(rf)
    err = np.linalg.norm(tf.invert(gated.states.transform)[:, :3, 3] - poses[:, :3, 3], axis=1)
    assert np.median(err) < 0.2
    # frame by frame gives the same
    det = ev.amode.EchoDetector(50e6, windows=brace.windows, offset=pipe.detector.offset)
    one = ev.amode.Pipeline(
        brace, det, ev.BoneTracker(model, tf.invert(rest), kernel="tukey", kernel_scale=2.0), gate=2.0
    )
    states = [one.process(rf[k], t[k]) for k in range(len(rf))]
    assert np.allclose(np.array([s.transform for s in states]), gated.states.transform)


def test_a_bad_gate_is_refused():
    model = ev.SurfaceModel(*sample_bone())
    brace, rest = ev.amode.brace_on_bone(model, n=12)
    with pytest.raises(ValueError, match="gate must be > 0"):
        ev.amode.Pipeline(
            brace, ev.amode.EchoDetector(50e6, windows=brace.windows), ev.BoneTracker(model, tf.invert(rest)), gate=0.0
        )


def test_validity_led_by_the_model_holds_on_noisy_rf_for_every_echo_above_the_noise():
    # simulate_rf's default 20 dB: a quarter of the bone echoes stand under 4 times the noise RMS
    # (oblique beams), where no rule can tell them from noise in one frame; the others must stay
    # valid, and the lines without bone must not
    model, brace, rest, poses, rf, truth, lost, echo = recording_with_snr(60, 25, 20.0)
    has = np.isfinite(truth)
    settings, gate = MODEL_LED
    det = ev.amode.EchoDetector(50e6, windows=np.minimum(brace.windows, 23.0), **settings)
    det.calibrate_offset(rf[:10], truth[:10])
    det.reset_statistics()
    tracker = ev.BoneTracker(model, tf.invert(rest), kernel="tukey", kernel_scale=2.0)
    r = ev.amode.Pipeline(brace, det, tracker, gate=gate).process_many(rf, np.arange(len(rf)) / 100.0)
    v = r.echoes.valid
    assert not v[:, 26:].any()  # never bone
    assert 1 - v[30:, lost].mean() >= 0.95  # contact lost 5 frames before or more
    strong = has & (echo >= 4.0)
    assert 0.6 < strong.sum() / has.sum() < 0.9
    assert (v & (np.abs(r.echoes.depth - truth) < 1.0))[strong].mean() >= 0.99
    assert r.states.statuses.count("tracked") == len(rf)
    # without the model, the same settings let the lines without bone through
    plain = ev.amode.EchoDetector(50e6, windows=np.minimum(brace.windows, 23.0), offset=det.offset, **settings)
    e = plain.detect_many(rf)
    assert e.valid[30:, lost].mean() > 0.15 and e.valid[:, 26:].mean() > 0.5
