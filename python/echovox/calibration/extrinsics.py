"""Tracker-to-camera co-calibration with a tracked chessboard: the board's corners triangulated
by a calibrated stereo (or RGB-D) camera and the same corners in the tracker's frame from the
board's geometry and pose, registered by Horn's absolute orientation."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._checks import ArrayLike, as_chessboard
from .._repr import summarised
from ..registration.rigid import rigid_register
from ..tracking.stereo import StereoCamera, triangulate
from ._poses import tracker_poses
from ..verdict import FAILED, WEAK, Verdict, grade, judge

__all__ = ["ExtrinsicsResult", "chessboard_corners", "chessboard_extrinsics"]


@summarised
@dataclass(frozen=True)
class ExtrinsicsResult:
    """``tracker_to_camera`` (4x4, mm) maps the tracker's frame to the left camera's;
    ``residuals`` (M,) each corner's distance (mm) between its triangulated position and where
    the calibration puts the tracker-side corner, ``rms`` their root mean square;
    ``points_camera`` / ``points_tracker`` (M, 3) the corners used, in order (viewpoint by
    viewpoint, row by row); ``views`` (M,) the viewpoint each came from; ``rows_used`` per
    viewpoint the board rows kept (the farthest ``drop_rows`` left out); ``reversed`` per
    viewpoint whether OpenCV had numbered the corners from the board's other end; ``verdict`` ok
    / weak / failed with its reasons (the corners' RMS residual against the board's size)."""

    tracker_to_camera: np.ndarray
    residuals: np.ndarray
    rms: float
    points_camera: np.ndarray
    points_tracker: np.ndarray
    views: np.ndarray
    rows_used: list
    reversed: list
    verdict: Verdict | None = None


#: the verdict's thresholds: the corners' RMS residual as a fraction of a board square above
#: which the result is weak (the stereo calibration, the board's tracking or its geometry is
#: off), and above which it failed (the wrong board, square size or poses)
WEAK_RMS_SQUARES, FAILED_RMS_SQUARES = 0.1, 0.5


def extrinsics_verdict(rms: float, square: float, views: int) -> Verdict:
    """The verdict of a tracked-chessboard extrinsic calibration."""
    ratio = rms / square
    off = f"the corners lie {rms:.3g} mm RMS from where the calibration puts them, {ratio:.2f} of a square"
    checks = grade(
        ratio,
        FAILED_RMS_SQUARES,
        WEAK_RMS_SQUARES,
        f"{off} (more than {FAILED_RMS_SQUARES:g}): the board's size, its poses or the stereo calibration do not match",
        f"{off} (more than {WEAK_RMS_SQUARES:g})",
        high_is_bad=True,
    )
    advice = {
        FAILED: "check --board (columns x rows x square mm), the board's poses and the stereo calibration",
        WEAK: "add viewpoints, or leave out the farthest rows (--drop-rows)",
    }
    return judge(checks, advice, {"rms_mm": rms, "rms_squares": ratio, "views": views})


def _grey(image: ArrayLike, name: str) -> np.ndarray:
    import cv2

    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(np.ascontiguousarray(img[..., :3]).astype(np.uint8), cv2.COLOR_BGR2GRAY)
    if img.ndim != 2 or img.size == 0:
        raise ValueError(f"{name} must be a grey (H, W) or colour (H, W, 3) image, got shape {img.shape}")
    if img.dtype != np.uint8:
        if not np.issubdtype(img.dtype, np.number) or img.min() < 0 or img.max() > 255:
            raise ValueError(f"{name} must hold 8-bit grey levels, got {img.dtype} in [{img.min()}, {img.max()}]")
        img = img.astype(np.uint8)
    return img


def chessboard_corners(image: ArrayLike, board: tuple) -> tuple[np.ndarray, bool] | None:
    """The inner corners of ``board`` (inner corners per row, per column, square size) in one
    image, (rows x cols, 2) pixels numbered in the board's own frame (row by row from the
    first inner corner, whose outward square is black), and whether OpenCV had numbered them
    from the other end; None when the board is not found. OpenCV's detection, refined to
    sub-pixel positions (cornerSubPix, 11 x 11 window). ValueError for a board whose colours
    cannot tell its ends apart (an odd total of squares along both sides is needed)."""
    import cv2

    cols, rows, _ = as_chessboard(board)
    if (cols + rows) % 2 == 0:
        raise ValueError(
            f"a {cols} x {rows} inner-corner board looks the same turned half round (its corner squares share one "
            "colour); use one with an odd number of squares along one side and an even number along the other"
        )
    img = _grey(image, "image")
    found, corners = cv2.findChessboardCorners(
        img, (cols, rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    )
    if not found:
        return None
    corners = cv2.cornerSubPix(
        img, corners, (11, 11), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    )
    return orient_corners(img, corners.reshape(rows, cols, 2).astype(np.float64))


def orient_corners(image: np.ndarray, grid: np.ndarray) -> tuple[np.ndarray, bool]:
    """Corners (rows, cols, 2) as a detector numbered them, renumbered so that the first is the
    one whose outward diagonal square is black: (rows x cols, 2) and whether they were turned."""

    def outward(g):
        p = g[0, 0] + 0.5 * (g[0, 0] - g[1, 1])
        x, y = int(round(p[0])), int(round(p[1]))
        if not (0 <= x < image.shape[1] and 0 <= y < image.shape[0]):
            return None
        return float(image[max(0, y - 1) : y + 2, max(0, x - 1) : x + 2].mean())

    a, b = outward(grid), outward(grid[::-1, ::-1])
    if a is None and b is None:
        raise ValueError("the board's outer squares lie outside the image; its numbering cannot be fixed")
    flip = (a is None) or (b is not None and b < a)
    if flip:
        grid = grid[::-1, ::-1]
    return grid.reshape(-1, 2), bool(flip)


def _views(left_image, right_image, board_to_tracker) -> tuple[list, list, np.ndarray]:
    several = isinstance(left_image, (list, tuple))
    lefts = list(left_image) if several else [left_image]
    rights = list(right_image) if isinstance(right_image, (list, tuple)) else [right_image]
    if len(lefts) != len(rights):
        raise ValueError(f"left and right images must pair up, got {len(lefts)} and {len(rights)}")
    poses = tracker_poses(
        np.asarray(board_to_tracker, float).reshape(-1, 4, 4)
        if np.ndim(board_to_tracker) in (2, 3)
        else board_to_tracker,
        "board_to_tracker",
    )
    if len(poses) != len(lefts):
        raise ValueError(f"board_to_tracker must hold one 4x4 pose per viewpoint ({len(lefts)}), got {len(poses)}")
    return lefts, rights, poses


def chessboard_extrinsics(
    stereo: StereoCamera,
    left_image: ArrayLike | Sequence,
    right_image: ArrayLike | Sequence,
    board: tuple,
    board_to_tracker: ArrayLike,
    drop_rows: int = 0,
    weights: str = "uniform",
) -> ExtrinsicsResult:
    """TrackerToCamera (the stereo pair's left camera) from a tracked chessboard seen by both
    cameras: the inner corners found in both images (:func:`chessboard_corners`, numbered in
    the board's frame), triangulated with the pair's calibration; the same corners in the
    tracker's frame from the board's geometry (corner (row i, column j) at (j, i, 0) x square
    in the board frame, origin at the first inner corner) and ``board_to_tracker``; Horn's
    absolute orientation between the two. ``drop_rows`` leaves out that many rows of corners
    farthest from the camera (triangulation loses depth precision with distance); ``weights``
    "uniform", or "depth" to weight each corner by 1 / z^4 (the variance of a triangulated depth
    grows as z^4). Several viewpoints (lists of images and an (V, 4, 4) ``board_to_tracker``)
    are combined into one fit. ValueError when the board is not found in an image, naming it."""
    if not isinstance(stereo, StereoCamera):
        raise TypeError(f"stereo must be an echovox.tracking.StereoCamera, got {type(stereo).__name__}")
    cols, rows, square = as_chessboard(board)
    if isinstance(drop_rows, bool) or not isinstance(drop_rows, (int, np.integer)) or not 0 <= drop_rows <= rows - 2:
        raise ValueError(
            f"drop_rows must be a whole number from 0 to {rows - 2} (two rows must stay), got {drop_rows!r}"
        )
    if weights not in ("uniform", "depth"):
        raise ValueError(f"weights must be 'uniform' or 'depth', got {weights!r}")
    lefts, rights, poses = _views(left_image, right_image, board_to_tracker)
    jj, ii = np.meshgrid(np.arange(cols), np.arange(rows))
    local = np.column_stack([jj.ravel() * square, ii.ravel() * square, np.zeros(rows * cols), np.ones(rows * cols)])
    cam_pts, trk_pts, views, rows_used, flips = [], [], [], [], []
    for v, (li, ri, pose) in enumerate(zip(lefts, rights, poses)):
        found = []
        for side, img in (("left", li), ("right", ri)):
            got = chessboard_corners(img, board)
            if got is None:
                raise ValueError(
                    f"the {cols} x {rows} chessboard was not found in the {side} image"
                    + (f" of viewpoint {v}" if len(lefts) > 1 else "")
                )
            found.append(got)
        (cl, fl), (cr, _) = found
        xyz = triangulate(stereo.left, stereo.right, stereo.left_to_right, cl, cr)
        depth = xyz[:, 2].reshape(rows, cols).mean(axis=1)
        keep_rows = np.sort(np.argsort(depth, kind="stable")[: rows - drop_rows])
        keep = np.isin(ii.ravel(), keep_rows)
        cam_pts.append(xyz[keep])
        trk_pts.append((local[keep] @ pose.T)[:, :3])
        views.append(np.full(int(keep.sum()), v))
        rows_used.append(keep_rows.tolist())
        flips.append(fl)
    cam, trk = np.concatenate(cam_pts), np.concatenate(trk_pts)
    w = None if weights == "uniform" else cam[:, 2] ** -4.0
    reg = rigid_register(trk, cam, weights=w)
    res = np.linalg.norm((np.column_stack([trk, np.ones(len(trk))]) @ reg.transform.T)[:, :3] - cam, axis=1)
    rms = float(np.sqrt(np.mean(res**2)))
    return ExtrinsicsResult(
        reg.transform,
        res,
        rms,
        cam,
        trk,
        np.concatenate(views),
        rows_used,
        flips,
        verdict=extrinsics_verdict(rms, square, len(lefts)),
    )
