"""Safe when things go wrong (issue 28): every command that writes, interrupted by SIGINT (and
the long-running ones by SIGTERM) at the start, in the middle of its work and while writing,
exits 130 (143) with one line on stderr and no traceback, within a second, and leaves every file
either absent, as it was before, or complete and readable; recordings killed with SIGKILL come
back whole through ``echovox recover``.

Each run is a real process (``python -m echovox``); ``ECHOVOX_STAGE_LOG`` makes it write the
stages it enters ("start", "progress <step>", "writing <file>", "recording <file>") to a file,
and the signal is sent when the stage wanted appears there."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import echovox as ev
from echovox.demo.samples import sample_sequence

#: the longest a command may take to exit after the signal; the target is 0.5 s, the margin is
#: the shared 2-core machine's noise (process teardown included)
EXIT_WITHIN_S = 1.5


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Run:
    """One command in its own process, with its stage log."""

    def __init__(self, args, cwd: Path, env: dict | None = None):
        self.log = cwd / f".stages-{time.monotonic_ns()}.log"
        e = dict(os.environ, ECHOVOX_STAGE_LOG=str(self.log), PYTHONUNBUFFERED="1", **(env or {}))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "echovox", *map(str, args)],
            cwd=cwd,
            env=e,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )

    def stages(self) -> list[str]:
        return self.log.read_text().splitlines() if self.log.exists() else []

    def wait_for(self, prefix: str, timeout: float = 120.0) -> bool:
        """Waits until a stage starting with ``prefix`` is logged; False if the process ended first."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(s.startswith(prefix) for s in self.stages()):
                return True
            if self.proc.poll() is not None:
                return False
            time.sleep(0.01)
        raise AssertionError(f"stage {prefix!r} not reached in {timeout} s; stages {self.stages()}")

    def stop(self, sig: int) -> tuple[int, str, str, float, bool]:
        """Sends ``sig``; (exit status, stdout, stderr, seconds to exit, whether it was still running)."""
        running = self.proc.poll() is None
        t0 = time.monotonic()
        if running:
            self.proc.send_signal(sig)
        out, err = self.proc.communicate(timeout=60)
        return self.proc.returncode, out, err, time.monotonic() - t0, running


def readable(path: Path) -> None:
    """Reads ``path`` with the reader of its kind (raises if it is not complete)."""
    name = path.name.lower()
    if name.endswith((".igs.mha", ".seq.nrrd", ".igs.nrrd")) or (
        name.endswith((".mha", ".nrrd")) and not ev.io.is_volume_file(path)
    ):
        ev.io.read_sequence(path)
    elif name.endswith((".nrrd", ".mha", ".mhd")):
        ev.io.read_volume(path)
    elif name.endswith((".stl", ".ply", ".obj")):
        ev.io.read_mesh(path)
    elif name.endswith(".json"):
        json.loads(path.read_text())
    elif name.endswith(".png"):
        ev.io.read_png(path)
    elif name.endswith(".npz"):
        np.load(path)
    elif name.endswith(".csv"):
        rows = path.read_text().splitlines()
        assert rows and len({r.count(",") for r in rows}) == 1, f"{path}: ragged rows"
    elif name.endswith(".txt"):
        np.loadtxt(path)


def snapshot(folder: Path) -> dict:
    return {p: p.read_bytes() for p in folder.rglob("*") if p.is_file() and not p.name.startswith(".stages-")}


def check_folder(folder: Path, before: dict) -> None:
    """Every file is as it was before, or new (or changed) and complete; no temporary, partial
    or working file is left."""
    for p in folder.rglob("*"):
        if p.name.startswith(".stages-") or p.is_dir() and p.name.startswith(".") and ".partial-" not in p.name:
            continue
        assert ".echovox-tmp-" not in p.name and ".part" not in p.name, f"left behind: {p}"
        assert not p.name.endswith((".frames.z", ".journal.csv")), f"working file left behind: {p}"
        if p.is_dir():
            continue
        if p in before and before[p] == p.read_bytes():
            continue
        readable(p)


def check_stopped(status, err, seconds, running, sig=signal.SIGINT, command="", within: float = EXIT_WITHIN_S) -> None:
    print(
        f"echovox {command}: {signal.Signals(sig).name} -> status {status} after {seconds:.3f} s (running: {running})"
    )
    if not running:  # it had finished before the signal: its outputs are complete (checked by the caller)
        assert status == 0, err
        return
    # killed by the signal itself while exiting (Python restores the default action as it
    # finalises) is what a shell reports as the same status
    want = {130, -signal.SIGINT} if sig == signal.SIGINT else {143, -signal.SIGTERM}
    # progress bars (tqdm's "[00:01, ...]") aside, one line
    lines = [s for s in err.replace("\r", "\n").splitlines() if s.strip() and not re.search(r"\[\d\d:\d\d", s)]
    assert status in want, err
    assert "Traceback" not in err, err
    assert len(lines) == 1 and lines[0].startswith(f"echovox {command}"), lines
    assert seconds < within, f"took {seconds:.2f} s to exit"


# -- inputs ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A tracked sweep large enough that each step of a reconstruction at 0.15 mm takes a while,
    its configuration, and the previous versions of the outputs."""
    d = tmp_path_factory.mktemp("safety")
    seq = sample_sequence(frames=60, width=320, height=240, seed=1)
    ev.io.write_sequence(d / "sweep.igs.mha", seq)
    (d / "recon.xml").write_text(f"""<PlusConfiguration version="2.1">
  <CoordinateDefinitions>
    <Transform From="Image" To="Probe" Matrix="{seq.fields["ImageToProbeTransform"]}"/>
  </CoordinateDefinitions>
  <VolumeReconstruction OutputSpacing="0.15 0.15 0.15" ImageCoordinateFrame="Image" ReferenceCoordinateFrame="Reference"
    Interpolation="NEAREST_NEIGHBOR" Optimization="NONE" CompoundingMode="MEAN" FillHoles="ON" NumberOfThreads="0">
    <HoleFilling><HoleFillingElement Type="STICK" StickLengthLimit="9" NumberOfSticksToUse="1"/></HoleFilling>
  </VolumeReconstruction>
</PlusConfiguration>
""")
    small = sample_sequence(frames=6, width=32, height=24, seed=2)
    ev.io.write_sequence(d / "small.igs.mha", small)
    np.savetxt(d / "i2p.txt", np.diag([0.2, 0.2, 0.2, 1.0]))
    return d


@pytest.mark.parametrize("moment", ["start", "progress inserting frames", "progress filling holes", "writing"])
def test_reconstruct_interrupted(work, tmp_path, moment):
    out = tmp_path / "v.nrrd"
    old = ev.io.Volume(np.ones((3, 4, 5), np.uint8), np.zeros(3), np.ones(3))
    ev.io.write_volume(out, old)  # the previous version
    before = snapshot(tmp_path)
    run = Run(
        [
            "reconstruct",
            "--config-file",
            work / "recon.xml",
            "--source-seq-file",
            work / "sweep.igs.mha",
            "--output-volume-file",
            out,
            "--output-volume-accumulation-file",
            tmp_path / "acc.nrrd",
            "--quiet",
        ],
        tmp_path,
    )
    run.wait_for(moment)
    status, _, err, seconds, running = run.stop(signal.SIGINT)
    check_stopped(status, err, seconds, running, command="reconstruct")
    check_folder(tmp_path, before)
    if running and moment != "writing":
        assert out.read_bytes() == before[out]  # the old volume, untouched


@pytest.mark.parametrize("moment", ["start", "progress filling holes", "writing volume"])
def test_demo_interrupted(tmp_path, moment):
    run = Run(
        [
            "demo",
            "--output-dir",
            tmp_path / "d",
            "--spacing",
            "0.15",
            "--amode-frames",
            "0",
            "--tracking-frames",
            "0",
            "--quiet",
        ],
        tmp_path,
    )
    run.wait_for(moment)
    status, _, err, seconds, running = run.stop(signal.SIGINT)
    check_stopped(status, err, seconds, running, command="demo")
    check_folder(tmp_path, {})


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_batch_stops_its_cluster_quietly_and_leaves_no_scratch(work, tmp_path, sig):
    out = tmp_path / "out"
    out.mkdir()
    # a scratch folder a killed run left (its process is gone): removed by the next run
    stale = out / ".old.reconstruct.partial-999999999-deadbeef"
    stale.mkdir()
    (stale / "old.nrrd").write_bytes(b"half")
    run = Run(
        [
            "batch",
            "reconstruct",
            "--inputs",
            work / "sweep.igs.mha",
            work / "small.igs.mha",
            "--config-file",
            work / "recon.xml",
            "--output-dir",
            out,
            "--workers",
            "2",
            "--quiet",
        ],
        tmp_path,
    )
    run.wait_for("progress batch")
    time.sleep(1.0)  # the workers are inside their tasks
    status, _, err, seconds, running = run.stop(sig)
    check_stopped(status, err, seconds, running, sig, command="batch")
    assert not stale.exists()
    assert not [p for p in out.iterdir() if ".partial-" in p.name], list(out.iterdir())
    check_folder(tmp_path, {})


@pytest.fixture(scope="module")
def tracking_files(tmp_path_factory):
    from echovox.demo.tracking import run_tracking_demo

    d = tmp_path_factory.mktemp("tracking")
    run_tracking_demo(d, frames=60, quiet=True)
    return d / "tracking"


def _track(files: Path, record: Path, cwd: Path) -> Run:
    # the video paced at its frame rate by --realtime would be slower still; --frames keeps it bounded
    return Run(
        [
            "track",
            "--camera",
            files / "camera.yml",
            "--rig",
            files / "rig.json",
            "--video",
            files / "probe.avi",
            "--record",
            record,
            "--quiet",
        ],
        cwd,
    )


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_track_record_interrupted_keeps_every_frame_written(tracking_files, tmp_path, sig):
    record = tmp_path / "rec.igs.mha"
    run = _track(tracking_files, record, tmp_path)
    run.wait_for("recording")
    time.sleep(0.8)
    status, _, err, seconds, running = run.stop(sig)
    check_stopped(status, err, seconds, running, sig, command="track")
    seq = ev.io.read_sequence(record)
    size = ev.tracking.Camera.read(tracking_files / "camera.yml").size
    assert len(seq) > 0 and seq.images.shape[1:] == (size[1], size[0], 3)
    check_folder(tmp_path, {})


def test_track_record_killed_is_recovered_through_the_command_line(tracking_files, tmp_path):
    from echovox.cli import main

    record = tmp_path / "killed.igs.mha"
    run = _track(tracking_files, record, tmp_path)
    run.wait_for("recording")
    time.sleep(1.0)
    run.stop(signal.SIGKILL)
    assert not record.exists() and Path(str(record) + ".journal.csv").is_file()
    # what a user meets first: info says how to get it back
    assert main(["info", str(record)]) == 2
    assert main(["recover", str(record)]) == 0
    seq = ev.io.read_sequence(record)
    assert (
        len(seq) > 0
        and not Path(str(record) + ".journal.csv").exists()
        and not Path(str(record) + ".frames.z").exists()
    )
    truth = ev.io.read_sequence(tracking_files / "tracked.igs.mha")
    assert np.allclose(
        seq.transforms["DodecahedronToCamera"][:5], truth.transforms["DodecahedronToCamera"][:5], atol=1e-6
    )
    assert main(["recover", str(record)]) == 2  # nothing left to recover


def test_info_points_to_recover(tracking_files, tmp_path, capsys):
    from echovox.cli import main

    record = tmp_path / "killed.igs.mha"
    run = _track(tracking_files, record, tmp_path)
    run.wait_for("recording")
    time.sleep(0.5)
    run.stop(signal.SIGKILL)
    capsys.readouterr()
    assert main(["info", str(record)]) == 2
    assert f"`echovox recover {record}`" in capsys.readouterr().err
    # a new recording at that name is refused until the old one is recovered
    assert (
        main(
            [
                "track",
                "--camera",
                str(tracking_files / "camera.yml"),
                "--rig",
                str(tracking_files / "rig.json"),
                "--video",
                str(tracking_files / "probe.avi"),
                "--record",
                str(record),
            ]
        )
        == 2
    )
    assert "unfinished recording" in capsys.readouterr().err


class Feeder:
    """An OpenIGTLink server on loopback sending a tracked image stream until stopped."""

    def __init__(self, frames: int = 10_000, rate: float = 50.0):
        self.server = ev.stream.IgtlServer(port=0)
        self.port = self.server.port
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, args=(frames, rate), daemon=True)
        self.thread.start()

    def _run(self, frames, rate):
        rng = np.random.default_rng(0)
        image = (rng.random((48, 64)) * 255).astype(np.uint8)
        pose = np.eye(4)
        if not self.server.wait_for_clients(1, 60):
            return
        for i in range(frames):
            if self.done.is_set():
                break
            pose[0, 3] = i * 0.1
            self.server.send_transform("ProbeToTracker", pose, timestamp=i / rate)
            self.server.send_image("Image", image, image_to_reference=pose, timestamp=i / rate)
            time.sleep(1 / rate)

    def close(self):
        self.done.set()
        self.thread.join(5)
        self.server.close()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_receive_interrupted_closes_its_recording_whole(tmp_path, sig):
    feeder = Feeder()
    try:
        record = tmp_path / "rx.igs.mha"
        run = Run(["receive", "--port", feeder.port, "--record", record, "--idle", "30"], tmp_path)
        run.wait_for("recording")
        time.sleep(0.8)
        status, _, err, seconds, running = run.stop(sig)
    finally:
        feeder.close()
    check_stopped(status, err, seconds, running, sig, command="receive")
    seq = ev.io.read_sequence(record)
    assert len(seq) > 5 and "ProbeToTracker" in seq.transforms
    check_folder(tmp_path, {})


def test_receive_killed_is_recovered(tmp_path):
    from echovox.cli import main

    feeder = Feeder()
    try:
        record = tmp_path / "rx.igs.mha"
        run = Run(["receive", "--port", feeder.port, "--record", record, "--idle", "30"], tmp_path)
        run.wait_for("recording")
        time.sleep(0.8)
        run.stop(signal.SIGKILL)
    finally:
        feeder.close()
    assert main(["recover", str(record)]) == 0
    seq = ev.io.read_sequence(record)
    assert len(seq) > 5 and np.all(np.diff(seq.transforms["ProbeToTracker"][:, 0, 3]) > 0)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_replay_stops_on_a_signal(work, tmp_path, sig):
    import pyigtl

    port = free_port()
    run = Run(["replay", work / "sweep.igs.mha", "--port", port, "--rate", "5", "--wait", "30"], tmp_path)
    client = None
    deadline = time.monotonic() + 60
    while client is None and time.monotonic() < deadline:  # connect once the server listens
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                pass
            client = pyigtl.OpenIGTLinkClient("127.0.0.1", port)
        except OSError:
            time.sleep(0.1)
    try:
        time.sleep(1.0)
        status, _, err, seconds, running = run.stop(sig)
    finally:
        if client is not None:
            client.stop()
    check_stopped(status, err, seconds, running, sig, command="replay")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_live_interrupted_closes_recordings_and_writes_the_volume(tmp_path, tracking_files, sig):
    """Ctrl-C or SIGTERM ends a live session: the recordings are closed whole and the volume so
    far is written."""
    from echovox.tracking import Camera

    cam = Camera.read(tracking_files / "camera.yml")
    feeder = Feeder()
    np.savetxt(tmp_path / "i2p.txt", np.diag([0.2, 0.2, 0.2, 1.0]))
    try:
        run = Run(
            [
                "live",
                "--camera",
                tracking_files / "camera.yml",
                "--rig",
                tracking_files / "rig.json",
                "--image-to-probe",
                tmp_path / "i2p.txt",
                "--video",
                tracking_files / "probe.avi",
                "--us-port",
                feeder.port,
                "--spacing",
                "2",
                "--volume-origin",
                "-300,-300,0",
                "--volume-size",
                "600,600,900",
                "--port",
                "-1",
                "--record-camera",
                tmp_path / "cam.igs.mha",
                "--volume-out",
                tmp_path / "v.nrrd",
            ],
            tmp_path,
        )
        run.wait_for("recording")
        time.sleep(1.0)
        status, out, err, seconds, running = run.stop(sig)
    finally:
        feeder.close()
    # the stages end after the frame in hand; the recordings are closed and the 301 x 301 x 451 volume written
    check_stopped(status, err, seconds, running, sig, command="live")
    inserted = int(re.search(r"(\d+) inserted", out).group(1))  # the report is printed
    assert (tmp_path / "v.nrrd").is_file() == (inserted > 0)  # and the volume so far written
    cam_seq = ev.io.read_sequence(tmp_path / "cam.igs.mha")
    assert len(cam_seq) > 0 and cam_seq.images.shape[1:3] == tuple(cam.size[::-1])
    check_folder(tmp_path, {})


@pytest.mark.parametrize("mode", ["one bone", "self-calibrate", "bones", "auto-windows"])
def test_amode_track_interrupted(tmp_path, mode):
    """Interrupted while tracking, while self-calibrating (its first pass), while tracking two
    bones and while finding the windows: a prompt stop, exit 130, nothing left behind."""
    import shlex

    from echovox.demo.amode import run_amode_demo

    # 40 dB for the found windows: at the demo's 20 dB no line stands out of its floor
    r = run_amode_demo(tmp_path, frames=300, quiet=True, snr=40.0 if mode == "auto-windows" else 20.0)
    words = shlex.split(r["command"])[1:]
    stage = "progress amode-track"
    if mode == "auto-windows":
        words += ["--auto-windows", "3"]
        stage = "progress amode-track auto-windows"
    elif mode == "self-calibrate":
        words.append("--self-calibrate")
        stage = "progress amode-track self-calibration"
    elif mode == "bones":
        mesh = words[words.index("--mesh") + 1]
        words = [w for w in words if w not in ("--mesh", mesh)] + ["--bone", f"1={mesh}", "--bone", f"2={mesh}"]
    before = snapshot(tmp_path)
    out = tmp_path / "track-out"
    run = Run(words + ["--output-dir", str(out)], tmp_path)
    run.wait_for(stage)
    status, _, err, seconds, running = run.stop(signal.SIGINT)
    check_stopped(status, err, seconds, running, command="amode-track")
    check_folder(tmp_path, before)


def test_calibrate_probe_interrupted_while_segmenting(plus_images, tmp_path):
    config = plus_images.parent / "ConfigFiles" / "Testing" / "PlusDeviceSet_fCal_Sim_SpatialCalibration_1.2.xml"
    run = Run(
        [
            "calibrate",
            "probe",
            plus_images / "fCal_Test_Calibration_3NWires.igs.mha",
            "--config-file",
            config,
            "--report",
            tmp_path / "probe.json",
            "--snippet",
            tmp_path / "probe.xml",
            "--quiet",
        ],
        tmp_path,
    )
    run.wait_for("progress")
    time.sleep(0.3)
    status, _, err, seconds, running = run.stop(signal.SIGINT)
    check_stopped(status, err, seconds, running, command="calibrate")
    assert not (tmp_path / "probe.json").exists() or running is False
    check_folder(tmp_path, {})


def test_evaluate_mass_interrupted_while_segmenting(tmp_path):
    from echovox.demo.mass import simulate_mass_sweep
    from echovox.demo.sweep import image_to_probe

    sweep = simulate_mass_sweep(frames=100)
    ev.io.write_sequence(tmp_path / "mass.igs.mha", sweep.sequence)
    np.savetxt(tmp_path / "itp.txt", image_to_probe())
    before = snapshot(tmp_path)
    run = Run(
        [
            "evaluate",
            "mass",
            tmp_path / "mass.igs.mha",
            "--image-to-probe",
            tmp_path / "itp.txt",
            "--roi",
            "20,40,160,140",
            "--output-mesh",
            tmp_path / "mass.stl",
            "--report",
            tmp_path / "m.json",
            "--quiet",
        ],
        tmp_path,
    )
    run.wait_for("progress")
    status, _, err, seconds, running = run.stop(signal.SIGINT)
    check_stopped(status, err, seconds, running, command="evaluate")
    check_folder(tmp_path, before)


# -- outputs -------------------------------------------------------------------------------------
def test_same_path_outputs_are_refused_before_any_work(work, tmp_path, capsys):
    from echovox.cli import main

    v = tmp_path / "v.nrrd"
    ev.io.write_mesh(
        work / "a.stl",
        (
            np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]),
            np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]),
        ),
    )
    cases = [
        [
            "reconstruct",
            "--config-file",
            work / "recon.xml",
            "--source-seq-file",
            work / "sweep.igs.mha",
            "--output-volume-file",
            v,
            "--output-volume-accumulation-file",
            v,
        ],
        [
            "reconstruct",
            "--config-file",
            work / "recon.xml",
            "--source-seq-file",
            work / "sweep.igs.mha",
            "--output-volume-file",
            work / "sweep.igs.mha",
        ],
        [
            "live",
            "--camera",
            work / "recon.xml",
            "--rig",
            work / "recon.xml",
            "--image-to-probe",
            work / "recon.xml",
            "--video",
            work / "sweep.igs.mha",
            "--us-port",
            "1",
            "--spacing",
            "1",
            "--volume-origin",
            "0,0,0",
            "--volume-size",
            "1,1,1",
            "--record",
            tmp_path / "r.igs.mha",
            "--record-camera",
            tmp_path / "r.igs.mha",
        ],
        [
            "evaluate",
            "mass",
            work / "sweep.igs.mha",
            "--image-to-probe",
            work / "recon.xml",
            "--output-mesh",
            work / "a.stl",
            "--reference-mesh",
            work / "a.stl",
        ],
    ]
    for argv in cases:
        before = snapshot(tmp_path)
        assert main([str(a) for a in argv]) == 2, argv
        err = capsys.readouterr().err
        assert ("both name" in err or "is also the input" in err or "is also the output" in err) and err.count(
            "\n"
        ) == 1, err
        assert snapshot(tmp_path) == before
    assert ev.io.read_sequence(work / "sweep.igs.mha").images.shape[0] == 60  # the input was not touched


@pytest.mark.parametrize(
    "command",
    [
        "reconstruct",
        "track",
        "receive",
        "calibrate pivot",
        "evaluate mesh",
        "demo",
        "batch",
        "amode-track",
        "live",
        "info",
    ],
)
def test_unwritable_and_missing_output_folders(work, tmp_path, capsys, command):
    """Output files need an existing folder one can write in (checked before any work, named
    by the user's path); output folders (--output-dir) are made, but not inside /proc or a file."""
    from echovox.cli import main

    a_file = tmp_path / "plain.txt"
    a_file.write_text("x")
    file_outputs = {
        "reconstruct": lambda o: [
            "reconstruct",
            "--config-file",
            work / "recon.xml",
            "--source-seq-file",
            work / "sweep.igs.mha",
            "--output-volume-file",
            o / "v.nrrd",
        ],
        "track": lambda o: [
            "track",
            "--camera",
            work / "recon.xml",
            "--rig",
            work / "recon.xml",
            "--video",
            work / "sweep.igs.mha",
            "--record",
            o / "r.igs.mha",
        ],
        "receive": lambda o: ["receive", "--port", "1", "--record", o / "r.igs.mha"],
        "calibrate pivot": lambda o: ["calibrate", "pivot", work / "sweep.igs.mha", "--report", o / "p.json"],
        "evaluate mesh": lambda o: ["evaluate", "mesh", work / "a.stl", work / "a.stl", "--report", o / "m.json"],
        "live": lambda o: [
            "live",
            "--camera",
            work / "recon.xml",
            "--rig",
            work / "recon.xml",
            "--image-to-probe",
            work / "recon.xml",
            "--video",
            work / "sweep.igs.mha",
            "--us-port",
            "1",
            "--spacing",
            "1",
            "--volume-origin",
            "0,0,0",
            "--volume-size",
            "1,1,1",
            "--record",
            o / "r.igs.mha",
        ],
    }
    folder_outputs = {
        "demo": lambda o: ["demo", "--output-dir", o, "--frames", "3"],
        "batch": lambda o: [
            "batch",
            "reconstruct",
            "--inputs",
            work / "small.igs.mha",
            "--config-file",
            work / "recon.xml",
            "--output-dir",
            o,
        ],
        "amode-track": lambda o: [
            "amode-track",
            work / "small.igs.mha",
            "--brace",
            work / "recon.xml",
            "--mesh",
            work / "a.stl",
            "--init-bone-to-brace",
            work / "recon.xml",
            "--output-dir",
            o,
        ],
        "info": lambda o: ["info", "--output-dir", o],
    }
    ev.io.write_mesh(
        work / "a.stl",
        (
            np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]),
            np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]),
        ),
    )
    if command in file_outputs:
        make = file_outputs[command]
        for folder, words in (
            (tmp_path / "missing", "does not exist"),
            (Path("/proc"), "cannot write in the folder /proc"),
            (a_file, "is a file"),
        ):
            assert main([str(a) for a in make(folder)]) == 2
            err = capsys.readouterr().err
            assert words in err and str(folder) in err and ".echovox-tmp-" not in err and err.count("\n") == 1, err
        assert not (tmp_path / "missing").exists()
    else:
        make = folder_outputs[command]
        for folder, words in (
            (Path("/proc/echovox-out"), "cannot write in the folder /proc"),
            (a_file / "out", "is a file"),
        ):
            assert main([str(a) for a in make(folder)]) == 2
            err = capsys.readouterr().err
            assert words in err and err.count("\n") == 1, err


def test_a_failed_write_names_the_users_path(tmp_path):
    vol = ev.io.Volume(np.ones((3, 4, 5), np.uint8), np.zeros(3), np.ones(3))
    with pytest.raises(OSError) as info:
        ev.io.write_volume(tmp_path / "missing" / "v.nrrd", vol)
    assert str(tmp_path / "missing" / "v.nrrd") in str(info.value) and ".echovox-tmp-" not in str(info.value)
    assert not (tmp_path / "missing").exists()


def test_an_interrupted_write_leaves_the_old_file(tmp_path):
    """A write that fails midway (here: the payload cannot be encoded) leaves the previous file."""
    path = tmp_path / "v.nrrd"
    ev.io.write_volume(path, ev.io.Volume(np.ones((3, 4, 5), np.uint8), np.zeros(3), np.ones(3)))
    old = path.read_bytes()

    def boom(done, total):
        raise KeyboardInterrupt

    big = ev.io.Volume(np.ones((64, 256, 512), np.uint8), np.zeros(3), np.ones(3))  # 8 MiB: two pieces
    with pytest.raises(KeyboardInterrupt):
        ev.io.write_volume(path, big, progress=boom)
    assert path.read_bytes() == old and sorted(p.name for p in tmp_path.iterdir()) == ["v.nrrd"]


# -- reprs, messages, volumes from PLUS, the demo's self-check -------------------------------------
def test_every_public_result_and_container_type_has_a_short_repr(plus_images):
    """Reprs stay under 400 characters: every public dataclass and named tuple of the package
    summarises its arrays (echovox._repr) or has a repr of its own that bounds itself, and real
    instances of the large ones say so."""
    import dataclasses
    import importlib
    import inspect
    import pkgutil

    own = {"Verdict", "IgtlMessage", "Fan", "HoleFilling", "Task"}  # bounded by their own reprs (scalars, names)
    unbounded = []
    for m in pkgutil.walk_packages(ev.__path__, "echovox."):
        if m.name.startswith("echovox.cli") or m.name.endswith("__main__"):
            continue
        mod = importlib.import_module(m.name)
        for name, cls in vars(mod).items():
            if (
                not inspect.isclass(cls)
                or cls.__module__ != m.name
                or name.startswith("_")
                or issubclass(cls, BaseException)
            ):
                continue
            if (dataclasses.is_dataclass(cls) or hasattr(cls, "_fields")) and name not in own:
                if getattr(cls.__repr__, "__module__", "") != "echovox._repr":
                    unbounded.append(f"{m.name}.{name}")
    assert not unbounded, unbounded
    seq = ev.io.read_sequence(plus_images / "SpinePhantomFreehand.igs.mha")
    samples = [
        seq,
        ev.io.read_volume(plus_images / "vtkVolumeReconstructorTestNNMEANvolumeRef.mha"),
        ev.io.metaimage.read_header(plus_images / "SpinePhantomFreehand.igs.mha"),
        ev.stream.igtl.codec.IgtlMessage("STRING", "x" * 200, 0.0, text="y" * 5000)
        if hasattr(ev.stream, "igtl")
        else seq,
        ev.calibration.pivot(seq.transforms["ProbeToTracker"][seq.transform_valid["ProbeToTracker"]]),
        ev.amode.EchoDetector(50e6).detect(np.random.default_rng(0).normal(size=(30, 1500)).astype(np.float32)),
    ]
    for s in samples:
        assert len(repr(s)) < 400, (type(s).__name__, len(repr(s)))


def test_messages_name_flags_files_and_nothing_is_left_behind(tmp_path, capsys):
    import tempfile

    from echovox.cli import main

    # an empty file says so, in the reader and on the command line
    (tmp_path / "empty.igs.mha").write_bytes(b"")
    with pytest.raises(ev.io.FormatError, match="empty file"):
        ev.io.read_sequence(tmp_path / "empty.igs.mha")
    assert main(["info", str(tmp_path / "empty.igs.mha")]) == 2 and "is an empty file" in capsys.readouterr().err
    # a bad --resample name is refused before anything is printed
    assert main(["info", "--resample", "Bogus"]) == 2
    out = capsys.readouterr()
    assert out.out == "" and "no transform named 'Bogus' in the built-in sample" in out.err
    # info without a file leaves no temporary folder behind
    before = set(os.listdir(tempfile.gettempdir()))
    assert main(["info"]) == 0
    assert {n for n in set(os.listdir(tempfile.gettempdir())) - before if n.startswith("echovox-")} == set()


def test_plus_reconstructed_volumes_are_volumes_and_sequences_stay_sequences(plus_images, capsys):
    from echovox.cli import main

    for name in ("NNMEAN", "NNLATE", "LNMEAN", "LNMAXI"):
        path = plus_images / f"vtkVolumeReconstructorTest{name}volumeRef.mha"
        assert ev.io.is_volume_file(path)
        assert main(["info", str(path)]) == 0
        out = capsys.readouterr().out
        assert "volume of" in out and "frame" not in out
    for name in (
        "SpinePhantomFreehand.igs.mha",
        "fCal_Test_Calibration_3NWires.igs.mha",
        "NwirePhantomFreehand.igs.nrrd",
    ):
        assert not ev.io.is_volume_file(plus_images / name)


def test_the_demo_fails_a_part_it_cannot_measure(tmp_path, capsys):
    from echovox.cli import main

    assert (
        main(
            [
                "demo",
                "--output-dir",
                str(tmp_path / "d"),
                "--spacing",
                "50",
                "--amode-frames",
                "0",
                "--tracking-frames",
                "0",
                "--quiet",
            ]
        )
        == 1
    )
    err = capsys.readouterr().err
    assert "self-check failed" in err and "the sweep part's surface_median_mm is nan" in err and err.count("\n") == 1


@pytest.mark.parametrize(
    "command",
    [
        "reconstruct",
        "demo",
        "track",
        "calibrate",
        "evaluate",
        "receive",
        "replay",
        "live",
        "batch",
        "amode-track",
        "info",
        "recover",
        "view",
        "data",
    ],
)
@pytest.mark.parametrize("moment", ["importing", "start"])
def test_every_command_interrupted_at_its_start(work, tracking_files, tmp_path, command, moment):
    """SIGINT while the package is still importing, and as the command begins: one line, 130,
    nothing written (but for the frames a recording command had already written, closed whole)."""
    f = tracking_files
    argv = {
        "reconstruct": [
            "reconstruct",
            "--config-file",
            work / "recon.xml",
            "--source-seq-file",
            work / "sweep.igs.mha",
            "--output-volume-file",
            tmp_path / "v.nrrd",
        ],
        "demo": ["demo", "--output-dir", tmp_path / "d"],
        "track": [
            "track",
            "--camera",
            f / "camera.yml",
            "--rig",
            f / "rig.json",
            "--video",
            f / "probe.avi",
            "--record",
            tmp_path / "r.igs.mha",
        ],
        "calibrate": ["calibrate", "pivot", work / "sweep.igs.mha", "--report", tmp_path / "p.json"],
        "evaluate": ["evaluate", "mesh", f / "rig.json", f / "rig.json", "--report", tmp_path / "m.json"],
        "receive": ["receive", "--port", free_port(), "--record", tmp_path / "r.igs.mha", "--connect-timeout", "30"],
        "replay": ["replay", work / "sweep.igs.mha", "--port", free_port(), "--wait", "30"],
        "live": [
            "live",
            "--camera",
            f / "camera.yml",
            "--rig",
            f / "rig.json",
            "--image-to-probe",
            work / "i2p.txt",
            "--video",
            f / "probe.avi",
            "--us-port",
            free_port(),
            "--spacing",
            "1",
            "--volume-origin",
            "0,0,0",
            "--volume-size",
            "9,9,9",
        ],
        "batch": [
            "batch",
            "reconstruct",
            "--inputs",
            work / "sweep.igs.mha",
            "--config-file",
            work / "recon.xml",
            "--output-dir",
            tmp_path / "b",
        ],
        "amode-track": [
            "amode-track",
            work / "sweep.igs.mha",
            "--brace",
            work / "recon.xml",
            "--mesh",
            f / "rig.json",
            "--init-bone-to-brace",
            work / "recon.xml",
            "--output-dir",
            tmp_path / "a",
        ],
        "info": ["info", "--output-dir", tmp_path / "i"],
        "recover": ["recover", tmp_path / "r.igs.mha"],
        "view": ["view", work / "sweep.igs.mha", "--html", "--output", tmp_path / "s.html"],
        "data": ["data", "fetch", "lsqrrecipes", "--mirror", f"http://127.0.0.1:{free_port()}", "--quiet"],
    }[command]
    run = Run(argv, tmp_path)
    if moment == "importing":
        time.sleep(0.3)
    else:
        run.wait_for("start")
    status, _, err, seconds, running = run.stop(signal.SIGINT)
    if running:
        check_stopped(status, err, seconds, running, command=command)
    else:  # it ended before the signal (a bad input found at once): one line, no traceback
        assert "Traceback" not in err and status in (0, 1, 2), err
    assert len([s for s in err.splitlines() if s.strip()]) == 1, err
    left = [p for p in tmp_path.rglob("*") if p.is_file() and not p.name.startswith(".stages-")]
    if command in ("track", "receive", "live"):  # a recording keeps the frames written before the signal, whole
        check_folder(tmp_path, {})
        for p in left:
            assert len(ev.io.read_sequence(p)) > 0, p
    else:
        assert not left, left


def test_an_interrupt_while_the_command_shuts_down_is_one_status_not_a_traceback(tmp_path):
    """After the command's last line, a Ctrl-C that lands in Python's own clean-up (logging's
    shutdown, here a slow atexit step) ends the process with 130 and nothing more on stderr."""
    script = tmp_path / "echovox"  # the process is the echovox command: its name is argv[0]
    script.write_text(
        "import atexit, sys, time\n"
        "from echovox.cli import main\n"
        "atexit.register(lambda: time.sleep(5))\n"
        "status = main(['recover', sys.argv[1]])\n"
        "print('main returned', flush=True)\n"
        "sys.exit(status)\n"
    )
    proc = subprocess.Popen(
        [sys.executable, str(script), str(tmp_path / "missing.igs.mha")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline() == "main returned\n"
    time.sleep(0.3)  # in the atexit step
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and time.monotonic() - t0 < 2, (proc.returncode, err)
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1 and "echovox recover: error" in err, err


def test_live_killed_is_recovered(tmp_path, tracking_files):
    from echovox.cli import main

    feeder = Feeder()
    np.savetxt(tmp_path / "i2p.txt", np.diag([0.2, 0.2, 0.2, 1.0]))
    try:
        run = Run(
            [
                "live",
                "--camera",
                tracking_files / "camera.yml",
                "--rig",
                tracking_files / "rig.json",
                "--image-to-probe",
                tmp_path / "i2p.txt",
                "--video",
                tracking_files / "probe.avi",
                "--us-port",
                feeder.port,
                "--spacing",
                "2",
                "--volume-origin",
                "-300,-300,0",
                "--volume-size",
                "600,600,900",
                "--port",
                "-1",
                "--record-camera",
                tmp_path / "cam.igs.mha",
            ],
            tmp_path,
        )
        run.wait_for("recording")
        time.sleep(1.5)
        run.stop(signal.SIGKILL)
    finally:
        feeder.close()
    assert main(["recover", str(tmp_path / "cam.igs.mha")]) == 0
    assert len(ev.io.read_sequence(tmp_path / "cam.igs.mha")) > 0


def test_a_stop_request_ends_long_engine_calls_and_the_next_call_runs(shared_data):
    """The engine's stop flag (what SIGINT sets) ends a fresh model's closest points (its band
    built as the queries reach it: band_build_after=0, a call of seconds) and hole filling with
    KeyboardInterrupt within a fraction of a second; the next call clears it and gives the full
    answer."""
    from echovox import _core

    mesh = ev.io.read_mesh(shared_data / "meshes" / "VHF_Left_Bone_Tibia_smooth.stl")
    points = mesh.vertices[::2] + 0.5
    model = ev.SurfaceModel(mesh.vertices, mesh.faces, band_build_after=0)
    timer = threading.Timer(0.3, _core.request_stop)
    timer.start()
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        model.closest_points(points)
    assert time.monotonic() - t0 < 0.3 + EXIT_WITHIN_S
    again = model.closest_points(points[:2000])
    assert again.found.all()
    fresh = ev.SurfaceModel(mesh.vertices, mesh.faces).closest_points(points[:2000])
    assert np.array_equal(again.points, fresh.points) and np.array_equal(again.distance, fresh.distance)


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_an_interrupt_python_drops_in_a_callback_is_raised_at_the_next_step(monkeypatch):
    """Python drops an exception raised while it runs a weakref callback (a SIGINT that lands
    in importlib's module-lock callback, seen once in CI: the demo then ran to its end). Under
    the command line the interrupt is sent again at once (sys.unraisablehook) and raised again at
    the command's next progress step; as a library nothing is kept."""
    import gc
    import weakref

    from echovox import interrupt
    from echovox._progress import ProgressBar

    class Thing:
        pass

    def lost_interrupt():
        thing = Thing()
        ref = weakref.ref(thing, lambda _: interrupt._interrupt(signal.SIGINT, None))
        del thing  # the callback raises KeyboardInterrupt; Python prints "Exception ignored" and goes on
        gc.collect()
        assert ref() is None

    monkeypatch.setattr(interrupt, "_command_line", [True])
    monkeypatch.setattr(interrupt, "_pending", [])
    lost_interrupt()
    with pytest.raises(KeyboardInterrupt):
        ProgressBar("work", quiet=True)(1, 2)
    # and at once: the command line's unraisable hook sends the signal again, outside the callback
    monkeypatch.setattr(interrupt, "_pending", [])
    monkeypatch.setattr(sys, "unraisablehook", interrupt._unraisable)
    old = signal.signal(signal.SIGINT, interrupt._interrupt)
    try:
        with pytest.raises(KeyboardInterrupt):
            lost_interrupt()
            time.sleep(1.0)
    finally:
        signal.signal(signal.SIGINT, old)
        ev.interrupt.hook_engine()
    monkeypatch.setattr(interrupt, "_command_line", [False])
    monkeypatch.setattr(interrupt, "_pending", [])
    lost_interrupt()
    ProgressBar("work", quiet=True)(1, 2)  # a library keeps nothing
