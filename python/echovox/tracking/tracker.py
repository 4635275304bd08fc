"""Rig poses from one camera: ArUco detection, then PnP over all the rig's matched corners
(RANSAC for an initial pose, Levenberg-Marquardt on the inliers)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .camera import Camera
from .detect import REFINEMENTS, detected, detector_parameters, gray_image, refine_corners
from .rig import MarkerRig
from .._repr import summarised
from .._checks import ArrayLike

__all__ = ["ArucoTracker", "PoseEstimate", "TRACK_STATUSES", "AUGMENTS", "augment_points", "probe_to_camera"]

#: a rig's status in a frame
TRACK_STATUSES = ("tracked", "not_seen", "too_few_points", "pnp_failed", "too_few_inliers")
#: extra correspondences per marker
AUGMENTS = (None, "midpoints", "centers")


@summarised
@dataclass(frozen=True)
class PoseEstimate:
    """A rig's pose in one frame. ``rig_to_camera`` (4x4, mm; NaN unless tracked), ``markers``
    the ids seen, ``points`` the correspondences used (corners, plus augmented points),
    ``inliers`` how many RANSAC kept, ``rms`` the reprojection RMS of the inliers (px),
    ``status`` one of :data:`TRACK_STATUSES`, ``timestamp`` as given. ``marker_rms`` {id: px}
    each marker's own reprojection RMS under the pose (so a bad fit shows where it is);
    ``fallbacks`` the markers whose refined corners fitted the pose worse than the detector's
    unrefined ones and were replaced by them before the final fit ("edges" refinement)."""

    rig_to_camera: np.ndarray
    markers: list[int]
    points: int
    inliers: int
    rms: float
    status: str
    timestamp: float | None = None
    marker_rms: dict = field(default_factory=dict)
    fallbacks: tuple = ()

    @property
    def tracked(self) -> bool:
        """Whether a pose was found in this frame."""
        return self.status == "tracked"


def _diagonal_centre(c: np.ndarray) -> np.ndarray:
    """Where the diagonals of the image quadrilateral c (4, 2) cross: the image of a square's
    centre, exactly (a projective map keeps lines and their intersections)."""
    p, r = c[0], c[2] - c[0]
    q, s = c[1], c[3] - c[1]
    den = r[0] * s[1] - r[1] * s[0]
    if abs(den) < 1e-12:
        return c.mean(axis=0)
    t = ((q - p)[0] * s[1] - (q - p)[1] * s[0]) / den
    return p + t * r


def augment_points(obj: np.ndarray, img: np.ndarray, how: str) -> tuple[np.ndarray, np.ndarray]:
    """Adds correspondences to a marker's four corners (obj (4, 3), img (4, 2)):

    - "midpoints" (the published method): the midpoints of the four sides, in the rig and in
      the image. Image-space midpoints are biased under perspective: the image of a side's
      midpoint is not the midpoint of the side's image unless the side is parallel to the image
      plane (so these points pull the pose slightly);
    - "centers": the marker's centre, and in the image where the diagonals cross, which is the
      exact image of the centre under any perspective.
    """
    if how is None:
        return obj, img
    if how == "midpoints":
        return (
            np.vstack([obj, (obj + np.roll(obj, -1, axis=0)) / 2]),
            np.vstack([img, (img + np.roll(img, -1, axis=0)) / 2]),
        )
    if how == "centers":
        return np.vstack([obj, obj.mean(axis=0)]), np.vstack([img, _diagonal_centre(img)])
    raise ValueError(f"augment must be one of {AUGMENTS}, got {how!r}")


@summarised
@dataclass
class ArucoTracker:
    """Tracks ``rigs`` (MarkerRig or a list of them) in images from ``camera``.

    Per frame and dictionary, markers are detected once (corner refinement ``refine``: by
    default "edges", echovox's own, the most accurate that stays fast: see benches/RESULTS.md);
    for each rig with at
    least ``min_markers`` markers seen and ``min_points`` correspondences, the pose comes from
    RANSAC PnP (reprojection threshold ``ransac_px``) over all its matched corners, then
    Levenberg-Marquardt on the inliers; a single marker uses the square-marker solution (IPPE)
    instead of RANSAC. ``augment`` adds correspondences per marker (see :func:`augment_points`).
    A frame without the rig is a status, never an exception."""

    camera: Camera
    rigs: list[MarkerRig] | MarkerRig
    refine: str = "edges"
    min_markers: int = 1
    min_points: int = 4
    ransac_px: float = 8.0
    augment: str | None = None
    _detectors: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        import cv2

        if not isinstance(self.camera, Camera):
            raise TypeError(f"camera must be an echovox.tracking.Camera, got {type(self.camera).__name__}")
        self.rigs = [self.rigs] if isinstance(self.rigs, MarkerRig) else list(self.rigs)
        if not self.rigs or not all(isinstance(r, MarkerRig) for r in self.rigs):
            raise TypeError("rigs must be one or more echovox.tracking.MarkerRig")
        names = [r.name for r in self.rigs]
        if len(set(names)) != len(names):
            raise ValueError(f"rig names must be distinct, got {names}")
        if self.refine not in REFINEMENTS:
            raise ValueError(f"refine must be one of {REFINEMENTS}, got {self.refine!r}")
        if self.augment not in AUGMENTS:
            raise ValueError(f"augment must be one of {AUGMENTS}, got {self.augment!r}")
        if self.min_markers < 1 or self.min_points < 4:
            raise ValueError("min_markers must be >= 1 and min_points >= 4 (PnP needs four points)")
        params = detector_parameters(self.refine)
        for r in self.rigs:
            key = id(r.aruco_dictionary)
            if key not in self._detectors:
                self._detectors[key] = (cv2.aruco.ArucoDetector(r.aruco_dictionary, params), [])
            self._detectors[key][1].append(r)

    def detect(self, image: ArrayLike) -> dict[int, dict[int, np.ndarray]]:
        """The markers seen, per dictionary of the rigs: {id(dictionary): {marker id: (4, 2)}}."""
        return {key: refined for key, (_, refined) in self._detect_both(image).items()}

    def _detect_both(self, image: ArrayLike) -> dict[int, tuple[dict, dict]]:
        """Per dictionary, the detector's corners and the refined ones (the same dict unless the
        refinement is "edges", which refines the detector's unrefined corners)."""
        gray = gray_image(self.camera.check_image(image))
        out = {}
        for key, (det, rigs) in self._detectors.items():
            raw = detected(det, gray)
            out[key] = (raw, refine_corners(gray, raw, self.refine, self.camera, rigs[0].aruco_dictionary))
        return out

    def track(self, image: ArrayLike, timestamp: float | None = None) -> dict[str, PoseEstimate]:
        """The pose of every rig in ``image``: {rig name: PoseEstimate}."""
        seen = self._detect_both(image)
        return {
            r.name: self.pose(
                r,
                seen[id(r.aruco_dictionary)][1],
                timestamp,
                unrefined=seen[id(r.aruco_dictionary)][0] if self.refine == "edges" else None,
            )
            for key, (_, rigs) in self._detectors.items()
            for r in rigs
        }

    def pose(
        self,
        rig: MarkerRig,
        found: dict[int, np.ndarray],
        timestamp: float | None = None,
        unrefined: dict[int, np.ndarray] | None = None,
    ) -> PoseEstimate:
        """The pose of ``rig`` from detected markers {id: (4, 2) corners}. With ``unrefined``
        (the same markers' corners before refinement), a marker whose refined corners fit the
        pose worse than its unrefined ones falls back to them and the pose is fitted again;
        the estimate lists those markers in ``fallbacks``."""
        estimate, projected = self._fit(rig, found, timestamp)
        if unrefined is None or not estimate.tracked:
            return estimate
        worse = [i for i, p in projected.items() if i in unrefined and _rms(p, unrefined[i]) < estimate.marker_rms[i]]
        if not worse:
            return estimate
        mixed = {i: (unrefined[i] if i in worse else c) for i, c in found.items()}
        again, _ = self._fit(rig, mixed, timestamp)
        return replace(again, fallbacks=tuple(worse)) if again.tracked else estimate

    def _fit(self, rig: MarkerRig, found: dict[int, np.ndarray], timestamp: float | None) -> tuple[PoseEstimate, dict]:
        """The estimate, and the seen markers' corners projected by its pose ({id: (4, 2)}; empty
        unless tracked)."""
        estimate = self._solve(rig, found, timestamp)
        if not estimate.tracked:
            return estimate, {}
        import cv2

        ids = estimate.markers
        rvec = cv2.Rodrigues(estimate.rig_to_camera[:3, :3])[0]
        corners = np.concatenate([rig.markers[i] for i in ids]).astype(np.float64)
        proj = cv2.projectPoints(
            corners, rvec, estimate.rig_to_camera[:3, 3], self.camera.matrix, self.camera.distortion
        )[0]
        projected = dict(zip(ids, proj.reshape(len(ids), 4, 2)))
        return replace(estimate, marker_rms={i: _rms(p, found[i]) for i, p in projected.items()}), projected

    def _solve(self, rig: MarkerRig, found: dict[int, np.ndarray], timestamp: float | None) -> PoseEstimate:
        import cv2

        nan = np.full((4, 4), np.nan)
        ids = [i for i in rig.ids if i in found]
        if not ids:
            return PoseEstimate(nan, [], 0, 0, float("nan"), "not_seen", timestamp)
        pairs = [augment_points(rig.markers[i], found[i], self.augment) for i in ids]
        obj = np.concatenate([p[0] for p in pairs]).astype(np.float64)
        img = np.concatenate([p[1] for p in pairs]).astype(np.float64)
        if len(ids) < self.min_markers or len(obj) < self.min_points:
            return PoseEstimate(nan, ids, len(obj), 0, float("nan"), "too_few_points", timestamp)
        k, d = self.camera.matrix, self.camera.distortion
        inliers = np.arange(len(obj))
        try:
            if len(ids) == 1 and self.augment is None:
                ok, rvec, tvec = cv2.solvePnP(obj, img, k, d, flags=cv2.SOLVEPNP_IPPE_SQUARE)
            else:
                ok, rvec, tvec, inl = cv2.solvePnPRansac(
                    obj,
                    img,
                    k,
                    d,
                    reprojectionError=float(self.ransac_px),
                    iterationsCount=200,
                    confidence=0.999,
                    flags=cv2.SOLVEPNP_ITERATIVE,
                )
                if ok and inl is not None:
                    inliers = np.asarray(inl).ravel()
            if not ok:
                return PoseEstimate(nan, ids, len(obj), 0, float("nan"), "pnp_failed", timestamp)
            if len(inliers) < 4:
                return PoseEstimate(nan, ids, len(obj), len(inliers), float("nan"), "too_few_inliers", timestamp)
            rvec, tvec = cv2.solvePnPRefineLM(obj[inliers], img[inliers], k, d, rvec, tvec)
        except cv2.error:
            return PoseEstimate(nan, ids, len(obj), 0, float("nan"), "pnp_failed", timestamp)
        proj, _ = cv2.projectPoints(obj[inliers], rvec, tvec, k, d)
        rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img[inliers]) ** 2, axis=1))))
        m = np.eye(4)
        m[:3, :3] = cv2.Rodrigues(rvec)[0]
        m[:3, 3] = np.asarray(tvec).ravel()
        return PoseEstimate(m, ids, len(obj), len(inliers), rms, "tracked", timestamp)


def _rms(projected: np.ndarray, corners: np.ndarray) -> float:
    """A marker's reprojection RMS (px): its projected corners against detected ones."""
    return float(np.sqrt(np.mean(np.sum((projected - corners) ** 2, axis=1))))


def probe_to_camera(rig_to_camera: ArrayLike, rig_to_probe: ArrayLike) -> np.ndarray:
    """The probe's pose by concatenation: the tracked ``rig_to_camera`` times the calibrated
    ProbeToRig (the inverse of ``rig_to_probe``). The "direct" alternative tracks
    ``rig.transformed(rig_to_probe)``, whose corners are in the probe frame."""
    from .. import transforms as tf

    return tf.compose(np.asarray(rig_to_camera, float), tf.invert(np.asarray(rig_to_probe, float)))
