"""Automatic bone windows (``echovox.amode.find_windows``, ``amode-track --auto-windows``) on the
Twente lab's recordings against the lab's own windows and detections, and the detector's lines
without bone (rows of NaN windows)."""

from __future__ import annotations

import subprocess
import sys

import echovox as ev
import numpy as np
import pytest
from echovox.amode import read_lab_detections, read_window_table
from test_model_gate import brace_with_beams_away, recording
from test_twente import TRIALS

#: per trial, how many of the 15 transducers the lab set windows for (16-30) hold >= 95% of the
#: lab's detections in the found window (measured: benches/RESULTS.md, "Automatic windows")
HELD = {"test2_static": 10, "test2_dorsiflexion": 14, "mocap_testAmode2": 13}


@pytest.fixture(scope="module")
def found(shared_data):
    d = shared_data / "amode" / "twente"
    if not d.is_dir():
        pytest.skip("the Twente lab's recordings are not in ../shared/data/amode/twente")
    out = {}
    for folder, windows, detections, speed in TRIALS:
        rec = ev.amode.read_recording(d / folder)
        first = int(np.searchsorted(rec.timestamps - rec.timestamps[0], 3.0))  # three seconds
        lab, _ = read_lab_detections(d / folder / detections)
        out[folder] = (
            ev.amode.find_windows(rec.frames[:first], 50e6, speed),
            lab,
            read_window_table(d / folder / windows),
        )
    return out


def _held(w, depths):
    return np.mean((depths >= w[0]) & (depths <= w[1])) if np.isfinite(w[0]) else 0.0


@pytest.mark.parametrize("folder", list(HELD))
def test_found_windows_hold_the_labs_detections(found, folder):
    """From the first 3 s: the 15 transducers the lab left at its default window (their lines show
    only the ring-down's tail; its sharpness there 11-230 against 150-1200 on bone) have no bone
    window; of the 15 it set, the found windows (3 mm or wider) hold >= 95% of its detections on
    as many as measured."""
    bw, lab, _ = found[folder]
    assert bw.windows.shape == (30, 2) and not bw.found[:15].any() and bw.found[15:].all()
    assert np.all(bw.windows[15:, 1] - bw.windows[15:, 0] >= 3.0 - 1e-9)
    assert np.isnan(bw.depth[:15]).all() and (bw.level[15:] > 10).all() and (bw.level[:15] == 0).all()
    held = [_held(bw.windows[i], lab[:, i]) for i in range(15, 30)]
    assert sum(h >= 0.95 for h in held) >= HELD[folder], np.round(held, 2)


def test_the_static_trials_misses_are_the_labs_own_changes_of_echo(found):
    """Where the found window of test2_static misses the lab's static detections (21, 23, 25), it
    holds (>= 90%) the lab's dorsiflexion detections of the same transducer instead: the brace was not
    moved between the trials (the same echoes in both), and the lab's two windows do not overlap."""
    s, d = found["test2_static"], found["test2_dorsiflexion"]
    for i in (21, 23, 25):
        assert _held(s[0].windows[i], s[1][:, i]) < 0.05
        assert _held(s[0].windows[i], d[1][:, i]) >= 0.9
        assert min(s[2][i, 1], d[2][i, 1]) - max(s[2][i, 0], d[2][i, 0]) <= 0.25
        ws, wd = s[0].windows[i], d[0].windows[i]
        assert min(ws[1], wd[1]) - max(ws[0], wd[0]) >= 1.5  # the same echo found in both trials


def test_the_detector_leaves_out_lines_without_bone(found):
    """A row of NaN windows: no echo on that line; the other lines exactly as a detector of them
    alone (frame by frame and in a batch, the lab's method and the default)."""
    rng = np.random.default_rng(3)
    frames = rng.normal(0, 30, (6, 5, 1500)).astype(np.int16)
    frames[:, :, 600:620] += (800 * np.sin(np.arange(20))).astype(np.int16)
    w = np.array([[2.0, 12.0], [np.nan, np.nan], [3.0, 11.0], [np.nan, np.nan], [4.0, 10.0]])
    for method, speed in (("twente", 1540.0), ("onset", 1590.0)):
        det = ev.amode.EchoDetector(50e6, speed, method, windows=w)
        alone = ev.amode.EchoDetector(50e6, speed, method, windows=w[[0, 2, 4]])
        e, a = det.detect_many(frames), alone.detect_many(frames[:, [0, 2, 4]])
        assert np.isnan(e.depth[:, [1, 3]]).all() and not e.valid[:, [1, 3]].any()
        assert (e.confidence[:, [1, 3]] == 0).all()
        assert np.array_equal(e.depth[:, [0, 2, 4]], a.depth, equal_nan=True)
        assert np.array_equal(e.valid[:, [0, 2, 4]], a.valid)
        one = ev.amode.EchoDetector(50e6, speed, method, windows=w).detect(frames[2])
        assert np.array_equal(one.depth, e.depth[2], equal_nan=True)
        lines, env = det.filtered(frames[0])
        assert lines.shape == env.shape == (5, 1500) and (env[[1, 3]] == 0).all()
    with pytest.raises(ValueError, match="whole rows"):
        ev.amode.EchoDetector(50e6, windows=[[1.0, np.nan], [2.0, 4.0]])
    with pytest.raises(ValueError, match="every window is NaN"):
        ev.amode.EchoDetector(50e6, windows=[[np.nan, np.nan]])


def test_find_windows_refuses_bad_input():
    f = np.zeros((3, 4, 200), np.int16)
    with pytest.raises(ValueError, match="frames must have shape"):
        ev.amode.find_windows(f[0], 50e6)
    with pytest.raises(ValueError, match="above 8 MHz"):
        ev.amode.find_windows(f, 5e6)
    with pytest.raises(ValueError, match="prominence"):
        ev.amode.find_windows(f, 50e6, prominence=-1)
    with pytest.raises(ValueError, match="finite"):
        ev.amode.find_windows(f, 50e6, width=np.nan)
    bw = ev.amode.find_windows(f, 50e6)  # silence: no bone anywhere
    assert not bw.found.any() and np.isnan(bw.windows).all() and len(bw) == 4


def test_amode_track_auto_windows_on_the_labs_recording(shared_data, tmp_path):
    """The command on test2_dorsiflexion's folder with a 30-transducer brace: it finds the windows
    from the first 2 s, leaves out the 15 lines without bone, writes windows_found.txt and
    tracks."""
    rf = shared_data / "amode" / "twente" / "test2_dorsiflexion"
    if not rf.is_dir():
        pytest.skip("the Twente lab's recordings are not in ../shared/data/amode/twente")
    import trimesh
    from echovox.demo.samples import sample_bone

    v, f = sample_bone()
    trimesh.Trimesh(v, f, process=False).export(tmp_path / "bone.stl")
    brace, rest = ev.amode.brace_on_bone(ev.SurfaceModel(v, f), n=30, seed=1)
    brace.to_json(tmp_path / "brace.json")
    np.savetxt(tmp_path / "init.txt", rest)
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-m", "echovox", "amode-track", str(rf), "--brace", str(tmp_path / "brace.json")]
        + ["--mesh", str(tmp_path / "bone.stl"), "--init-bone-to-brace", str(tmp_path / "init.txt")]
        + ["--auto-windows", "2", "--speed-of-sound", "1540", "--output-dir", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "automatic windows from" in r.stdout and "bone on 15 of 30 transducers" in r.stdout
    table = np.loadtxt(out / "windows_found.txt")
    assert table.shape == (30, 6) and np.isnan(table[:15, 1]).all() and np.isfinite(table[15:, 1:3]).all()
    assert (table[:, 5] > 0).all()
    assert (out / "poses.csv").is_file() and not list(out.glob("*.tmp*"))
    # the lab's method with the floor rule and the model gate: this brace's geometry is not the lab's,
    # so the gate keeps no echo, and the command says so instead of printing a residual of nothing
    r = subprocess.run(
        [sys.executable, "-m", "echovox", "amode-track", str(rf), "--brace", str(tmp_path / "brace.json")]
        + ["--mesh", str(tmp_path / "bone.stl"), "--init-bone-to-brace", str(tmp_path / "init.txt")]
        + ["--auto-windows", "2", "--method", "twente", "--model-gate", "2", "--speed-of-sound", "1540"]
        + ["--output-dir", str(tmp_path / "gated"), "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "no frame tracked" in r.stdout and "check the windows" in r.stdout and "nan" not in r.stdout


def test_found_windows_hold_the_true_depth_on_simulated_rf():
    """simulate_rf's swinging sample bone at 40 dB (bone 11-44 times the envelope's floor, as on
    the lab's recordings): every beam on the bone gets a window holding its true depth in >= 95%
    of the frames, the two beams turned away from it none. At the simulator's default 20 dB no
    line passes (benches/RESULTS.md)."""

    from echovox.demo.amode import swing

    model, brace, rest = brace_with_beams_away(12, 2)
    _, poses = swing(rest, 150)
    sims = [ev.amode.simulate_rf(brace, model, p, seed=i, snr=40.0) for i, p in enumerate(poses)]
    rf, truth = np.stack([s.frame for s in sims]), np.array([s.depth for s in sims])
    bw = ev.amode.find_windows(rf, 50e6, 1590.0)
    assert bw.found[:12].all() and not bw.found[12:].any()
    held = [np.mean((truth[:, i] >= bw.windows[i, 0]) & (truth[:, i] <= bw.windows[i, 1])) for i in range(12)]
    assert min(held) >= 0.95, np.round(held, 2)
    quiet = ev.amode.find_windows(
        np.stack([ev.amode.simulate_rf(brace, model, p, seed=i).frame for i, p in enumerate(poses[:40])]), 50e6, 1590.0
    )
    assert not quiet.found.any()  # 20 dB: nothing stands 10 times the floor


@pytest.mark.parametrize("folder", list(HELD))
def test_the_noise_floor_keeps_the_labs_bone_lines_valid(found, shared_data, folder):
    """The lab's method in the found windows, an echo valid at 3 times its line's floor: >= 99% of
    the frames of the 15 bone lines valid in every trial (the unused lines left out: none)."""
    speed = dict((t[0], t[3]) for t in TRIALS)[folder]
    rec = ev.amode.read_recording(shared_data / "amode" / "twente" / folder)
    bw = found[folder][0]
    e = ev.amode.EchoDetector(50e6, speed, "twente", windows=bw.windows, noise_floor=bw.floor).detect_many(rec.frames)
    assert not e.valid[:, :15].any() and e.valid[:, 15:].mean() >= 0.99


def test_a_lost_contact_is_invalid_by_the_noise_floor():
    """simulate_rf at 40 dB (test_model_gate's recording): 3 lines lose their bone echo at frame 60
    of 120 (tissue RF only after), 2 beams never meet bone. Windows and floors found from the first
    60 frames; the lab's method with the floor rule: the lost lines invalid in >= 95% of the frames
    after, the never-bone lines left out, >= 98% of the bone echoes it finds within 1 mm valid
    (benches/RESULTS.md: the rest are oblique-incidence echoes under 2 times the floor)."""
    loss = 60
    model, brace, rest, poses, rf, truth, lost = recording(120, loss, snr=40.0)
    bw = ev.amode.find_windows(rf[:loss], 50e6, 1590.0)
    assert not bw.found[26:].any() and bw.found[lost].all()
    e = ev.amode.EchoDetector(50e6, 1590.0, "twente", windows=bw.windows, noise_floor=bw.floor).detect_many(rf)
    assert 1 - e.valid[loss + 2 :, lost].mean() >= 0.95 and not e.valid[:, 26:].any()
    near = np.isfinite(truth) & (np.abs(e.depth - truth) < 1.0)
    assert e.valid[near].mean() >= 0.98
    # without the floor rule the lab's method calls every lost frame valid
    plain = ev.amode.EchoDetector(50e6, 1590.0, "twente", windows=bw.windows).detect_many(rf)
    assert plain.valid[loss:, lost].all()


def test_the_noise_floor_refuses_bad_input():
    w = [[2.0, 5.0], [3.0, 6.0]]
    with pytest.raises(ValueError, match="is for method 'twente'"):
        ev.amode.EchoDetector(50e6, windows=w, noise_floor=[1.0, 1.0])
    with pytest.raises(ValueError, match="one level > 0 per window"):
        ev.amode.EchoDetector(50e6, 1540, "twente", windows=w, noise_floor=[1.0])
    with pytest.raises(ValueError, match="one level > 0 per window"):
        ev.amode.EchoDetector(50e6, 1540, "twente", windows=w, noise_floor=[1.0, 0.0])
    with pytest.raises(ValueError, match="min_level must be > 0"):
        ev.amode.EchoDetector(50e6, 1540, "twente", windows=w, noise_floor=[1.0, 1.0], min_level=0.0)


def test_amode_track_auto_windows_on_rf_without_a_bone_echo(tmp_path):
    """The demo's recording at 20 dB, where no line's echo stands 10 times its floor: one line on
    stderr naming what to do, exit 2, no output folder left."""
    from echovox.demo.amode import run_amode_demo

    r = run_amode_demo(tmp_path, frames=40, quiet=True)
    import shlex

    out = tmp_path / "auto"
    p = subprocess.run(
        [sys.executable, "-m", "echovox"]
        + shlex.split(r["command"])[1:]
        + ["--auto-windows", "--output-dir", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "no transducer's line holds a bone echo" in p.stderr
    assert not out.exists()
