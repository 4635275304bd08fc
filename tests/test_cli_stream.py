"""``echovox replay`` and ``echovox receive`` end to end on loopback: a recorded sequence
replayed as PLUS Server would and recorded back, frame for frame; replay read by pyigtl (an
independent client); receive from a server that stops."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

import echovox as ev
from echovox.cli import main
from echovox.demo.samples import sample_sequence
from echovox.repository import TransformRepository


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, seconds: float) -> None:
    """Waits until a server listens on ``port``."""
    deadline = time.time() + seconds
    while True:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            assert time.time() < deadline
            time.sleep(0.05)


def image_to_reference(seq) -> np.ndarray:
    repo = TransformRepository()
    repo.set_from_sequence(seq)
    repo.set("ImageToProbe", np.array(seq.fields["ImageToProbeTransform"].split(), float).reshape(4, 4))
    return repo.get("ImageToReference")[0]


def test_replay_then_receive_gives_the_recording_back(tmp_path, capsys):
    seq = sample_sequence(frames=12, width=64, height=48)
    src, out = tmp_path / "in.igs.mha", tmp_path / "back.igs.mha"
    ev.io.write_sequence(src, seq)
    port = free_port()
    status = {}
    replay = threading.Thread(
        target=lambda: status.setdefault("replay", main(["replay", str(src), "--port", str(port), "--rate", "60"]))
    )
    replay.start()
    status["receive"] = main(["receive", "--port", str(port), "--record", str(out), "--idle", "5"])
    replay.join(20)
    assert status == {"replay": 0, "receive": 0}
    printed = capsys.readouterr().out
    # frame 4's ProbeToTracker is invalid, so its ImageToReference is: PLUS Server (sending
    # valid transforms only) leaves such a frame out, and so does replay
    keep = seq.transform_valid["ProbeToTracker"]
    assert keep.sum() == 11
    assert (
        "sent 11 frames to 1 client(s)" in printed
        and "1 frames without a valid image or ImageToReference not sent" in printed
    )
    assert "recorded 11 frames" in printed
    back = ev.io.read_sequence(out)
    assert len(back) == 11 and np.array_equal(back.images, seq.images[keep])
    np.testing.assert_allclose(back.timestamps, seq.timestamps[keep], atol=1e-6)
    # the transforms and the image matrix, through OpenIGTLink's float32
    for name in seq.transforms:
        want = seq.transforms[name][keep]
        assert np.all(np.abs(back.transforms[name] - want) <= 1e-6 * (1 + np.abs(want)) * 10), name
    np.testing.assert_allclose(back.transforms["ImageToReference"], image_to_reference(seq)[keep], atol=2e-4)


def test_pyigtl_sees_replay_as_from_plus_server(tmp_path):
    pyigtl = pytest.importorskip("pyigtl")
    seq = sample_sequence(frames=5, width=40, height=30)
    src = tmp_path / "in.igs.mha"
    ev.io.write_sequence(src, seq)
    port = free_port()
    status = {}
    replay = threading.Thread(
        target=lambda: status.setdefault("replay", main(["replay", str(src), "--port", str(port), "--rate", "20"]))
    )
    replay.start()
    wait_for_port(port, 10)
    client = pyigtl.OpenIGTLinkClient("127.0.0.1", port)
    try:
        image = client.wait_for_message("Image", timeout=10)
        probe = client.wait_for_message("ProbeToTracker", timeout=10)
    finally:
        replay.join(20)
        client.stop()
    assert status == {"replay": 0}
    # pyigtl reads (k, j, i): one slice of H x W; the frame is one of the sequence's
    assert image.image.shape == (1, 30, 40) and any(np.array_equal(image.image[0], f) for f in seq.images)
    assert any(np.allclose(probe.matrix, m, atol=1e-3) for m in seq.transforms["ProbeToTracker"])


def test_receive_stops_when_the_server_goes_away(tmp_path, capsys):
    server = ev.stream.IgtlServer(port=0)
    out = tmp_path / "rec.igs.mha"
    frames = [(np.arange(20 * 30, dtype=np.uint16) * (k + 1)).reshape(20, 30) for k in range(4)]

    def serve():
        assert server.wait_for_clients(1, 10)
        for k, f in enumerate(frames):
            server.send_transform("ProbeToTracker", np.eye(4), timestamp=10.0 + k)
            server.send_image("Image", f, timestamp=10.0 + k)
        server.flush(5)
        time.sleep(0.2)
        server.close()

    t = threading.Thread(target=serve)
    t.start()
    status = main(["receive", "--port", str(server.port), "--record", str(out)])
    t.join(10)
    assert status == 0 and "stopped: the server closed the connection" in capsys.readouterr().out
    back = ev.io.read_sequence(out)
    assert len(back) == 4 and all(np.array_equal(b, f) for b, f in zip(back.images, frames))
    assert list(back.timestamps) == [10.0, 11.0, 12.0, 13.0]


def test_replay_of_plus_recording_with_its_configuration_as_plus_server_sends_it(plus_images, shared_data, capsys):
    """`replay --config-file` on PLUS's SpinePhantomFreehand recording with the NN_MEAN
    configuration: pyigtl receives each image with the matrix PLUS Server sends, ImageToReference
    = ReferenceToTracker^-1 ProbeToTracker ImageToProbe (the configuration's), and the help's
    example is this command. Without the configuration it says to give it."""
    pyigtl = pytest.importorskip("pyigtl")
    src = plus_images / "SpinePhantomFreehand.igs.mha"
    config = (
        shared_data
        / "plus"
        / "ConfigFiles"
        / "Testing"
        / "PlusDeviceSet_VolumeReconstructionOnly_SpinePhantom_NN_MEAN.xml"
    )
    assert main(["replay", str(src), "--port", str(free_port()), "--wait", "0.1"]) == 2
    assert "give the PLUS configuration with --config-file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["replay", "--help"])
    assert f"echovox replay {src.name} --config-file {config.name} --realtime" in " ".join(
        capsys.readouterr().out.split()
    )
    port = free_port()
    status = {}
    replay = threading.Thread(
        target=lambda: status.setdefault(
            "replay", main(["replay", str(src), "--config-file", str(config), "--port", str(port), "--rate", "40"])
        )
    )
    replay.start()
    wait_for_port(port, 20)
    client = pyigtl.OpenIGTLinkClient("127.0.0.1", port)
    images, _probes = [], []
    try:
        end = time.time() + 20
        while len(images) < 5 and time.time() < end:
            m = client.wait_for_message("Image", timeout=5)
            if m is not None:
                images.append(m)
    finally:
        replay.join(30)
        client.stop()
    assert status == {"replay": 0} and len(images) >= 5
    seq = ev.io.read_sequence(src)
    i2p = ev.io.read_plus_config(config).transforms["ImageToProbe"]
    want = np.linalg.inv(seq.transforms["ReferenceToTracker"]) @ seq.transforms["ProbeToTracker"] @ i2p
    for img in images:
        k = int(np.argmin(np.abs(seq.timestamps - img.timestamp)))
        assert abs(seq.timestamps[k] - img.timestamp) < 1e-5
        assert img.image.shape == (1, 616, 820) and np.array_equal(img.image[0], seq.images[k])
        np.testing.assert_allclose(img.ijk_to_world_matrix, want[k], atol=2e-3)
