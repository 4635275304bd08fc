"""Corner refinements on small, soft, compressed markers and on the real footage in
../shared/data, every refinement on the same images:

- rendered: a dodecahedron of 20 mm DICT_6X6_250 markers 330-410 mm from a RealSense-like
  camera (sides about 30 px), defocus blur 1.6 px, uneven light, JPEG quality 80 with 4:2:0
  chroma subsampling: corner RMS against the true projections and the mean radial offset
  (positive: corners outside the true marker);
- dodecapen_realsense: 12 real RealSense frames of such a rig; the reprojection RMS of all
  corners after PnP against the bundle-adjusted layout, at the nominal marker size (20 mm) and
  at the marker size that fits each refinement's corners best (the layout was adjusted on
  unrefined corners, which are biased inwards: see the rendered radial offsets); and each frame
  against a layout bundle-adjusted on the other 11 frames' corners of the same refinement (the
  rig as a user would calibrate it with that refinement);
- multipattern.avi (scikit-surgery): the reference body's reprojection RMS over every frame;
- the OpenCV tutorial photos: the largest distance to the gold corners (OpenCV's own unrefined
  detections, which its test holds to 1 px: agreement, not truth).

    python benches/refinement_real.py [--frames 30]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = Path(os.environ.get("ECHOVOX_DATA", HERE.parent.parent / "shared" / "data"))
REFINEMENTS = ("none", "subpix", "contour", "apriltag", "edges")


def realsense_like():
    from echovox.tracking import Camera

    return Camera(
        np.array([[647.2, 0, 638.4], [0, 646.5, 361.2], [0, 0, 1]]),
        np.array([-0.055, 0.063, 0.0005, 0.001, -0.021]),
        (1280, 720),
    )


def small_marker_frames(n: int = 30, seed: int = 0, blur: float = 1.6, quality: int = 80):
    """(camera, rig, [(BGR JPEG-decoded image, rig_to_camera)]) of the rendered hard case."""
    import cv2

    from echovox import transforms as tf
    from echovox.tracking import MarkerRig, render_rig

    cam = realsense_like()
    rig = MarkerRig.dodecahedron(edge=30.0, marker_size=20.0, dictionary="DICT_6X6_250")
    rng = np.random.default_rng(seed)
    xx = np.arange(cam.size[0])[None, :]
    out = []
    for k in range(n):
        m = tf.from_rotvec(rng.normal(0, 1.2, 3), [rng.uniform(-60, 60), rng.uniform(-40, 40), rng.uniform(330, 410)])
        g = render_rig(
            cam, rig, m, blur=blur, noise=2.0, light=(rng.uniform(-1, 1), rng.uniform(-1, 1), 1.0), ambient=0.4, seed=k
        )
        g = np.clip(g * (0.75 + 0.35 * xx / cam.size[0]), 0, 255).astype(np.uint8)  # light falling off across the frame
        ok, buf = cv2.imencode(
            ".jpg",
            cv2.cvtColor(g, cv2.COLOR_GRAY2BGR),
            [cv2.IMWRITE_JPEG_QUALITY, quality, cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420],
        )
        out.append((cv2.imdecode(buf, cv2.IMREAD_COLOR), m))
    return cam, rig, out


def rendered(refine: str, cam, rig, frames) -> dict:
    import cv2

    from echovox.tracking import detect_markers

    err, rad = [], []
    for img, m in frames:
        r = cv2.Rodrigues(m[:3, :3])[0]
        for i, c in detect_markers(img, rig.aruco_dictionary, refine=refine, camera=cam).items():
            if i not in rig.markers:
                continue
            t = cv2.projectPoints(rig.markers[i], r, m[:3, 3], cam.matrix, cam.distortion)[0].reshape(4, 2)
            u = t - t.mean(axis=0)
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            err += list(np.linalg.norm(c - t, axis=1))
            rad += list(((c - t) * u).sum(axis=1))
    return {"rms": float(np.sqrt(np.mean(np.square(err)))), "radial": float(np.mean(rad)), "corners": len(err)}


def dodecapen(refine: str, sizes=None) -> dict:
    sizes = np.arange(19.2, 21.21, 0.1) if sizes is None else sizes
    cam, poses, found = _dodecapen_corners(refine)

    def rms(size):

        h = size / 2
        local = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], float)
        layout = {int(k): (np.array(v["R"]) @ local.T).T + np.array(v["t"]) for k, v in poses.items()}
        e = np.concatenate([_pnp(cam, layout, f)[2] for f in found])
        return float(np.sqrt(np.mean(np.sum(e**2, axis=1)))), len(e)

    nominal, corners = rms(20.0)
    best = min(((float(s), rms(s)[0]) for s in sizes), key=lambda x: x[1])
    return {"nominal": nominal, "best_size": best[0], "best": best[1], "corners": corners}


def _dodecapen_corners(refine: str):
    import cv2

    from echovox.tracking import Camera, detect_markers

    d = DATA / "aruco" / "dodecapen_realsense"
    cam = Camera.read(d / "realsense_color_intrinsics_1280x720.yaml")
    poses = json.loads((d / "optimized_marker_object_poses_SQPNP.json").read_text())
    found = [
        detect_markers(cv2.imread(str(f)), "DICT_6X6_250", refine=refine, camera=cam)
        for f in sorted((d / "images").glob("*.jpg"))
    ]
    return cam, poses, found


def _pnp(cam, layout: dict, corners: dict):
    """(rvec, tvec, residuals) of one frame's corners against a layout {id: 4x3 corners}."""
    import cv2

    ids = [i for i in corners if i in layout]
    obj, pts = np.concatenate([layout[i] for i in ids]), np.concatenate([corners[i] for i in ids])
    _, r, t = cv2.solvePnP(obj, pts, cam.matrix, cam.distortion, flags=cv2.SOLVEPNP_SQPNP)
    r, t = cv2.solvePnPRefineLM(obj, pts, cam.matrix, cam.distortion, r, t)
    return r.ravel(), t.ravel(), cv2.projectPoints(obj, r, t, cam.matrix, cam.distortion)[0].reshape(-1, 2) - pts


def dodecapen_held_out(refine: str) -> dict:
    """Each frame against a layout adjusted (`echovox.tracking.adjust_rig`, marker 0 fixed) on
    the other 11 frames' corners of the same refinement (the rig as a user would calibrate it
    with that refinement): the reprojection RMS of the held-out frames' corners after PnP,
    markers seen only in the held-out frame left out."""
    from echovox.tracking import MarkerRig, adjust_rig

    cam, poses, found = _dodecapen_corners(refine)
    local = np.array([[-10, -10, 0], [10, -10, 0], [10, 10, 0], [-10, 10, 0]], float)
    rig = MarkerRig(
        "dodecapen",
        {int(k): (np.array(v["R"]) @ local.T).T + np.array(v["t"]) for k, v in poses.items()},
        "DICT_6X6_250",
    )
    e = []
    for k, f in enumerate(found):
        rest = found[:k] + found[k + 1 :]
        seen = {i for g in rest for i in g}
        lay = adjust_rig(rig, cam, rest, fixed=0).rig.markers
        e.append(_pnp(cam, lay, {i: c for i, c in f.items() if i in seen})[2])
    e = np.concatenate(e)
    return {"rms": float(np.sqrt(np.mean(np.sum(e**2, axis=1)))), "corners": len(e)}


def multipattern(refine: str) -> dict:
    import cv2

    from echovox.tracking import ArucoTracker, Camera, MarkerRig

    d = DATA / "aruco" / "sksurgeryarucotracker"
    cam = Camera.from_matrix_file(d / "calibration.txt", (640, 480))
    rig = MarkerRig.from_tag_file(d / "reference.txt", "DICT_ARUCO_ORIGINAL", name="reference")
    tracker = ArucoTracker(cam, rig, refine=refine)
    cap = cv2.VideoCapture(str(d / "multipattern.avi"))
    rms, fallbacks = [], 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        p = tracker.track(frame)["reference"]
        if p.tracked:
            rms.append(p.rms)
            fallbacks += len(p.fallbacks)
    return {"median": float(np.median(rms)), "mean": float(np.mean(rms)), "frames": len(rms), "fallbacks": fallbacks}


def tutorial(refine: str) -> dict:
    import cv2

    from echovox.tracking import detect_markers

    d = DATA / "aruco" / "opencv_tutorial"
    gold = json.loads((d / "gold_corners_from_opencv_test_aruco_tutorial.json").read_text())
    worst, errs = 0.0, []
    for photo, g in gold.items():
        if photo.startswith("_"):
            continue
        found = detect_markers(cv2.imread(str(d / photo)), g["dictionary"], refine=refine)
        for k, corners in g["markers"].items():
            e = np.linalg.norm(found[int(k)] - np.reshape(corners, (4, 2)), axis=1)
            errs += list(e)
            worst = max(worst, float(e.max()))
    return {"max": worst, "mean": float(np.mean(errs))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    args = ap.parse_args()
    cam, rig, frames = small_marker_frames(args.frames)
    print(
        "| refinement | rendered: corner RMS | rendered: radial offset | dodecapen: RMS at 20 mm | dodecapen: best "
        "size, RMS | "
        "dodecapen: held out, own layout | multipattern: median RMS (fallbacks) | tutorial: max / mean corner error |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for refine in REFINEMENTS:
        r, dp, mp, tu = rendered(refine, cam, rig, frames), dodecapen(refine), multipattern(refine), tutorial(refine)
        ho = dodecapen_held_out(refine)
        print(
            f"| {refine} | {r['rms']:.3f} px | {r['radial']:+.3f} px | {dp['nominal']:.3f} px | {dp['best_size']:.1f} "
            f"mm, "
            f"{dp['best']:.3f} px | {ho['rms']:.3f} px ({ho['corners']}) | {mp['median']:.3f} px ({mp['fallbacks']}) | "
            f"{tu['max']:.2f} / {tu['mean']:.2f} px |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
