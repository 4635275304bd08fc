"""Stereo rig poses: corners matched in two calibrated cameras, triangulated, and the rig fitted
to them by rigid registration."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._checks import as_poses
from ..registration.rigid import rigid_register
from .camera import Camera
from .rig import MarkerRig
from .tracker import ArucoTracker, PoseEstimate
from .._repr import summarised
from .._checks import ArrayLike

__all__ = ["StereoCamera", "triangulate"]


def triangulate(
    left: Camera, right: Camera, left_to_right: ArrayLike, pts_left: ArrayLike, pts_right: ArrayLike
) -> np.ndarray:
    """3D points (N, 3) in the left camera's frame (mm) from matched image points (N, 2) of both
    cameras; ``left_to_right`` (4x4) maps left-camera coordinates to right-camera ones."""
    import cv2

    def rays(cam, pts):  # normalised image coordinates, the distortion undone to convergence
        ideal = cam.undistort_points(np.asarray(pts, np.float64).reshape(-1, 2))
        return (np.column_stack([ideal, np.ones(len(ideal))]) @ np.linalg.inv(cam.matrix).T)[:, :2]

    a, b = rays(left, pts_left), rays(right, pts_right)
    p1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    p2 = np.asarray(left_to_right, float)[:3]
    x = cv2.triangulatePoints(p1, p2, a.T, b.T)
    return (x[:3] / x[3]).T


@summarised
@dataclass
class StereoCamera:
    """Two calibrated cameras and ``left_to_right`` (4x4, mm). :meth:`track` detects the rig in
    both images, triangulates the corners seen in both, and fits the rig to them by rigid
    registration (``rig_to_camera`` in the left camera's frame); with ``mono_rotation`` the
    rotation comes from the left camera's PnP estimate and only the translation from stereo,
    as the endoscope study did. The estimate's ``rms`` is the fit's RMS distance (mm) between
    the rig's corners and the triangulated ones."""

    left: Camera
    right: Camera
    left_to_right: np.ndarray
    _trackers: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        m, one = as_poses(self.left_to_right, "left_to_right")
        if not one:
            raise ValueError("left_to_right must be one 4x4 transform")
        self.left_to_right = m[0]

    def track(
        self,
        left_image: ArrayLike,
        right_image: ArrayLike,
        rig: MarkerRig,
        refine: str = "edges",
        mono_rotation: bool = False,
        timestamp: float | None = None,
    ) -> PoseEstimate:
        """The rig's pose in the left camera from one stereo pair: corners detected in both images,
        triangulated and registered to the rig (Horn); with ``mono_rotation`` the rotation from
        the left image's PnP.
        """
        # the detectors are built once per rig and refinement, not per frame
        key = (id(rig), refine)
        if key not in self._trackers:
            self._trackers[key] = (
                rig,
                ArucoTracker(self.left, rig, refine=refine),
                ArucoTracker(self.right, rig, refine=refine),
            )
        _, tl, tr = self._trackers[key]
        key = id(rig.aruco_dictionary)
        seen_l, seen_r = tl.detect(left_image)[key], tr.detect(right_image)[key]
        both = [i for i in rig.ids if i in seen_l and i in seen_r]
        nan = np.full((4, 4), np.nan)
        if not both:
            return PoseEstimate(nan, [], 0, 0, float("nan"), "not_seen", timestamp)
        xyz = triangulate(
            self.left,
            self.right,
            self.left_to_right,
            np.concatenate([seen_l[i] for i in both]),
            np.concatenate([seen_r[i] for i in both]),
        )
        obj = rig.object_points(both)
        reg = rigid_register(obj, xyz)
        m = reg.transform.copy()
        if mono_rotation:
            mono = tl.pose(rig, seen_l, timestamp)
            if mono.tracked:
                m[:3, :3] = mono.rig_to_camera[:3, :3]
                # the translation that best places the rig's corners on the triangulated points
                m[:3, 3] = (xyz - obj @ m[:3, :3].T).mean(axis=0)
        return PoseEstimate(m, both, len(obj), len(obj), float(reg.fre), "tracked", timestamp)
