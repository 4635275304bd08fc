"""echovox.tracking: dictionaries, cameras, marker rigs, detection and ChArUco calibration, on
OpenCV's tutorial photos and scikit-surgeryarucotracker's files."""

import json
import math

import numpy as np
import pytest

import echovox as ev
from echovox.io import FormatError
from echovox.tracking import Camera, CharucoBoard, MarkerRig, calibrate_camera, detect_markers


@pytest.fixture(scope="module")
def tutorial(shared_data):
    return shared_data / "aruco" / "opencv_tutorial"


def imread(path):
    import cv2

    img = cv2.imread(str(path))
    assert img is not None, path
    return img


@pytest.mark.parametrize("photo", ["singlemarkersoriginal.jpg", "choriginal.jpg", "chocclusion_original.jpg"])
@pytest.mark.parametrize("refine", ["none", "subpix"])
def test_detected_corners_are_the_gold_corners(tutorial, photo, refine):
    gold = json.loads((tutorial / "gold_corners_from_opencv_test_aruco_tutorial.json").read_text())[photo]
    found = detect_markers(imread(tutorial / photo), gold["dictionary"], refine=refine)
    assert set(found) == {int(k) for k in gold["markers"]}
    for k, corners in gold["markers"].items():
        assert np.abs(found[int(k)] - np.reshape(corners, (4, 2))).max() <= gold["tolerance_px"], (k, found[int(k)])


def test_the_custom_dictionary_decodes_its_grid_board(tutorial, tmp_path):
    d = ev.tracking.load_dictionary(tutorial / "tutorial_dict.yml")
    found = detect_markers(imread(tutorial / "gboriginal.png"), d)
    assert sorted(found) == list(range(35))
    # saved and loaded again, it still decodes them
    ev.tracking.save_dictionary(tmp_path / "d.yml", d)
    again = detect_markers(imread(tutorial / "gboriginal.png"), tmp_path / "d.yml")
    assert sorted(again) == list(range(35))
    # the stock 6x6 dictionary does not
    assert len(detect_markers(imread(tutorial / "gboriginal.png"), "DICT_6X6_250")) < 35


def test_charuco_calibration_lands_near_the_reference_intrinsics(tutorial):
    ref = Camera.read(tutorial / "tutorial_camera_charuco.yml")
    cal = calibrate_camera(
        [imread(tutorial / f"img_0{i}.jpg") for i in range(4)], CharucoBoard((5, 7), 40.0, 20.0, "DICT_6X6_250")
    )
    assert cal.corners == [24, 24, 24, 24]
    assert cal.rms < 0.3
    (fx, fy), (cx, cy) = cal.camera.focal, cal.camera.centre
    (rfx, rfy), (rcx, rcy) = ref.focal, ref.centre
    assert abs(fx / rfx - 1) < 0.03 and abs(fy / rfy - 1) < 0.03
    assert abs(cx - rcx) < 0.03 * rcx and abs(cy - rcy) < 0.03 * rcy
    assert cal.camera.size == (640, 480) == ref.size


def test_camera_files_round_trip_and_bad_ones_are_named(tutorial, tmp_path):
    with pytest.raises(FormatError, match="give size"):
        Camera.read(tutorial / "tutorial_camera_params.yml")
    cam = Camera.read(tutorial / "tutorial_camera_params.yml", size=(640, 480))
    assert cam.focal[0] == pytest.approx(628.158, abs=1e-3)
    for suffix in (".yml", ".json"):
        cam.write(tmp_path / f"c{suffix}")
        back = Camera.read(tmp_path / f"c{suffix}")
        assert (
            np.allclose(back.matrix, cam.matrix)
            and np.allclose(back.distortion, cam.distortion)
            and back.size == cam.size
        )
    rs = Camera.from_realsense(
        {
            "fx": 900.0,
            "fy": 901.0,
            "ppx": 640.5,
            "ppy": 360.2,
            "width": 1280,
            "height": 720,
            "coeffs": [0.1, 0, 0, 0, 0],
        }
    )
    assert rs.size == (1280, 720) and rs.centre == (640.5, 360.2)
    with pytest.raises(ValueError, match="distortion model"):
        Camera.from_realsense(
            {"fx": 9, "fy": 9, "ppx": 1, "ppy": 1, "width": 2, "height": 2, "model": "inverse_brown_conrady"}
        )
    (tmp_path / "bad.yml").write_text("%YAML:1.0\n---\nimage_width: 640\n")
    with pytest.raises(FormatError, match="bad.yml: camera_matrix"):
        Camera.read(tmp_path / "bad.yml")
    with pytest.raises(ValueError, match="fx, fy > 0"):
        Camera(np.eye(3) * [[-1], [1], [1]], np.zeros(5), (640, 480))
    with pytest.raises(ValueError, match="calibrated at 640 x 480"):
        cam.check_image(np.zeros((720, 1280, 3), np.uint8))
    with pytest.raises(TypeError, match="uint8 or uint16"):
        cam.check_image(np.zeros((480, 640), np.float32))


def test_the_dodecahedron_is_exact():
    edge, size = 40.0, 25.0
    rig = MarkerRig.dodecahedron(edge, size, edge_gap=2.5)
    assert rig.ids == list(range(12))
    inradius = edge / 2 * math.sqrt((25 + 11 * math.sqrt(5)) / 10)
    normals = []
    for _k, c in rig.markers.items():
        centre = c.mean(axis=0)
        n = centre / np.linalg.norm(centre)
        normals.append(n)
        assert np.linalg.norm(centre) == pytest.approx(inradius, rel=1e-12)  # centred on its face
        assert np.allclose((c - centre) @ n, 0, atol=1e-9)  # flat on it
        sides = np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)
        assert np.allclose(sides, size) and np.linalg.norm(c[2] - c[0]) == pytest.approx(size * math.sqrt(2))
        # OpenCV's order: clockwise seen from outside
        assert np.dot(np.cross(c[1] - c[0], c[2] - c[1]), n) < 0
    normals = np.array(normals)
    cos = np.clip(normals @ normals.T, -1, 1)
    # each face has five neighbours at the dihedral angle (116.57 degrees between the faces)
    neighbours = np.isclose(np.degrees(np.arccos(cos)), 180 - 116.56505117707799, atol=1e-9).sum(axis=1)
    assert np.all(neighbours == 5)
    # the marker stays edge_gap inside its pentagon: the corners' distance to the nearest face
    # edge (in the face plane) is at least the gap
    frames = ev.tracking.dodecahedron_faces(edge)
    apothem = edge / (2 * math.tan(math.pi / 5))
    for f, (_k, c) in zip(frames, sorted(rig.markers.items())):
        local = (np.linalg.inv(f) @ np.c_[c, np.ones(4)].T).T[:, :2]
        for j in range(5):
            a = math.radians(90 + 72 * j)
            assert np.all(apothem - local @ [math.cos(a), math.sin(a)] >= 2.5 - 1e-9)
    # a bigger marker does not fit, and the error says the minimum edge
    with pytest.raises(ValueError, match=r"at least 2\d\.\d\d mm"):
        MarkerRig.dodecahedron(20.0, size)
    # a bare face and another reference edge
    r2 = MarkerRig.dodecahedron(edge, size, ids=[None] + list(range(1, 12)), reference_edges=[2] + [0] * 11)
    assert 0 not in r2.markers and np.allclose(r2.markers[5], rig.markers[5])


def test_tag_files_grids_and_rig_json(shared_data, tmp_path):
    ref = MarkerRig.from_tag_file(
        shared_data / "aruco" / "sksurgeryarucotracker" / "reference.txt", "DICT_ARUCO_ORIGINAL"
    )
    assert len(ref.markers) == 12 and ref.name == "reference"
    assert np.allclose(ref.markers[860], [[0, 0, 0], [14.5, 0, 0], [14.5, 14.5, 0], [0, 14.5, 0]])
    g = MarkerRig.grid(3, 2, 10.0, 2.0, first_id=4)
    assert g.ids == [4, 5, 6, 7, 8, 9] and np.allclose(g.markers[5][0], [12, 0, 0])
    ref.to_json(tmp_path / "ref.json")
    back = MarkerRig.from_json(tmp_path / "ref.json")
    assert back.ids == ref.ids and all(np.allclose(back.markers[k], ref.markers[k]) for k in ref.ids)
    text = (tmp_path / "ref.json").read_text()
    dup = text.replace('"759"', '"860"', 1)
    (tmp_path / "dup.json").write_text(dup)
    with pytest.raises(FormatError, match="dup.json: markers: marker id 860 appears twice"):
        MarkerRig.from_json(tmp_path / "dup.json")
    # a custom dictionary goes beside the rig
    d = ev.tracking.custom_dictionary(8, 3, seed=1)
    small = MarkerRig.planar({0: (0, 0, 10), 7: (20, 0, 10, 90)}, dictionary=d, name="clip")
    small.to_json(tmp_path / "clip.json")
    assert (tmp_path / "clip.dict.yml").is_file()
    again = MarkerRig.from_json(tmp_path / "clip.json")
    assert again.aruco_dictionary.markerSize == 3 and len(again.aruco_dictionary.bytesList) == 8


def test_bad_rigs_and_dictionaries_are_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown ArUco dictionary 'DICT_9X9'"):
        ev.tracking.dictionary("DICT_9X9")
    with pytest.raises(ValueError, match="not in the dictionary"):
        MarkerRig("r", {300: np.zeros((4, 3))}, "DICT_4X4_50")
    with pytest.raises(ValueError, match=r"\(4, 3\)"):
        MarkerRig("r", {1: np.zeros((3, 3))})
    (tmp_path / "t.txt").write_text("1 0 0 0 " + "0 " * 12 + "\n1 0 0 0 " + "0 " * 12 + "\n")
    with pytest.raises(FormatError, match="t.txt: line 2: marker id 1 appears twice"):
        MarkerRig.from_tag_file(tmp_path / "t.txt", "DICT_4X4_50")
    with pytest.raises(TypeError, match="uint8 or uint16"):
        detect_markers(np.zeros((10, 10), np.float64), "DICT_4X4_50")
    assert detect_markers(np.zeros((100, 100), np.uint8), "DICT_4X4_50") == {}


# --- poses -----------------------------------------------------------------------------

CUBE = np.array([[x, y, z, 1.0] for x in (-250, 250) for y in (-250, 250) for z in (0, 500)])


def cube_error(a, b):
    """scikit-surgery's criterion: the 8 corners of a 500 mm cube (camera at the centre of its
    z = 0 face) moved by both transforms, largest difference (mm)."""
    return np.abs(CUBE @ np.asarray(a).T - CUBE @ np.asarray(b).T).max()


@pytest.fixture(scope="module")
def sks(shared_data):
    base = shared_data / "aruco" / "sksurgeryarucotracker"
    return base, json.loads((base / "expected_results_from_tests.json").read_text())


@pytest.mark.parametrize("case", ["frame0_reference_pose_with_K_test", "frame0_reference_pose_with_calibration_txt"])
def test_the_reference_body_in_multipattern_matches_scikit_surgery(sks, case):
    base, exp = sks
    want = exp["multipattern.avi"][case]
    cam = Camera(np.array(want["K"]), np.array(want["dist"]), (640, 480))
    rigs = [MarkerRig.from_tag_file(base / f, "DICT_ARUCO_ORIGINAL") for f in ("reference.txt", "pointer.txt")]
    # upstream's corners are OpenCV's unrefined ones
    poses = ev.tracking.ArucoTracker(cam, rigs, refine="none").track(
        imread(base / "multipattern_frame0.png"), timestamp=0.0
    )
    ref = poses["reference"]
    assert ref.tracked and len(ref.markers) == 11 and ref.timestamp == 0.0
    assert cube_error(ref.rig_to_camera, want["T"]) < 5.0
    assert poses["pointer"].tracked and len(poses["pointer"].markers) == 5  # upstream: quality 5/6


def test_the_single_tag_in_output_matches_scikit_surgery(sks):
    base, exp = sks
    cam = Camera.from_matrix_file(base / "calibration.txt", (640, 480))
    tag = MarkerRig.single(0, 50.0, "DICT_4X4_50")
    pose = ev.tracking.ArucoTracker(cam, tag, refine="none").track(imread(base / "output_frame1.png"))["marker0"]
    assert pose.tracked and pose.points == 4
    assert cube_error(pose.rig_to_camera, exp["output.avi"]["frame1_pose"]) < 5.0


def project(cam, rig, rig_to_camera):
    import cv2

    r, _ = cv2.Rodrigues(rig_to_camera[:3, :3])
    return {
        k: cv2.projectPoints(c, r, rig_to_camera[:3, 3], cam.matrix, cam.distortion)[0].reshape(4, 2)
        for k, c in rig.markers.items()
    }


def test_exact_corners_give_the_exact_pose_and_midpoints_are_biased():
    cam = Camera([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]], np.zeros(5), (1280, 720))
    rig = MarkerRig.dodecahedron(40.0, 25.0)
    truth = ev.transforms.from_rotvec([0.5, -0.4, 0.3], [10.0, -5.0, 300.0])
    corners = project(cam, rig, truth)
    # the faces the camera sees
    seen = {
        k: c
        for k, c in corners.items()
        if (truth[:3, :3] @ rig.markers[k].mean(axis=0) + truth[:3, 3])[2] > 0
        and np.dot(
            truth[:3, :3] @ (rig.markers[k].mean(axis=0) / np.linalg.norm(rig.markers[k].mean(axis=0))),
            truth[:3, :3] @ rig.markers[k].mean(axis=0) + truth[:3, 3],
        )
        < 0
    }
    assert len(seen) >= 4
    results = {}
    for how in (None, "centers", "midpoints"):
        t = ev.tracking.ArucoTracker(cam, rig, augment=how)
        est = t.pose(rig, seen)
        assert est.tracked
        pts = np.c_[rig.object_points(est.markers), np.ones(4 * len(est.markers))]
        results[how] = np.abs(pts @ est.rig_to_camera.T - pts @ truth.T).max()
    assert results[None] < 1e-4 and results["centers"] < 1e-4
    assert results["midpoints"] > 0.05  # the image midpoints pull the pose off (0.37 mm here)
    # the bias itself: the midpoint of a side's image is not the image of the side's midpoint
    k = next(iter(seen))
    obj, img = ev.tracking.augment_points(rig.markers[k], seen[k], "midpoints")
    true_mid = project(cam, MarkerRig("m", {0: obj[4:8]}), truth)[0]
    assert np.abs(img[4:8] - true_mid).max() > 0.01
    obj, img = ev.tracking.augment_points(rig.markers[k], seen[k], "centers")
    assert np.abs(img[4] - project(cam, MarkerRig("c", {0: np.repeat(obj[4:5], 4, axis=0)}), truth)[0][0]).max() < 1e-9


def test_frames_without_the_rig_are_a_status_and_bad_input_an_error():
    cam = Camera([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]], np.zeros(5), (1280, 720))
    t = ev.tracking.ArucoTracker(cam, MarkerRig.grid(2, 2, 30.0, 5.0))
    p = t.track(np.zeros((720, 1280), np.uint8))["grid"]
    assert p.status == "not_seen" and not p.tracked and np.isnan(p.rig_to_camera).all()
    with pytest.raises(ValueError, match="calibrated at 1280 x 720"):
        t.track(np.zeros((480, 640), np.uint8))
    with pytest.raises(ValueError, match="refine"):
        ev.tracking.ArucoTracker(cam, MarkerRig.grid(2, 2, 30.0, 5.0), refine="best")
    with pytest.raises(ValueError, match="distinct"):
        ev.tracking.ArucoTracker(cam, [MarkerRig.grid(2, 2, 30.0, 5.0), MarkerRig.grid(2, 2, 30.0, 5.0)])


def test_a_rendered_dodecahedron_is_tracked_to_tenths_of_a_millimetre():
    # 1280 x 720, f = 900 px, 300 mm away, blur and noise; the default refinement (echovox's
    # edges) beside OpenCV's sub-pixel and unrefined corners on the same images
    cam = Camera([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]], np.zeros(5), (1280, 720))
    rig = MarkerRig.dodecahedron(40.0, 25.0)
    trackers = {k: ev.tracking.ArucoTracker(cam, rig, refine=k) for k in ("edges", "subpix", "none")}
    assert ev.tracking.ArucoTracker(cam, rig).refine == "edges"
    rng = np.random.default_rng(3)
    err = {k: ([], [], []) for k in trackers}
    import cv2

    for i in range(12):
        rv = rng.normal(size=3)
        rv *= rng.uniform(0, np.pi) / np.linalg.norm(rv)
        truth = ev.transforms.from_rotvec(rv, [rng.uniform(-40, 40), rng.uniform(-30, 30), 300.0])
        img = ev.tracking.render_rig(cam, rig, truth, blur=1.0, noise=2.0, seed=i)
        r, _ = cv2.Rodrigues(truth[:3, :3])
        for name, t in trackers.items():
            seen = t.detect(img)[id(rig.aruco_dictionary)]
            for k, c in seen.items():
                proj = cv2.projectPoints(rig.markers[k], r, truth[:3, 3], cam.matrix, cam.distortion)[0].reshape(4, 2)
                err[name][2].append(np.linalg.norm(c - proj, axis=1).mean())
            p = t.pose(rig, seen)
            assert p.tracked and len(p.markers) >= 3, p.status
            e = p.rig_to_camera
            err[name][0].append(np.linalg.norm(e[:3, 3] - truth[:3, 3]))
            err[name][1].append(np.degrees(np.arccos(np.clip((np.trace(e[:3, :3] @ truth[:3, :3].T) - 1) / 2, -1, 1))))
    med = {k: [float(np.median(x)) for x in v] for k, v in err.items()}
    assert med["edges"][0] <= 0.2 and med["edges"][1] <= 0.3, med
    # OpenCV's corners sit further from the truth, and so do their poses
    assert med["edges"][2] < med["subpix"][2] < med["none"][2], med
    assert med["edges"][0] < med["subpix"][0] < med["none"][0], med


def test_stereo_triangulation_and_the_direct_and_concatenated_probe_poses():
    left = Camera([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]], np.zeros(5), (1280, 720))
    right = Camera([[905.0, 0, 630], [0, 905, 365], [0, 0, 1]], np.zeros(5), (1280, 720))
    left_to_right = ev.transforms.from_rotvec([0.0, -0.05, 0.0], [-60.0, 0.0, 0.0])
    rig = MarkerRig.dodecahedron(40.0, 25.0)
    truth = ev.transforms.from_rotvec([0.4, 0.2, 0.1], [5.0, 0.0, 300.0])
    imgs = [
        ev.tracking.render_rig(c, rig, m, blur=0.8, noise=1.0, seed=k)
        for k, (c, m) in enumerate(((left, truth), (right, left_to_right @ truth)))
    ]
    stereo = ev.tracking.StereoCamera(left, right, left_to_right)
    for mono in (False, True):
        p = stereo.track(imgs[0], imgs[1], rig, mono_rotation=mono)
        assert p.tracked and len(p.markers) >= 3 and p.rms < 0.5
        assert np.linalg.norm(p.rig_to_camera[:3, 3] - truth[:3, 3]) < 1.0
    # exact image points triangulate exactly
    pts = rig.object_points()
    cam_pts = pts @ truth[:3, :3].T + truth[:3, 3]
    uv = lambda c, x: (x @ c.matrix.T)[:, :2] / x[:, 2:]  # noqa: E731
    right_pts = cam_pts @ left_to_right[:3, :3].T + left_to_right[:3, 3]
    assert (
        np.abs(
            ev.tracking.triangulate(left, right, left_to_right, uv(left, cam_pts), uv(right, right_pts)) - cam_pts
        ).max()
        < 1e-6
    )
    # the probe: concatenation and direct PnP agree
    rig_to_probe = ev.transforms.from_rotvec([0.0, 0.3, 0.0], [0.0, 0.0, -120.0])
    mono = ev.tracking.ArucoTracker(left, rig).track(imgs[0])["dodecahedron"]
    direct = ev.tracking.ArucoTracker(left, rig.transformed(rig_to_probe, "probe")).track(imgs[0])["probe"]
    assert np.abs(ev.tracking.probe_to_camera(mono.rig_to_camera, rig_to_probe) - direct.rig_to_camera).max() < 1e-3


def test_smoothing_never_spans_a_gap():
    t = np.arange(60) / 30.0
    t[30:] += 1.0  # a second of lost tracking
    rng = np.random.default_rng(0)
    poses = ev.transforms.from_rotvec(
        np.zeros((60, 3)),
        np.c_[
            np.where(np.arange(60) < 30, 0.0, 50.0) + rng.normal(scale=0.3, size=60), np.zeros(60), np.full(60, 300.0)
        ],
    )
    valid = np.ones(60, bool)
    valid[10] = False
    out = ev.tracking.smooth_translations(t, poses, valid, window=9, polyorder=2, max_gap=0.1)
    # each run is smoothed on its own: nothing of the 50 mm step leaks across the gap
    assert np.abs(out[:30, 0, 3]).max() < 1.0 and np.abs(out[30:, 0, 3] - 50).max() < 1.0
    assert np.allclose(out[11:30, 0, 3], ev.savgol(poses[11:30, 0, 3], 9, 2))
    assert np.array_equal(out[10], poses[10])
    live = ev.tracking.PoseSmoother(window=9, polyorder=2, max_gap=0.1)
    got = np.array([live.push(tt, p, v)[0, 3] for tt, p, v in zip(t, poses, valid)])
    assert np.abs(got[:30]).max() < 1.0 and got[30] == pytest.approx(poses[30, 0, 3])  # restarted after the gap


def test_trajectory_metrics_recover_the_time_offset_and_the_error():
    rng = np.random.default_rng(4)
    rt = np.arange(0, 10, 0.005)  # a 200 Hz reference tracker
    ref = ev.transforms.from_rotvec(
        np.c_[0.3 * np.sin(rt), 0.2 * np.cos(0.7 * rt), 0.1 * rt],
        np.c_[80 * np.sin(0.9 * rt), 40 * np.cos(1.3 * rt), 30 * np.sin(0.5 * rt)],
    )
    camera_to_tracker = ev.transforms.from_rotvec([0.2, -1.0, 0.4], [500.0, -200.0, 1000.0])
    t = np.arange(0.5, 9.5, 1 / 30)  # the 30 Hz camera, 40 ms late
    at, _ = ev.resample_poses(rt, ref, t + 0.04)
    est = ev.transforms.compose(ev.transforms.invert(camera_to_tracker), at)
    est[:, :3, 3] += rng.normal(scale=0.2, size=(len(t), 3))
    valid = rng.uniform(size=len(t)) > 0.1
    est[~valid] = np.nan
    assert ev.tracking.success_rate(valid) == pytest.approx(valid.mean())
    assert ev.tracking.time_offset(t[valid], est[valid], rt, ref) == pytest.approx(0.04, abs=0.005)
    err = ev.tracking.compare_trajectories(t, est, rt, ref, points=ev.tracking.image_corners(40.0, 60.0), valid=valid)
    assert err.time_offset == pytest.approx(0.04, abs=0.005) and err.frames == valid.sum()
    assert np.all(err.norm_mean < 0.6) and np.all(np.abs(err.mean) < 0.1)
    assert np.allclose(err.registration[:3, :3], camera_to_tracker[:3, :3], atol=2e-3)
    assert np.allclose(err.registration[:3, 3], camera_to_tracker[:3, 3], atol=1.0)
    still = np.repeat(ref[:1], 50, axis=0)
    still[:, :3, 3] += rng.normal(scale=0.1, size=(50, 3))
    jitter = ev.tracking.consecutive_motion(still)
    assert 0.1 < jitter["displacement_mean"] < 0.3 and jitter["rotation_mean"] == pytest.approx(0, abs=1e-6)


def test_through_a_distorting_lens_the_edges_are_fitted_where_they_are_straight():
    from echovox.tracking.edges import refine_edges

    # strong barrel distortion, the rig near the image's corners where the sides curve most
    import cv2

    cam = Camera([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]], np.array([-0.3, 0.12, 0.0, 0.0, 0.0]), (1280, 720))
    grid = np.stack(np.meshgrid(np.arange(0, 1280, 7.0), np.arange(0, 720, 7.0)), axis=-1)
    assert np.abs(cam.distort_points(cam.undistort_points(grid)) - grid).max() < 1e-6
    rig = MarkerRig.dodecahedron(40.0, 25.0)
    tracker = ev.tracking.ArucoTracker(cam, rig)
    rng = np.random.default_rng(3)
    err = {"ideal": ([], []), "image": ([], [])}
    for i in range(6):
        rv = rng.normal(size=3)
        rv *= rng.uniform(0, np.pi) / np.linalg.norm(rv)
        truth = ev.transforms.from_rotvec(rv, [rng.choice([-1, 1]) * 150.0, rng.choice([-1, 1]) * 70.0, 300.0])
        img = ev.tracking.render_rig(cam, rig, truth, blur=1.0, noise=2.0, seed=i)
        r, _ = cv2.Rodrigues(truth[:3, :3])
        raw = ev.tracking.detect_markers(img, rig.dictionary, "none")
        for name, lens in (("ideal", cam), ("image", None)):
            found = {k: refine_edges(img, c, lens) for k, c in raw.items()}
            for k, c in found.items():
                proj = cv2.projectPoints(rig.markers[k], r, truth[:3, 3], cam.matrix, cam.distortion)[0].reshape(4, 2)
                err[name][0].append(np.linalg.norm(c - proj, axis=1).mean())
            p = tracker.pose(rig, found)
            assert p.tracked, p.status
            err[name][1].append(np.linalg.norm(p.rig_to_camera[:3, 3] - truth[:3, 3]))
        # the tracker fits in ideal pixels itself (beside the black cells, falling back where worse)
        from echovox.tracking.detect import EDGE_SAMPLES
        from echovox.tracking.edges import marker_bits

        mine = {
            k: refine_edges(img, c, cam, samples=EDGE_SAMPLES, bits=marker_bits(rig.aruco_dictionary, k))
            for k, c in raw.items()
        }
        assert np.allclose(
            tracker.track(img)[rig.name].rig_to_camera, tracker.pose(rig, mine, unrefined=raw).rig_to_camera
        )
    med = {k: [float(np.median(x)) for x in v] for k, v in err.items()}
    assert med["ideal"][0] <= 0.3 and med["ideal"][1] <= 0.25, med
    # lines fitted in the distorted image itself miss the curved sides
    assert med["ideal"][0] < med["image"][0] and med["ideal"][1] < med["image"][1], med


def test_camera_files_are_read_by_echovox_in_every_filestorage_format(tmp_path):
    """Camera files go through echovox's own FileStorage parser (OpenCV's double-freed on a
    damaged file): what OpenCV writes as YAML, JSON or XML reads back exactly."""
    cam = ev.tracking.Camera(
        [[612.5, 0, 330.25], [0, 611.0, 241.5], [0, 0, 1]], [0.11, -0.21, 0.001, -0.002, 0.05], (640, 480)
    )
    for suffix in (".yml", ".json", ".xml"):
        path = tmp_path / f"camera{suffix}"
        cam.write(path)
        back = ev.tracking.Camera.read(path)
        assert back.size == (640, 480) and np.array_equal(back.matrix, cam.matrix), suffix
        assert np.array_equal(np.ravel(back.distortion), np.ravel(cam.distortion)), suffix
    (tmp_path / "bad.yml").write_text(
        "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1, 2,\n"
    )
    with pytest.raises(FormatError, match="never closes"):
        ev.tracking.Camera.read(tmp_path / "bad.yml")
