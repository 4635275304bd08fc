"""Corner refinement where it used to fail: small, soft markers in JPEG frames with chroma
subsampling and uneven light (rendered, against the truth), the real RealSense dodecahedron
frames and scikit-surgery's webcam clip, every refinement on the same images; and the per-marker
fall-back to the unrefined corners."""

import importlib.util
from pathlib import Path

import numpy as np

import echovox as ev
from echovox import transforms as tf


def bench():
    path = Path(__file__).resolve().parents[1] / "benches" / "refinement_real.py"
    spec = importlib.util.spec_from_file_location("refinement_real", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_small_compressed_markers_edges_beat_every_opencv_refinement():
    b = bench()
    cam, rig, frames = b.small_marker_frames(n=12, seed=5)
    res = {k: b.rendered(k, cam, rig, frames) for k in ("none", "subpix", "contour", "edges")}
    assert res["edges"]["corners"] >= 80
    assert all(res["edges"]["rms"] < 0.75 * res[k]["rms"] for k in ("none", "subpix", "contour")), res
    assert res["edges"]["rms"] < 0.35 and abs(res["edges"]["radial"]) < 0.1, res["edges"]


def test_real_realsense_dodecahedron_frames(shared_data, monkeypatch):
    b = bench()
    monkeypatch.setattr(b, "DATA", shared_data)
    kinds = ("none", "subpix", "contour", "edges")
    res = {k: b.dodecapen(k, sizes=np.arange(19.8, 20.81, 0.1)) for k in kinds}
    # at the layout's nominal marker size: far from the 1.09-1.20 px it was; that layout was
    # bundle-adjusted on unrefined corners, which sit inside the marker (the rendered radial offsets)
    assert res["edges"]["nominal"] < 0.55
    # with the marker size each refinement's corners fit best, edges' corners fit the rigid layout
    # better than any of these OpenCV refinements
    assert all(res["edges"]["best"] < res[k]["best"] for k in ("none", "subpix", "contour")), res
    # each frame against a layout adjusted on the other frames' corners of the same refinement:
    # edges' held-out corners fit better than any refinement's do against any layout
    held = {k: b.dodecapen_held_out(k) for k in kinds}
    assert held["edges"]["corners"] == held["none"]["corners"] >= 170
    assert all(held["edges"]["rms"] < 0.8 * min(held[k]["rms"], res[k]["nominal"]) for k in kinds if k != "edges"), (
        held,
        res,
    )
    assert held["edges"]["rms"] < 0.3


def test_real_webcam_clip_edges_is_the_best(shared_data, monkeypatch):
    b = bench()
    monkeypatch.setattr(b, "DATA", shared_data)
    res = {k: b.multipattern(k) for k in ("none", "subpix", "contour", "edges")}
    assert res["edges"]["frames"] == res["none"]["frames"] >= 10
    assert all(res["edges"]["median"] < res[k]["median"] for k in ("none", "subpix", "contour")), res
    assert res["edges"]["median"] < 0.65


def test_a_marker_whose_refinement_fits_worse_falls_back_and_says_so():
    cam = ev.tracking.Camera([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]], np.zeros(5), (1280, 720))
    rig = ev.tracking.MarkerRig.dodecahedron(40.0, 25.0)
    truth = tf.from_rotvec([2.5, 0.4, 0.3], [10.0, -5.0, 300.0])
    img = ev.tracking.render_rig(cam, rig, truth, blur=1.0, noise=2.0, seed=1)
    tracker = ev.tracking.ArucoTracker(cam, rig)
    raw = ev.tracking.detect_markers(img, rig.dictionary, "none")
    refined = ev.tracking.detect_markers(img, rig.dictionary, "edges", camera=cam)
    assert len(refined) >= 3
    spoiled_id = sorted(refined)[0]
    spoiled = dict(refined)
    spoiled[spoiled_id] = refined[spoiled_id] + [
        [3.0, 0.0],
        [0.0, 3.0],
        [-3.0, 0.0],
        [0.0, -3.0],
    ]  # a refinement gone wrong
    plain = tracker.pose(rig, spoiled)
    assert plain.fallbacks == () and max(plain.marker_rms, key=plain.marker_rms.get) == spoiled_id
    p = tracker.pose(rig, spoiled, unrefined=raw)
    assert p.fallbacks == (spoiled_id,) and p.tracked
    assert p.marker_rms[spoiled_id] < plain.marker_rms[spoiled_id] and p.rms < plain.rms
    assert np.linalg.norm(p.rig_to_camera[:3, 3] - truth[:3, 3]) < np.linalg.norm(
        plain.rig_to_camera[:3, 3] - truth[:3, 3]
    )
    # well refined corners do not fall back, and every marker's fit is reported
    good = tracker.pose(rig, refined, unrefined=raw)
    assert good.fallbacks == () and set(good.marker_rms) == set(good.markers) and max(good.marker_rms.values()) < 0.5
    assert tracker.track(img)[rig.name].marker_rms.keys() == good.marker_rms.keys()
