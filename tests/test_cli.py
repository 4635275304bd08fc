import subprocess
import sys
import time

import numpy as np
import pytest

import echovox as ev
from echovox import transforms as tf
from echovox.cli import main


def test_info_on_the_built_in_sample(tmp_path, capsys):
    assert main(["info", "--output-dir", str(tmp_path), "--resample"]) == 0
    out = capsys.readouterr().out
    assert "60 frames of 128 x 96 px" in out
    assert "ProbeToTracker: 59/60 valid" in out
    assert "ImageToReference resolvable for 59/60 frames" in out
    seq = ev.io.read_sequence(tmp_path / "sample.igs.mha")  # a real file written by echovox
    assert len(seq) == 60 and seq.images.std() > 0


def test_info_on_a_real_file_and_on_errors(plus_images, tmp_path, capsys):
    assert main(["info", str(plus_images / "SpinePhantomFreehand.igs.mha")]) == 0
    assert "21 frames of 820 x 616 px" in capsys.readouterr().out
    bad = tmp_path / "bad.mha"
    bad.write_text("NDims = 3\n")
    assert main(["info", str(bad)]) == 2
    assert "ElementDataFile" in capsys.readouterr().err


def test_console_script_runs():
    r = subprocess.run([sys.executable, "-m", "echovox", "info", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "built-in sample" in r.stdout


def test_amode_demo_then_amode_track_from_its_files(tmp_path, capsys):
    from echovox.demo.amode import run_amode_demo

    r = run_amode_demo(tmp_path, frames=80, quiet=True)
    assert r["statuses"] == {"tracked": 80}
    assert r["error_median_mm"] < 0.3 and r["error_max_mm"] < 1.0 and r["rotation_max_deg"] < 1.0
    d = tmp_path / "amode"
    assert (d / "truth_BoneToBrace.igs.mha").is_file()
    # the command the demo printed, as a user would paste it: the same result
    import shlex

    words = shlex.split(r["command"])
    assert (
        words[:2] == ["echovox", "amode-track"] and "--init-bone-to-brace" in words and f"{r['offset_mm']:.6f}" in words
    )
    args = words[1:]
    args[args.index("--output-dir") + 1] = str(tmp_path / "out")
    args.append("--quiet")
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "80 frames (0 dropped" in out and "80 tracked" in out
    rows = (tmp_path / "out" / "poses.csv").read_text().splitlines()
    assert len(rows) == 81 and rows[1].split(",")[2] == "tracked"
    seq = ev.io.read_sequence(tmp_path / "out" / "BoneToBrace.igs.mha")
    demo_poses = np.loadtxt(d / "poses.csv", delimiter=",", skiprows=1, usecols=range(5, 21)).reshape(-1, 4, 4)
    assert np.allclose(seq.transforms["BoneToBrace"], demo_poses, atol=1e-6)
    # --max-uncertainty: each pose's uncertainty in poses.csv, the poses above it flagged
    assert main(args + ["--max-uncertainty", "0.01", "--output-dir", str(tmp_path / "out4")]) == 0
    assert "pose uncertainty: median" in capsys.readouterr().out
    head, *body = (tmp_path / "out4" / "poses.csv").read_text().splitlines()
    assert head.split(",")[-2:] == ["uncertainty_mm", "uncertain"]
    u = np.array([float(r.split(",")[-2]) for r in body])
    flagged = np.array([r.split(",")[-1] == "1" for r in body])
    assert len(body) == 80 and np.all(np.isfinite(u) & (u > 0)) and np.array_equal(flagged, u > 0.01)
    # --self-calibrate: a first pass refines the holders (the demo's brace is exact: they stay), then the same track
    assert main(args + ["--self-calibrate", "--output-dir", str(tmp_path / "out5")]) == 0
    assert "self-calibration: 3 holders refined" in capsys.readouterr().out
    refined = ev.amode.Brace.from_json(tmp_path / "out5" / "brace_refined.json")
    exact = ev.amode.Brace.from_json(d / "brace.json")
    assert np.abs(refined.origins - exact.origins).max() < 0.5
    calibrated = ev.io.read_sequence(tmp_path / "out5" / "BoneToBrace.igs.mha").transforms["BoneToBrace"]
    # the brace frame is the reference holder's (the others moved by the echoes' own biases):
    # compare the bone's motion since the first frame, which no rigid move of the brace changes
    moved = np.einsum("ij,fjk->fik", tf.invert(calibrated[0]), calibrated)
    truth = np.einsum("ij,fjk->fik", tf.invert(demo_poses[0]), demo_poses)
    assert np.abs(moved[:, :3, 3] - truth[:, :3, 3]).max() < 0.5
    # --bone: two groups of the brace each track the bone on their own
    from dataclasses import replace

    exact = ev.amode.Brace.from_json(d / "brace.json")
    halves = ev.amode.Brace(
        [replace(t, group="low" if t.id % 2 else "high") for t in exact.transducers]
    )  # every other one: both span the bone
    halves.to_json(tmp_path / "halves.json")
    bones_args = [a for a in args if a not in ("--mesh", str(d / "bone.stl"))]
    bones_args[bones_args.index("--brace") + 1] = str(tmp_path / "halves.json")
    assert (
        main(
            bones_args
            + [
                "--bone",
                f"low={d / 'bone.stl'}",
                "--bone",
                f"high={d / 'bone.stl'}",
                "--output-dir",
                str(tmp_path / "out6"),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "low: median" in out and "high: median" in out
    seq = ev.io.read_sequence(tmp_path / "out6" / "BoneToBrace.igs.mha")
    assert set(seq.transforms) == {"lowToBrace", "highToBrace"}
    for g in ("low", "high"):
        rows = (tmp_path / "out6" / f"poses_{g}.csv").read_text().splitlines()
        assert len(rows) == 81 and rows[0].split(",")[5] == f"{g}ToBrace_00"
        assert sum(r.split(",")[2] == "tracked" for r in rows[1:]) >= 70
        ok = seq.transform_valid[f"{g}ToBrace"]
        assert np.median(np.abs(seq.transforms[f"{g}ToBrace"][ok, :3, 3] - demo_poses[ok, :3, 3])) < 1.0
    # the model gate: the same track (every echo of the demo's brace meets the bone)
    assert main(args + ["--model-gate", "2", "--output-dir", str(tmp_path / "out7")]) == 0
    gated = ev.io.read_sequence(tmp_path / "out7" / "BoneToBrace.igs.mha")
    ok = gated.transform_valid["BoneToBrace"]
    assert (
        ok.mean() > 0.9 and np.median(np.abs(gated.transforms["BoneToBrace"][ok, :3, 3] - demo_poses[ok, :3, 3])) < 1.0
    )
    # the model-led rule for noisy RF (tight gate, low threshold, no levels, no dominance): the same track
    led = ["--model-gate", "0.5", "--threshold", "3", "--relative", "0", "--dominance", "0"]
    assert main(args + led + ["--output-dir", str(tmp_path / "out8")]) == 0
    seq = ev.io.read_sequence(tmp_path / "out8" / "BoneToBrace.igs.mha")
    ok = seq.transform_valid["BoneToBrace"]
    assert ok.mean() > 0.9 and np.median(np.abs(seq.transforms["BoneToBrace"][ok, :3, 3] - demo_poses[ok, :3, 3])) < 1.0
    # --search from a rough start reaches the same track
    rough = tf.compose(
        tf.from_rotvec([0.0, 0.0, np.radians(8)], [4.0, -3.0, 2.0]), np.loadtxt(d / "init_BoneToBrace.txt")
    )
    np.savetxt(tmp_path / "rough.txt", rough)
    args[args.index("--init-bone-to-brace") + 1] = str(tmp_path / "rough.txt")
    assert main(args + ["--search", "--output-dir", str(tmp_path / "out2")]) == 0
    searched = ev.io.read_sequence(tmp_path / "out2" / "BoneToBrace.igs.mha").transforms["BoneToBrace"]
    assert np.abs(searched[:, :3, 3] - demo_poses[:, :3, 3]).max() < 0.5
    # errors name the file, and leave no output folder behind
    assert (
        main(
            [
                "amode-track",
                str(tmp_path / "missing"),
                "--brace",
                str(d / "brace.json"),
                "--mesh",
                str(d / "bone.stl"),
                "--init",
                str(d / "init_BoneToBrace.txt"),
                "--quiet",
                "--output-dir",
                str(tmp_path / "out3"),
            ]
        )
        == 2
    )
    assert "missing" in capsys.readouterr().err
    assert not (tmp_path / "out3").exists()


def test_track_replays_a_video_and_records_a_plus_sequence(shared_data, tmp_path, capsys):
    from echovox.tracking import Camera, MarkerRig

    base = shared_data / "aruco" / "sksurgeryarucotracker"
    Camera.from_matrix_file(base / "calibration.txt", (640, 480)).write(tmp_path / "camera.yml")
    MarkerRig.single(0, 50.0, "DICT_4X4_50", name="tag").to_json(tmp_path / "tag.json")
    out = tmp_path / "tracked.igs.mha"
    args = [
        "track",
        "--camera",
        str(tmp_path / "camera.yml"),
        "--rig",
        str(tmp_path / "tag.json"),
        "--video",
        str(base / "output.avi"),
        "--record",
        str(out),
        "--refine",
        "none",
    ]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "10 frames" in text and "tag in 10" in text
    seq = ev.io.read_sequence(out)
    assert len(seq) == 10 and seq.images.shape[1:3] == (480, 640)
    assert seq.transform_valid["TagToCamera"].all()
    assert np.allclose(seq.timestamps, np.arange(10) / 10.0)
    assert not (tmp_path / "tracked.igs.mha.frames").exists()
    # frame 1 as scikit-surgery found it (its 5 mm criterion on a 500 mm cube)
    import json

    want = np.array(json.loads((base / "expected_results_from_tests.json").read_text())["output.avi"]["frame1_pose"])
    cube = np.array([[x, y, z, 1.0] for x in (-250, 250) for y in (-250, 250) for z in (0, 500)])
    assert np.abs(cube @ seq.transforms["TagToCamera"][1].T - cube @ want.T).max() < 5.0
    # a missing video is an error, not a traceback
    assert main(args[:6] + [str(tmp_path / "none.avi")]) == 2
    assert "none.avi" in capsys.readouterr().err


def test_a_recording_survives_a_crash(tmp_path):
    from echovox.stream import Recorder

    # a process records five frames and dies without closing the recording
    script = (
        "import os, sys, time, numpy as np\n"
        "from echovox.stream import Recorder\n"
        "rec = Recorder(sys.argv[1], ['ProbeToCamera'])\n"
        "for k in range(5):\n"
        "    rec.write(k / 30, {'ProbeToCamera': np.eye(4) if k != 2 else None}, np.full((8, 10), k, np.uint8))\n"
        "while rec.frames_written < 5:\n"
        "    time.sleep(0.01)\n"
        "os._exit(9)\n"
    )
    path = tmp_path / "r.igs.mha"
    r = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True, text=True)
    assert r.returncode == 9, r.stderr
    assert not path.exists()
    # the last frame's pixels were cut short on disk: it is left out, the others come back
    chunks = tmp_path / "r.igs.mha.frames.z"
    chunks.write_bytes(chunks.read_bytes()[:-3])
    Recorder.recover(path)
    seq = ev.io.read_sequence(path)
    assert len(seq) == 4 and list(seq.transform_valid["ProbeToCamera"]) == [True, True, False, True]
    assert np.array_equal(seq.images[:, 0, 0], [0, 1, 2, 3]) and np.all(seq.images[3] == 3)
    assert not chunks.exists() and not (tmp_path / "r.igs.mha.journal.csv").exists()


def test_recorder_writes_colour_frames_losslessly_in_every_format(tmp_path):
    from echovox.stream import Recorder

    rng = np.random.default_rng(3)
    frames = [rng.integers(0, 256, (72, 128, 3), dtype=np.uint8) for _ in range(6)]
    frames[2][:] = 7  # a flat frame (long runs) beside noisy ones
    for name in ("a.igs.mha", "a.igs.mhd", "a.igs.nrrd"):
        with Recorder(tmp_path / name, ["ProbeToCamera"], queue_frames=2) as rec:
            for k, f in enumerate(frames):
                rec.write(k * 0.04, {"ProbeToCamera": np.diag([1.0, 2.0, 3.0, 1.0])}, f)
        seq = ev.io.read_sequence(tmp_path / name)
        assert seq.images.shape == (6, 72, 128, 3)
        assert all(np.array_equal(seq.images[k], f[..., ::-1]) for k, f in enumerate(frames))  # BGR in, RGB stored
        assert np.allclose(seq.timestamps, np.arange(6) * 0.04) and seq.transforms["ProbeToCamera"][0, 1, 1] == 2.0
        assert rec.frames_written == 6 and rec.write_rate > 0
    with pytest.raises(ValueError, match="PLUS sequence"):
        Recorder(tmp_path / "a.avi", ["ProbeToCamera"])
    with pytest.raises(FileNotFoundError, match="folder"):
        Recorder(tmp_path / "missing" / "a.igs.mha", ["ProbeToCamera"])


def test_tracking_demo_then_track_from_its_files(tmp_path, capsys):
    from echovox.demo.tracking import run_tracking_demo

    r = run_tracking_demo(tmp_path, frames=30, quiet=True)
    e, s = r["edges"], r["subpix"]
    assert r["frames"] == 30 and e["tracked"] == 1.0
    assert e["position_median_mm"] <= 0.2 and e["rotation_median_deg"] <= 0.3, e
    assert e["position_median_mm"] < s["position_median_mm"], (e, s)
    d = tmp_path / "tracking"
    demo = ev.io.read_sequence(d / "tracked.igs.mha").transforms["DodecahedronToCamera"]
    truth = np.load(d / "true_RigToCamera.npy")
    assert demo.shape == (30, 4, 4) and np.median(np.linalg.norm(demo[:, :3, 3] - truth[:, :3, 3], axis=1)) <= 0.2
    # the command on the demo's files records the same poses
    out = tmp_path / "again.igs.mha"
    assert (
        main(
            [
                "track",
                "--camera",
                str(d / "camera.yml"),
                "--rig",
                str(d / "rig.json"),
                "--video",
                str(d / "probe.avi"),
                "--record",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    again = ev.io.read_sequence(out)
    assert np.allclose(again.transforms["DodecahedronToCamera"], demo, atol=1e-6)


def test_amode_track_streams_bone_to_brace_over_openigtlink(tmp_path, capsys):
    import socket
    import threading

    from echovox.demo.amode import run_amode_demo

    r = run_amode_demo(tmp_path, frames=40, quiet=True)
    import shlex

    args = shlex.split(r["command"])[1:]
    args[args.index("--output-dir") + 1] = str(tmp_path / "out")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    anatomy = tf.from_rotvec([0.0, 0.2, 0.0], [5.0, 0.0, -3.0])
    np.savetxt(tmp_path / "anatomy.txt", anatomy)
    status = {}
    run = threading.Thread(
        target=lambda: status.setdefault(
            "run",
            main(
                args
                + [
                    "--quiet",
                    "--igtl-port",
                    str(port),
                    "--igtl-wait",
                    "20",
                    "--anatomy-to-bone",
                    str(tmp_path / "anatomy.txt"),
                ]
            ),
        )
    )
    run.start()
    deadline = time.time() + 20
    while True:
        try:
            client = ev.stream.IgtlClient(port=port, connect_timeout=0.5, queue_depth=1000)
            break
        except ConnectionError:
            assert time.time() < deadline
            time.sleep(0.05)
    run.join(60)
    assert status == {"run": 0}
    got = [client.receive("BoneToBrace", timeout=5) for _ in range(40)]
    anat = [client.receive("AnatomyToBrace", timeout=5) for _ in range(40)]
    client.close()
    assert "streamed 40 poses to 1 client(s)" in capsys.readouterr().out
    poses = np.loadtxt(tmp_path / "out" / "poses.csv", delimiter=",", skiprows=1, usecols=range(5, 21)).reshape(
        -1, 4, 4
    )
    times = np.loadtxt(tmp_path / "out" / "poses.csv", delimiter=",", skiprows=1, usecols=0)
    for k in range(40):
        np.testing.assert_allclose(got[k].matrix, poses[k], atol=1e-4)
        np.testing.assert_allclose(anat[k].matrix, poses[k] @ anatomy, atol=1e-4, err_msg=f"frame {k}")
        assert got[k].timestamp == pytest.approx(times[k], abs=1e-6)
