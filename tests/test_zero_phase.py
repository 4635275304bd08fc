"""Zero-phase echo detection: the filtered lines and envelopes equal scipy.signal.sosfiltfilt's,
and with them the peak method needs no offset calibration for a symmetric pulse (the causal
filters' 0.39 mm is gone) on simulated frames of a bone."""

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt

import echovox as ev
from echovox.demo import sample_bone

FS = 50e6


def reference(x, highpass, lowpass, tgc, ring_down=2.0, speed=1590.0):
    step = speed * 1e3 / (2 * FS)
    n = np.arange(x.shape[1])
    gain = np.where(n < np.ceil(ring_down / step), 0.0, 10 ** (tgc * n * step / 20))
    y = (
        sosfiltfilt(butter(2, highpass, "highpass", fs=FS, output="sos"), x, axis=1)
        if highpass > 0
        else x.astype(float)
    )
    y = y * gain
    return y, sosfiltfilt(butter(4, lowpass, fs=FS, output="sos"), np.abs(y), axis=1)


@pytest.mark.parametrize("highpass, lowpass, tgc", [(3.5e6, 1e6, 0.0), (2e6, 1.5e6, 0.08), (0.0, 1e6, 0.0)])
def test_filtered_lines_equal_sosfiltfilt(highpass, lowpass, tgc):
    rng = np.random.default_rng(1)
    x = rng.normal(0, 200, (11, 900))
    x[:, 400:440] += 4000 * np.sin(np.arange(40) * 2 * np.pi * 5e6 / FS)
    ref_y, ref_e = reference(x, highpass, lowpass, tgc)
    for frame in (x, x.astype(np.float32), np.round(x).astype(np.int16)):
        d = ev.amode.EchoDetector(FS, method="peak", highpass=highpass, lowpass=lowpass, tgc=tgc, zero_phase=True)
        y, e = d.filtered(frame)
        ry, re = reference(np.asarray(frame, float), highpass, lowpass, tgc)
        assert np.abs(y - ry).max() <= 1e-12 * np.abs(ry).max() and np.abs(e - re).max() <= 1e-12 * np.abs(re).max()
    # the Hilbert envelope is of the zero-phase signal
    y, _ = ev.amode.EchoDetector(
        FS, envelope="hilbert", highpass=highpass, lowpass=lowpass, tgc=tgc, zero_phase=True
    ).filtered(x)
    assert np.abs(y - ref_y).max() <= 1e-12 * np.abs(ref_y).max()
    causal, _ = ev.amode.EchoDetector(FS, highpass=highpass, lowpass=lowpass, tgc=tgc).filtered(x)
    if highpass > 0:
        assert np.abs(causal - ref_y).max() > 1e-3 * np.abs(ref_y).max()  # the causal path is another filter


def test_zero_phase_peak_needs_no_offset():
    v, f = sample_bone(length=60.0, sections=30, around=24)
    model = ev.SurfaceModel(v, f)
    brace, bone_to_brace = ev.amode.brace_on_bone(model, n=30, seed=3)
    frames = [ev.amode.simulate_rf(brace, model, bone_to_brace, seed=k) for k in range(8)]
    err = {}
    for zero_phase in (False, True):
        d = ev.amode.EchoDetector(FS, method="peak", zero_phase=zero_phase)
        e = []
        for fr in frames:
            r = d.detect(fr.frame)
            ok = fr.hit & r.valid
            assert ok.sum() >= 0.9 * fr.hit.sum()
            e += list((r.depth - fr.depth)[ok])
        err[zero_phase] = (np.median(e), np.std(e))
    assert 0.3 < err[False][0] < 0.5  # the causal filters' delay
    assert abs(err[True][0]) < 0.01 and err[True][1] < 0.03, err


def test_zero_phase_needs_lines_longer_than_its_padding():
    with pytest.raises(ValueError, match="longer than 15 samples"):
        ev.amode.EchoDetector(FS, zero_phase=True).detect(np.zeros((2, 12)))
    with pytest.raises(TypeError, match="zero_phase"):
        ev.amode.EchoDetector(FS, zero_phase="yes")


def test_recording_relative_validity_on_an_independent_tissue_simulator():
    """benches/rf_tissue.py: tissue interfaces, speckle, attenuation, bone with its shadow, 30% of
    the lines without bone. Without the recording's levels (relative=0) a soft-tissue interface
    passes as bone in about a quarter of those lines; by default fewer than 5% do, and at least
    99% of the bone echoes stay valid at 20 dB."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "rf_tissue", Path(__file__).resolve().parents[1] / "benches" / "rf_tissue.py"
    )
    sim = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sim)
    data = sim.frames(32, seed=7)
    off = sim.rates(ev.amode.EchoDetector(sim.FS, sim.SPEED, relative=0.0), data)
    assert off["absent_valid"] > 0.15 and off["bone_valid"] > 0.99 and off["absent"] > 200
    for method in ("onset", "peak"):
        d = ev.amode.EchoDetector(sim.FS, sim.SPEED, method=method)
        on = sim.rates(d, data)
        assert on["absent_valid"] < 0.05 and on["bone_valid"] >= 0.99, (method, on)
    assert d.bone_level is not None and d.bone_level > 15
    # a recording at once gives what frame by frame gives; the levels are kept until reset
    frames = np.stack([rf for rf, _ in data])
    many = ev.amode.EchoDetector(sim.FS, sim.SPEED).detect_many(frames)
    one = ev.amode.EchoDetector(sim.FS, sim.SPEED)
    assert np.array_equal(many.valid, np.stack([one.detect(rf).valid for rf, _ in data]))
    one.reset_statistics()
    assert one.bone_level is None
    assert np.array_equal(one.detect_many(frames).valid, many.valid)
    assert ev.amode.EchoDetector(sim.FS, sim.SPEED, relative=0.0).bone_level is None
    with pytest.raises(ValueError, match="relative"):
        ev.amode.EchoDetector(sim.FS, relative=1.5)
    with pytest.raises(ValueError, match="history"):
        ev.amode.EchoDetector(sim.FS, history=0)


def test_oblique_bone_echoes_keep_their_validity_against_the_lines_own_level():
    """simulate_rf's beams meet the sample bone at up to steep incidence as it swings: those
    echoes are weak, yet each line's own level keeps them (the frame level alone would drop
    about 15% of them)."""
    from echovox.demo.amode import swing
    from echovox.demo.samples import sample_bone

    bone = ev.SurfaceModel(*sample_bone())
    brace, rest = ev.amode.brace_on_bone(bone, n=26, tilt=3.0, window=4.0, seed=2)
    _, poses = swing(rest, 60)
    frames = np.stack([ev.amode.simulate_rf(brace, bone, p, seed=i).frame for i, p in enumerate(poses)])
    plain = ev.amode.EchoDetector(FS, windows=brace.windows, relative=0.0).detect_many(frames).valid
    levels = ev.amode.EchoDetector(FS, windows=brace.windows).detect_many(frames).valid
    assert not (levels & ~plain).any()
    assert levels.sum() >= 0.97 * plain.sum(), (levels.sum(), plain.sum())
