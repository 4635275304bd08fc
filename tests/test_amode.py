"""echovox.amode: echo detection, brace geometry and files, the RF simulator and the pipeline
from RF frames to bone poses (on echovox's own sample bone, and on the VHF tibia)."""

import numpy as np
import pytest
import scipy.signal as ss

import echovox as ev
from echovox import transforms as tf
from echovox.amode import Brace, EchoDetector, Transducer
from echovox.io import FormatError
from echovox.demo.samples import sample_bone


@pytest.fixture(scope="module")
def bone():
    return ev.SurfaceModel(*sample_bone())


@pytest.fixture(scope="module")
def tibia(shared_data):
    return ev.SurfaceModel.from_file(shared_data / "meshes" / "VHF_Left_Bone_Tibia_smooth.stl")


def test_the_filters_are_scipys_butterworth_filters():
    rng = np.random.default_rng(0)
    frame = rng.normal(size=(5, 1500)) * 100
    det = EchoDetector(50e6, ring_down=0.0)
    signal, envelope = det.filtered(frame)
    hp = ss.butter(2, 3.5e6, "highpass", fs=50e6, output="sos")
    lp = ss.butter(4, 1e6, fs=50e6, output="sos")
    want = ss.sosfilt(hp, frame, axis=1)
    assert np.allclose(signal, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
    want_env = ss.sosfilt(lp, np.abs(want), axis=1)
    assert np.allclose(envelope, want_env, rtol=1e-9, atol=1e-9 * want_env.max())
    # the analytic envelope against scipy's (FFT) Hilbert transform, away from the line's ends
    sig, env = EchoDetector(50e6, ring_down=0.0, envelope="hilbert").filtered(frame)
    ref = np.abs(ss.hilbert(sig, axis=1))
    assert np.median(np.abs(env[:, 100:-100] - ref[:, 100:-100])) < 0.05 * np.median(ref)


def test_depths_at_20_db_and_perpendicular_incidence_are_within_a_tenth_of_a_millimetre(bone):
    brace, rest = ev.amode.brace_on_bone(bone, window=4.0)
    sims = [ev.amode.simulate_rf(brace, bone, rest, snr=20.0, seed=s) for s in range(30)]
    assert np.nanmax(np.concatenate([s.incidence for s in sims])) < 1.0
    frames, truth = np.stack([s.frame for s in sims]), np.stack([s.depth for s in sims])
    for method, kw in (("onset", {}), ("peak", {}), ("matched", {"template": ev.amode.gaussian_pulse(7.5e6, 50e6)})):
        det = EchoDetector(50e6, method=method, windows=brace.windows, **kw)
        offset = det.calibrate_offset(frames[:10], truth[:10])
        e = det.detect_many(frames[10:])
        err = np.abs(e.depth - truth[10:])[e.valid]
        assert e.valid.mean() > 0.98, method
        assert np.median(err) <= 0.1, (method, offset, np.median(err))
    # without the offset, the onset is off by it: the documented systematic offset
    raw = EchoDetector(50e6, windows=brace.windows).detect_many(frames)
    assert abs(np.nanmedian(raw.depth - truth)) > 0.05


def test_misses_and_bones_outside_the_window_are_flagged(bone):
    brace, rest = ev.amode.brace_on_bone(bone, n=8, levels=1, window=3.0)
    # transducer 0 looks away from the bone; transducer 1's window lies beyond its bone
    t = brace.transducers
    away = Transducer(t[0].id, t[0].local_to_brace @ tf.from_rotvec([np.pi, 0, 0]), window=t[0].window)
    d1 = np.mean(t[1].window)
    far = Transducer(t[1].id, t[1].local_to_brace, window=(d1 + 4.0, d1 + 10.0))
    b = Brace([away, far] + t[2:], frequency=brace.frequency)
    sim = ev.amode.simulate_rf(b, bone, rest, seed=3)
    assert not sim.hit[0] and np.isnan(sim.depth[0]) and sim.hit[1:].all()
    det = EchoDetector(50e6, windows=b.windows)
    det.offset = -0.095
    e = det.detect(sim.frame)
    assert not e.valid[0] and np.isnan(e.depth[1]) and not e.valid[1]
    assert e.valid[2:].all() and np.all(np.abs(e.depth[2:] - sim.depth[2:]) < 0.2)


def test_a_frame_in_any_memory_layout_gives_the_same_echoes(bone):
    brace, rest = ev.amode.brace_on_bone(bone, n=12, levels=1, window=4.0)
    frame = ev.amode.simulate_rf(brace, bone, rest, seed=2).frame
    det = EchoDetector(50e6, windows=brace.windows)
    want = det.detect(frame)
    assert want.valid.all()
    wider = np.zeros((frame.shape[0], frame.shape[1] + 37), np.int16)
    wider[:, 5 : 5 + frame.shape[1]] = frame
    for f in (
        np.asfortranarray(frame),
        wider[:, 5 : 5 + frame.shape[1]],
        frame[::-1][::-1],
        frame.astype(np.float64),
        frame.tolist(),
    ):
        got = det.detect(f)
        for name in ("depth", "confidence", "sharpness", "valid"):
            assert np.array_equal(getattr(got, name), getattr(want, name), equal_nan=True), name
    with pytest.raises(ValueError, match="shape"):
        det.detect(frame[None])


def test_noise_alone_is_rarely_an_echo():
    rng = np.random.default_rng(1)
    for envelope in ("rectified", "hilbert"):
        e = EchoDetector(50e6, envelope=envelope).detect_many((rng.normal(size=(40, 26, 1500)) * 300).astype(np.int16))
        assert e.valid.mean() < 0.01, envelope


def test_bad_detector_input_is_refused():
    with pytest.raises(ValueError, match="template"):
        EchoDetector(50e6, method="matched")
    with pytest.raises(ValueError, match="method"):
        EchoDetector(50e6, method="loudest")
    with pytest.raises(ValueError, match="window 1"):
        EchoDetector(50e6, windows=[[1, 5], [6, 2]])
    det = EchoDetector(50e6, windows=[[1, 5], [2, 6]])
    with pytest.raises(ValueError, match="one line per window"):
        det.detect(np.zeros((3, 1500)))
    with pytest.raises(ValueError, match="non-finite"):
        EchoDetector(50e6).detect(np.full((2, 100), np.nan))
    with pytest.raises(TypeError):
        EchoDetector(50e6).detect(np.array([["a"]]))


def test_pitch_and_roll_follow_the_stated_convention():
    t = Transducer(1, np.eye(4), pitch=90.0)
    assert np.allclose(Brace([t]).directions[0], [0, -1, 0])  # Rx(90) takes z to -y
    t = Transducer(1, np.eye(4), roll=90.0)
    assert np.allclose(Brace([t]).directions[0], [1, 0, 0])  # Ry(90) takes z to x
    # R = R_pitch R_roll: roll about the pitched y axis
    t = Transducer(1, np.eye(4), pitch=90.0, roll=90.0, padding=2.0)
    b = Brace([t])
    assert np.allclose(b.directions[0], [1, 0, 0])
    assert np.allclose(b.points([5.0])[0], [3.0, 0, 0])


def test_brace_files_round_trip_and_bad_ones_name_file_and_line(tmp_path):
    table = tmp_path / "holders.csv"
    table.write_text(
        "Number;Group;WindowPosition;WindowWidth;Local_Rx;Local_Ry;Local_Rz;Local_tx;Local_ty;Local_tz;Comment\n"
        "1;1;5,5;10;0;90;0;10;0;0;lateral\n"
        "2;2;3.0;8,25;-90;0;0;0;10;0;anterior\n"
    )
    b = Brace.from_table(table)
    assert list(b.ids) == [1, 2] and b.groups == ["1", "2"]
    assert np.allclose(b.windows, [[0.5, 10.5], [0.0, 7.125]])  # centred on the position, cut at the face
    assert np.allclose(b.directions, [[1, 0, 0], [0, 1, 0]], atol=1e-12)
    ini = tmp_path / "rig.ini"
    ini.write_text(
        '[Transducer_01]\nLowerBound = "6,5"\nUpperBound = 14,0\nGroup = 3\nRoll = 0,0\nPitch = 2,5\nPadding = 1,5\n'
        "[Transducer_02]\nLowerBound = 2\nUpperBound = 9\nGroup = 2\nRoll = -1,25\nPitch = 0\nPadding = 0\n"
    )
    r = Brace.from_ini(ini, geometry=table)
    assert np.allclose(r.windows, [[6.5, 14.0], [2.0, 9.0]])
    one = r.transducers[0]
    assert (one.group, one.pitch, one.roll, one.padding) == ("3", 2.5, 0.0, 1.5)
    assert np.allclose(one.local_to_brace, b.transducers[0].local_to_brace)
    alone = Brace.from_ini(ini)  # no geometry: windows, groups and angles, no poses
    assert not alone.has_poses and np.allclose(alone.windows, r.windows) and alone.groups == ["3", "2"]
    with pytest.raises(ValueError, match=r"transducers \[1, 2\] have no nominal pose.*geometry"):
        alone.points([10.0, 10.0])
    js = tmp_path / "brace.json"
    r.to_json(js)
    back = Brace.from_json(js)
    assert np.allclose(back.adjusted, r.adjusted) and np.allclose(back.windows, r.windows)
    bad = tmp_path / "bad.csv"
    bad.write_text(table.read_text().replace("8,25", "eight"))
    with pytest.raises(FormatError, match=r"bad.csv: line 3, WindowWidth: not a number"):
        Brace.from_table(bad)


TWENTE_INI = """[Transducer_01]\r
LowerBound = "6,5" \r
UpperBound = "14,0"  \r
Group = "Tibia-Malleolus" \r
Roll = "0,0"\r
Pitch = "2,5" \r
Padding = "1,5"\r
\r
[Transducer_02]\r
LowerBound = "2" \r
UpperBound = "9,75"\r
Group = "Tibia-Shaft"\r
Roll = "-1,25"\r
Pitch = "0"\r
Padding = "0"\r
"""
TWENTE_TABLE = (
    "\ufeffNumber;Group;GroupName;WindowPosition;WindowWidth;Local_Rx;Local_Ry;Local_Rz;Local_tx;Local_ty;Local_tz;"
    "Setup_Rx;Setup_Ry;Setup_Rz\r"
    "1;1;Tibia-Malleolus;5,5;10;0;90;0;10;0;0;0;0;0\r"
    "2;2;Tibia-Shaft;3,0;8,25;-90;0;0;0;10;0;0;0;0\r"
    ";;;;;;;;;;;;;\r"
)


@pytest.mark.parametrize("ending", ["\r", "\r\n", "\n"])
def test_the_twente_labs_own_ini_and_holder_table_read(tmp_path, ending):
    """The University of Twente rig's files as its lab writes them (issue: Brace.from_ini refused
    a quoted group name, Brace.from_table the Excel export): quoted names, comma decimals,
    trailing spaces, a BOM, CR/CRLF/LF line ends, a row of empty fields, extra columns."""
    table = tmp_path / "holders.csv"
    table.write_bytes(TWENTE_TABLE.replace("\r", ending).encode("utf-8"))
    b = Brace.from_table(table)
    assert list(b.ids) == [1, 2] and b.groups == ["Tibia-Malleolus", "Tibia-Shaft"]
    assert np.allclose(b.windows, [[0.5, 10.5], [0.0, 7.125]])  # centred on the position, cut at the face
    ini = tmp_path / "rig.ini"
    ini.write_bytes(TWENTE_INI.replace("\r\n", ending).encode("cp1252"))
    alone = Brace.from_ini(ini)
    assert alone.groups == ["Tibia-Malleolus", "Tibia-Shaft"] and not alone.has_poses
    assert np.allclose(alone.windows, [[6.5, 14.0], [2.0, 9.75]])
    assert [(t.pitch, t.roll, t.padding) for t in alone.transducers] == [(2.5, 0.0, 1.5), (0.0, -1.25, 0.0)]
    with pytest.raises(ValueError, match="no nominal pose"):
        alone.points([5.0, 5.0])
    alone.to_json(tmp_path / "alone.json")
    back = Brace.from_json(tmp_path / "alone.json")
    assert not back.has_poses and back.groups == alone.groups and np.allclose(back.windows, alone.windows)
    posed = Brace.from_ini(ini, geometry=table)
    assert posed.has_poses and posed.groups == alone.groups
    assert np.allclose(posed.transducers[1].local_to_brace, b.transducers[1].local_to_brace)
    assert np.all(np.isfinite(posed.points([5.0, 5.0])))
    # a row with some fields and not others is still an error naming its line
    partial = tmp_path / "partial.csv"
    partial.write_text(TWENTE_TABLE.replace(";;;;;;;;;;;;;", "3;3;;2;;;;;;;;;;"))
    with pytest.raises(FormatError, match=r"partial.csv: line 4, Local_Rx: missing number"):
        Brace.from_table(partial)


def test_brace_ini_errors_name_the_file_once(tmp_path):
    bad = tmp_path / "rig.ini"
    bad.write_text(TWENTE_INI.replace('"2,5"', '"two"'))
    with pytest.raises(FormatError) as err:
        Brace.from_ini(bad)
    assert str(err.value).count("rig.ini") == 1 and "[Transducer_01] Pitch: not a number" in str(err.value)
    garbage = tmp_path / "garbage.ini"
    garbage.write_text("[Transducer_01]\nLowerBound = 1\nthis is no ini line\n")
    with pytest.raises(FormatError) as err:
        Brace.from_ini(garbage)
    assert str(err.value).count("garbage.ini") == 1 and "line 3" in str(err.value)


def swing(rest, n, rate=100.0):
    t = np.arange(n) / rate
    return t, np.stack(
        [
            tf.compose(
                tf.from_rotvec(
                    [np.radians(3) * np.sin(np.pi * s), np.radians(2) * np.sin(0.7 * np.pi * s), 0.0],
                    [2 * np.sin(0.5 * np.pi * s), 1.5 * np.sin(np.pi * s), 0.5],
                ),
                rest,
            )
            for s in t
        ]
    )


def pose_errors(estimated, truth, points):
    """Mean displacement (mm) of the brace's bone points and rotation error (deg), per frame."""
    mm, deg = [], []
    for e, p, h in zip(estimated, truth, points):
        a, b = tf.invert(e), tf.invert(p)
        h = h[np.isfinite(h).all(axis=1)]
        mm.append(np.mean(np.linalg.norm((h @ a[:3, :3].T + a[:3, 3]) - (h @ b[:3, :3].T + b[:3, 3]), axis=1)))
        deg.append(np.degrees(np.arccos(np.clip((np.trace(e[:3, :3] @ p[:3, :3].T) - 1) / 2, -1, 1))))
    return np.array(mm), np.array(deg)


@pytest.mark.parametrize("which", ["bone", "tibia"])
def test_rf_to_pose_tracks_a_swinging_bone_within_a_millimetre_and_a_degree(which, request):
    model = request.getfixturevalue(which)
    brace, rest = ev.amode.brace_on_bone(model, n=26, tilt=3.0, window=4.0, seed=2)
    assert len(brace) == 26
    t, poses = swing(rest, 150)
    sims = [ev.amode.simulate_rf(brace, model, p, seed=i) for i, p in enumerate(poses)]
    cal = [ev.amode.simulate_rf(brace, model, rest, seed=1000 + i) for i in range(4)]
    det = EchoDetector(50e6, windows=brace.windows)
    det.calibrate_offset(np.stack([c.frame for c in cal]), np.stack([c.depth for c in cal]))
    tracker = ev.BoneTracker(model, tf.invert(poses[0]), kernel="tukey", kernel_scale=2.0)
    pipe = ev.amode.Pipeline(brace, det, tracker)
    res = pipe.process_many(np.stack([s.frame for s in sims]), t)
    assert np.mean(res.states.status == 0) > 0.95
    mm, deg = pose_errors(res.bone_to_brace, poses, np.stack([s.points for s in sims]))
    assert np.median(mm) < 0.3 and mm.max() < 1.0, (np.median(mm), mm.max())
    assert np.median(deg) < 0.3 and deg.max() < 1.0, (np.median(deg), deg.max())
    # frame by frame gives the same poses (a new recording: the detector's levels start afresh)
    pipe.reset(tf.invert(poses[0]))
    one = [pipe.process(s.frame, tt) for s, tt in zip(sims[:20], t)]
    assert np.array_equal(np.stack([o.transform for o in one]), res.states.transform[:20])


def test_the_speed_gate_rejects_an_implausible_jump(bone):
    brace, rest = ev.amode.brace_on_bone(bone, n=26, window=4.0, seed=4)
    t, poses = swing(rest, 40)
    shown = poses.copy()
    shown[20] = tf.compose(tf.from_rotvec(np.zeros(3), [3.0, 0.0, 0.0]), poses[20])  # 3 mm in 10 ms: 300 mm/s
    sims = [ev.amode.simulate_rf(brace, bone, p, seed=i) for i, p in enumerate(shown)]
    det = EchoDetector(50e6, windows=brace.windows, offset=-0.095)
    # (a kernel wide enough that ICP follows the jump, so that the gate has to judge it)
    pipe = ev.amode.Pipeline(brace, det, ev.BoneTracker(bone, tf.invert(poses[0]), kernel="tukey", kernel_scale=4.0))
    res = pipe.process_many(np.stack([s.frame for s in sims]), t)
    st = res.states.statuses
    assert st[20] in ("speed_limited", "implausible") and st.count("tracked") >= 37, st
    mm, _ = pose_errors(res.bone_to_brace, poses, np.stack([s.points for s in sims]))
    assert mm[20] < 1.0 and np.median(mm) < 0.3, mm


# --- recordings ----------------------------------------------------------------------


def small_recording(n=6, lines=4, samples=300, seed=0):
    rng = np.random.default_rng(seed)
    frames = rng.integers(-3000, 3000, size=(n, lines, samples)).astype(np.int16)
    frames[0, 0, :3] = [-32768, 32767, -1]  # the sign bit survives the uint16 files
    return frames, 1_700_000_000.0 + np.arange(n) / 50.0


def test_tiff_folders_read_as_int16_with_dropped_frames(tmp_path):
    frames, t = small_recording()
    paths = ev.amode.write_tiff_folder(tmp_path / "rf", frames, t)
    paths[2].unlink()  # a dropped frame
    (tmp_path / "rf" / "notes.txt").write_text("not a frame")
    rec = ev.amode.read_recording(tmp_path / "rf")
    assert rec.format == "tiff" and rec.frames.dtype == np.int16
    assert np.array_equal(rec.frames, frames[[0, 1, 3, 4, 5]])
    assert np.array_equal(rec.indices, [0, 1, 3, 4, 5]) and list(rec.dropped) == [2]
    assert np.allclose(rec.timestamps, t[[0, 1, 3, 4, 5]], atol=1e-3)
    assert rec.rate == pytest.approx(50.0, rel=1e-3)
    streamed = list(ev.amode.iter_recording(tmp_path / "rf"))
    assert len(streamed) == 5 and np.array_equal(streamed[2][0], frames[3])
    (tmp_path / "rf" / "1700000000_7.tiff").write_bytes(b"garbage")
    with pytest.raises(FormatError, match="1700000000_7.tiff"):
        ev.amode.read_recording(tmp_path / "rf")


def test_tdms_recordings_stream_in_chunks(tmp_path):
    frames, t = small_recording(n=10)
    ev.amode.write_tdms(tmp_path / "rf.tdms", frames, t)
    rec = ev.amode.read_recording(tmp_path / "rf.tdms")
    assert rec.format == "tdms" and np.array_equal(rec.frames, frames) and np.allclose(rec.timestamps, t)
    chunks = list(ev.amode.iter_recording(tmp_path / "rf.tdms", chunk=3))
    assert np.array_equal(np.stack([c[0] for c in chunks]), frames)
    from nptdms import ChannelObject, TdmsWriter

    with TdmsWriter(tmp_path / "bad.tdms") as w:
        w.write_segment([ChannelObject("RF", "T01", np.zeros(1000, np.int16))])
    with pytest.raises(FormatError, match="bad.tdms.*samples_per_line"):
        ev.amode.read_recording(tmp_path / "bad.tdms")
    rec = ev.amode.read_recording(tmp_path / "bad.tdms", samples_per_line=250, frame_rate=40.0)
    assert rec.frames.shape == (4, 1, 250) and np.allclose(np.diff(rec.timestamps), 0.025)


def test_csv_exports_read_and_bad_rows_name_the_line(tmp_path):
    frames, t = small_recording(n=3)
    ev.amode.write_csv(tmp_path / "rf.csv", frames, t)
    rec = ev.amode.read_recording(tmp_path / "rf.csv")
    assert np.array_equal(rec.frames, frames) and np.allclose(rec.timestamps, t)
    lines = (tmp_path / "rf.csv").read_text().splitlines()
    lines[3] = lines[3].replace(",", ",x", 3)
    (tmp_path / "bad.csv").write_text("\n".join(lines))
    with pytest.raises(FormatError, match=r"bad.csv: line 4"):
        ev.amode.read_recording(tmp_path / "bad.csv")
    (tmp_path / "rf.bin").write_bytes(b"")
    with pytest.raises(FormatError, match="unknown recording format"):
        ev.amode.read_recording(tmp_path / "rf.bin")
    with pytest.raises(FormatError, match="no such file"):
        ev.amode.read_recording(tmp_path / "nothing.tdms")


def test_qualisys_6dof_rotations_are_column_major(tmp_path):
    r = tf.from_euler("xyz", [10.0, -20.0, 35.0], degrees=True)[:3, :3]
    rot = "\t".join(f"{v:.9f}" for v in r.T.ravel())  # Rot[0..8], column-major
    text = (
        "NO_OF_FRAMES\t3\nNO_OF_CAMERAS\t8\nNO_OF_BODIES\t2\nFREQUENCY\t100\nNO_OF_ANALOG\t0\nDATA_INCLUDED\t6D\n"
        "BODY_NAMES\tbrace\tshank\n"
        "Frame\tTime\tX\tY\tZ\tRoll\tPitch\tYaw\tResidual\t"
        + "\t".join(f"Rot[{k}]" for k in range(9))
        + "\tX\tY\tZ\tRoll\tPitch\tYaw\tResidual\t"
        + "\t".join(f"Rot[{k}]" for k in range(9))
        + "\n"
    )
    eye = "\t".join(["1", "0", "0", "0", "1", "0", "0", "0", "1"])
    for f in range(3):
        second = "\t".join(["0"] * 16) if f == 1 else f"5\t6\t7\t0\t0\t0\t0.5\t{eye}"
        text += f"{f + 1}\t{f / 100:.3f}\t{100 + f}\t200\t300\t10\t-20\t35\t0.8\t{rot}\t{second}\n"
    p = tmp_path / "take_6D.tsv"
    p.write_text(text)
    bodies = ev.io.read_qualisys(p)
    assert set(bodies) == {"brace", "shank"}
    b = bodies["brace"]
    assert np.allclose(b.times, [0, 0.01, 0.02]) and b.valid.all()
    assert np.allclose(b.poses[:, :3, :3], r, atol=1e-8) and np.allclose(b.poses[2, :3, 3], [102, 200, 300])
    assert list(bodies["shank"].valid) == [True, False, True] and np.isnan(bodies["shank"].poses[1]).all()
    p.write_text(text.replace(rot, rot.replace("0.", "2.", 1), 1))
    with pytest.raises(FormatError, match="line 9, brace.*not a rotation"):
        ev.io.read_qualisys(p)


def test_trc_markers_give_rigid_body_poses(tmp_path):
    body = np.array([[0, 0, 0], [50, 0, 0], [0, 30, 0], [0, 0, 20.0]])
    truth = [tf.from_rotvec([0, 0, 0.1 * k], [k, 2 * k, 0]) for k in range(4)]
    rows = []
    for k, m in enumerate(truth):
        pts = (body @ m[:3, :3].T + m[:3, 3]) / 1000.0  # metres in the file
        cells = [f"{v:.9f}" for v in pts.ravel()]
        if k == 2:
            cells[3:6] = ["", "", ""]  # marker 2 missing
        rows.append("\t".join([str(k + 1), f"{k / 100:.2f}"] + cells))
    text = (
        "PathFileType\t4\t(X/Y/Z)\ttake.trc\n"
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
        "100\t100\t4\t4\tm\t100\t1\t4\n"
        "Frame#\tTime\tA\t\t\tB\t\t\tC\t\t\tD\n"
        "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\tX3\tY3\tZ3\tX4\tY4\tZ4\n\n" + "\n".join(rows) + "\n"
    )
    (tmp_path / "take.trc").write_text(text)
    m = ev.io.read_trc(tmp_path / "take.trc")
    assert m.names == ["A", "B", "C", "D"] and np.isnan(m.positions[2, 1]).all()
    assert np.allclose(m.positions[1, 1], (body[1] @ truth[1][:3, :3].T + truth[1][:3, 3]), atol=1e-5)
    poses, valid = m.poses(reference=body)
    assert valid.all()
    assert np.allclose(poses, np.stack(truth), atol=1e-5)


def test_a_brace_with_and_without_windows_feeds_the_detector():
    a = Transducer(1, np.eye(4), window=(2.0, 9.0))
    b = Transducer(2, tf.from_rotvec([0, 0, 0], [5.0, 0, 0]))
    brace = Brace([a, b])
    assert np.array_equal(brace.windows, [[2.0, 9.0], [0.0, np.inf]])
    det = EchoDetector(50e6, windows=brace.windows)
    frame = np.zeros((2, 1500))
    step = det.depth_step
    pulse = ev.amode.gaussian_pulse(7.5e6, 50e6)
    for i, z in enumerate((6.0, 20.0)):
        n = int(round(z / step))
        frame[i, n - len(pulse) // 2 : n + len(pulse) // 2 + 1] += 1000 * pulse
    e = det.detect(frame)
    assert e.valid.all() and abs(e.depth[1] - e.depth[0] - 14.0) < 0.05
