"""Hand-eye calibration from the calibration target's corners as the camera saw them: the
maximum-likelihood solution, X, the target's pose and every station's marker pose adjusted
jointly to the corners' reprojection error over all stations, the marker poses held to what the
tracker measured by the tracker's noise. The camera's noise is its pixel noise (estimated from
the reprojection residuals unless given) and the tracker's its stated accuracy (estimated from
the adjustments unless given), by Helmert's variance components."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from .._checks import ArrayLike, as_chessboard, as_float_array
from ._poses import tracker_poses
from .hand_eye import HandEyeResult, hand_eye_from_poses, pair_residuals
from .hand_eye_ml import _exp, _inv, noise_covariance

if TYPE_CHECKING:
    from ..tracking.camera import Camera

__all__ = ["hand_eye_from_corners", "target_points"]

#: Gauss-Newton steps at most (each with the variance components' update)
MAX_ITERATIONS = 50


def target_points(board: tuple) -> np.ndarray:
    """(M, 3) a chessboard's inner corners in its own frame as :func:`chessboard_corners`
    numbers them (row by row; corner (row i, column j) at (j, i, 0) x square), from (inner
    corners per row, per column, square size)."""
    cols, rows, square = as_chessboard(board)
    j, i = np.meshgrid(np.arange(cols), np.arange(rows))
    return np.stack([j.ravel() * square, i.ravel() * square, np.zeros(cols * rows)], axis=1)


def _project(matrix: np.ndarray, pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, M, 2) ideal pixels of ``points`` (M, 3) under target-to-camera ``pose`` (N, 4, 4)."""
    cam = np.einsum("nij,mj->nmi", pose[:, :3, :3], points) + pose[:, None, :3, 3]
    uv = cam[..., :2] / cam[..., 2:3]
    return uv @ matrix[:2, :2].T + matrix[:2, 2]


def hand_eye_from_corners(
    marker_to_tracker: ArrayLike,
    corners: ArrayLike,
    target: ArrayLike | tuple,
    camera: "Camera",
    setup: str = "eye_in_hand",
    method: str = "park_martin",
    pixel_noise: float | None = None,
    tracker_noise: ArrayLike | None = None,
) -> HandEyeResult:
    """X from the target's corners seen at every station: ``marker_to_tracker`` (N, 4, 4) as
    for :func:`hand_eye_from_poses`, ``corners`` (N, M, 2) the image pixels of the target's M
    points at each station (NaN where a point was not seen; at least 4 a station), ``target``
    the points in the target's frame, (M, 3), or a chessboard (inner corners per row, per
    column, square size) numbered as :func:`chessboard_corners` does, ``camera`` the
    :class:`echovox.tracking.Camera` (its distortion taken out of the corners first). The start
    is :func:`hand_eye_from_poses` (``method`` and its refinement) on each station's solvePnP
    pose; then X, the target's pose and the marker poses are adjusted to the corners.
    ``pixel_noise`` (px) and ``tracker_noise`` ((rotation sd in deg, translation sd) or a (6, 6)
    covariance in the marker's frame) weight the two kinds of residual; each not given is
    estimated. The result's ``noise`` reports both and the reprojection RMS (px), its
    ``covariance`` is X's."""
    import cv2

    from ..tracking.camera import Camera

    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be an echovox.tracking.Camera, got {type(camera).__name__}")
    points = target_points(target) if isinstance(target, tuple) else as_float_array(target, "target", ndim=2)
    if points.shape[1:] != (3,) or len(points) < 4 or not np.isfinite(points).all():
        raise ValueError(
            f"target must be (M, 3) finite points (M >= 4) or a chessboard tuple, got shape {points.shape}"
        )
    px = as_float_array(corners, "corners", ndim=3, finite=False)
    if px.shape[1:] != (len(points), 2):
        raise ValueError(
            f"corners must have shape (N, {len(points)}, 2): each station's pixel of each target point, got {px.shape}"
        )
    seen = np.isfinite(px).all(axis=2)
    few = np.flatnonzero(seen.sum(axis=1) < 4)
    if len(few):
        raise ValueError(
            f"every station needs at least 4 of the target's points seen; stations {few[:10].tolist()} have fewer"
        )
    if pixel_noise is not None and not (np.isfinite(pixel_noise) and pixel_noise > 0):
        raise ValueError(f"pixel_noise must be a positive number of pixels, got {pixel_noise!r}")
    tracker = None if tracker_noise is None else noise_covariance(tracker_noise, "tracker_noise")
    ideal = np.where(seen[..., None], camera.undistort_points(np.nan_to_num(px)), np.nan)
    k = camera.matrix
    poses = []
    for i in range(len(px)):
        ok, rvec, tvec = cv2.solvePnP(points[seen[i]], ideal[i, seen[i]], k, None, flags=cv2.SOLVEPNP_ITERATIVE)
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
        poses.append(pose)
    start = hand_eye_from_poses(marker_to_tracker, np.stack(poses), method=method, setup=setup)
    g = tracker_poses(marker_to_tracker, "marker_to_tracker")
    n = len(g)
    eye_in_hand = setup == "eye_in_hand"
    obs = ideal[seen]  # (S, 2) in station order
    station = np.nonzero(seen)[0]
    which = np.nonzero(seen)[1]

    def predicted(dx, dy, dg):
        """(S, 2) predicted pixels for perturbations of X, Y (6) and each marker pose (N, 6)."""
        xx = start.transform @ _exp(dx)
        yy = start.target @ _exp(dy)
        gi = g @ _exp(dg)
        h = _inv(gi) if eye_in_hand else gi
        return _project(k, _inv(xx) @ h @ yy, points)[station, which]

    def jacobian(p):
        """(2S + 6N, 12 + 6N) derivatives of the unweighted residuals (central differences, all
        stations' marker perturbations at once: each touches its own pixels only)."""
        dx, dy, dg = p[:6], p[6:12], p[12:].reshape(n, 6)
        out = np.zeros((2 * len(obs) + 6 * n, 12 + 6 * n))
        eps = 1e-6
        for c_ in range(18):
            e = np.zeros(6)
            e[c_ % 6] = eps
            args_plus = [dx, dy, dg]
            args_minus = [dx, dy, dg]
            slot = c_ // 6
            args_plus[slot] = args_plus[slot] + e
            args_minus[slot] = args_minus[slot] - e
            d = ((predicted(*args_plus) - predicted(*args_minus)) / (2 * eps)).reshape(-1)
            if slot < 2:
                out[: 2 * len(obs), 6 * slot + c_ % 6] = d
            else:
                cols = 12 + 6 * np.repeat(station, 2) + c_ % 6
                out[np.arange(2 * len(obs)), cols] = d
        out[2 * len(obs) :, 12:] = np.eye(6 * n)
        return out

    sigma_px = pixel_noise
    if sigma_px is None:  # start from solvePnP's reprojection RMS
        sigma_px = max(
            float(np.sqrt(np.mean(np.sum((predicted(np.zeros(6), np.zeros(6), np.zeros((n, 6))) - obs) ** 2, axis=1)))),
            1e-6,
        )
    # the tracker's rotation and translation variances start from the pose refinement's: all of
    # its rotation and its translation (the estimate then only falls, in few steps)
    comps = None
    if tracker is None:
        est = start.noise or {}
        rot0 = sum(v for name, v in est.items() if "rotation" in name)
        trans0 = sum(v for name, v in est.items() if "translation" in name)
        comps = np.array([max(rot0, 1e-12), max(trans0, 1e-8)])

    def weights():
        cov = tracker if tracker is not None else np.diag([comps[0]] * 3 + [comps[1]] * 3)
        vals, vecs = np.linalg.eigh(cov)
        vals = np.maximum(vals, 1e-12 * max(vals.max(), 1e-300))  # a zero variance: a very large weight
        return np.full(2 * len(obs), 1.0 / sigma_px), vecs @ np.diag(vals**-0.5) @ vecs.T

    def residuals(p):
        return np.concatenate([(predicted(p[:6], p[6:12], p[12:].reshape(n, 6)) - obs).ravel(), p[12:]])

    p = np.zeros(12 + 6 * n)
    r = residuals(p)
    steady = 0
    for _ in range(MAX_ITERATIONS):
        pix_w, root = weights()
        j = jacobian(p)
        # whitened Jacobian and residuals: pixels by 1/sigma, each marker's prior by root
        jw = np.empty_like(j)
        jw[: 2 * len(obs)] = j[: 2 * len(obs)] * pix_w[:, None]
        jw[2 * len(obs) :] = np.einsum("ab,nbc->nac", root, j[2 * len(obs) :].reshape(n, 6, -1)).reshape(6 * n, -1)
        rw = np.concatenate([r[: 2 * len(obs)] * pix_w, (r[2 * len(obs) :].reshape(n, 6) @ root.T).ravel()])
        normal = jw.T @ jw
        normal_inv = np.linalg.inv(normal)
        step = -normal_inv @ (jw.T @ rw)
        p = p + step
        r = residuals(p)
        rw = np.concatenate([r[: 2 * len(obs)] * pix_w, (r[2 * len(obs) :].reshape(n, 6) @ root.T).ravel()])
        hat = ((jw @ normal_inv) * jw).sum(axis=1)  # each residual's share of the fit
        old = (sigma_px, None if comps is None else comps.copy())
        pix = slice(0, 2 * len(obs))
        if pixel_noise is None:  # Helmert: each group's variance from its residuals and redundancy
            sigma_px = max(
                sigma_px * float(np.sqrt(np.sum(rw[pix] ** 2) / max(2 * len(obs) - hat[pix].sum(), 1.0))), 1e-9
            )
        if comps is not None:
            prior = rw[2 * len(obs) :].reshape(n, 6)
            hp = hat[2 * len(obs) :].reshape(n, 6)
            for c_, cols in enumerate((slice(0, 3), slice(3, 6))):
                red = 3 * n - hp[:, cols].sum()
                if red > 1e-6 and np.sum(prior[:, cols] ** 2) > 0:
                    comps[c_] = max(comps[c_] * np.sum(prior[:, cols] ** 2) / red, 1e-12 * (1e-6 if c_ == 0 else 1.0))
        moved = abs(sigma_px / old[0] - 1) + (0.0 if comps is None else float(np.abs(comps / old[1] - 1).max()))
        small = bool(np.all(np.abs(step[:12]) <= 1e-3 * np.sqrt(np.diag(normal_inv)[:12])))
        steady = steady + 1 if (small and moved < 1e-2) else 0
        if steady >= 2:
            break
    x = start.transform @ _exp(p[:6])
    y = start.target @ _exp(p[6:12])
    cov = normal_inv[:6, :6]
    reprojection = float(np.sqrt(np.mean(np.sum(r[: 2 * len(obs)].reshape(-1, 2) ** 2, axis=1))))
    noise = {
        "pixel sd (px)": float(sigma_px),
        "pixel sd estimated": pixel_noise is None,
        "tracker covariance": (tracker if tracker is not None else np.diag([comps[0]] * 3 + [comps[1]] * 3)).tolist(),
        "tracker noise estimated": tracker is None,
        "reprojection rms (px)": reprojection,
    }
    rot_res, trans_res = pair_residuals(g, np.stack(poses), start.pairs, x, setup)
    return replace(
        start,
        transform=x,
        rotation_residuals=rot_res,
        translation_residuals=trans_res,
        covariance=0.5 * (cov + cov.T),
        target=y,
        noise=noise,
    )
