"""`echovox calibrate probe | temporal | hand-eye | extrinsics` as a user runs them: PLUS's own
recordings through the command (N-wire, water tank), LSQRRecipes' cross-wire frames written as a
PLUS sequence, OpenCV's synthetic hand-eye protocol as pose files, rendered stereo chessboards as
PNG files; each checked against the library's answer and the reference's figure."""

import json
import xml.etree.ElementTree as ET

import cv2
import numpy as np

import echovox as ev
from echovox import transforms as tf
from echovox.cli import main

PLUS_IMAGE_TO_PROBE = np.array(
    [
        [0.00183186, 0.0729281, -0.0100928, 11.1551],
        [-0.0777188, 0.00280788, 0.00822424, 45.9713],
        [0.008793, 0.00953226, 0.0747944, -7.35909],
        [0, 0, 0, 1],
    ]
)


def run(argv, capsys):
    status = main([str(a) for a in argv])
    return status, capsys.readouterr().out


def test_probe_nwire_on_plus_fcal_recording(plus_images, tmp_path, capsys):
    (tmp_path / "r").mkdir()
    config = plus_images.parent / "ConfigFiles" / "Testing" / "PlusDeviceSet_fCal_Sim_SpatialCalibration_1.2.xml"
    status, out = run(
        [
            "calibrate",
            "probe",
            plus_images / "fCal_Test_Calibration_3NWires.igs.mha",
            "--config-file",
            config,
            "--report",
            tmp_path / "r" / "probe.json",
            "--snippet",
            tmp_path / "r" / "probe.xml",
            "--quiet",
        ],
        capsys,
    )
    assert status == 0 and "wires found in 188 of 188 frames" in out and "1.155 mm" in out
    report = json.loads((tmp_path / "r" / "probe.json").read_text())
    itp = np.array(report["image_to_probe"])
    corners = np.array([[0, 0, 0, 1], [820, 0, 0, 1], [0, 616, 0, 1], [820, 616, 0, 1]], float)
    assert np.linalg.norm((corners @ (itp - PLUS_IMAGE_TO_PROBE).T)[:, :3], axis=1).max() < 0.05
    assert report["segmented"] == 188 and report["not_segmented"] == [] and len(report["calibration_2d_error_px"]) == 9
    el = ET.fromstring((tmp_path / "r" / "probe.xml").read_text())
    assert el.get("From") == "Image" and el.get("To") == "Probe"
    assert np.allclose(np.array(el.get("Matrix").split(), float).reshape(4, 4), itp, atol=1e-6)
    assert abs(float(el.get("Error")) - 1.155) < 0.01


def test_probe_crosswire_on_lsqrrecipes_frames(shared_data, tmp_path, capsys):
    folder = shared_data / "calib" / "lsqrrecipes"
    rows = np.loadtxt(folder / "crossWirePhantomTransformations.txt").reshape(-1, 3, 4)
    poses = np.concatenate([rows, np.tile([0, 0, 0, 1.0], (len(rows), 1, 1))], axis=1)
    n = len(poses)
    valid = np.ones(n, bool)
    valid[5] = False
    seq = ev.io.TrackedSequence(
        np.zeros((n, 0, 0), np.uint8), np.arange(n) * 0.1, {"ProbeToTracker": poses}, {"ProbeToTracker": valid}
    )
    ev.io.write_sequence(tmp_path / "cw.igs.mha", seq)
    uv = np.loadtxt(folder / "crossWirePhantom2DPoints.txt")
    np.savetxt(tmp_path / "points.txt", np.column_stack([np.arange(n), uv]), fmt="%d %.6f %.6f")
    status, out = run(
        [
            "calibrate",
            "probe",
            tmp_path / "cw.igs.mha",
            "--points",
            tmp_path / "points.txt",
            "--report",
            tmp_path / "cw.json",
        ],
        capsys,
    )
    assert status == 0 and "1 invalid left out" in out
    report = json.loads((tmp_path / "cw.json").read_text())
    lib = ev.calibration.crosswire(uv[valid], poses[valid])
    assert np.allclose(report["image_to_probe"], lib.image_to_probe, atol=1e-9) and report["left_out"][
        "invalid_transform"
    ] == [5]
    assert np.allclose(report["scales_mm_per_px"], [0.1478, 0.1398], atol=2e-4) and report["method"] == "crosswire"


def test_temporal_on_plus_water_tank(plus_images, tmp_path, capsys):
    status, out = run(
        [
            "calibrate",
            "temporal",
            plus_images / "WaterTankBottomTranslationTrackerBuffer.igs.mha",
            plus_images / "WaterTankBottomTranslationVideoBuffer.igs.mha",
            "--report",
            tmp_path / "lag.json",
            "--quiet",
        ],
        capsys,
    )
    assert status == 0 and "TrackerLagSec = -0.06" in out
    report = json.loads((tmp_path / "lag.json").read_text())
    assert abs(report["result"]["tracker_lag_s"] - -0.0648266) < 0.005
    assert len(report["signals"]["video_px"]) == 201 and report["video_frames_without_line"] == []


def test_hand_eye_from_pose_files_and_from_a_sequence(tmp_path, capsys):
    from test_calibration import load_bench

    bench = load_bench("hand_eye")
    x, g, c = bench.simulate(np.random.default_rng(7), noisy=False)
    np.savetxt(tmp_path / "gripper.txt", g.reshape(-1, 16))
    np.savetxt(tmp_path / "target.txt", c[:, :3].reshape(-1, 12))  # the top three rows only
    status, out = run(
        [
            "calibrate",
            "hand-eye",
            "--marker-poses",
            tmp_path / "gripper.txt",
            "--target-poses",
            tmp_path / "target.txt",
            "--method",
            "daniilidis",
            "--report",
            tmp_path / "he.json",
        ],
        capsys,
    )
    assert status == 0 and "CameraToMarker" in out and "yaw" in out
    report = json.loads((tmp_path / "he.json").read_text())
    assert np.allclose(report["result"]["transform"], x, atol=1e-8) and len(report["residuals"]["pairs"]) == 45
    # the same poses in a PLUS sequence, one frame's target invalid
    valid = np.ones(len(g), bool)
    valid[3] = False
    seq = ev.io.TrackedSequence(
        np.zeros((len(g), 0, 0), np.uint8),
        np.arange(len(g)) * 0.1,
        {"MarkerToTracker": g, "TargetToCamera": c},
        {"MarkerToTracker": np.ones(len(g), bool), "TargetToCamera": valid},
    )
    ev.io.write_sequence(tmp_path / "he.igs.mha", seq)
    status, out = run(
        [
            "calibrate",
            "hand-eye",
            tmp_path / "he.igs.mha",
            "--marker-transform",
            "MarkerToTracker",
            "--target-transform",
            "TargetToCamera",
            "--report",
            tmp_path / "he2.json",
        ],
        capsys,
    )
    report = json.loads((tmp_path / "he2.json").read_text())
    assert (
        status == 0 and 3 not in report["inputs"]["frames"] and np.allclose(report["result"]["transform"], x, atol=1e-5)
    )
    assert report["left_out"]["invalid_pose"] == [3] and "1 frames with an invalid pose left out" in out
    # noisy poses: the refinement's predicted error and the noise it weighed by, estimated or given
    x, g, c = bench.simulate_rig(np.random.default_rng(7), (0.1, 0.3), (0.05, 0.25))
    np.savetxt(tmp_path / "gripper.txt", g.reshape(-1, 16))
    np.savetxt(tmp_path / "target.txt", c.reshape(-1, 16))
    files = [
        "calibrate",
        "hand-eye",
        "--marker-poses",
        tmp_path / "gripper.txt",
        "--target-poses",
        tmp_path / "target.txt",
    ]
    status, out = run(files + ["--report", tmp_path / "he3.json"], capsys)
    report = json.loads((tmp_path / "he3.json").read_text())["result"]
    assert status == 0 and "maximum-likelihood refinement" in out and "predicted error (RMS)" in out
    assert np.array(report["covariance"]).shape == (6, 6) and report["predicted_error"]["translation"] > 0
    assert any("translation" in k for k in report["noise"])
    status, out = run(
        files + ["--camera-noise", "0.1,0.3", "--tracker-noise", "0.05,0.25", "--report", tmp_path / "he4.json"],
        capsys,
    )
    given = json.loads((tmp_path / "he4.json").read_text())["result"]
    assert status == 0 and np.allclose(np.array(given["noise"]["camera"]).diagonal()[3:], 0.09)
    assert bench.errors(x, np.array(given["transform"]))[1] < 5.0
    status = main([str(a) for a in files + ["--camera-noise", "-1,0.3"]])
    err = capsys.readouterr().err
    assert status == 2 and "camera_noise" in err and "Traceback" not in err
    status = main([str(a) for a in files + ["--no-refine", "--tracker-noise", "0.1,0.3"]])
    err = capsys.readouterr().err
    assert status == 2 and "--no-refine" in err


def test_extrinsics_from_png_files(tmp_path, capsys):
    from test_extrinsics import BOARD, LEFT, LEFT_TO_RIGHT, RIGHT, TRACKER_TO_CAMERA, VIEWS, errors, stereo_pair

    LEFT.write(tmp_path / "left.yml")
    RIGHT.write(tmp_path / "right.yml")
    np.savetxt(tmp_path / "l2r.txt", LEFT_TO_RIGHT.reshape(1, 16))
    names = ["front", "left side"]
    for k, n in enumerate(names):
        li, ri = stereo_pair(VIEWS[n], seed=k)
        cv2.imwrite(str(tmp_path / f"l{k}.png"), li)
        cv2.imwrite(str(tmp_path / f"r{k}.png"), ri)
    np.savetxt(
        tmp_path / "board.txt", np.stack([tf.invert(TRACKER_TO_CAMERA) @ VIEWS[n] for n in names]).reshape(-1, 16)
    )
    status, out = run(
        [
            "calibrate",
            "extrinsics",
            "--left-camera",
            tmp_path / "left.yml",
            "--right-camera",
            tmp_path / "right.yml",
            "--left-to-right",
            tmp_path / "l2r.txt",
            "--left",
            tmp_path / "l0.png",
            tmp_path / "l1.png",
            "--right",
            tmp_path / "r0.png",
            tmp_path / "r1.png",
            "--board",
            "9,6,25",
            "--board-poses",
            tmp_path / "board.txt",
            "--drop-rows",
            "1",
            "--report",
            tmp_path / "ex.json",
        ],
        capsys,
    )
    assert status == 0 and "2 viewpoint(s), 90 corners used" in out
    report = json.loads((tmp_path / "ex.json").read_text())
    mm, deg = errors(np.array(report["result"]["tracker_to_camera"]))
    assert mm < 0.5 and deg < 0.1 and len(report["residuals_mm"]) == 90 and BOARD == (9, 6, 25.0)
