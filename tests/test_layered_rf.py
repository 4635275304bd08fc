"""Echo validity on the third RF simulator (tests/layered_rf.py, built apart from simulate_rf and
benches/rf_tissue.py): what holds there (benches/RESULTS.md, "A third simulator")."""

from __future__ import annotations

import echovox as ev
import layered_rf
import numpy as np
from test_model_gate import brace_with_beams_away


def test_the_layered_simulator_places_bone_where_its_layers_say():
    """The bone's depth is the layers' round trip at the quoted sound speed, and the line shows its
    echo there: the envelope's strongest peak beyond the skin lies within 0.5 mm of it."""
    rng = np.random.default_rng(0)
    line = layered_rf.Line(gel=0.5, skin=1.5, fat=2.0, muscle=6.0)
    rf, depth = layered_rf.line_rf(line, rng)
    speeds = [layered_rf.LAYERS[k][0] for k in ("gel", "skin", "fat", "muscle")]
    t = sum(2 * h * 1e-3 / c for h, c in zip((0.5, 1.5, 2.0, 6.0), speeds))
    assert abs(depth - t * layered_rf.SPEED / 2 * 1e3) < 1e-9
    env = ev.amode.windows.envelopes(rf[None], 50e6)[0]
    d = (np.arange(len(env)) + 1) * layered_rf.SPEED * 1e3 / (2 * layered_rf.FS)
    beyond = d > 4.0
    assert abs(d[beyond][np.argmax(env[beyond])] - depth) < 0.5
    lost, none = layered_rf.line_rf(line, rng, contact=False)
    assert np.isnan(none) and np.abs(lost[d > 6.0]).max() < 60  # an air gap: nothing past the face's ringing


def test_found_windows_and_the_noise_floor_on_the_third_simulator():
    """60 frames, the contact lost at frame 30 on 4 lines: the found windows hold the true bone depth
    in >= 95% of the frames, the lab's method with the floor rule keeps >= 99% of the bone echoes
    valid (within 1 mm) and calls the lost contact invalid in >= 95% of the frames after it. Lines
    that never meet bone (soft-tissue interfaces only) are not recognised: the RESULTS say so."""
    rf, truth, g = layered_rf.recording(frames=60, loss_frame=30, seed=4)
    found = ev.amode.find_windows(rf[:30], 50e6, layered_rf.SPEED)
    for i in g["bone"]:
        assert np.mean((truth[:, i] >= found.windows[i, 0]) & (truth[:, i] <= found.windows[i, 1])) >= 0.95
    det = ev.amode.EchoDetector(50e6, layered_rf.SPEED, "twente", windows=found.windows, noise_floor=found.floor)
    e = det.detect_many(rf)
    has = np.isfinite(truth)
    assert (e.valid & (np.abs(e.depth - truth) < 1.0))[has].mean() >= 0.99
    assert 1 - e.valid[35:, g["lost"]].mean() >= 0.95


def test_the_floor_and_the_model_gate_on_the_third_simulator():
    """The layers under a brace on the swinging sample bone: 2 beams turned away (never bone), 2
    losing contact at frame 30 of 60. The lab's method in the brace's windows with the floor rule,
    through Pipeline with the model gate: >= 95% of the frames without a bone echo invalid (both
    kinds), >= 99% of the bone echoes valid; without the gate the never-bone lines pass."""

    from echovox import transforms as tf
    from echovox.demo.amode import swing

    model, brace, rest = brace_with_beams_away(12, 2)
    _, poses = swing(rest, 60)
    lost, never = [4, 9], [12, 13]
    rf, truth = layered_rf.on_bone(model, brace, poses, lost=lost, loss_frame=30, seed=3)
    assert np.isnan(truth[:, never]).all() and np.isnan(truth[30:, lost]).all() and np.isfinite(truth[:, :4]).all()
    floor = ev.amode.find_windows(rf[:30], 50e6, layered_rf.SPEED).floor
    windows = np.minimum(brace.windows, 22.5)
    valid = {}
    for gate in (None, 2.0):
        det = ev.amode.EchoDetector(50e6, layered_rf.SPEED, "twente", windows=windows, noise_floor=floor)
        tracker = ev.BoneTracker(model, tf.invert(rest), kernel="tukey", kernel_scale=2.0)
        r = ev.amode.Pipeline(brace, det, tracker, gate=gate).process_many(rf, np.arange(60) / 100.0)
        valid[gate] = r.echoes.valid
        assert r.states.statuses.count("tracked") >= 57
    v, has = valid[2.0], np.isfinite(truth)
    assert 1 - v[:, never].mean() >= 0.95 and 1 - v[35:, lost].mean() >= 0.95 and v[has].mean() >= 0.99
    assert valid[None][:, never].mean() > 0.3  # the floor alone does not see that those lines meet no bone
