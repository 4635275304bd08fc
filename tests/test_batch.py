"""Batch processing on a real Dask LocalCluster: two workers give the serial run's outputs bit
for bit; a broken recording fails alone with its reason; a rerun skips what is complete and
redoes what is not; outputs appear whole or not at all."""

from __future__ import annotations

import json
import numpy as np
import pytest

import echovox as ev
from echovox.cli import main
from echovox.cli.batch_procedures import CALIBRATIONS
from echovox.demo.samples import sample_sequence

pytest.importorskip("dask.distributed")


def config(tmp_path, seq) -> str:
    p = tmp_path / "recon.xml"
    p.write_text(f"""<PlusConfiguration version="2.1">
  <CoordinateDefinitions>
    <Transform From="Image" To="Probe" Matrix="{seq.fields["ImageToProbeTransform"]}"/>
  </CoordinateDefinitions>
  <VolumeReconstruction OutputSpacing="0.5 0.5 0.5" ImageCoordinateFrame="Image" ReferenceCoordinateFrame="Reference"
    Interpolation="LINEAR" Optimization="NONE" CompoundingMode="MEAN" FillHoles="OFF" NumberOfThreads="0"/>
</PlusConfiguration>
""")
    return str(p)


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweeps")
    seqs = [sample_sequence(frames=20, width=64, height=48, seed=k) for k in range(4)]
    for k, s in enumerate(seqs):
        ev.io.write_sequence(d / f"sweep{k}.igs.mha", s)
    return d, config(d, seqs[0])


def test_two_workers_give_the_serial_runs_bits(sweeps, tmp_path):
    d, cfg = sweeps
    serial = ev.batch.run(
        "reconstruct", str(d / "sweep*.igs.mha"), tmp_path / "serial", {"config": cfg}, workers=0, progress=False
    )
    cluster = ev.batch.run(
        "reconstruct", sorted(d.glob("sweep*.igs.mha")), tmp_path / "dask", {"config": cfg}, workers=2, progress=False
    )
    assert serial.workers == 0 and cluster.workers == 2
    assert [r["status"] for r in serial.rows] == ["done"] * 4 == [r["status"] for r in cluster.rows]
    # each worker's engine got its share of the two cores
    assert {r["engine_threads"] for r in cluster.rows} == {"1"}
    for k in range(4):
        a, b = (
            ev.io.read_volume(tmp_path / "serial" / f"sweep{k}.nrrd"),
            ev.io.read_volume(tmp_path / "dask" / f"sweep{k}.nrrd"),
        )
        assert a.data.tobytes() == b.data.tobytes() and np.array_equal(a.origin, b.origin)
        assert serial.rows[k]["frames"] == cluster.rows[k]["frames"] > 0
    text = cluster.table()
    assert "sweep0.igs.mha" in text and "frames" in text.splitlines()[0]


def test_a_failure_is_reported_alone_and_a_rerun_resumes(sweeps, tmp_path):
    d, cfg = sweeps
    inputs = sorted(d.glob("sweep*.igs.mha"))[:2] + [tmp_path / "broken.igs.mha"]
    (tmp_path / "broken.igs.mha").write_text("NDims = 3\n")
    out = tmp_path / "out"
    first = ev.batch.run("reconstruct", inputs, out, {"config": cfg}, workers=2, progress=False)
    assert [r["status"] for r in first.rows] == ["done", "done", "failed"]
    assert "broken.igs.mha" in first.rows[2]["input"] and "FormatError" in first.rows[2]["error"]
    assert not (out / "broken.nrrd").exists() and not list(out.glob(".*partial*"))
    # again: the complete ones are skipped; a removed output is made again
    (out / "sweep1.nrrd").unlink()
    second = ev.batch.run("reconstruct", inputs, out, {"config": cfg}, workers=0, progress=False)
    assert [r["status"] for r in second.rows] == ["skipped", "done", "failed"]
    assert second.rows[0]["frames"] == first.rows[0]["frames"]


def test_the_batch_command(sweeps, tmp_path, capsys):
    d, cfg = sweeps
    status = main(
        [
            "batch",
            "reconstruct",
            "--inputs",
            str(d / "sweep*.igs.mha"),
            "--output-dir",
            str(tmp_path / "o"),
            "--config-file",
            cfg,
            "--workers",
            "0",
            "--quiet",
        ]
    )
    out = capsys.readouterr().out
    assert status == 0 and "4 done" in out and "sweep3.igs.mha" in out
    assert (tmp_path / "o" / "batch-reconstruct.json").is_file()
    # a failing input: status 1, the others written
    (tmp_path / "bad.igs.mha").write_text("NDims = 3\n")
    status = main(
        [
            "batch",
            "reconstruct",
            "--inputs",
            str(d / "sweep0.igs.mha"),
            str(tmp_path / "bad.igs.mha"),
            "--output-dir",
            str(tmp_path / "p"),
            "--config-file",
            cfg,
            "--workers",
            "0",
            "--quiet",
        ]
    )
    assert status == 1 and (tmp_path / "p" / "sweep0.nrrd").is_file() and "1 failed" in capsys.readouterr().out


def test_calibrate_task_matches_the_library(tmp_path):
    rng = np.random.default_rng(4)
    tip, pivot = np.array([1.0, 2.0, 150.0]), np.array([10.0, -20.0, 5.0])
    poses = []
    for _ in range(40):
        rot = ev.transforms.from_rotvec(rng.normal(scale=0.4, size=3))[:3, :3]
        m = np.eye(4)
        m[:3, :3] = rot
        m[:3, 3] = pivot - rot @ tip + rng.normal(scale=0.05, size=3)
        poses.append(m)
    seq = ev.io.TrackedSequence(
        images=np.zeros((40, 0, 0), np.uint8),
        timestamps=np.arange(40) / 20.0,
        transforms={"StylusToTracker": np.stack(poses)},
    )
    ev.io.write_sequence(tmp_path / "pivot.igs.mha", seq)
    r = ev.batch.run("calibrate", [tmp_path / "pivot.igs.mha"], tmp_path / "cal", workers=0, progress=False)
    want = ev.calibration.pivot(np.stack(poses))
    assert r.rows[0]["status"] == "done" and np.allclose(r.rows[0]["tip_mm"], np.round(want.tip, 4))
    with pytest.raises(ValueError, match="task must be one of"):
        ev.batch.run("frobnicate", [tmp_path / "pivot.igs.mha"], tmp_path / "cal")
    with pytest.raises(ValueError, match="needs config"):
        ev.batch.run("reconstruct", [tmp_path / "pivot.igs.mha"], tmp_path / "cal")
    with pytest.raises(FileNotFoundError, match="no input matches"):
        ev.batch.run("calibrate", str(tmp_path / "nothing*.mha"), tmp_path / "cal")


def test_an_existing_cluster_by_its_schedulers_address(sweeps, tmp_path):
    from dask.distributed import LocalCluster

    d, cfg = sweeps
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        r = ev.batch.run(
            "reconstruct",
            sorted(d.glob("sweep*.igs.mha"))[:2],
            tmp_path / "o",
            {"config": cfg},
            scheduler=cluster.scheduler_address,
            progress=False,
        )
    assert r.workers == 1 and [row["status"] for row in r.rows] == ["done", "done"]
    ev.batch.run(
        "reconstruct", sorted(d.glob("sweep*.igs.mha"))[:2], tmp_path / "s", {"config": cfg}, workers=0, progress=False
    )
    for k in range(2):
        assert (
            ev.io.read_volume(tmp_path / "o" / f"sweep{k}.nrrd").data.tobytes()
            == ev.io.read_volume(tmp_path / "s" / f"sweep{k}.nrrd").data.tobytes()
        )


def test_amode_track_and_track_tasks(tmp_path):
    import shlex

    import cv2

    from echovox.demo.amode import run_amode_demo
    from echovox.tracking import Camera, MarkerRig, render_rig

    # amode-track: the demo's recording, as the CLI would track it
    r = run_amode_demo(tmp_path / "a", frames=30, quiet=True)
    words = shlex.split(r["command"])
    opt = lambda flag: words[words.index(flag) + 1]  # noqa: E731
    res = ev.batch.run(
        "amode-track",
        [words[2]],
        tmp_path / "amode",
        {
            "brace": opt("--brace"),
            "mesh": opt("--mesh"),
            "init": opt("--init-bone-to-brace"),
            "offset": float(opt("--offset")),
        },
        workers=0,
        progress=False,
    )
    row = res.rows[0]
    assert row["status"] == "done" and row["frames"] == 30 and row["tracked"] == 30
    name = words[2].rstrip("/").split("/")[-1].split(".")[0]
    assert (tmp_path / "amode" / name / "poses.csv").is_file() and (
        tmp_path / "amode" / name / "BoneToBrace.igs.mha"
    ).is_file()
    # track: a short rendered video of a rig
    cam = Camera([[700.0, 0, 319.5], [0, 700, 239.5], [0, 0, 1]], [0, 0, 0, 0, 0], (640, 480))
    rig = MarkerRig.dodecahedron(40.0, 25.0)
    cam.write(tmp_path / "cam.yml")
    rig.to_json(tmp_path / "rig.json")
    writer = cv2.VideoWriter(
        str(tmp_path / "probe.avi"), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, cam.size, isColor=False
    )
    poses = [ev.transforms.from_rotvec([0.2, 0.1 * k, 0.0], [5.0 * k, 0.0, 320.0]) for k in range(5)]
    for m in poses:
        writer.write(render_rig(cam, rig, m))
    writer.release()
    res = ev.batch.run(
        "track",
        [tmp_path / "probe.avi"],
        tmp_path / "track",
        {"camera": str(tmp_path / "cam.yml"), "rigs": [str(tmp_path / "rig.json")]},
        workers=0,
        progress=False,
    )
    assert res.rows[0]["status"] == "done" and res.rows[0]["frames"] == 5 and res.rows[0][f"tracked_{rig.name}"] == 5
    rows = np.genfromtxt(tmp_path / "track" / "probe.poses.csv", delimiter=",", skip_header=1, usecols=range(5, 21))
    assert np.allclose(rows[:, [3, 7, 11]], np.array([m[:3, 3] for m in poses]), atol=1.0)


def _hand_eye_sequences(folder, n=2):
    from test_calibration import load_bench

    bench = load_bench("hand_eye")
    paths, truth = [], []
    for k in range(n):
        x, g, c = bench.simulate(np.random.default_rng(10 + k), noisy=False)
        seq = ev.io.TrackedSequence(
            np.zeros((len(g), 0, 0), np.uint8),
            np.arange(len(g)) * 0.1,
            {"MarkerToTracker": g, "TargetToCamera": c},
            {"MarkerToTracker": np.ones(len(g), bool), "TargetToCamera": np.ones(len(g), bool)},
        )
        paths.append(folder / f"station{k}.igs.mha")
        ev.io.write_sequence(paths[-1], seq)
        truth.append(x)
    return paths, truth


def test_batch_calibrate_hand_eye_and_a_recording_that_cannot_calibrate(tmp_path):
    """`batch calibrate --procedure hand-eye`: each recording through the command's own procedure, its
    report and printout written; a recording whose verdict fails gives no result, its row says why."""
    paths, truth = _hand_eye_sequences(tmp_path)
    still = ev.io.read_sequence(paths[0])
    for name in still.transforms:  # nothing moves: AX = XB cannot be solved
        still.transforms[name] = np.repeat(still.transforms[name][:1], len(still), axis=0)
    ev.io.write_sequence(tmp_path / "still.igs.mha", still)
    args = ["--marker-transform", "MarkerToTracker", "--target-transform", "TargetToCamera", "--method", "tsai"]
    r = ev.batch.run(
        CALIBRATIONS["hand-eye"],
        [*paths, tmp_path / "still.igs.mha"],
        tmp_path / "he",
        {"args": args},
        workers=0,
        progress=False,
    )
    rows = {row["input"].split("/")[-1]: row for row in r.rows}
    for p, x in zip(paths, truth):
        assert rows[p.name]["status"] == "done"
        report = json.loads((tmp_path / "he" / f"{p.name.split('.')[0]}.hand-eye.json").read_text())
        assert np.allclose(report["result"]["transform"], x, atol=1e-6)
        assert "CameraToMarker" in (tmp_path / "he" / f"{p.name.split('.')[0]}.hand-eye.txt").read_text()
    assert rows["still.igs.mha"]["status"] == "failed" and "motions that rotate" in rows["still.igs.mha"]["error"]
    assert not (tmp_path / "he" / "still.hand-eye.json").exists()
    with pytest.raises(ValueError, match="unrecognized arguments"):
        ev.batch.run(CALIBRATIONS["hand-eye"], paths, tmp_path / "x", {"args": ["--no-such-flag"]}, workers=0)


def test_batch_calibrate_from_the_command_line(tmp_path, plus_images, capsys):
    """The command line: --procedure with the command's own arguments after --procedure-args; probe on fCal's own
    recording, hand-eye on two stations, temporal on a tracked video holding both streams."""
    from echovox.cli import main

    paths, _ = _hand_eye_sequences(tmp_path)
    common = ["--workers", "0", "--quiet"]
    status = main(
        ["batch", "calibrate", "--procedure", "hand-eye", "--inputs", *map(str, paths),
         "--output-dir", str(tmp_path / "o"), *common,
         "--procedure-args", "--marker-transform", "MarkerToTracker", "--target-transform", "TargetToCamera"]
    )  # fmt: skip
    out = capsys.readouterr().out
    assert status == 0 and "2 done" in out and (tmp_path / "o" / "batch-calibrate-hand-eye.json").is_file()
    fcal = plus_images.parent / "ConfigFiles" / "Testing" / "PlusDeviceSet_fCal_Sim_SpatialCalibration_1.2.xml"
    recording = str(plus_images / "fCal_Test_Calibration_3NWires.igs.mha")
    status = main(
        ["batch", "calibrate", "--procedure", "probe", "--inputs", recording, "--output-dir", str(tmp_path / "p"),
         *common, "--procedure-args", "--config-file", str(fcal)]
    )  # fmt: skip
    assert status == 0, capsys.readouterr().err
    report = json.loads((tmp_path / "p" / "fCal_Test_Calibration_3NWires.probe.json").read_text())
    assert abs(report["calibration_3d_error_mm"]["mean_best_95pct"] - 1.155) < 0.01
    # temporal: the water tank's tracker poses resampled at its video frames' times, into one recording
    video = ev.io.read_sequence(plus_images / "WaterTankBottomTranslationVideoBuffer.igs.mha")
    tracker = ev.io.read_sequence(plus_images / "WaterTankBottomTranslationTrackerBuffer.igs.mha")
    video.transforms, video.transform_valid = {}, {}
    for name in ("ProbeToTracker", "ReferenceToTracker"):  # what the lag is measured on
        poses, v = tracker.transforms[name].copy(), tracker.transform_valid[name]
        u, _, vt = np.linalg.svd(poses[:, :3, :3])  # the file's rotations to their nearest orthonormal ones
        poses[:, :3, :3] = u @ vt
        at, ok = ev.resample_poses(tracker.timestamps[v], poses[v], video.timestamps, max_gap=0.5)
        video.transforms[name], video.transform_valid[name] = at, ok
    ev.io.write_sequence(tmp_path / "tank.igs.mha", video)
    status = main(
        ["batch", "calibrate", "--procedure", "temporal", "--inputs", str(tmp_path / "tank.igs.mha"),
         "--output-dir", str(tmp_path / "t"), "--workers", "0", "--quiet"]
    )  # fmt: skip
    assert status == 0, capsys.readouterr().err
    lag = json.loads((tmp_path / "t" / "tank.temporal.json").read_text())["result"]["tracker_lag_s"]
    assert abs(lag - -0.0648266) < 0.005  # PLUS's TrackerLagSec on these recordings, its tolerance
    capsys.readouterr()
    status = main(
        [
            "batch",
            "reconstruct",
            "--inputs",
            str(paths[0]),
            "--output-dir",
            str(tmp_path / "r"),
            "--procedure-args",
            "x",
        ]
    )
    assert status == 2 and "takes no --procedure-args" in capsys.readouterr().err


def test_batch_calibrate_extrinsics_sessions(tmp_path):
    """--procedure extrinsics: each input a session's folder (its image pairs and board poses); a folder
    without its poses file is that row's reason."""
    import cv2
    from test_extrinsics import LEFT, LEFT_TO_RIGHT, RIGHT, TRACKER_TO_CAMERA, VIEWS, errors, stereo_pair

    LEFT.write(tmp_path / "left.yml")
    RIGHT.write(tmp_path / "right.yml")
    np.savetxt(tmp_path / "l2r.txt", LEFT_TO_RIGHT.reshape(1, 16))
    names = ["front", "left side"]
    for session in ("monday", "tuesday"):
        d = tmp_path / "sessions" / session
        d.mkdir(parents=True)
        for k, n in enumerate(names):
            li, ri = stereo_pair(VIEWS[n], seed=k + (session == "tuesday"))
            cv2.imwrite(str(d / f"left{k}.png"), li)
            cv2.imwrite(str(d / f"right{k}.png"), ri)
        if session == "monday":
            poses = np.stack([ev.transforms.invert(TRACKER_TO_CAMERA) @ VIEWS[n] for n in names])
            np.savetxt(d / "board_poses.txt", poses.reshape(-1, 16))
    args = ["--left-camera", tmp_path / "left.yml", "--right-camera", tmp_path / "right.yml"]
    args += ["--left-to-right", tmp_path / "l2r.txt", "--board", "9,6,25", "--drop-rows", "1"]
    r = ev.batch.run(
        CALIBRATIONS["extrinsics"],
        sorted((tmp_path / "sessions").iterdir()),
        tmp_path / "out",
        {"args": [str(a) for a in args]},
        workers=0,
        progress=False,
    )
    rows = {row["input"].split("/")[-1]: row for row in r.rows}
    assert rows["monday"]["status"] == "done" and rows["tuesday"]["status"] == "failed"
    assert "board_poses.txt" in rows["tuesday"]["error"]
    report = json.loads((tmp_path / "out" / "monday.extrinsics.json").read_text())
    mm, deg = errors(np.array(report["result"]["tracker_to_camera"]))
    assert mm < 0.5 and deg < 0.1
