"""Tracker-to-camera co-calibration with a tracked chessboard, on stereo pairs rendered at known
poses (front on, turned to either side, turned half round in its plane), against what OpenCV's
own corners, sub-pixel refinement, triangulation and Horn's method reach on the same images."""

import cv2
import numpy as np
import pytest

from echovox import transforms as tf
from echovox.calibration import chessboard_corners, chessboard_extrinsics
from echovox.calibration.extrinsics import orient_corners
from echovox.registration import rigid_register
from echovox.tracking import Camera, StereoCamera, render_chessboard, triangulate

LEFT = Camera(
    np.array([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]]), np.array([0.05, -0.1, 0.001, -0.001, 0]), (1280, 720)
)
RIGHT = Camera(np.array([[905.0, 0, 630], [0, 903, 365], [0, 0, 1]]), np.array([0.04, -0.08, 0, 0.001, 0]), (1280, 720))
LEFT_TO_RIGHT = tf.from_euler("xyz", [0.5, -4, 0.2], [-60, 0.5, 1], degrees=True)
STEREO = StereoCamera(LEFT, RIGHT, LEFT_TO_RIGHT)
BOARD = (9, 6, 25.0)
TRACKER_TO_CAMERA = tf.from_euler("xyz", [170, 20, -30], [100, -50, 900], degrees=True)


def view(tilt, yaw, roll, distance=600.0):
    """BoardToCamera: the board's centre on the optical axis ``distance`` mm away, turned."""
    cx, cy = (BOARD[0] - 1) * BOARD[2] / 2, (BOARD[1] - 1) * BOARD[2] / 2
    return tf.from_euler("xyz", [tilt, yaw, roll], [-20, 10, distance], degrees=True) @ tf.from_rotvec(
        [0, 0, 0], [-cx, -cy, 0]
    )


VIEWS = {
    "front": view(10, 0, 3),
    "left side": view(15, 28, -5),
    "right side": view(12, -28, 4),
    "half round": view(8, 5, 180),
}


def stereo_pair(board_to_camera, seed):
    kw = dict(blur=0.9, noise=2.0, ambient=0.5)
    return (
        render_chessboard(LEFT, BOARD, board_to_camera, seed=seed, **kw),
        render_chessboard(RIGHT, BOARD, LEFT_TO_RIGHT @ board_to_camera, seed=seed + 100, **kw),
    )


def errors(estimate):
    d = tf.invert(TRACKER_TO_CAMERA) @ estimate
    return float(np.linalg.norm(d[:3, 3])), float(np.degrees(np.linalg.norm(tf.to_rotvec(d)[0])))


def opencv_reference(left_image, right_image, board_to_tracker):
    """The same calibration done by hand with OpenCV (corners numbered as OpenCV returns them,
    which for this board starts at its black corner) and Horn."""
    cols, rows, sq = BOARD
    pts = []
    for img in (left_image, right_image):
        ok, c = cv2.findChessboardCorners(
            img, (cols, rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        assert ok
        pts.append(
            cv2.cornerSubPix(
                img, c, (11, 11), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
            ).reshape(-1, 2)
        )
    xyz = triangulate(LEFT, RIGHT, LEFT_TO_RIGHT, pts[0], pts[1])
    jj, ii = np.meshgrid(np.arange(cols), np.arange(rows))
    local = np.column_stack([jj.ravel() * sq, ii.ravel() * sq, np.zeros(cols * rows), np.ones(cols * rows)])
    return rigid_register((local @ board_to_tracker.T)[:, :3], xyz).transform


@pytest.mark.parametrize("name", list(VIEWS))
def test_each_viewpoint_recovers_tracker_to_camera_as_closely_as_opencv_allows(name):
    board_to_camera = VIEWS[name]
    board_to_tracker = tf.invert(TRACKER_TO_CAMERA) @ board_to_camera
    li, ri = stereo_pair(board_to_camera, seed=len(name))
    r = chessboard_extrinsics(STEREO, li, ri, BOARD, board_to_tracker)
    mm, deg = errors(r.tracker_to_camera)
    ref_mm, ref_deg = errors(opencv_reference(li, ri, board_to_tracker))
    assert mm < 0.6 and deg < 0.15
    assert mm <= ref_mm * 1.0001 + 1e-9 and deg <= ref_deg * 1.0001 + 1e-9
    assert r.residuals.shape == (54,) and r.rms < 0.6 and r.rows_used == [list(range(6))]
    # the corners are numbered in the board's frame: the first lies where the board's origin projects
    first = LEFT.distort_points((LEFT.matrix @ board_to_camera[:3, 3] / board_to_camera[2, 3])[None, :2])[0]
    corners, _ = chessboard_corners(li, BOARD)
    assert np.linalg.norm(corners[0] - first) < 0.3


def test_viewpoints_combine_and_far_rows_drop():
    names = list(VIEWS)
    pairs = [stereo_pair(VIEWS[n], seed=k) for k, n in enumerate(names)]
    poses = np.stack([tf.invert(TRACKER_TO_CAMERA) @ VIEWS[n] for n in names])
    r = chessboard_extrinsics(STEREO, [p[0] for p in pairs], [p[1] for p in pairs], BOARD, poses)
    mm, deg = errors(r.tracker_to_camera)
    assert mm < 0.3 and deg < 0.08 and len(r.residuals) == 4 * 54 and np.array_equal(np.unique(r.views), np.arange(4))
    # the tilted board's far rows go first
    far = chessboard_extrinsics(STEREO, pairs[0][0], pairs[0][1], BOARD, poses[0], drop_rows=3)
    depth = (np.column_stack([np.zeros(6), np.arange(6) * 25.0, np.zeros(6), np.ones(6)]) @ VIEWS["front"].T)[:, 2]
    assert far.rows_used == [sorted(np.argsort(depth)[:3].tolist())] and len(far.residuals) == 27
    weighted = chessboard_extrinsics(STEREO, pairs[0][0], pairs[0][1], BOARD, poses[0], weights="depth")
    assert errors(weighted.tracker_to_camera)[0] < 0.6


def test_corner_numbering_follows_the_board_not_opencv():
    li, _ = stereo_pair(VIEWS["front"], seed=3)
    corners, _ = chessboard_corners(li, BOARD)
    # corners a detector numbered from the far end are turned back
    grid = corners.reshape(6, 9, 2)
    turned, was_turned = orient_corners(li, grid[::-1, ::-1])
    assert was_turned and np.array_equal(turned, corners)
    same, was = orient_corners(li, grid)
    assert not was and np.array_equal(same, corners)


def test_extrinsics_refuse_bad_input():
    li, ri = stereo_pair(VIEWS["front"], seed=1)
    pose = tf.invert(TRACKER_TO_CAMERA) @ VIEWS["front"]
    blank = np.full_like(li, 90)
    with pytest.raises(ValueError, match="not found in the right image"):
        chessboard_extrinsics(STEREO, li, blank, BOARD, pose)
    with pytest.raises(ValueError, match="looks the same turned half round"):
        chessboard_extrinsics(STEREO, li, ri, (9, 7, 25.0), pose)
    with pytest.raises(ValueError, match="drop_rows"):
        chessboard_extrinsics(STEREO, li, ri, BOARD, pose, drop_rows=5)
    with pytest.raises(ValueError, match="weights"):
        chessboard_extrinsics(STEREO, li, ri, BOARD, pose, weights="inverse")
    with pytest.raises(ValueError, match="pair up"):
        chessboard_extrinsics(STEREO, [li, li], [ri], BOARD, np.stack([pose, pose]))
    with pytest.raises(ValueError, match="one 4x4 pose per viewpoint"):
        chessboard_extrinsics(STEREO, [li, li], [ri, ri], BOARD, pose)
    with pytest.raises(TypeError, match="StereoCamera"):
        chessboard_extrinsics(LEFT, li, ri, BOARD, pose)
    with pytest.raises(ValueError, match="board must be"):
        chessboard_extrinsics(STEREO, li, ri, (9, 6), pose)
    with pytest.raises(ValueError, match="image must be"):
        chessboard_corners(np.zeros((4, 4, 4, 4)), BOARD)


def test_the_verdict_passes_a_good_board_and_fails_a_wrong_square_size():
    """Issue 28: a board given with the wrong square size cannot calibrate anything: failed,
    with the reason; the rendered board with its true size is ok."""
    name = next(iter(VIEWS))
    board_to_camera = VIEWS[name]
    board_to_tracker = tf.invert(TRACKER_TO_CAMERA) @ board_to_camera
    li, ri = stereo_pair(board_to_camera, seed=len(name))
    assert chessboard_extrinsics(STEREO, li, ri, BOARD, board_to_tracker).verdict.status == "ok"
    cols, rows, square = BOARD
    v = chessboard_extrinsics(STEREO, li, ri, (cols, rows, 2 * square), board_to_tracker).verdict
    assert v.failed and "of a square" in v.reasons[0] and "--board" in v.advice
