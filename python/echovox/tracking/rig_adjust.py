"""Calibrating a marker rig's layout from images: the markers' poses in the rig frame adjusted
(bundle adjustment) to the corners a refinement finds in several views, so that the layout
matches the corners the tracker will see (a layout adjusted on another refinement's corners
carries that refinement's bias)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .camera import Camera
from .rig import MarkerRig
from .._repr import summarised

__all__ = ["RigAdjustment", "adjust_rig"]


@summarised
@dataclass
class RigAdjustment:
    """What :func:`adjust_rig` found: ``rig`` the adjusted layout (in the frame of the marker
    ``fixed``, which keeps its corners), the corner reprojection RMS (px) of every view after PnP
    against the layout before and after, the views used and the corners counted."""

    rig: MarkerRig
    fixed: int
    rms_before: float
    rms_after: float
    views: int
    corners: int


def _pnp(camera: Camera, obj: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    _, r, t = cv2.solvePnP(obj, pts, camera.matrix, camera.distortion, flags=cv2.SOLVEPNP_SQPNP)
    r, t = cv2.solvePnPRefineLM(obj, pts, camera.matrix, camera.distortion, r, t)
    return r.ravel(), t.ravel()


def _rms(camera: Camera, markers: dict, views: list[dict]) -> float:
    e = []
    for v in views:
        obj = np.concatenate([markers[i] for i in v])
        pts = np.concatenate([v[i] for i in v])
        r, t = _pnp(camera, obj, pts)
        e.append(cv2.projectPoints(obj, r, t, camera.matrix, camera.distortion)[0].reshape(-1, 2) - pts)
    return float(np.sqrt(np.mean(np.sum(np.concatenate(e) ** 2, axis=1))))


def adjust_rig(
    rig: MarkerRig, camera: Camera, detections: list[dict], fixed: int | None = None, max_iterations: int = 200
) -> RigAdjustment:
    """Adjusts ``rig``'s layout to ``detections`` (one dict a view, marker id -> (4, 2) corners in
    pixels, as :func:`detect_markers` returns them; markers not in the rig are ignored).

    Each marker stays the rigid square it is (its corners move together); the markers' poses in
    the rig frame and every view's pose are adjusted together (scipy's least squares on the
    reprojection error of all corners, through the camera's intrinsics and distortion). The
    marker ``fixed`` (default: the rig's marker seen in most views) keeps its corners, which fixes
    the frame; markers never seen keep theirs. Needs at least two views; a view needs at least
    one marker of the rig."""
    from scipy.optimize import least_squares

    if not isinstance(rig, MarkerRig):
        raise TypeError(f"rig must be a MarkerRig, got {type(rig).__name__}")
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be an echovox.tracking.Camera, got {type(camera).__name__}")
    views = []
    for k, d in enumerate(detections):
        if not isinstance(d, dict):
            raise TypeError(f"detections[{k}] must be a dict of marker id -> (4, 2) corners, got {type(d).__name__}")
        v = {}
        for i, c in d.items():
            if i in rig.markers:
                a = np.asarray(c, float)
                if a.shape != (4, 2) or not np.all(np.isfinite(a)):
                    raise ValueError(f"detections[{k}][{i}] must be (4, 2) finite corners, got shape {a.shape}")
                v[i] = a
        if v:
            views.append(v)
    if len(views) < 2:
        raise ValueError(f"adjusting a rig needs at least two views that see its markers, got {len(views)}")
    seen = sorted({i for v in views for i in v})
    if fixed is None:
        fixed = max(seen, key=lambda i: (sum(i in v for v in views), -i))
    elif fixed not in seen:
        raise ValueError(f"the fixed marker {fixed} is not seen in any view (seen: {seen})")
    moving = [i for i in seen if i != fixed]
    centre = {i: rig.markers[i].mean(axis=0) for i in moving}

    def layout(x: np.ndarray) -> dict:
        out = dict(rig.markers)
        for j, i in enumerate(moving):
            r = cv2.Rodrigues(x[6 * j : 6 * j + 3])[0]
            out[i] = (rig.markers[i] - centre[i]) @ r.T + centre[i] + x[6 * j + 3 : 6 * j + 6]
        return out

    n = 6 * len(moving)
    start = np.concatenate(
        [np.zeros(n)]
        + [
            np.concatenate(_pnp(camera, np.concatenate([rig.markers[i] for i in v]), np.concatenate([v[i] for i in v])))
            for v in views
        ]
    )

    def residuals(x: np.ndarray) -> np.ndarray:
        lay = layout(x[:n])
        out = []
        for k, v in enumerate(views):
            r, t = x[n + 6 * k : n + 6 * k + 3], x[n + 6 * k + 3 : n + 6 * k + 6]
            obj = np.concatenate([lay[i] for i in v])
            out.append(
                (
                    cv2.projectPoints(obj, r, t, camera.matrix, camera.distortion)[0].reshape(-1, 2)
                    - np.concatenate([v[i] for i in v])
                ).ravel()
            )
        return np.concatenate(out)

    fit = least_squares(residuals, start, x_scale="jac", max_nfev=max_iterations * len(start))
    adjusted = layout(fit.x[:n])
    out = MarkerRig(rig.name, adjusted, rig.dictionary)
    return RigAdjustment(
        out,
        int(fixed),
        _rms(camera, rig.markers, views),
        _rms(camera, adjusted, views),
        len(views),
        sum(4 * len(v) for v in views),
    )
