"""Degenerate input gives a verdict, not a number (issue 28): every calibration's result carries
ok / weak / failed with its reasons. The reference recordings of PLUS, scikit-surgery,
LSQRRecipes and OpenCV pass; spoiled or wrong versions of them fail with their reason, through
Python and through the command line (exit status 1, the reason and what to do)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import echovox as ev
from echovox import transforms as tf
from echovox.cli import main


def run(argv, capsys):
    status = main([str(a) for a in argv])
    out = capsys.readouterr()
    return status, out.out, out.err


# -- pivot ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sksurgery_pivot(shared_data):
    folder = shared_data / "calib" / "pivot_sksurgerycore" / "PivotCalibration"
    return np.stack([np.loadtxt(f) for f in sorted(folder.glob("*.txt"))])


def test_pivot_verdicts_on_reference_and_spoiled_recordings(sksurgery_pivot, shared_data, plus_images):
    assert ev.calibration.pivot(sksurgery_pivot).verdict.status == "ok"
    d = np.loadtxt(shared_data / "calib" / "lsqrrecipes" / "pivotCalibrationData.txt")
    lsqr = tf.from_quaternion(d[:, 3:] / np.linalg.norm(d[:, 3:], axis=1, keepdims=True), d[:, :3])
    assert ev.calibration.pivot(lsqr).verdict.status == "ok"
    # the tip slipped half way: the second half 15 mm off in the tool frame
    slipped = sksurgery_pivot.copy()
    half = len(slipped) // 2
    slipped[half:, :3, 3] += np.einsum("nij,j->ni", slipped[half:, :3, :3], [15.0, 0, 0])
    v = ev.calibration.pivot(slipped).verdict
    assert v.failed and "scatter" in v.reasons[0] and v.advice
    # a few poses about one pose: too little rotation, measured and the range needed named
    angle = np.degrees(np.arccos(np.clip((np.einsum("ij,nij->n", lsqr[0, :3, :3], lsqr[:, :3, :3]) - 1) / 2, -1, 1)))
    near = lsqr[angle < 4.0]
    assert len(near) >= 6
    v = ev.calibration.pivot(near).verdict
    assert v.failed and any("deg about its tip" in r and "at least 10 deg" in r for r in v.reasons), v
    # PLUS's freehand recording's stylus lies still: not a pivot recording
    seq = ev.io.read_sequence(plus_images / "SpinePhantomFreehand.igs.mha")
    stylus = seq.transforms["StylusToTracker"][seq.transform_valid["StylusToTracker"]]
    v = ev.calibration.pivot(stylus).verdict
    assert v.failed and any("moves 0.3 mm" in r for r in v.reasons) and v.measures["rotation_deg"] < 1


def test_pivot_command_fails_with_the_reason_and_reports_it(plus_images, tmp_path, capsys):
    status, out, err = run(
        ["calibrate", "pivot", plus_images / "SpinePhantomFreehand.igs.mha", "--report", tmp_path / "p.json"], capsys
    )
    assert (
        status == 1
        and "pivot calibration from StylusToTracker failed" in err
        and "record again" in err
        and err.count("\n") == 1
    )
    assert "tip in the marker frame" not in out  # no number it cannot stand behind
    report = json.loads((tmp_path / "p.json").read_text())
    assert report["verdict"]["status"] == "failed" and "result" not in report


def test_pivot_command_passes_scikit_surgerys_recording_with_its_verdict(sksurgery_pivot, tmp_path, capsys):
    seq = ev.io.TrackedSequence(
        np.zeros((len(sksurgery_pivot), 0, 0), np.uint8),
        np.arange(len(sksurgery_pivot)) / 20.0,
        {"StylusToTracker": sksurgery_pivot},
        {"StylusToTracker": np.ones(len(sksurgery_pivot), bool)},
    )
    ev.io.write_sequence(tmp_path / "p.igs.mha", seq)
    status, out, _ = run(["calibrate", "pivot", tmp_path / "p.igs.mha", "--report", tmp_path / "p.json"], capsys)
    assert status == 0 and "verdict: ok" in out
    assert json.loads((tmp_path / "p.json").read_text())["verdict"]["status"] == "ok"


# -- temporal -------------------------------------------------------------------------------------
def test_temporal_verdicts(plus_images, capsys):
    video = ev.io.read_sequence(plus_images / "WaterTankBottomTranslationVideoBuffer.igs.mha")
    tracker = ev.io.read_sequence(plus_images / "WaterTankBottomTranslationTrackerBuffer.igs.mha")
    assert ev.calibration.temporal(tracker, video).verdict.status == "ok"
    # a tracker whose samples are shuffled in time shows no motion the video shows
    order = np.random.default_rng(0).permutation(len(tracker))
    shuffled = ev.io.TrackedSequence(
        tracker.images,
        tracker.timestamps,
        {k: v[order] for k, v in tracker.transforms.items()},
        {k: v[order] for k, v in tracker.transform_valid.items()},
    )
    v = ev.calibration.temporal(shuffled, video).verdict
    assert v.failed and any("do not show the same motion" in r for r in v.reasons)
    # one file given as both streams (the case): the lag pinned at the search's edge from 9 samples
    spine = plus_images / "SpinePhantomFreehand.igs.mha"
    status, out, err = run(["calibrate", "temporal", spine, spine, "--quiet"], capsys)
    assert (
        status == 1
        and "at the limit of the search" in err
        and "9 tracker samples" in err
        and "TrackerLagSec" not in out
    )


# -- probe calibrations ---------------------------------------------------------------------------
def test_nwire_verdicts_and_the_phantom_hint(plus_images, capsys):
    configs = plus_images.parent / "ConfigFiles"
    seq = ev.io.read_sequence(plus_images / "fCal_Test_Calibration_3NWires.igs.mha")
    r = ev.calibration.nwire(seq, configs / "Testing" / "PlusDeviceSet_fCal_Sim_SpatialCalibration_1.2.xml")
    assert r.verdict.status == "ok"
    # the other fCal configuration's phantom is not the one recorded: said, with the wires it expected
    status, _, err = run(
        [
            "calibrate",
            "probe",
            plus_images / "fCal_Test_Calibration_3NWires.igs.mha",
            "--config-file",
            configs / "PlusDeviceSet_fCal_Sim_SpatialCalibration_2.0.xml",
            "--quiet",
        ],
        capsys,
    )
    assert (
        status == 2
        and "0 of 188 frames" in err
        and "phantom definition" in err
        and "may not match the recording" in err
    )
    assert "1:H5_h5" in err or "G1_g1" in err


def test_crosswire_verdicts(shared_data, tmp_path, capsys):
    folder = shared_data / "calib" / "lsqrrecipes"
    rows = np.loadtxt(folder / "crossWirePhantomTransformations.txt").reshape(-1, 3, 4)
    poses = np.concatenate([rows, np.tile([0, 0, 0, 1.0], (len(rows), 1, 1))], axis=1)
    pixels = np.loadtxt(folder / "crossWirePhantom2DPoints.txt")
    assert ev.calibration.crosswire(pixels, poses).verdict.status == "ok"
    # the probe held at nearly one orientation (translated, turned by a degree or two): the scales
    # and the crossing are hardly separable
    still = poses.copy()
    jitter = tf.from_rotvec(
        np.random.default_rng(0).normal(scale=np.radians(1.0), size=(len(poses), 3)), np.zeros((len(poses), 3))
    )
    still[:, :3, :3] = jitter[:, :3, :3] @ poses[0, :3, :3]
    v = ev.calibration.crosswire(pixels, still).verdict
    assert v.failed and any("orientation varies" in r and "at least 10 deg" in r for r in v.reasons), v
    seq = ev.io.TrackedSequence(
        np.zeros((len(still), 0, 0), np.uint8),
        np.arange(len(still)) * 0.1,
        {"ProbeToTracker": still},
        {"ProbeToTracker": np.ones(len(still), bool)},
    )
    ev.io.write_sequence(tmp_path / "cw.igs.mha", seq)
    np.savetxt(tmp_path / "px.txt", pixels)
    status, out, err = run(
        [
            "calibrate",
            "probe",
            tmp_path / "cw.igs.mha",
            "--method",
            "crosswire",
            "--points",
            tmp_path / "px.txt",
            "--transform",
            "ProbeToTracker",
            "--snippet",
            tmp_path / "s.xml",
        ],
        capsys,
    )
    assert status == 1 and "crosswire probe calibration failed" in err and "tilted" in err
    assert "ImageToProbe" not in out and not (tmp_path / "s.xml").exists()


# -- hand-eye -------------------------------------------------------------------------------------
def _opencv_case(shared_data):
    case = json.loads((shared_data / "calib" / "opencv_handeye" / "regression_24871.json").read_text())

    def pose(rot, t):
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = rot, np.ravel(t)
        return m

    g = np.stack([pose(p["R_gripper2base"], p["t_gripper2base"]) for p in case["poses"]])
    c = np.stack([pose(p["R_target2cam"], p["t_target2cam"]) for p in case["poses"]])
    return g, c


def test_hand_eye_verdicts(shared_data, tmp_path, capsys):
    g, c = _opencv_case(shared_data)
    assert ev.calibration.hand_eye_from_poses(g, c).verdict.status == "ok"
    # stations that turn about one axis (within 5 degrees): X is not determined
    rng = np.random.default_rng(1)
    x = tf.from_rotvec([0.1, 0.2, 0.3], [10.0, 20.0, 30.0])  # CameraToMarker
    target = tf.from_rotvec([0.0, 0.0, 0.0], [0.0, 0.0, 500.0])  # TargetToTracker
    axis = np.array([0.0, 0.0, 1.0])
    gs, cs = [], []
    for k in range(8):
        tilt = rng.normal(scale=np.radians(0.5), size=3)
        m = tf.from_rotvec(axis * np.radians(25 * k) + tilt, rng.normal(scale=50, size=3))  # MarkerToTracker
        gs.append(m)
        cs.append(tf.invert(m @ x) @ target)
    v = ev.calibration.hand_eye_from_poses(np.stack(gs), np.stack(cs)).verdict
    assert v.failed and any("about any other" in r for r in v.reasons), v
    np.savetxt(tmp_path / "g.txt", np.stack(gs).reshape(-1, 16))
    np.savetxt(tmp_path / "c.txt", np.stack(cs).reshape(-1, 16))
    status, out, err = run(
        [
            "calibrate",
            "hand-eye",
            "--marker-poses",
            tmp_path / "g.txt",
            "--target-poses",
            tmp_path / "c.txt",
            "--report",
            tmp_path / "he.json",
        ],
        capsys,
    )
    assert status == 1 and "hand-eye calibration failed" in err and "different axes" in err and "yaw" not in out
    assert json.loads((tmp_path / "he.json").read_text())["verdict"]["status"] == "failed"


# -- paired points --------------------------------------------------------------------------------
def test_paired_point_verdicts(shared_data):
    anchors = json.loads((shared_data / "calib" / "registration_sksurgerycore" / "anchors.json").read_text())
    bard = anchors["BARD_reflection_test"]
    assert ev.rigid_register(bard["moving_ct"], bard["fixed_world"]).verdict.status == "ok"
    moving, fixed = np.asarray(bard["moving_ct"], float), np.asarray(bard["fixed_world"], float)
    # the pairing shuffled: a large FRE against the points' spread
    v = ev.rigid_register(moving, fixed[np.roll(np.arange(len(fixed)), 1)]).verdict
    assert v.failed and "paired wrongly" in v.reasons[0]
    # points on a line: the rotation about it is free
    line = np.outer(np.arange(5.0), [1.0, 2.0, 0.5]) + np.random.default_rng(0).normal(scale=1e-3, size=(5, 3))
    v = ev.rigid_register(line, line + [1.0, 0, 0]).verdict
    assert v.failed and "on a line" in v.reasons[0]
