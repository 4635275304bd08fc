"""Pivot calibration and sphere fitting against what scikit-surgery and LSQRRecipes publish on
their own recordings (../shared/data/calib), and on poses with a known answer."""

import numpy as np
import pytest

import echovox as ev
from echovox import transforms as tf
from echovox.calibration import fit_sphere, pivot


def pivoting_poses(tip, centre, n=60, noise=0.0, seed=0):
    """ToolToTracker poses of a tool whose ``tip`` rests at ``centre``, rotating up to 40 deg."""
    rng = np.random.default_rng(seed)
    rot = tf.from_rotvec(rng.uniform(-0.7, 0.7, (n, 3)))
    m = rot.copy()
    m[:, :3, 3] = centre - np.einsum("nij,j->ni", rot[:, :3, :3], tip) + rng.normal(0, noise, (n, 3))
    return m


def test_pivot_recovers_a_known_tip_both_ways_and_ransac_drops_outliers():
    tip, centre = np.array([3.0, -150.0, 12.0]), np.array([100.0, 20.0, -900.0])
    m = pivoting_poses(tip, centre)
    for method in ("algebraic", "sphere"):
        r = pivot(m, method=method)
        assert np.allclose(r.tip, tip, atol=1e-8) and np.allclose(r.pivot, centre, atol=1e-8) and r.rms < 1e-8
    noisy = pivoting_poses(tip, centre, n=200, noise=0.3, seed=1)
    noisy[::10, :3, 3] += 25.0  # one pose in ten slipped out of the divot
    plain, robust = pivot(noisy), pivot(noisy, ransac_threshold=2.0)
    assert not robust.inliers[::10].any() and robust.inliers.sum() >= 170
    assert np.linalg.norm(robust.tip - tip) < 0.3 < np.linalg.norm(plain.tip - tip)
    assert robust.residuals.shape == (200,) and robust.rms < 1.0
    # the same answer each run
    again = pivot(noisy, ransac_threshold=2.0)
    assert np.array_equal(again.tip, robust.tip) and np.array_equal(again.inliers, robust.inliers)


def test_pivot_refuses_too_little_rotation_and_bad_input():
    tip, centre = np.array([0.0, 0.0, 100.0]), np.zeros(3)
    about_z = np.stack([tf.from_rotvec([0, 0, a]) for a in np.linspace(0, 1, 20)])
    about_z[:, :3, 3] = centre - np.einsum("nij,j->ni", about_z[:, :3, :3], tip)
    with pytest.raises(ValueError, match="rank deficient.*rotate"):
        pivot(about_z)
    with pytest.raises(ValueError, match="shape"):
        pivot(np.zeros((5, 3, 4)))
    with pytest.raises(ValueError, match="method"):
        pivot(pivoting_poses(tip, centre), method="svd")
    skewed = pivoting_poses(tip, centre)
    skewed[3, :3, :3] *= 1.1
    with pytest.raises(ValueError, match=r"rigid.*\[3\]"):
        pivot(skewed)
    with pytest.raises(ValueError, match="ransac_threshold"):
        pivot(pivoting_poses(tip, centre), ransac_threshold=-1.0)


def test_pivot_matches_scikit_surgery_on_its_recording(shared_data):
    """scikit-surgery's 1151 tracked pointer poses: tip (-14.476, 395.143, -7.558), pivot
    (-805.285, -85.448, -2112.066), residual 1.838 (its RMS over the 3N components)."""
    folder = shared_data / "calib" / "pivot_sksurgerycore"
    m = np.stack([np.loadtxt(f) for f in sorted((folder / "PivotCalibration").glob("*.txt"))])
    r = ev.calibration.pivot(m)
    assert np.allclose(r.tip, [-14.476, 395.143, -7.558], atol=5e-4)
    assert np.allclose(r.pivot, [-805.285, -85.448, -2112.066], atol=5e-4)
    assert round(r.rms / np.sqrt(3), 3) == 1.838
    with pytest.raises(ValueError, match="rank deficient"):
        pivot(np.loadtxt(folder / "test_case_data.txt").reshape(-1, 4, 4))


def test_pivot_matches_lsqrrecipes_on_its_recording(shared_data):
    """LSQRRecipes' 481 poses (x y z, then a scalar-last quaternion): its least squares gives
    [tip; pivot] = [-17.7799, 1.1113, -156.865, 146.901, -62.9689, -1042.14]."""
    d = np.loadtxt(shared_data / "calib" / "lsqrrecipes" / "pivotCalibrationData.txt")
    q = d[:, 3:] / np.linalg.norm(d[:, 3:], axis=1, keepdims=True)
    r = pivot(tf.from_quaternion(q, d[:, :3]))
    assert np.allclose(
        np.concatenate([r.tip, r.pivot]), [-17.7799, 1.1113, -156.865, 146.901, -62.9689, -1042.14], atol=1e-3
    )


def test_fit_sphere_matches_scikit_surgery_on_its_segmented_spheres(shared_data):
    folder = shared_data / "calib" / "sphere_fitting_sksurgery"
    us = np.loadtxt(folder / "US_Sphere_2_points.csv", delimiter=",", skiprows=1)
    fixed = fit_sphere(us, radius=4.5)
    assert np.allclose(fixed.centre, [86.474, -97.243, -208.528], atol=5e-4) and fixed.radius == 4.5
    ct = np.loadtxt(folder / "CT_Level_1_points.csv", delimiter=",", skiprows=1)
    free = fit_sphere(ct)
    assert np.allclose(free.centre, [136.571, 151.973, -95.518], atol=5e-4) and round(free.radius, 3) == 8.119
    assert free.residuals.shape == (len(ct),) and np.isclose(free.rms, np.sqrt(np.mean(free.residuals**2)))


def test_fit_sphere_exact_and_refusals():
    rng = np.random.default_rng(2)
    u = rng.normal(size=(50, 3))
    pts = np.array([1.0, -2.0, 3.0]) + 7.5 * u / np.linalg.norm(u, axis=1, keepdims=True)
    f = fit_sphere(pts)
    assert np.allclose(f.centre, [1, -2, 3], atol=1e-9) and abs(f.radius - 7.5) < 1e-9 and f.rms < 1e-9
    with pytest.raises(ValueError, match="at least 4"):
        fit_sphere(pts[:3])
    with pytest.raises(ValueError, match="one plane"):
        fit_sphere(np.c_[rng.normal(size=(20, 2)), np.zeros(20)])
    with pytest.raises(ValueError, match="radius"):
        fit_sphere(pts, radius=-1.0)


def test_expected_tre_and_fre_match_scikit_surgerys_cases(shared_data):
    import json

    anchors = json.loads((shared_data / "calib" / "registration_sksurgerycore" / "anchors.json").read_text())
    fre = anchors["fre_from_fle"]
    assert np.isclose(
        ev.calibration.expected_fre(len(fre["fiducials"]), np.sqrt(fre["mean_fle_squared"])) ** 2,
        fre["expected_mean_fre_squared"],
    )
    cases = [c for c in anchors["tre_from_fle"] if "target" in c]
    assert len(cases) == 3
    for c in cases:
        tre = ev.calibration.expected_tre(c["fiducials"], np.sqrt(c["mean_fle_squared"]), c["target"])
        assert np.isclose(tre**2, c["expected_mean_tre_squared"]), c


def test_expected_tre_agrees_with_simulated_registrations():
    """Monte Carlo: register noisy copies of the fiducials (FLE 0.5 mm RMS) and measure the
    target errors; the formula's RMS should be within a few percent."""
    rng = np.random.default_rng(7)
    fid = np.array([[0, 0, 0], [60, 0, 5], [10, 70, -5], [40, 40, 30], [-20, 30, 10.0]])
    targets = np.array([[20, 25, 8], [150, 0, 0], [0, 0, 120.0]])
    sigma = 0.5 / np.sqrt(3)  # per axis, so the 3D RMS FLE is 0.5
    errors = []
    for _ in range(3000):
        reg = ev.rigid_register(fid, fid + rng.normal(0, sigma, fid.shape))
        moved = targets @ reg.transform[:3, :3].T + reg.transform[:3, 3]
        errors.append(np.linalg.norm(moved - targets, axis=1))
    measured = np.sqrt(np.mean(np.square(errors), axis=0))
    predicted = ev.calibration.expected_tre(fid, 0.5, targets)
    assert np.allclose(measured, predicted, rtol=0.06), (measured, predicted)
    with pytest.raises(ValueError, match="collinear"):
        ev.calibration.expected_tre([[0, 0, 0], [1, 0, 0], [2, 0, 0]], 0.5, [0, 1, 0])
    with pytest.raises(ValueError, match="fle_rms"):
        ev.calibration.expected_tre(fid, -1.0, targets)


def test_pivot_ransac_recovers_scikit_surgerys_solution_with_30_percent_outliers(shared_data):
    folder = shared_data / "calib" / "pivot_sksurgerycore" / "PivotCalibration"
    m = np.stack([np.loadtxt(f) for f in sorted(folder.glob("*.txt"))])
    clean = pivot(m)
    rng = np.random.default_rng(11)
    spoiled = m.copy()
    bad = rng.choice(len(m), size=int(0.3 * len(m)), replace=False)
    # the pointer lifted out of the divot: other orientations, moved by up to 100 mm
    spoiled[bad, :3, :3] = tf.from_rotvec(rng.uniform(-1.5, 1.5, (len(bad), 3)))[:, :3, :3]
    spoiled[bad, :3, 3] += rng.uniform(-100, 100, (len(bad), 3))
    robust = pivot(spoiled, ransac_threshold=8.0)
    assert np.linalg.norm(robust.tip - clean.tip) < 1.0 and np.linalg.norm(robust.pivot - clean.pivot) < 1.0
    assert robust.inliers[bad].mean() < 0.02 and np.delete(robust.inliers, bad).mean() > 0.97
    assert np.linalg.norm(pivot(spoiled).tip - clean.tip) > 5.0  # without RANSAC the outliers pull it away


def test_rigid_register_reproduces_scikit_surgerys_paired_point_cases(shared_data):
    import json

    anchors = json.loads((shared_data / "calib" / "registration_sksurgerycore" / "anchors.json").read_text())
    case = anchors["reflection_test"]
    r = ev.rigid_register(case["moving"], case["fixed"])  # fixed ~= R @ moving + t
    assert np.allclose(r.transform[:3, :3], case["expected_R"], atol=1e-9) and np.allclose(
        r.transform[:3, 3], case["expected_t"], atol=1e-9
    )
    assert r.fre < case["expected_FRE_max"]
    bard = anchors["BARD_reflection_test"]
    r = ev.rigid_register(bard["moving_ct"], bard["fixed_world"])
    assert np.allclose(r.transform[:3, :3], bard["expected_R"], rtol=1e-7, atol=1e-8)
    assert np.linalg.det(r.transform[:3, :3]) > 0


def crosswire_frames(n=40, noise=0.0, seed=0):
    """Frames of a probe imaging a fixed crossing: the true ImageToProbe (scales 0.15 / 0.12
    mm/px), the crossing in the tracker frame, and each frame's pixel and pose."""
    rng = np.random.default_rng(seed)
    itp = tf.from_rotvec([0.1, -0.2, 1.5], [40.0, -30.0, 7.0])
    itp[:3, 0] *= 0.15
    itp[:3, 1] *= 0.12
    target = np.array([150.0, -60.0, -1000.0])
    uv = rng.uniform([50, 50], [600, 450], (n, 2))
    in_probe = itp @ np.c_[uv, np.zeros(n), np.ones(n)].T  # (4, n)
    poses = []
    for k in range(n):
        rot = tf.from_rotvec(rng.uniform(-0.5, 0.5, 3))
        rot[:3, 3] = target - rot[:3, :3] @ in_probe[:3, k] + rng.normal(0, noise, 3)
        poses.append(rot)
    return itp, target, uv, np.stack(poses)


def test_crosswire_recovers_a_known_calibration_and_drops_outliers():
    itp, target, uv, poses = crosswire_frames()
    r = ev.calibration.crosswire(uv, poses)
    assert np.allclose(r.image_to_probe, itp, atol=1e-7) and np.allclose(r.scales, [0.15, 0.12], atol=1e-9)
    assert np.allclose(r.target, target, atol=1e-6) and r.rms < 1e-6 and r.inliers.all()
    itp, target, uv, poses = crosswire_frames(n=60, noise=0.3, seed=1)
    uv[::12] += 80.0  # mis-segmented crossings
    robust = ev.calibration.crosswire(uv, poses, outlier_threshold=3.0)
    assert not robust.inliers[::12].any() and robust.inliers.sum() >= 50
    assert np.allclose(robust.scales, [0.15, 0.12], atol=3e-3) and robust.rms < 1.0
    snippet = robust.to_plus_config()
    assert snippet.startswith('<Transform From="Image" To="Probe" Matrix="')
    import xml.etree.ElementTree as ET

    matrix = np.array(ET.fromstring(snippet).get("Matrix").split(), dtype=float).reshape(4, 4)
    assert np.allclose(matrix, robust.image_to_probe, rtol=1e-8, atol=1e-8)


def test_single_point_target_with_noisy_tracking_and_its_fre():
    """A bead on a tank bottom seen from 50 poses, 0.2 mm of tracking noise: the calibration
    within a few tenths of a millimetre over the image, its FRE at the noise level."""
    itp, target, uv, poses = crosswire_frames(n=50, noise=0.2, seed=4)
    r = ev.calibration.single_point(uv, poses)
    corners = np.array([[0, 0, 0, 1], [640, 0, 0, 1], [0, 480, 0, 1], [640, 480, 0, 1]], float)
    assert np.linalg.norm((corners @ (r.image_to_probe - itp).T)[:, :3], axis=1).max() < 1.0
    assert 0.1 < r.fre == r.rms < 0.35 and np.linalg.norm(r.target - target) < 0.5
    with pytest.raises(ValueError, match="outlier_threshold"):
        ev.calibration.single_point(uv, poses, outlier_threshold=-1)


def test_crosswire_refuses_poses_that_cannot_fix_it():
    itp, target, uv, poses = crosswire_frames()
    still = poses.copy()
    still[:, :3, :3] = poses[0, :3, :3]  # translations only: the scales and rotation are not fixed
    with pytest.raises(ValueError, match="rank deficient"):
        ev.calibration.crosswire(uv, still)
    with pytest.raises(ValueError, match=r"shape \(40, 2\)"):
        ev.calibration.crosswire(uv[:5], poses)
    with pytest.raises(ValueError, match="at least 6"):
        ev.calibration.crosswire(uv[:4], poses[:4])
    skewed = poses.copy()
    skewed[2, :3, :3] *= 1.2
    with pytest.raises(ValueError, match=r"rigid.*\[2\]"):
        ev.calibration.crosswire(uv, skewed)


def test_crosswire_matches_lsqrrecipes_on_its_54_frames(shared_data):
    """LSQRRecipes' cross-wire recording: pixel scales about 0.1478 / 0.1398 mm/px and a residual
    RMS near 0.98 mm (its poses are 3x4 rows, rotations kept to about single precision)."""
    folder = shared_data / "calib" / "lsqrrecipes"
    rows = np.loadtxt(folder / "crossWirePhantomTransformations.txt").reshape(-1, 3, 4)
    poses = np.concatenate([rows, np.tile([0, 0, 0, 1.0], (len(rows), 1, 1))], axis=1)
    r = ev.calibration.crosswire(np.loadtxt(folder / "crossWirePhantom2DPoints.txt"), poses)
    assert np.allclose(r.scales, [0.1478, 0.1398], atol=1e-4)
    assert abs(r.rms - 0.98) < 0.01 and r.reprojection_3d_mean < r.rms


def load_bench(name):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benches" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_hand_eye_recovers_opencvs_regression_case_exactly(shared_data):
    import json

    case = json.loads((shared_data / "calib" / "opencv_handeye" / "regression_24871.json").read_text())

    def pose(rot, t):
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = rot, t
        return m

    g = np.stack([pose(p["R_gripper2base"], p["t_gripper2base"]) for p in case["poses"]])
    c = np.stack([pose(p["R_target2cam"], p["t_target2cam"]) for p in case["poses"]])
    truth = np.array(case["expected_T_cam2gripper"])
    for method in ("park_martin", "tsai", "horaud", "andreff", "daniilidis"):
        for refine in (False, True):
            r = ev.calibration.hand_eye_from_poses(g, c, method=method, refine=refine)
            assert np.linalg.norm(r.transform - truth) < 1e-9, (method, refine)
            assert (
                r.rotation_residuals.max() < 1e-9 and r.translation_residuals.max() < 1e-9 and r.pairs.shape == (6, 2)
            )
            assert r.method == method and r.refined == refine
    # the six parameters give the transform back
    p = r.parameters
    assert np.allclose(
        tf.from_euler("ZYX", [p["yaw"], p["pitch"], p["roll"]], [p["tx"], p["ty"], p["tz"]], degrees=True),
        truth,
        atol=1e-9,
    )
    assert "yaw" in r.table() and "translation residual" in r.table()


def test_every_hand_eye_method_is_exact_without_noise_and_matches_opencv_with_it():
    """OpenCV's synthetic protocol: exact poses give X to 1e-9 by every method; with its noise
    Horaud, Andreff and Daniilidis equal OpenCV's own (the same algorithms), and every method is
    within OpenCV's pass limits."""
    cv2 = pytest.importorskip("cv2")
    bench = load_bench("hand_eye")
    rng = np.random.default_rng(11)
    for _ in range(5):
        x, g, c = bench.simulate(rng, noisy=False)
        for method in ("park_martin", "tsai", "horaud", "andreff", "daniilidis"):
            assert (
                np.abs(ev.calibration.hand_eye_from_poses(g, c, method=method, refine=False).transform - x).max() < 1e-9
            )
        x, g, c = bench.simulate(rng)
        for method in ("tsai", "park_martin", "horaud", "andreff", "daniilidis"):
            est = ev.calibration.hand_eye_from_poses(g, c, method=method, refine=False).transform
            rot, trans = bench.errors(x, est)
            assert rot < (2e-2 if method in ("tsai", "park_martin", "horaud") else 1e-2) and trans < 5e-2
            if method in ("horaud", "andreff", "daniilidis", "park_martin"):
                name = "PARK" if method == "park_martin" else method.upper()
                r, t = cv2.calibrateHandEye(
                    g[:, :3, :3], g[:, :3, 3], c[:, :3, :3], c[:, :3, 3], method=getattr(cv2, f"CALIB_HAND_EYE_{name}")
                )
                assert np.abs(est[:3, :3] - r).max() < 1e-9 and np.abs(est[:3, 3] - t.ravel()).max() < 1e-9, method


def test_hand_eye_is_at_least_as_accurate_as_the_best_of_opencvs_methods():
    """OpenCV's own synthetic protocol, 60 trials of 10 noisy poses, the same data for all."""
    pytest.importorskip("cv2")
    bench = load_bench("hand_eye")
    result = bench.compare(60)
    ours = result[bench.DEFAULT]
    theirs = {k: v for k, v in result.items() if k.startswith("OpenCV")}
    assert ours["rot"] <= min(v["rot"] for v in theirs.values())
    assert ours["trans"] <= min(v["trans"] for v in theirs.values())
    # the closed form alone is OpenCV's Park-Martin
    closed = result["echovox park_martin, closed form"]
    assert (
        abs(closed["rot"] - result["OpenCV PARK"]["rot"]) < 1e-6
        and abs(closed["trans"] - result["OpenCV PARK"]["trans"]) < 1e-6
    )


CLOSED_FORMS = tuple(f"echovox {m}, closed form" for m in ("park_martin", "tsai", "horaud", "andreff", "daniilidis"))


@pytest.mark.parametrize("protocol", [1, 2, 3, 4])
def test_hand_eye_default_is_never_behind_the_best_closed_form_wherever_the_noise_enters(protocol):
    """The millimetre rig of benches/hand_eye.py, 60 trials of 12 stations: noise at the camera,
    at the tracker, at both, and the camera's poses from solvePnP on noisy corners; the default
    (the maximum-likelihood refinement with the noise estimated from the residuals) at least as
    accurate as every closed form in rotation and in translation (medians), and its predicted
    error within 30% of the observed RMS error."""
    pytest.importorskip("cv2")
    bench = load_bench("hand_eye")
    name = list(bench.PROTOCOLS)[protocol]
    result = bench.compare(60, seed=protocol, protocol=name, names=CLOSED_FORMS + ("echovox maximum likelihood",))
    ours = result[bench.DEFAULT]
    closed = [result[k] for k in CLOSED_FORMS]
    assert ours["rot"] <= min(v["rot"] for v in closed), (name, ours, closed)
    assert ours["trans"] <= min(v["trans"] for v in closed), (name, ours, closed)
    for row in (v for v in result.values() if "predicted_rot" in v):
        assert 0.7 < row["predicted_rot"] / row["observed_rot"] < 1.3, row
        assert 0.7 < row["predicted_trans"] / row["observed_trans"] < 1.3, row


def test_hand_eye_refinement_with_the_noise_given_and_its_checks():
    bench = load_bench("hand_eye")
    rng = np.random.default_rng(21)
    x, g, c = bench.simulate_rig(rng, (0.1, 0.3), (0.05, 0.25))
    r = ev.calibration.hand_eye_from_poses(g, c, camera_noise=(0.1, 0.3), tracker_noise=(0.05, 0.25))
    assert (
        r.covariance.shape == (6, 6)
        and np.allclose(r.covariance, r.covariance.T)
        and np.linalg.eigvalsh(r.covariance).min() > 0
    )
    assert r.noise["camera"] is not None and r.target.shape == (4, 4) and "predicted error" in r.table()
    u = r.uncertainty
    assert 0.02 < u["rotation_deg"] < 0.5 and 0.1 < u["translation"] < 5.0
    # the target's fitted pose is the truth's: target2base = G X C for every station
    rot, trans = bench.errors(g[0] @ x @ c[0], r.target)
    assert np.degrees(rot) < 1.0 and trans < 10.0
    # a full covariance gives the same as the per-axis form
    full = np.diag([np.radians(0.1) ** 2] * 3 + [0.3**2] * 3)
    same = ev.calibration.hand_eye_from_poses(g, c, camera_noise=full, tracker_noise=(0.05, 0.25))
    assert np.allclose(same.transform, r.transform, atol=1e-9)
    # estimated noise is reported by component, and closed forms carry no covariance
    est = ev.calibration.hand_eye_from_poses(g, c)
    assert any("translation" in k for k in est.noise) and all(v >= 0 for v in est.noise.values())
    closed = ev.calibration.hand_eye_from_poses(g, c, refine=False)
    assert closed.covariance is None and closed.uncertainty is None and "predicted" not in closed.table()
    for bad, match in (
        ((0.1,), "rotation sd"),
        ((-0.1, 0.3), "rotation sd"),
        ((0.0, 0.0), "not both 0"),
        (np.ones((3, 3)), r"\(6, 6\)"),
        (-np.eye(6), "positive semi-definite"),
        ((np.nan, 1.0), "finite"),
    ):
        with pytest.raises(ValueError, match=match):
            ev.calibration.hand_eye_from_poses(g, c, camera_noise=bad)
    with pytest.raises(ValueError, match="tracker_noise"):
        ev.calibration.hand_eye_from_poses(g, c, tracker_noise=np.eye(6) * [1, 1, 1, 1, 1, -1])


def test_hand_eye_refinement_eye_to_hand_with_noise():
    """The camera fixed in the world and the target on the gripper, noise at both: the refined
    result beats the closed form's median errors over 20 trials."""
    bench = load_bench("hand_eye")
    rng = np.random.default_rng(8)
    rows = {"refined": [], "closed": []}
    for _ in range(20):
        cam_to_base = bench.random_pose(rng, (10, 50), (200, 600))
        target_to_gripper = bench.random_pose(rng, (10, 50), (20, 60))
        g = np.stack([bench.random_pose(rng, (5, 45), (50, 150)) for _ in range(12)])
        c = np.stack([tf.invert(cam_to_base) @ gi @ target_to_gripper for gi in g])
        g = np.stack([gi @ tf.from_rotvec(rng.normal(0, np.radians(0.05), 3), rng.normal(0, 0.25, 3)) for gi in g])
        c = np.stack([ci @ tf.from_rotvec(rng.normal(0, np.radians(0.1), 3), rng.normal(0, 0.3, 3)) for ci in c])
        for key, refine in (("refined", True), ("closed", False)):
            rows[key].append(
                bench.errors(
                    cam_to_base, ev.calibration.hand_eye_from_poses(g, c, setup="eye_to_hand", refine=refine).transform
                )
            )
    refined, closed = np.median(rows["refined"], axis=0), np.median(rows["closed"], axis=0)
    assert refined[0] < closed[0] and refined[1] < closed[1], (refined, closed)


def test_hand_eye_refuses_parallel_rotation_axes_and_bad_input():
    bench = load_bench("hand_eye")
    x, g, c = bench.simulate(np.random.default_rng(3), noisy=False)
    about_z = np.stack([tf.from_rotvec([0, 0, a], [a, 0.2 * a, 0]) for a in np.linspace(0.1, 1.0, 6)])
    world = tf.from_rotvec([0.3, 0.1, 0], [1, 2, 3])
    cams = np.stack([tf.invert(x) @ tf.invert(gi) @ world for gi in about_z])
    with pytest.raises(ValueError, match=r"parallel axes.*pairs 0 \(poses 0, 1\)"):
        ev.calibration.hand_eye_from_poses(about_z, cams)
    with pytest.raises(ValueError, match="pair up"):
        ev.calibration.hand_eye_from_poses(g, c[:-1])
    with pytest.raises(ValueError, match="at least 3"):
        ev.calibration.hand_eye_from_poses(g[:2], c[:2])
    with pytest.raises(ValueError, match="method"):
        ev.calibration.hand_eye_from_poses(g, c, method="shah")
    with pytest.raises(ValueError, match="setup"):
        ev.calibration.hand_eye_from_poses(g, c, setup="eye_on_hand")
    r = ev.calibration.hand_eye_from_poses(g, c)
    assert np.allclose(r.transform, x, atol=1e-9)


def test_hand_eye_eye_to_hand_gives_the_camera_in_the_world():
    bench = load_bench("hand_eye")
    rng = np.random.default_rng(5)
    cam_to_base = bench.random_pose(rng, (10, 50), (0.5, 1.5))
    target_to_gripper = bench.random_pose(rng, (10, 50), (0.05, 0.2))
    g = np.stack([bench.random_pose(rng, (5, 45), (0.5, 1.5)) for _ in range(8)])
    c = np.stack([tf.invert(cam_to_base) @ gi @ target_to_gripper for gi in g])
    r = ev.calibration.hand_eye_from_poses(g, c, setup="eye_to_hand")
    assert np.allclose(r.transform, cam_to_base, atol=1e-9)


def test_calibrate_pivot_command_on_scikit_surgerys_recording(shared_data, tmp_path, capsys):
    """`echovox calibrate pivot` on scikit-surgery's poses written as a PLUS sequence, two frames
    marked invalid: the same tip, and a report saying what was left out."""
    import json

    from echovox.cli import main

    folder = shared_data / "calib" / "pivot_sksurgerycore" / "PivotCalibration"
    m = np.stack([np.loadtxt(f) for f in sorted(folder.glob("*.txt"))])
    spoiled = np.concatenate([m, tf.from_rotvec(np.zeros((2, 3)), [[500.0, 0, 0], [0, 500.0, 0]])])
    valid = np.r_[np.ones(len(m), bool), False, False]
    seq = ev.io.TrackedSequence(
        np.zeros((len(spoiled), 0, 0), np.uint8),
        np.arange(len(spoiled)) / 20.0,
        {"StylusToTracker": spoiled},
        {"StylusToTracker": valid},
    )
    ev.io.write_sequence(tmp_path / "pivot.igs.mha", seq)
    (tmp_path / "out").mkdir()
    status = main(
        ["calibrate", "pivot", str(tmp_path / "pivot.igs.mha"), "--report", str(tmp_path / "out" / "pivot.json")]
    )
    out = capsys.readouterr().out
    assert status == 0 and "(-14.476, 395.143, -7.558) mm" in out and "2 invalid left out" in out
    report = json.loads((tmp_path / "out" / "pivot.json").read_text())
    assert np.allclose(report["result"]["tip_in_marker_mm"], [-14.476, 395.143, -7.558], atol=5e-4)
    assert (
        report["left_out"]["invalid_transform"] == [len(m), len(m) + 1]
        and report["inputs"]["transform"] == "StylusToTracker"
    )
    assert len(report["residuals_mm"]["per_frame"]) == len(m)


def test_hand_eye_from_corners_is_the_most_accurate_on_solvepnps_protocol():
    """The rig's camera poses from noisy chessboard corners: the adjustment of X, the target and
    the marker poses to the corners beats the pose refinement and every closed form (medians
    over 30 trials), its noise estimates near the truth (0.3 px), its predicted error within 30%."""
    pytest.importorskip("cv2")
    bench = load_bench("hand_eye")
    name = list(bench.PROTOCOLS)[4]
    result = bench.compare(30, seed=40, protocol=name, names=CLOSED_FORMS + ("echovox from the corners",))
    corners, default = result["echovox from the corners (maximum likelihood)"], result[bench.DEFAULT]
    for key in ("rot", "trans"):
        assert corners[key] <= default[key] and corners[key] <= min(result[k][key] for k in CLOSED_FORMS), (key, result)
        assert 0.7 < corners[f"predicted_{key}"] / corners[f"observed_{key}"] < 1.3, corners


def test_hand_eye_from_corners_exact_distorted_partial_and_its_checks():
    cv2 = pytest.importorskip("cv2")
    bench = load_bench("hand_eye")
    rng = np.random.default_rng(12)
    x, g, c, _ = bench.simulate_rig(rng, (0, 0), (0, 0), pixel_noise=0.0)
    cam = ev.tracking.Camera(bench.camera().matrix, np.array([-0.2, 0.05, 0.001, -0.001, 0.0]), (1280, 960))
    board = (9, 6, 25.0)
    pts = ev.calibration.target_points(board)
    assert pts.shape == (54, 3) and np.allclose(pts[10], [25.0, 25.0, 0.0])
    corners = np.stack(
        [
            cv2.projectPoints(pts, cv2.Rodrigues(ci[:3, :3])[0], ci[:3, 3], cam.matrix, cam.distortion)[0][:, 0]
            for ci in c
        ]
    )
    corners[0, :20] = np.nan  # a station that saw part of the board
    r = ev.calibration.hand_eye_from_corners(g, corners, board, cam)
    rot, trans = bench.errors(x, r.transform)
    assert rot < 1e-6 and trans < 1e-4 and r.noise["reprojection rms (px)"] < 1e-4, (rot, trans, r.noise)
    assert r.covariance.shape == (6, 6) and r.target.shape == (4, 4) and r.pairs.shape == (66, 2)
    given = ev.calibration.hand_eye_from_corners(g, corners, pts, cam, pixel_noise=0.3, tracker_noise=(0.05, 0.25))
    assert bench.errors(x, given.transform)[1] < 1e-4 and not given.noise["pixel sd estimated"]
    with pytest.raises(ValueError, match="at least 4"):
        bad = corners.copy()
        bad[2, 3:] = np.nan
        ev.calibration.hand_eye_from_corners(g, bad, board, cam)
    with pytest.raises(ValueError, match=r"shape \(N, 54, 2\)"):
        ev.calibration.hand_eye_from_corners(g, corners[:, :50], board, cam)
    with pytest.raises(TypeError, match="Camera"):
        ev.calibration.hand_eye_from_corners(g, corners, board, cam.matrix)
    with pytest.raises(ValueError, match="pixel_noise"):
        ev.calibration.hand_eye_from_corners(g, corners, board, cam, pixel_noise=-1.0)
    with pytest.raises(ValueError, match="pair up"):
        ev.calibration.hand_eye_from_corners(g[:-1], corners, board, cam)
