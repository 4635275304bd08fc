"""BoneTracker: frame-by-frame tracking of the VHF tibia with a speed gate and bad frames."""

import numpy as np
import pytest

import echovox as ev
from echovox import transforms as tf


@pytest.fixture(scope="module")
def tibia(shared_data):
    return ev.SurfaceModel.from_file(shared_data / "meshes" / "VHF_Left_Bone_Tibia_smooth.stl")


def brace_points(model, rng, n=25):
    """n surface points of the distal tibia (model frame) and their normals."""
    centres = model.vertices[model.faces].mean(axis=1)
    pick = np.flatnonzero(centres[:, 2] < np.percentile(centres[:, 2], 35))
    on = centres[rng.choice(pick, n, replace=False)]
    return on, model.closest_points(on).normal


def motion(frames, rate=100.0, speed=20.0):
    """PointsToModel poses of a bone swinging about the knee-ish end at up to about `speed` mm/s."""
    t = np.arange(frames) / rate
    amplitude = np.radians(5.0)
    angle = amplitude * np.sin(2 * np.pi * 0.5 * t)  # peak angular speed 2 pi 0.5 amplitude
    base = tf.from_rotvec([0.1, -0.2, 0.3], [5.0, -3.0, 2.0])
    poses = np.stack(
        [
            tf.compose(base, tf.from_rotvec([a, 0.3 * a, 0.0], [0.5 * speed * np.sin(np.pi * tt), 0.0, 0.0]))
            for a, tt in zip(angle, t)
        ]
    )
    return t, poses


def frames_for(on, normals, poses, rng, noise=0.3):
    """Each frame's points in the points' frame: the model points with noise along the normal,
    moved by the inverse pose."""
    out = []
    for m in poses:
        noisy = on + rng.normal(scale=noise, size=(len(on), 1)) * normals
        inv = tf.invert(m)
        out.append(noisy @ inv[:3, :3].T + inv[:3, 3])
    return np.stack(out)


def point_errors(a, b, pts):
    return np.linalg.norm(pts @ a[:3, :3].T + a[:3, 3] - (pts @ b[:3, :3].T + b[:3, 3]), axis=-1).mean()


def test_follows_a_swinging_bone_at_the_noise_level(tibia):
    rng = np.random.default_rng(0)
    on, normals = brace_points(tibia, rng)
    t, poses = motion(200)
    frames = frames_for(on, normals, poses, rng)
    tracker = ev.BoneTracker(tibia, poses[0], max_speed=200.0)
    states = [tracker.update(f, timestamp=tt) for f, tt in zip(frames, t)]
    assert all(s.status == "tracked" and not s.kept_previous for s in states)
    errors = [point_errors(s.transform, m, f) for s, m, f in zip(states, poses, frames)]
    assert np.median(errors) < 0.35 and max(errors) < 1.0, (np.median(errors), max(errors))
    assert np.median([s.iterations for s in states]) <= 10
    speeds = np.array([s.speed for s in states[1:]])
    assert speeds.max() < 200.0 and speeds.min() >= 0 and states[0].speed == 0
    assert np.array_equal(tracker.pose, states[-1].transform) and tracker.last_time == t[-1]


def test_walked_pairs_track_as_exact_ones_do(tibia):
    # the default correspondence "walk" against "mesh": the same errors and statuses, and each
    # walked pose one exact ICP stops at (its pairs there are exact ICP's: the same residual)
    rng = np.random.default_rng(3)
    on, normals = brace_points(tibia, rng)
    t, poses = motion(300, speed=40.0)
    frames = frames_for(on, normals, poses, rng)
    runs = {c: ev.BoneTracker(tibia, poses[0], correspondence=c).update_many(frames, t) for c in ("walk", "mesh")}
    errors = {
        c: np.array([point_errors(m, p, f) for m, p, f in zip(r.transform, poses, frames)]) for c, r in runs.items()
    }
    assert runs["walk"].statuses == runs["mesh"].statuses
    assert abs(np.median(errors["walk"]) - np.median(errors["mesh"])) < 0.01
    assert np.abs(errors["walk"] - errors["mesh"]).max() < 0.05
    walk = runs["walk"]
    for k in range(0, 300, 30):
        exact = ev.icp(tibia, frames[k], walk.transform[k], max_iterations=1, tolerance=0.01)
        assert exact.rms_plane == pytest.approx(walk.rms[k], rel=1e-12), k


def test_update_many_equals_update_and_is_deterministic(tibia):
    rng = np.random.default_rng(1)
    on, normals = brace_points(tibia, rng)
    t, poses = motion(40)
    frames = frames_for(on, normals, poses, rng)
    frames[7, :20] = np.nan  # a bad frame in the series
    weights = rng.uniform(0.5, 1.0, size=frames.shape[:2])
    one = ev.BoneTracker(tibia, poses[0])
    singles = [one.update(f, w, tt) for f, w, tt in zip(frames, weights, t)]
    many = ev.BoneTracker(tibia, poses[0]).update_many(frames, t, weights)
    again = ev.BoneTracker(tibia, poses[0]).update_many(frames, t, weights)
    assert len(many) == 40
    assert np.array_equal(many.transform, np.stack([s.transform for s in singles]))
    assert many.statuses == [s.status for s in singles]
    assert np.array_equal(many.rms, [s.rms for s in singles], equal_nan=True)
    assert np.array_equal(many.iterations, [s.iterations for s in singles])
    assert np.array_equal(many.kept_previous, [s.kept_previous for s in singles])
    assert many.statuses[7] == "too_few_points"
    for name in ("transform", "status", "rms", "speed", "iterations", "inliers", "converged"):
        assert np.array_equal(getattr(many, name), getattr(again, name), equal_nan=True), name


def test_the_speed_gate_rejects_an_implausible_jump_and_recovers(tibia):
    rng = np.random.default_rng(2)
    on, normals = brace_points(tibia, rng)
    t, poses = motion(30, speed=10.0)
    frames = frames_for(on, normals, poses, rng)
    # frame 10: the points as if the bone had jumped 8 mm along its surface in 10 ms
    jump = tf.compose(tf.invert(poses[10]), tf.from_rotvec([0.0, 0.0, 0.0], [8.0, 0.0, 0.0]), poses[10])
    frames[10] = frames[10] @ jump[:3, :3].T + jump[:3, 3]
    tracker = ev.BoneTracker(tibia, poses[0], max_speed=100.0)
    states = [tracker.update(f, timestamp=tt) for f, tt in zip(frames, t)]
    bad = states[10]
    assert bad.status in ("speed_limited", "implausible"), bad.status
    assert bad.speed > 100.0
    # the pose given moves the points no faster than the gate allows
    moved = np.linalg.norm(
        frames[10] @ bad.transform[:3, :3].T
        + bad.transform[:3, 3]
        - (frames[10] @ states[9].transform[:3, :3].T + states[9].transform[:3, 3]),
        axis=1,
    ).max()
    assert moved <= 100.0 * (t[10] - t[9]) + 1e-9
    if bad.status == "implausible":
        assert bad.kept_previous and np.array_equal(bad.transform, states[9].transform)
    # the next frames are tracked again, at the noise level
    assert all(s.status == "tracked" for s in states[11:])
    assert point_errors(states[-1].transform, poses[-1], frames[-1]) < 0.6


def test_bad_frames_keep_the_last_pose_and_say_why(tibia):
    rng = np.random.default_rng(3)
    on, normals = brace_points(tibia, rng)
    t, poses = motion(3)
    frames = frames_for(on, normals, poses, rng)
    tracker = ev.BoneTracker(tibia, poses[0])
    good = tracker.update(frames[0], timestamp=0.0)
    assert good.status == "tracked"
    cases = {
        "too_few_points": (np.full((25, 3), np.nan), None, 0.01),
        "bad_timestamp": (frames[1], None, 0.0),  # not after the last accepted frame
        "too_few_correspondences": (frames[1] + 500.0, None, 0.02),
        "degenerate": (np.repeat(frames[1][:1], 25, axis=0), None, 0.03),  # one point 25 times
    }
    for status, (pts, w, ts) in cases.items():
        s = tracker.update(pts, w, ts)
        assert s.status == status, (status, s.status)
        assert s.kept_previous and np.array_equal(s.transform, good.transform)
    nan_ts = tracker.update(frames[1], timestamp=float("nan"))
    assert nan_ts.status == "bad_timestamp"
    zero_weights = tracker.update(frames[1], np.zeros(25), 0.04)
    assert zero_weights.status == "too_few_points"
    assert tracker.last_time == 0.0  # only accepted frames move the clock
    assert tracker.update(frames[1], timestamp=0.05).status == "tracked"
    tracker.reset(poses[0])
    assert tracker.last_time is None and np.array_equal(tracker.pose, poses[0])


def test_anatomical_frame_gives_the_origin_trajectory(tibia):
    rng = np.random.default_rng(4)
    on, normals = brace_points(tibia, rng)
    t, poses = motion(10)
    frames = frames_for(on, normals, poses, rng, noise=0.0)
    v = tibia.vertices
    origin, knee = v[np.argmin(v[:, 2])], v[np.argmax(v[:, 2])]
    frame = ev.anatomical_frame(origin, knee, origin + [10.0, 0.0, 0.0])
    assert np.allclose(frame[:3, :3] @ frame[:3, :3].T, np.eye(3)) and np.isclose(np.linalg.det(frame[:3, :3]), 1)
    assert np.allclose(frame[:3, 2], (knee - origin) / np.linalg.norm(knee - origin))
    states = ev.BoneTracker(tibia, poses[0], anatomy=frame, tolerance=1e-9).update_many(frames, t)
    expected = np.stack([tf.invert(m) @ np.append(origin, 1.0) for m in poses])[:, :3]
    assert np.allclose(states.origins, expected, atol=1e-4)
    single = ev.BoneTracker(tibia, poses[0], anatomy=frame, tolerance=1e-9).update(frames[0], timestamp=0.0)
    assert np.allclose(single.anatomy_to_points[:3, 3], expected[0], atol=1e-4)
    with pytest.raises(ValueError, match="must not lie on the axis"):
        ev.anatomical_frame(origin, knee, origin + 2 * (knee - origin))


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        (dict(max_speed=0.0), ValueError, "max_speed"),
        (dict(min_points=3), ValueError, "min_points"),
        (dict(jitter=-1.0), ValueError, "jitter"),
        (dict(kernel="bogus"), ValueError, "kernel"),
        (dict(correspondence="bogus"), ValueError, "correspondence"),
        (dict(max_distance=-1.0), ValueError, "max_distance"),
        (dict(init=np.diag([2.0, 1, 1, 1])), ValueError, "rigid"),
        (dict(model="tibia"), TypeError, "SurfaceModel"),
    ],
)
def test_bad_arguments_raise_clear_errors(tibia, kwargs, error, message):
    args = dict(model=tibia, init=np.eye(4)) | kwargs
    with pytest.raises(error, match=message):
        ev.BoneTracker(**args)


def test_bad_update_arguments_raise(tibia):
    tracker = ev.BoneTracker(tibia, np.eye(4))
    with pytest.raises(ValueError, match="shape"):
        tracker.update(np.zeros((5, 2)), timestamp=0.0)
    with pytest.raises(ValueError, match="weights"):
        tracker.update(np.zeros((5, 3)), np.ones(4), 0.0)
    with pytest.raises(ValueError, match="timestamps"):
        tracker.update_many(np.zeros((3, 5, 3)), [0.0, 1.0])
    with pytest.raises(ValueError, match="weights"):
        tracker.update_many(np.zeros((3, 5, 3)), [0.0, 1.0, 2.0], -np.ones((3, 5)))
