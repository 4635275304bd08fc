"""icp: weighted point-to-plane ICP against the VHF tibia model."""

import numpy as np
import pytest

import echovox as ev
from echovox import transforms as tf


@pytest.fixture(scope="module")
def tibia(shared_data):
    return ev.SurfaceModel.from_file(shared_data / "meshes" / "VHF_Left_Bone_Tibia_smooth.stl")


def surface_points(model, n, rng, where=None):
    f = model.faces
    centres = model.vertices[f].mean(axis=1)
    pick = np.flatnonzero(where(centres)) if where is not None else np.arange(len(f))
    return centres[rng.choice(pick, n, replace=False)]


def long_axis(model):
    c = model.vertices - model.vertices.mean(axis=0)
    return np.linalg.svd(c, full_matrices=False)[2][0]


def perturb(pose, rng, mm, deg, about):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    r = tf.from_rotvec(np.radians(deg) * axis)
    d = rng.normal(size=3)
    shift = np.eye(4)
    shift[:3, 3] = mm * d / np.linalg.norm(d)
    move = tf.compose(tf.from_rotvec(np.zeros(3), about), r, tf.from_rotvec(np.zeros(3), -about))
    return tf.compose(shift, move, pose)


def point_error(a, b, pts):
    return np.max(np.linalg.norm((pts @ a[:3, :3].T + a[:3, 3]) - (pts @ b[:3, :3].T + b[:3, 3]), axis=1))


def test_noise_free_points_recover_the_pose_to_a_micrometre_fraction(tibia):
    rng = np.random.default_rng(0)
    on_bone = surface_points(tibia, 25, rng)
    truth = tf.from_rotvec([0.3, -0.2, 0.5], [10.0, -20.0, 5.0])  # PointsToModel
    local = tf.invert(truth)
    pts = on_bone @ local[:3, :3].T + local[:3, 3]
    for _k in range(5):
        init = perturb(truth, rng, 2.0, 2.0, on_bone.mean(axis=0))
        res = ev.icp(tibia, pts, init, max_iterations=100, tolerance=1e-10, max_distance=20.0)
        assert res.stop == "converged", res
        assert point_error(res.transform, truth, pts) < 1e-6
        assert res.rms_surface < 1e-6 and res.inliers.all()
        assert np.allclose(res.transform[:3, :3] @ res.transform[:3, :3].T, np.eye(3), atol=1e-12)


def test_same_input_same_bits(tibia):
    rng = np.random.default_rng(1)
    pts = surface_points(tibia, 25, rng) + rng.normal(scale=0.3, size=(25, 3))
    init = tf.from_rotvec([0.01, 0.02, 0.0], [1.0, 0.5, -1.0])
    a = ev.icp(tibia, pts, init, kernel="huber", kernel_scale=0.5)
    b = ev.icp(tibia, pts, init, kernel="huber", kernel_scale=0.5)
    assert np.array_equal(a.transform, b.transform) and a.iterations == b.iterations


def test_shaft_points_are_weak_in_rotation_about_the_long_axis(tibia):
    rng = np.random.default_rng(2)
    axis = long_axis(tibia)
    centre = tibia.vertices.mean(axis=0)
    along = (tibia.vertices - centre) @ axis
    span = along.max() - along.min()

    def shaft(c):
        s = (c - centre) @ axis
        return np.abs(s) < 0.15 * span

    shaft_fit = ev.icp(tibia, surface_points(tibia, 25, rng, shaft), np.eye(4))
    assert abs(shaft_fit.weakest_rotation_axis @ axis) > 0.9
    # points on either end of the bone (condyles, malleolus) pin that rotation far better
    for end in (1, -1):
        end_fit = ev.icp(
            tibia, surface_points(tibia, 25, rng, lambda c: end * ((c - centre) @ axis) > 0.35 * span), np.eye(4)
        )
        assert shaft_fit.condition > 3 * end_fit.condition


def test_outliers_are_left_out_and_kernels_work(tibia):
    rng = np.random.default_rng(3)
    on_bone = surface_points(tibia, 30, rng)
    pts = on_bone.copy()
    normals = tibia.closest_points(pts).normal
    pts[:3] += 6.0 * normals[:3]  # three points 6 mm off the surface
    init = tf.from_rotvec([0.0, 0.0, 0.005], [0.5, 0.0, 0.0])
    res = ev.icp(tibia, pts, init, max_distance=4.0, tolerance=1e-9, max_iterations=60)
    assert not res.inliers[:3].any() and res.inliers[3:].all()
    assert point_error(res.transform, np.eye(4), on_bone[3:]) < 1e-5
    for kernel in ("huber", "tukey", "cauchy"):
        r = ev.icp(
            tibia, pts, init, max_distance=20.0, kernel=kernel, kernel_scale=0.5, tolerance=1e-9, max_iterations=100
        )
        assert point_error(r.transform, np.eye(4), on_bone[3:]) < (0.05 if kernel != "huber" else 0.5), kernel
    trimmed = ev.icp(tibia, pts, init, max_distance=20.0, trim_fraction=0.2, tolerance=1e-9, max_iterations=60)
    assert not trimmed.inliers[:3].any()
    vertex = ev.icp(tibia, on_bone, init, correspondence="vertex")
    assert vertex.stop in ("converged", "max_iterations") and point_error(vertex.transform, np.eye(4), on_bone) < 1.0


def test_stop_reasons_and_bad_frames(tibia):
    rng = np.random.default_rng(4)
    pts = surface_points(tibia, 10, rng)
    far = ev.icp(tibia, pts + 100.0, np.eye(4), max_distance=1.0)
    assert far.stop == "too_few_correspondences" and not far.inliers.any()
    with_nan = pts.copy()
    with_nan[0] = np.nan
    res = ev.icp(tibia, with_nan, np.eye(4))
    assert not res.inliers[0] and res.inliers[1:].all()


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        (dict(init=np.eye(3)), ValueError, "init"),
        (dict(init=np.diag([1.0, 1.0, -1.0, 1.0])), ValueError, "rigid"),
        (dict(kernel="l1"), ValueError, "kernel"),
        (dict(correspondence="nearest"), ValueError, "correspondence"),
        (dict(max_distance=0.0), ValueError, "max_distance"),
        (dict(trim_fraction=1.0), ValueError, "trim_fraction"),
        (dict(max_iterations=0), ValueError, "max_iterations"),
        (dict(weights=np.ones(3)), ValueError, "weights"),
        (dict(points=np.zeros((5, 2))), ValueError, "points"),
        (dict(model="tibia"), TypeError, "SurfaceModel"),
    ],
)
def test_bad_arguments_raise_clear_errors(tibia, kwargs, error, message):
    args = dict(model=tibia, points=np.zeros((10, 3)), init=np.eye(4))
    args.update(kwargs)
    with pytest.raises(error, match=message):
        ev.icp(**args)


def test_noisy_problems_converge_without_cycling(tibia):
    # the pairs change with the pose; without its step control ICP can cycle between them and
    # never meet the tolerance. Here a step that raises the cost beyond the facets' ripple is
    # halved, so it converges.
    rng = np.random.default_rng(6)
    for _ in range(20):
        on_bone = surface_points(tibia, 25, rng)
        normals = tibia.closest_points(on_bone).normal
        pts = on_bone + rng.normal(scale=0.3, size=(25, 1)) * normals
        init = perturb(np.eye(4), rng, 4.0, 4.0, pts.mean(axis=0))
        res = ev.icp(tibia, pts, init, tolerance=1e-9, max_iterations=100)
        assert res.stop == "converged", res.stop
        assert res.rms_surface < 0.5


def rotation_angle(a, b):
    return np.degrees(np.arccos(np.clip((np.trace(a[:3, :3] @ b[:3, :3].T) - 1) / 2, -1, 1)))


def brace_problems(model, trials, seed=11):
    """tests/test_icp.py's brace-like problems: (points, noisy model points, truth, start) a trial."""
    rng = np.random.default_rng(seed)
    axis, mid = long_axis(model), model.vertices.mean(axis=0)
    centres = model.vertices[model.faces].mean(axis=1)
    s = (centres - mid) @ axis
    distal = s > s.max() - 0.4 * (s.max() - s.min())
    radial = centres - mid - np.outer(s, axis)
    posterior = radial @ [0.0, 1.0, 0.0] > np.cos(np.radians(45)) * np.linalg.norm(radial, axis=1)
    where = np.flatnonzero(distal & ~posterior)
    for _ in range(trials):
        on_bone = centres[rng.choice(where, 25, replace=False)]
        noisy = on_bone + rng.normal(scale=0.3, size=(25, 1)) * model.closest_points(on_bone).normal
        truth = tf.from_rotvec(rng.normal(size=3) * 0.5, rng.normal(size=3) * 30)
        local = tf.invert(truth)
        pts = noisy @ local[:3, :3].T + local[:3, 3]
        yield pts, noisy, truth, perturb(truth, rng, rng.uniform(0, 5), rng.uniform(0, 5), noisy.mean(axis=0))


def test_walked_pairs_stop_where_exact_icp_stops(tibia):
    # issue 34's first design: closest points walked on the mesh between steps, paired exactly
    # where ICP stops. Run to its fixed point (1e-10 mm), walked ICP must end where exact ICP
    # does within 1e-9 mm whenever both converge, most often with the same bits
    apart, same = [], 0
    for pts, _, _, init in brace_problems(tibia, 60):
        mesh, walk = (
            ev.icp(tibia, pts, init, correspondence=c, tolerance=1e-10, max_iterations=200) for c in ("mesh", "walk")
        )
        if mesh.stop == walk.stop == "converged":
            apart.append(point_error(mesh.transform, walk.transform, pts))
            same += np.array_equal(mesh.transform, walk.transform)
        # the walked result is an exact one: its pairs at the end are exact ICP's there
        exact_there = ev.icp(tibia, pts, walk.transform, correspondence="mesh", max_iterations=1, tolerance=1e-10)
        assert exact_there.rms_surface == walk.rms_surface and np.array_equal(exact_there.inliers, walk.inliers)
    assert len(apart) >= 55 and max(apart) <= 1e-9, (len(apart), max(apart))
    assert same >= 0.9 * len(apart), (same, len(apart))


@pytest.mark.parametrize("correspondence", ["mesh", "walk"])
def test_brace_like_points_reach_the_optimum_from_five_mm_and_five_degrees(tibia, correspondence):
    # 25 points on the distal 40% of the tibia, not on its posterior quarter (where a brace
    # sits), 0.3 mm noise along the normal, starts up to 5 mm and 5 degrees off about the
    # points' centre: ICP must reach the optimum it reaches from the true pose (noisy
    # 25-point problems have nearby minima: the mesh's facets ripple the cost) in 99% of trials
    centres = tibia.vertices[tibia.faces].mean(axis=1)
    s = (centres - tibia.vertices.mean(axis=0)) @ long_axis(tibia)
    assert centres[s > s.max() - 0.4 * (s.max() - s.min()), 2].mean() < tibia.vertices[:, 2].mean()  # distal: -z
    trials, reached, errors, ref_errors = 300, 0, [], []
    for pts, noisy, truth, init in brace_problems(tibia, trials):
        ref = ev.icp(tibia, pts, truth)
        res = ev.icp(tibia, pts, init, correspondence=correspondence)
        centre = pts.mean(axis=0)[None]
        reached += (
            point_error(res.transform, ref.transform, centre) < 0.1
            and rotation_angle(res.transform, ref.transform) < 0.1
        )

        def err(m):
            return (np.linalg.norm(pts @ m[:3, :3].T + m[:3, 3] - noisy, axis=1).mean(), rotation_angle(m, truth))

        errors.append(err(res.transform))
        ref_errors.append(err(ref.transform))
    assert reached >= 0.99 * trials, reached
    median, ref_median = np.median(errors, axis=0), np.median(ref_errors, axis=0)
    assert np.all(median <= ref_median * 1.05), (median, ref_median)
    # the noise allows about 0.3 mm of mean point error and 0.7 degree on this part of the bone
    assert median[0] < 0.4 and median[1] < 0.8, median


@pytest.mark.parametrize("correspondence", ["mesh", "vertex", "walk"])
def test_rms_surface_is_the_true_distance_to_the_surface_at_the_final_pose(tibia, correspondence):
    rng = np.random.default_rng(21)
    on_bone = surface_points(tibia, 25, rng)
    pts = on_bone + rng.normal(scale=0.5, size=(25, 1)) * tibia.closest_points(on_bone).normal
    res = ev.icp(
        tibia, pts, perturb(np.eye(4), rng, 1.0, 1.0, pts.mean(axis=0)), correspondence=correspondence, tolerance=1e-4
    )
    moved = pts @ res.transform[:3, :3].T + res.transform[:3, 3]
    d = tibia.closest_points(moved).distance[res.inliers]
    assert res.rms_surface == pytest.approx(np.sqrt(np.mean(d**2)), rel=1e-9)
