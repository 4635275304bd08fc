"""The live pipeline end to end on loopback with no device: a rendered camera video of the
probe's ArUco rig and ultrasound frames from an OpenIGTLink server (as from PLUS Server),
paced in real time; the reconstruction, the streamed poses, images and volume snapshots, the
recording and the per-stage latency; a source that stops early, a Slicer client that leaves and
comes back, and a stage that is too slow."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

import echovox as ev
from echovox import transforms as tf
from echovox.stream.live import LivePipeline, igtl_frames, paced
from echovox.tracking import ArucoTracker, Camera, MarkerRig, render_rig

RATE, US_RATE = 30.0, 20.0
CAMERA = Camera([[700.0, 0, 319.5], [0, 700, 239.5], [0, 0, 1]], [0, 0, 0, 0, 0], (640, 480))
IMAGE_TO_PROBE = tf.from_rotvec([0, 0, 0], [-6.4, 40.0, 0.0]) @ np.diag([0.2, 0.2, 0.2, 1.0])


def probe_poses(frames: int) -> np.ndarray:
    t = np.arange(frames) / RATE
    xyz = np.column_stack([30 * np.sin(0.9 * t), 15 * np.sin(1.3 * t), 320 + 10 * np.sin(0.7 * t)])
    rot = np.column_stack([0.3 * np.sin(0.8 * t), 0.2 * np.sin(1.1 * t), 0.1 * np.sin(0.6 * t)])
    return tf.from_rotvec(rot, xyz)


@pytest.fixture(scope="module")
def scene():
    rig = MarkerRig.dodecahedron(40.0, 25.0)
    frames = 45
    truth = probe_poses(frames)
    video = [(render_rig(CAMERA, rig, truth[i], seed=i), i / RATE) for i in range(frames)]
    rng = np.random.default_rng(3)
    us_times = np.arange(0.1, (frames - 3) / RATE, 1 / US_RATE)
    us = [((rng.random((48, 64)) * 200).astype(np.uint8), float(t)) for t in us_times]
    return rig, truth, video, us


def reconstructor_for(truth):
    i2r = truth @ IMAGE_TO_PROBE
    rec = ev.VolumeReconstructor(1.0, interpolation="nearest", compounding="mean")
    rec.fit_grid(i2r, (64, 48))
    return rec


def test_live_pipeline_from_a_plus_like_server_to_slicer(scene, tmp_path):
    rig, truth, video, us = scene
    plus = ev.stream.IgtlServer(port=0)  # the ultrasound source, as PLUS Server
    out = ev.stream.IgtlServer(port=0)  # what Slicer connects to
    source = ev.stream.IgtlClient(port=plus.port)
    slicer = ev.stream.IgtlClient(port=out.port, queue_depth=500)
    assert plus.wait_for_clients(1, 5) and out.wait_for_clients(1, 5)
    recorder = ev.stream.Recorder(tmp_path / "live.igs.mha", ["ProbeToReference", "ImageToReference"])
    pipe = LivePipeline(
        ArucoTracker(CAMERA, [rig]),
        rig.name,
        IMAGE_TO_PROBE,
        reconstructor_for(truth),
        server=out,
        recorder=recorder,
        snapshot_every=0.5,
        smoothing=None,
    )
    start = time.monotonic() + 0.2

    def feed():
        for image, t in paced(us, start):
            plus.send_image("Image", image, timestamp=t)
        plus.flush(5)
        time.sleep(0.3)
        plus.close()  # the source stops

    feeder = threading.Thread(target=feed)
    feeder.start()
    report = pipe.run(paced(video, start), igtl_frames(source, "Image", idle=2.0))
    feeder.join()
    recorder.close()
    assert not report.errors, report.errors
    assert report.camera_frames == len(video) and report.tracked >= len(video) - 2
    assert report.ultrasound_frames == len(us) and report.inserted >= len(us) - 2 and report.sent == report.inserted
    assert sum(report.dropped.values()) == 0
    for stage in ("camera to pose", "ultrasound to insertion", "ultrasound to sent"):
        assert report.latency[stage]["count"] > 0 and report.latency[stage]["median_ms"] < 500
    assert "latency camera to pose" in report.text()
    # the recording: each inserted frame with ImageToReference near the truth at its time
    seq = ev.io.read_sequence(tmp_path / "live.igs.mha")
    assert len(seq) == report.inserted
    want, _ = ev.resample_poses(np.arange(len(truth)) / RATE, truth, seq.timestamps)
    err = np.linalg.norm(seq.transforms["ProbeToReference"][:, :3, 3] - want[:, :3, 3], axis=1)
    assert np.median(err) < 0.5 and err.max() < 2.0
    us_times = np.array([t for _, t in us])
    for k in (0, len(seq) - 1):  # the frames themselves (their times through OpenIGTLink's 2^-32 s)
        assert np.array_equal(seq.images[k], us[int(np.argmin(np.abs(us_times - seq.timestamps[k])))][0])
    # Slicer saw poses, images and volume snapshots
    got = [slicer.receive("ProbeToReference", timeout=2) for _ in range(report.sent)]
    assert all(g is not None for g in got)
    vols = []
    while (v := slicer.receive("Volume", timeout=1)) is not None:
        vols.append(v)
    assert vols and vols[-1].image.shape == pipe.reconstructor.volume().data.shape
    assert np.array_equal(vols[-1].image, pipe.reconstructor.volume().data)
    slicer.close()
    source.close()
    out.close()


def test_a_slow_stage_drops_frames_and_a_client_comes_back(scene):
    rig, truth, video, us = scene
    out = ev.stream.IgtlServer(port=0)
    slicer = ev.stream.IgtlClient(port=out.port, queue_depth=500)
    assert out.wait_for_clients(1, 5)
    # reconstruction takes 0.15 s a frame while frames come every 0.05 s: its queue of 3 drops
    pipe = LivePipeline(
        ArucoTracker(CAMERA, [rig]),
        rig.name,
        IMAGE_TO_PROBE,
        reconstructor_for(truth),
        server=out,
        queue_depth=3,
        stage_delay={"reconstruction": 0.15},
        snapshot_every=100.0,
    )
    start = time.monotonic() + 0.2
    events = {}

    def leave_and_return():
        time.sleep(0.5)
        slicer.close()
        events["left"] = time.monotonic()
        time.sleep(0.3)
        events["client"] = ev.stream.IgtlClient(port=out.port, queue_depth=500)

    t = threading.Thread(target=leave_and_return)
    t.start()
    report = pipe.run(paced(video, start), paced(us, start))
    t.join()
    assert not report.errors
    assert report.dropped["reconstruction"] > 0
    assert report.inserted + report.no_pose + report.dropped["reconstruction"] == len(us)
    back = events["client"]
    assert back.receive("ProbeToReference", timeout=5) is not None  # streaming went on to the new client
    back.close()
    out.close()


def test_an_interrupt_ends_the_run_at_once_and_counts_what_was_left(scene):
    """Ctrl-C in the middle of a session whose stages are behind (queues of 20 holding frames):
    run() returns within a fraction of a second with the interrupt in its report and the frames
    the queues still held counted, not processed; every frame is accounted for."""
    import _thread

    rig, truth, video, us = scene
    pipe = LivePipeline(
        ArucoTracker(CAMERA, [rig]),
        rig.name,
        IMAGE_TO_PROBE,
        reconstructor_for(truth),
        queue_depth=20,
        stage_delay={"tracking": 0.1, "reconstruction": 0.1},
        smoothing=None,
    )
    timer = threading.Timer(0.8, _thread.interrupt_main)
    start = time.monotonic()
    timer.start()
    report = pipe.run(iter(video), iter(us))  # unpaced: every frame arrives at once, the stages fall behind
    ended = time.monotonic() - start - 0.8
    assert isinstance(report.interrupted, KeyboardInterrupt)
    assert ended < 0.5, f"run() took {ended:.2f} s after the interrupt"
    left = report.unprocessed
    assert left["tracking"] > 0 and left["reconstruction"] > 0
    assert (
        f"left unprocessed at the interrupt: tracking {left['tracking']}, reconstruction {left['reconstruction']}"
        in report.text()
    )
    # each frame was processed (the one in a stage's hands finished), dropped, or left in a queue
    assert (
        report.camera_frames - 3
        <= report.tracked + report.dropped["tracking"] + left["tracking"]
        <= report.camera_frames
    )
    assert (
        report.inserted + report.no_pose + report.dropped["reconstruction"] + left["reconstruction"]
        == report.ultrasound_frames
    )


def test_bad_setups_are_refused(scene):
    rig, truth, _, _ = scene
    with pytest.raises(ValueError, match="must be rigs of the tracker"):
        LivePipeline(ArucoTracker(CAMERA, [rig]), "nope", IMAGE_TO_PROBE, reconstructor_for(truth))
    with pytest.raises(ValueError, match="image_to_probe"):
        LivePipeline(ArucoTracker(CAMERA, [rig]), rig.name, np.eye(3), reconstructor_for(truth))
    with pytest.raises(ValueError, match="queue_depth"):
        LivePipeline(ArucoTracker(CAMERA, [rig]), rig.name, IMAGE_TO_PROBE, reconstructor_for(truth), queue_depth=0)


def test_the_live_command_from_files_and_a_server(scene, tmp_path, capsys):
    import cv2

    from echovox.cli import main

    rig, truth, video, us = scene
    CAMERA.write(tmp_path / "camera.yml")
    rig.to_json(tmp_path / "rig.json")
    np.savetxt(tmp_path / "i2p.txt", IMAGE_TO_PROBE)
    writer = cv2.VideoWriter(
        str(tmp_path / "probe.avi"), cv2.VideoWriter_fourcc(*"FFV1"), RATE, CAMERA.size, isColor=False
    )
    for image, _ in video:
        writer.write(image)
    writer.release()
    plus = ev.stream.IgtlServer(port=0)
    grid = reconstructor_for(truth)
    lo = np.asarray(grid.origin, float)
    size = (np.asarray(grid.dimensions) - 1) * np.asarray(grid.spacing, float)

    def feed():
        assert plus.wait_for_clients(1, 20)
        start = time.monotonic()
        for image, t in paced(us, start):
            plus.send_image("Image", image, timestamp=t)
        plus.flush(5)
        time.sleep(0.5)
        plus.close()

    feeder = threading.Thread(target=feed)
    feeder.start()
    status = main(
        [
            "live",
            "--camera",
            str(tmp_path / "camera.yml"),
            "--rig",
            str(tmp_path / "rig.json"),
            "--image-to-probe",
            str(tmp_path / "i2p.txt"),
            "--video",
            str(tmp_path / "probe.avi"),
            "--us-port",
            str(plus.port),
            "--spacing",
            "1",
            "--volume-origin",
            ",".join(map(str, lo)),
            "--volume-size",
            ",".join(map(str, size)),
            "--port",
            "-1",
            "--record",
            str(tmp_path / "live.igs.mha"),
            "--volume-out",
            str(tmp_path / "v.nrrd"),
            "--record-camera",
            str(tmp_path / "camera.igs.mha"),
        ]
    )
    feeder.join()
    out = capsys.readouterr().out
    assert status == 0, out
    assert f"{len(video)} camera frames" in out and "latency ultrasound to insertion" in out
    seq = ev.io.read_sequence(tmp_path / "live.igs.mha")
    assert len(seq) >= len(us) - 3 and (tmp_path / "v.nrrd").is_file()
    # every camera frame recorded with the probe's pose
    cam = ev.io.read_sequence(tmp_path / "camera.igs.mha")
    name = rig.name[:1].upper() + rig.name[1:] + "ToCamera"
    assert len(cam) == len(video) and np.array_equal(cam.images[5][..., 0], video[5][0])  # the video reads back as BGR
    assert cam.transform_valid[name].sum() >= len(video) - 2
    np.testing.assert_allclose(cam.transforms[name][10][:3, 3], truth[10][:3, 3], atol=1.0)


def test_a_recorder_given_no_frame_leaves_no_file(tmp_path):
    """Stopped before its first frame (an interrupt as a command begins), a recording has
    nothing to keep: no sequence and no working files are left."""
    from echovox.stream.recorder import Recorder

    out = tmp_path / "empty.igs.mha"
    rec = Recorder(out, ["ProbeToReference"])
    assert rec.close() == out
    assert list(tmp_path.iterdir()) == []
    # one frame is kept, whole
    rec = Recorder(out, ["ProbeToReference"])
    rec.write(0.5, {"ProbeToReference": np.eye(4)}, np.zeros((4, 5), np.uint8))
    rec.close()
    assert [p.name for p in tmp_path.iterdir()] == ["empty.igs.mha"] and len(ev.io.read_sequence(out)) == 1
