"""The optical tracking part of ``echovox demo``: a probe carrying a 12-marker ArUco
dodecahedron, moved freehand in front of a webcam with barrel distortion, rendered with known
poses into a lossless video; tracked from the files as a user would (camera and rig files, the
video, a PLUS recording of what was tracked) and checked against the truth, beside OpenCV's
own sub-pixel corners on the same frames."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .. import transforms as tf
from .._checks import PathLike

RATE = 30.0  # camera frames per second


def freehand(frames: int, seed: int = 5) -> np.ndarray:
    """RigToCamera poses of a hand-held probe 260-340 mm in front of the camera: a sweep
    across the image with smooth wobble, turning the rig through about +-50 degrees."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / RATE
    phase = rng.uniform(0, 2 * np.pi, 6)
    xyz = np.column_stack(
        [90 * np.sin(0.9 * t + phase[0]), 45 * np.sin(1.3 * t + phase[1]), 300 + 40 * np.sin(0.7 * t + phase[2])]
    )
    rot = np.column_stack(
        [0.9 * np.sin(0.8 * t + phase[3]), 0.7 * np.sin(1.1 * t + phase[4]), 0.5 * np.sin(0.6 * t + phase[5])]
    )
    return tf.from_rotvec(rot, xyz)


def _errors(est: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ok = np.isfinite(est).all(axis=(1, 2))
    mm = np.linalg.norm(est[ok, :3, 3] - truth[ok, :3, 3], axis=1)
    rel = np.einsum("nij,nkj->nik", est[ok, :3, :3], truth[ok, :3, :3])
    deg = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    return mm, deg


def run_tracking_demo(out_dir: PathLike, frames: int = 90, quiet: bool = False) -> dict:
    """The optical part of ``echovox demo``: renders a dodecahedron probe through a distorting
    webcam into a lossless video, tracks it from the files (echovox's corners and OpenCV's sub-
    pixel ones) and returns the errors against the rendered truth, per frame and summarised.
    """
    import cv2
    from tqdm import tqdm

    from ..stream import CameraSource, Recorder
    from ..tracking import ArucoTracker, Camera, MarkerRig, metrics, render_rig

    say = (lambda *a: None) if quiet else print
    out = Path(out_dir) / "tracking"
    out.mkdir(parents=True, exist_ok=True)
    camera = Camera([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]], [-0.1, 0.02, 0.0, 0.0, 0.0], (1280, 720))
    camera.write(out / "camera.yml")
    rig = MarkerRig.dodecahedron(40.0, 25.0)
    rig.to_json(out / "rig.json")
    truth = freehand(frames)
    video = out / "probe.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), RATE, camera.size, isColor=False)
    if not writer.isOpened():
        raise OSError(f"cannot write the lossless (FFV1) video {video}")
    for i, m in enumerate(tqdm(truth, desc="render camera frames", unit="frame", disable=quiet, leave=False)):
        writer.write(render_rig(camera, rig, m, blur=1.0, noise=2.0, seed=i))
    writer.release()
    np.save(out / "true_RigToCamera.npy", truth)
    say(
        f"wrote {out}: camera.yml (1280 x 720, f = 900 px, barrel distortion), rig.json (dodecahedron, 12 markers of "
        f"25 mm), "
        f"probe.avi ({frames} lossless frames at {RATE:.0f} frames/s), true_RigToCamera.npy"
    )

    # tracked from the files, as `echovox track --camera camera.yml --rig rig.json --video probe.avi --record ...` does
    cam, rig = Camera.read(out / "camera.yml"), MarkerRig.from_json(out / "rig.json")
    trackers = {k: ArucoTracker(cam, rig, refine=k) for k in ("edges", "subpix")}
    name = "DodecahedronToCamera"
    recorder = Recorder(out / "tracked.igs.mha", [name], images=False)
    est = {k: [] for k in trackers}
    spent = {k: 0.0 for k in trackers}
    times = []
    with CameraSource(video) as source:
        for image, t in tqdm(source, total=frames, desc="track", unit="frame", disable=quiet, leave=False):
            times.append(t)
            for k, tracker in trackers.items():
                t0 = time.perf_counter()
                p = tracker.track(image, t)[rig.name]
                spent[k] += time.perf_counter() - t0
                est[k].append(p.rig_to_camera)
                if k == "edges":
                    recorder.write(t, {name: p.rig_to_camera if p.tracked else None})
    recorder.close()
    result = dict(frames=len(times))
    for k in trackers:
        e = np.stack(est[k])
        mm, deg = _errors(e, truth[: len(e)])
        valid = np.isfinite(e).all(axis=(1, 2))
        result[k] = dict(
            tracked=metrics.success_rate(valid),
            error_mm=mm,
            position_median_mm=float(np.median(mm)),
            position_p95_mm=float(np.percentile(mm, 95)),
            rotation_median_deg=float(np.median(deg)),
            ms_per_frame=1e3 * spent[k] / max(len(e), 1),
        )
    r = result["edges"]
    say(
        f"tracking (echovox edges): {100 * r['tracked']:.0f}% of {result['frames']} frames, position vs truth median "
        f"{r['position_median_mm']:.2f} mm "
        f"(95th percentile {r['position_p95_mm']:.2f}), rotation {r['rotation_median_deg']:.2f} deg, "
        f"{r['ms_per_frame']:.1f} ms per frame"
    )
    s = result["subpix"]
    say(
        f"  OpenCV sub-pixel corners on the same frames: median {s['position_median_mm']:.2f} mm (95th "
        f"{s['position_p95_mm']:.2f}), "
        f"{s['rotation_median_deg']:.2f} deg, {s['ms_per_frame']:.1f} ms per frame; the published dodecahedron: 2.9 mm"
    )
    say(f"wrote {out / 'tracked.igs.mha'} ({name} per frame)")
    return result
