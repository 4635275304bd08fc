"""Probe spatial calibration: the ImageToProbe transform (with the pixel scales) of a tracked
ultrasound probe, from images of a phantom whose geometry fixes points in the tracker frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .. import _core
from .. import transforms as tf
from .._checks import ArrayLike, as_float_array, as_positive
from .._repr import summarised
from ._poses import tracker_poses
from ..verdict import FAILED, WEAK, Verdict, grade, judge

__all__ = ["ProbeCalibration", "crosswire", "single_point"]


@summarised
@dataclass(frozen=True)
class ProbeCalibration:
    """A probe calibration. ``image_to_probe`` is the 4x4 ImageToProbe with the pixel scales in
    its first two columns (pixel (u, v) to mm in the probe frame, as PLUS stores it); ``scales``
    (2,) the mm per pixel along u and v; ``target`` the fixed phantom point in the tracker frame
    where the method has one; ``residuals`` (N,) each frame's 3D distance (mm) between where the
    calibration puts its image point and where the phantom says it is; ``rms`` their root mean
    square and ``reprojection_3d_mean`` their mean over the inliers (PLUS reports the mean);
    ``inliers`` (N,) bool, the frames the fit used; ``verdict`` ok / weak / failed with its
    reasons (see :data:`WEAK_RMS_MM`)."""

    image_to_probe: np.ndarray
    scales: np.ndarray
    target: np.ndarray | None
    residuals: np.ndarray
    rms: float
    reprojection_3d_mean: float
    inliers: np.ndarray
    verdict: Verdict | None = None

    @property
    def fre(self) -> float:
        """The fiducial registration error: the RMS of the used residuals, mm (= ``rms``)."""
        return self.rms

    def to_plus_config(self) -> str:
        """The PLUS XML element for a device set's ``CoordinateDefinitions``, as fCal writes it
        (``echovox reconstruct`` and PLUS read it)."""
        matrix = " ".join(f"{v:.9g}" for v in self.image_to_probe.reshape(-1))
        return f'<Transform From="Image" To="Probe" Matrix="{matrix}" Error="{self.reprojection_3d_mean:.6g}" />'


#: the verdict's thresholds: the RMS 3D residual (mm) above which a probe calibration is weak,
#: and above which it failed; for point targets, the largest angle between two of the probe's
#: orientations (deg) below which the scales and the target are not determined (failed)
WEAK_RMS_MM, FAILED_RMS_MM = 2.0, 5.0
MIN_TILT_DEG = 10.0


def probe_verdict(rms: float, used: int, total: int, tilt_deg: float | None = None, minimum: int = 6) -> Verdict:
    """The verdict of a probe calibration from its RMS residual, the frames it used out of
    those given and (point targets) how far the probe's orientation varied."""
    checks = []
    if tilt_deg is not None and tilt_deg < MIN_TILT_DEG:
        checks.append(
            (
                FAILED,
                f"the probe's orientation varies {tilt_deg:.1f} deg over the frames; at least {MIN_TILT_DEG:g} deg "
                "in several directions is needed to separate the scales from the target",
            )
        )
    checks += grade(
        rms,
        FAILED_RMS_MM,
        WEAK_RMS_MM,
        f"the residuals are {rms:.2f} mm RMS (more than {FAILED_RMS_MM:g} mm)",
        f"the residuals are {rms:.2f} mm RMS (more than {WEAK_RMS_MM:g} mm)",
        high_is_bad=True,
    )
    if used < max(minimum, total // 2):
        checks.append((WEAK, f"only {used} of {total} frames were used"))
    advice = {
        FAILED: "record again with the target in view while the probe is tilted and turned in several directions, "
        "and check the points or the phantom definition",
        WEAK: "check the frames with the largest residuals (the report lists them)",
    }
    return judge(
        checks,
        advice,
        {"rms_mm": rms, "frames_used": used, "frames": total}
        | ({"tilt_deg": tilt_deg} if tilt_deg is not None else {}),
    )


def _pixels(points_px: ArrayLike, n: int) -> np.ndarray:
    uv = as_float_array(points_px, "points_px", ndim=2)
    if uv.shape != (n, 2):
        raise ValueError(f"points_px must hold one (u, v) pixel per pose, shape ({n}, 2), got {uv.shape}")
    return uv


def _point_target_start(uv: np.ndarray, m: np.ndarray) -> np.ndarray:
    """The closed form: with m1 = sx r1, m2 = sy r2 (ImageToProbe's scaled first columns), t its
    translation and p the target, R_i^T (p - t_i) = u_i m1 + v_i m2 + t is linear in
    (m1, m2, t, p); its least squares gives the start [rotvec, t, sx, sy, p]."""
    r, t = m[:, :3, :3], m[:, :3, 3]
    n = len(m)
    a = np.zeros((n, 3, 12))
    a[:, :, 0:3] = uv[:, 0, None, None] * np.eye(3)
    a[:, :, 3:6] = uv[:, 1, None, None] * np.eye(3)
    a[:, :, 6:9] = np.eye(3)
    a[:, :, 9:12] = -np.transpose(r, (0, 2, 1))
    b = -np.einsum("nji,nj->ni", r, t)
    a, b = a.reshape(3 * n, 12), b.reshape(-1)
    s = np.linalg.svd(a, compute_uv=False)
    if s[-1] <= 1e-10 * s[0]:
        raise ValueError(
            "the poses do not fix the calibration (rank deficient): image the target from poses that rotate "
            "the probe about at least two axes and place the point across the image"
        )
    x, *_ = np.linalg.lstsq(a, b, rcond=None)
    m1, m2, t_x, p = x[0:3], x[3:6], x[6:9], x[9:12]
    sx, sy = np.linalg.norm(m1), np.linalg.norm(m2)
    # the nearest rotation to [m1/sx, m2/sy, their cross product]
    r1, r2 = m1 / sx, m2 / sy
    u, _, vt = np.linalg.svd(np.column_stack([r1, r2, np.cross(r1, r2)]))
    rot = u @ np.diag([1, 1, np.linalg.det(u @ vt)]) @ vt
    return np.concatenate([Rotation.from_matrix(rot).as_rotvec(), t_x, [sx, sy], p])


def _image_to_probe(x: np.ndarray) -> np.ndarray:
    pose = tf.from_rotvec(x[0:3], x[3:6])
    pose[:3, 0] *= x[6]
    pose[:3, 1] *= x[7]
    return pose


def _point_residuals(x: np.ndarray, uv: np.ndarray, m: np.ndarray) -> np.ndarray:
    """(N, 3): each frame's image point in the tracker frame minus the target."""
    itp = _image_to_probe(x)
    local = itp[:3, 0] * uv[:, :1] + itp[:3, 1] * uv[:, 1:] + itp[:3, 3]
    return np.einsum("nij,nj->ni", m[:, :3, :3], local) + m[:, :3, 3] - x[8:11]


def crosswire(
    points_px: ArrayLike, probe_to_tracker: ArrayLike, outlier_threshold: float | None = None
) -> ProbeCalibration:
    """Calibration on a cross-wire phantom: ``points_px`` (N, 2) the crossing's pixel (u, v) in
    each image, ``probe_to_tracker`` (N, 4, 4) the probe's pose for it. The unknowns,
    ImageToProbe, the two pixel scales and the crossing in the tracker frame, start from the
    closed form (linear in the scaled axes, solved by SVD least squares) and are refined by
    Levenberg-Marquardt on the 3D distances (in the engine). With ``outlier_threshold`` (mm),
    frames farther than that are left out and the rest refitted (repeated until none is).
    ValueError when the poses cannot fix the calibration."""
    return _point_target(points_px, probe_to_tracker, outlier_threshold)


def single_point(
    points_px: ArrayLike, probe_to_tracker: ArrayLike, outlier_threshold: float | None = None
) -> ProbeCalibration:
    """Calibration on one fixed point target (a sphere or bead glued to a tank bottom) imaged
    from many poses: ``points_px`` (N, 2) the target's pixel in each image, ``probe_to_tracker``
    (N, 4, 4). Every image plane passes through the one target point, which makes the problem
    linear in ImageToProbe's scaled axes, its origin and the point; that closed form (SVD least
    squares) starts Levenberg-Marquardt on the 3D distances. The result's ``fre`` (the RMS of
    the frames' 3D distances to the target) is the fiducial registration error the procedure
    reports. The mathematics is the cross-wire's (:func:`crosswire`): one point, many views."""
    return _point_target(points_px, probe_to_tracker, outlier_threshold)


def _point_target(
    points_px: ArrayLike, probe_to_tracker: ArrayLike, outlier_threshold: float | None
) -> ProbeCalibration:
    if outlier_threshold is not None:
        outlier_threshold = as_positive(outlier_threshold, "outlier_threshold")
    m = tracker_poses(probe_to_tracker, "probe_to_tracker")
    uv = _pixels(points_px, len(m))
    if len(m) < 6:
        raise ValueError(f"a point-target calibration needs at least 6 poses (11 unknowns), got {len(m)}")
    inliers = np.ones(len(m), dtype=bool)
    x = _point_target_start(uv, m)
    while True:
        x = _core.point_target_refine(np.ascontiguousarray(uv[inliers]), np.ascontiguousarray(m[inliers]), x)
        residuals = np.linalg.norm(_point_residuals(x, uv, m), axis=1)
        if outlier_threshold is None:
            break
        keep = residuals <= outlier_threshold
        if np.array_equal(keep, inliers):
            break
        if keep.sum() < 6:
            raise ValueError(f"fewer than 6 frames lie within {outlier_threshold} mm of the calibration")
        inliers = keep
    itp = _image_to_probe(x)
    used = residuals[inliers]
    rms = float(np.sqrt(np.mean(used**2)))
    from .pivot import _largest_angle_deg

    verdict = probe_verdict(rms, int(inliers.sum()), len(m), _largest_angle_deg(m[inliers, :3, :3]))
    return ProbeCalibration(
        itp, np.abs(x[6:8]).copy(), x[8:11].copy(), residuals, rms, float(used.mean()), inliers, verdict=verdict
    )
