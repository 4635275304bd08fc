"""The live freehand loop: camera frames -> ArUco tracking -> smoothing -> the probe's pose
resampled at each ultrasound frame's time (:class:`echovox.Trajectory`) -> ImageToReference
through the calibration -> ``VolumeReconstructor.insert`` -> the probe pose, the live image and
periodic volume snapshots sent over OpenIGTLink, and everything recorded.

Each stage runs in its own thread and takes its input from a bounded queue: a stage that falls
behind makes its queue drop the oldest frame (counted per stage), never grow. Every frame
carries the monotonic time it arrived, so the report gives each stage's latency (arrival to
pose, to insertion, to sending)."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .. import transforms as tf
from .._checks import ArrayLike
from .._repr import summarised

if TYPE_CHECKING:
    from ..tracking import ArucoTracker
    from ..volume import VolumeReconstructor
    from .igtl import IgtlClient, IgtlServer
    from .recorder import Recorder

__all__ = ["LivePipeline", "LiveReport", "igtl_frames", "paced"]

_END = object()


class _Queue:
    """A bounded queue between two stages: ``put`` drops the oldest item when full (counted);
    ``halt`` ends it at once: the items it holds are left (counted) and ``get`` gives the end."""

    def __init__(self, depth: int):
        self.items: deque = deque()
        self.depth = depth
        self.dropped = 0
        self.unprocessed = 0
        self.halted = False
        self.cond = threading.Condition()

    def put(self, item) -> None:
        with self.cond:
            if self.halted:
                return
            if item is not _END and len(self.items) >= self.depth:
                self.items.popleft()
                self.dropped += 1
            self.items.append(item)
            self.cond.notify()

    def halt(self) -> None:
        with self.cond:
            if not self.halted:
                self.halted = True
                self.unprocessed += sum(1 for i in self.items if i is not _END)
                self.items.clear()
            self.cond.notify_all()

    def get(self):
        with self.cond:
            self.cond.wait_for(lambda: self.items or self.halted)
            return _END if self.halted else self.items.popleft()


def _stats(values: list) -> dict:
    a = np.asarray(values, float) * 1e3
    if a.size == 0:
        return {"count": 0}
    return {
        "count": int(a.size),
        "median_ms": float(np.median(a)),
        "p95_ms": float(np.percentile(a, 95)),
        "max_ms": float(a.max()),
    }


@summarised
@dataclass
class LiveReport:
    """What a live run did: frames per stage (``camera_frames``, ``tracked``, ``ultrasound_frames``,
    ``inserted``, ``no_pose`` (no pose within ``max_lag`` of the frame's time), ``sent``),
    ``dropped`` {stage queue: frames dropped because that stage fell behind}, ``latency``
    {stage: {"count", "median_ms", "p95_ms", "max_ms"}} from a frame's arrival to its pose
    ("camera to pose"), to its insertion ("ultrasound to insertion") and to its sending
    ("ultrasound to sent"), ``snapshots`` sent, ``seconds`` of wall time, ``errors`` (a
    stage's failure, by stage) and ``interrupted``: the interrupt (KeyboardInterrupt, or
    :class:`echovox.interrupt.Terminated`) that ended the run, else None."""

    camera_frames: int = 0
    tracked: int = 0
    ultrasound_frames: int = 0
    inserted: int = 0
    no_pose: int = 0
    sent: int = 0
    snapshots: int = 0
    seconds: float = 0.0
    unprocessed: dict = field(default_factory=dict)
    dropped: dict = field(default_factory=dict)
    latency: dict = field(default_factory=dict)
    errors: dict = field(default_factory=dict)
    interrupted: BaseException | None = field(default=None, repr=False)

    def text(self) -> str:
        """The report for people: counts, drops and each stage's latency."""
        lines = [
            f"{self.camera_frames} camera frames ({self.tracked} with the probe tracked), {self.ultrasound_frames} "
            f"ultrasound frames: "
            f"{self.inserted} inserted, {self.no_pose} without a pose in time, {self.sent} sent, {self.snapshots} "
            f"volume snapshots, "
            f"in {self.seconds:.1f} s"
        ]
        if any(self.dropped.values()):
            lines.append(
                "dropped by stages that fell behind: " + ", ".join(f"{k} {v}" for k, v in self.dropped.items() if v)
            )
        for k, s in self.latency.items():
            if s.get("count"):
                lines.append(
                    f"latency {k}: median {s['median_ms']:.1f} ms, p95 {s['p95_ms']:.1f} ms, max {s['max_ms']:.1f} ms "
                    f"({s['count']} frames)"
                )
        if any(self.unprocessed.values()):
            lines.append(
                "left unprocessed at the interrupt: " + ", ".join(f"{k} {v}" for k, v in self.unprocessed.items() if v)
            )
        for k, e in self.errors.items():
            lines.append(f"{k} failed: {e}")
        return "\n".join(lines)


class LivePipeline:
    """The live loop of one tracked probe (see the module's description).

    ``tracker`` an :class:`echovox.tracking.ArucoTracker`; ``probe`` the name of the probe's rig
    and ``image_to_probe`` (4x4, pixels to mm) its calibration; ``reference`` a rig whose frame is
    the reference (None: the camera's); ``reconstructor`` a :class:`VolumeReconstructor` with its
    grid set (origin and dimensions) in the reference frame. ``smoothing`` (window, order) of the
    causal Savitzky-Golay filter on the probe's position (None: off). ``max_lag`` seconds an
    ultrasound frame waits for a pose at its time before it is counted as without one.
    ``server`` an :class:`IgtlServer` to stream to (ProbeToReference, the image as "Image" with
    ImageToReference, and every ``snapshot_every`` seconds the volume as "Volume"); ``recorder``
    a :class:`Recorder` (names ProbeToReference and ImageToReference) for every inserted frame,
    ``camera_recorder`` one (names ``<Rig>ToCamera`` of every rig) for every camera frame with
    its tracked poses (None where a rig was not seen).
    ``queue_depth`` frames each stage may fall behind before its queue drops the oldest."""

    def __init__(
        self,
        tracker: "ArucoTracker",
        probe: str,
        image_to_probe: ArrayLike,
        reconstructor: "VolumeReconstructor",
        *,
        reference: str | None = None,
        smoothing: tuple | None = (5, 2),
        max_lag: float = 0.5,
        max_gap: float = 0.2,
        server: "IgtlServer | None" = None,
        snapshot_every: float = 1.0,
        recorder: "Recorder | None" = None,
        camera_recorder: "Recorder | None" = None,
        queue_depth: int = 8,
        stage_delay: dict | None = None,
    ):
        from ..filter import SavgolStream
        from ..resample import Trajectory

        names = {r.name for r in tracker.rigs}
        if probe not in names or (reference is not None and reference not in names):
            raise ValueError(
                f"probe {probe!r} and reference {reference!r} must be rigs of the tracker ({', '.join(sorted(names))})"
            )
        self.tracker, self.probe, self.reference = tracker, probe, reference
        self.image_to_probe = np.asarray(image_to_probe, float)
        if self.image_to_probe.shape != (4, 4) or not np.isfinite(self.image_to_probe).all():
            raise ValueError("image_to_probe must be a finite 4x4 matrix")
        self.reconstructor = reconstructor
        self.smoother = SavgolStream(*smoothing, dim=3) if smoothing else None
        self.trajectory = Trajectory(max_gap=max_gap)
        self.max_lag, self.server, self.recorder, self.camera_recorder = (
            float(max_lag),
            server,
            recorder,
            camera_recorder,
        )
        self.snapshot_every = float(snapshot_every)
        if not isinstance(queue_depth, int) or queue_depth < 1:
            raise ValueError(f"queue_depth must be an int >= 1, got {queue_depth!r}")
        self.queue_depth = queue_depth
        # seconds a stage sleeps per frame (tests make a stage too slow with it)
        self.stage_delay = dict(stage_delay or {})
        self._pose_lock = threading.Condition()
        self._volume_lock = threading.Lock()
        self._tracking_done = False  # the tracking stage has ended (no pose will come)
        self._reference_to_camera: np.ndarray | None = None

    # -- stages ----------------------------------------------------------------------------------
    def _capture(self, frames, q: _Queue, count: list, stop: threading.Event) -> None:
        try:
            for image, t in frames:
                if stop.is_set():
                    break
                count[0] += 1
                q.put((image, float(t), time.monotonic()))
        finally:
            q.put(_END)

    def _track(self, q: _Queue, report: LiveReport, latency: list) -> None:
        while (item := q.get()) is not _END:
            image, t, arrived = item
            self._delay("tracking")
            poses = self.tracker.track(image, t)
            if self.camera_recorder is not None:
                self.camera_recorder.write(
                    t, {rig_pose_name(n): (q.rig_to_camera if q.tracked else None) for n, q in poses.items()}, image
                )
            p = poses[self.probe]
            if self.reference is not None:
                r = poses[self.reference]
                if r.tracked:
                    self._reference_to_camera = r.rig_to_camera
            if not p.tracked or (self.reference is not None and self._reference_to_camera is None):
                continue
            m = p.rig_to_camera if self.reference is None else tf.invert(self._reference_to_camera) @ p.rig_to_camera
            if self.smoother is not None:
                m = m.copy()
                m[:3, 3] = self.smoother.push(m[:3, 3])
            with self._pose_lock:
                last = self.trajectory.last_time
                if last is None or t > last:
                    self.trajectory.append(t, m)
                    report.tracked += 1
                self._pose_lock.notify_all()
            latency.append(time.monotonic() - arrived)
        with self._pose_lock:
            self._tracking_done = True
            self._pose_lock.notify_all()

    def _insert(self, q: _Queue, out: _Queue, report: LiveReport, latency: list) -> None:
        try:
            while (item := q.get()) is not _END:
                image, t, arrived = item
                self._delay("reconstruction")
                with self._pose_lock:
                    # wait until the trajectory reaches the frame's time (or max_lag passes)
                    self._pose_lock.wait_for(
                        lambda: self._tracking_done or (self.trajectory.last_time or -np.inf) >= t,
                        max(0.0, arrived + self.max_lag - time.monotonic()),
                    )
                    pose, valid = self.trajectory.at(t) if len(self.trajectory) else (None, False)
                if not valid:
                    report.no_pose += 1
                    continue
                i2r = pose @ self.image_to_probe
                with self._volume_lock:  # the sending stage takes snapshots of the same volume
                    inserted = self.reconstructor.insert(image, i2r)
                if inserted:
                    report.inserted += 1
                latency.append(time.monotonic() - arrived)
                out.put((image, i2r, pose, t, arrived))
        finally:
            out.put(_END)

    def _send(self, q: _Queue, report: LiveReport, latency: list) -> None:
        last_snapshot = time.monotonic()
        while (item := q.get()) is not _END:
            image, i2r, pose, t, arrived = item
            self._delay("sending")
            stamp = t if 0 <= t < 2.0**32 else None
            if self.server is not None:
                self.server.send_transform("ProbeToReference", pose, timestamp=stamp)
                self.server.send_image("Image", image, image_to_reference=i2r, timestamp=stamp)
                if time.monotonic() - last_snapshot >= self.snapshot_every:
                    self._snapshot(stamp)
                    report.snapshots += 1
                    last_snapshot = time.monotonic()
            if self.recorder is not None:
                self.recorder.write(t, {"ProbeToReference": pose, "ImageToReference": i2r}, image)
            report.sent += 1
            latency.append(time.monotonic() - arrived)
        if self.server is not None and self.reconstructor.frames_inserted and not q.halted:
            self._snapshot(None)
            report.snapshots += 1

    def _snapshot(self, stamp) -> None:
        with self._volume_lock:
            vol = self.reconstructor.volume(accumulation=False)
        data = vol.data if vol.data.ndim == 3 else vol.data[..., 0]
        m = np.eye(4)
        m[:3, :3] = vol.direction
        m[:3, 3] = vol.origin
        self.server.send_image(
            "Volume", np.ascontiguousarray(data), spacing=tuple(vol.spacing), image_to_reference=m, timestamp=stamp
        )

    def status(self) -> LiveReport:
        """The report so far, while :meth:`run` runs (an empty one before)."""
        live = getattr(self, "_live", None)
        if live is None:
            return LiveReport()
        report, queues, lat, cam, us, start = live
        now = LiveReport(**{k: getattr(report, k) for k in ("tracked", "inserted", "no_pose", "sent", "snapshots")})
        now.camera_frames, now.ultrasound_frames, now.seconds = cam[0], us[0], time.monotonic() - start
        now.dropped = {name: q.dropped for name, q in queues.items()}
        now.latency = {k: _stats(list(v)) for k, v in lat.items()}
        return now

    def _delay(self, stage: str) -> None:
        d = self.stage_delay.get(stage)
        if d:
            time.sleep(d)

    # -- the run ---------------------------------------------------------------------------------
    def run(self, camera_frames: Iterable, ultrasound_frames: Iterable, duration: float | None = None) -> LiveReport:
        """Runs until both sources end (or ``duration`` seconds, or an interrupt):
        ``camera_frames`` and ``ultrasound_frames`` iterables of (image, timestamp) on one clock
        (e.g. a :class:`CameraSource` and :func:`echovox.stream.igtl_frames` of a PLUS Server).
        Returns the :class:`LiveReport` (after an interrupt too, with ``interrupted`` set: the
        stages end after the frame each has in hand, the frames still queued are counted in
        ``unprocessed``, and the caller closes the recordings and re-raises)."""
        report = LiveReport()
        self._tracking_done = False
        queues = {name: _Queue(self.queue_depth) for name in ("tracking", "reconstruction", "sending")}
        lat = {"camera to pose": [], "ultrasound to insertion": [], "ultrasound to sent": []}
        cam_count, us_count = [0], [0]
        self._live = (report, queues, lat, cam_count, us_count, time.monotonic())
        stop = threading.Event()
        errors: dict = {}

        def halt() -> None:  # an interrupt: every stage ends after the item in hand
            stop.set()
            for q in queues.values():
                q.halt()
            with self._pose_lock:
                self._tracking_done = True
                self._pose_lock.notify_all()

        def guarded(name, fn, *a):
            def body():
                try:
                    fn(*a)
                except KeyboardInterrupt:  # an engine call the interrupt stopped: the run is ending anyway
                    halt()
                except Exception as exc:  # a stage's failure ends the run and is reported
                    errors[name] = f"{type(exc).__name__}: {exc}"
                    stop.set()
                    for q in queues.values():
                        q.put(_END)

            return threading.Thread(target=body, name=f"live {name}", daemon=True)

        threads = [
            guarded("camera", self._capture, camera_frames, queues["tracking"], cam_count, stop),
            guarded("ultrasound", self._capture, ultrasound_frames, queues["reconstruction"], us_count, stop),
            guarded("tracking", self._track, queues["tracking"], report, lat["camera to pose"]),
            guarded(
                "reconstruction",
                self._insert,
                queues["reconstruction"],
                queues["sending"],
                report,
                lat["ultrasound to insertion"],
            ),
            guarded("sending", self._send, queues["sending"], report, lat["ultrasound to sent"]),
        ]
        start = time.monotonic()
        for t in threads:
            t.start()

        def join(t: threading.Thread, until: float | None = None) -> None:
            # in short waits: a signal's handler runs between them, whichever thread the signal reached
            while t.is_alive() and (until is None or time.monotonic() < until):
                t.join(0.1 if until is None else max(0.0, min(0.1, until - time.monotonic())))

        try:
            if duration is not None:
                join(threads[0], start + duration)
                join(threads[1], start + duration)
                stop.set()
            for t in threads:
                join(t)
        except KeyboardInterrupt as exc:  # Ctrl-C (or SIGTERM under the CLI) ends the session cleanly
            report.interrupted = exc
            from ..interrupt import deferred

            with deferred():  # each stage ends after the frame in hand (a tracking step, one insertion, one send)
                halt()
                deadline = time.monotonic() + 2.0
                for t in threads[2:]:
                    t.join(max(0.0, deadline - time.monotonic()))
        report.seconds = time.monotonic() - start
        report.camera_frames, report.ultrasound_frames = cam_count[0], us_count[0]
        report.dropped = {name: q.dropped for name, q in queues.items()}
        report.unprocessed = {name: q.unprocessed for name, q in queues.items()}
        report.latency = {k: _stats(v) for k, v in lat.items()}
        report.errors = errors
        return report


def rig_pose_name(rig: str) -> str:
    """The PLUS name of a rig's pose in the camera: ``probe`` -> ``ProbeToCamera``."""
    return rig[:1].upper() + rig[1:] + "ToCamera"


def paced(frames: Iterable, start: float | None = None) -> Iterator:
    """Each (image, timestamp) of ``frames`` when the monotonic clock reaches ``start`` +
    timestamp (``start`` None: the first frame now), as a live source would give them: a
    recorded video or sequence replayed in real time."""
    for image, t in frames:
        if start is None:
            start = time.monotonic() - t
        wait = start + t - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        yield image, t


def igtl_frames(client: "IgtlClient", name: str | None = "Image", idle: float = 5.0) -> Iterator:
    """(image, timestamp) of each IMAGE an :class:`IgtlClient` receives (from device ``name``;
    any when None) until nothing arrives for ``idle`` seconds or the server goes away: an
    ultrasound source for :meth:`LivePipeline.run` from a PLUS Server."""
    last = time.monotonic()
    while True:
        m = client.receive(name, timeout=0.1)
        if m is None:
            if not client.connected or time.monotonic() - last >= idle:
                return
            continue
        last = time.monotonic()
        if m.type == "IMAGE":
            yield m.image, m.timestamp
