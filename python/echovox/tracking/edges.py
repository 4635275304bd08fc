"""A corner refinement of our own: each side of a detected marker is located to a fraction of a
pixel where the image gradient across it peaks, a line is fitted through those edge points,
and the corners are where adjacent lines cross. Unlike corner-based refinements it is not
pulled inward by the blurred, rounded corner itself. Through a distorting lens the sides are
curved in the image, so with the camera given they are located and fitted in ideal
(undistorted) pixels, where they are straight."""

from __future__ import annotations

import numpy as np

__all__ = ["refine_edges"]


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    h, w = img.shape
    x = np.clip(x, 0, w - 1.001)
    y = np.clip(y, 0, h - 1.001)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    a, b = img[y0, x0], img[y0, x0 + 1]
    c, d = img[y0 + 1, x0], img[y0 + 1, x0 + 1]
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


def refine_edges(gray, corners, camera=None, samples: int = 24, reach: float = 2.5, step: float = 0.1, margin: float = 0.15) -> np.ndarray:
    """Refined (4, 2) corners of one marker in the grey image ``gray`` from its approximate
    ``corners`` (OpenCV order): along each side, at ``samples`` points between ``margin`` and
    1 - ``margin`` of its length, the intensity profile across the side is sampled every ``step``
    px within ``reach`` px; the edge point is the peak of the profile's derivative (refined by
    a parabola). A total-least-squares line through a side's points, and the corners as the
    crossings of adjacent lines. A side with too few usable points keeps the input corners.

    With a ``camera`` (echovox.tracking.Camera) whose lens distorts, the profiles, lines and
    crossings are in its ideal pixels (the image sampled through the distortion), and the
    corners are returned in image pixels."""
    img = np.asarray(gray, np.float64)
    given = np.asarray(corners, np.float64).reshape(4, 2)
    lens = camera if camera is not None and camera.distorted else None
    c = lens.undistort_points(given) if lens else given
    lines = []
    offs = np.arange(-reach, reach + step / 2, step)
    for k in range(4):
        a, b = c[k], c[(k + 1) % 4]
        d = b - a
        length = np.linalg.norm(d)
        if length < 4:
            return given
        u = d / length
        n = np.array([-u[1], u[0]])
        ts = np.linspace(margin, 1 - margin, samples)
        base = a[None, :] + ts[:, None] * d[None, :]
        px = base[:, None, 0] + offs[None, :] * n[0]
        py = base[:, None, 1] + offs[None, :] * n[1]
        if lens:
            at = lens.distort_points(np.stack([px, py], axis=-1))
            px, py = at[..., 0], at[..., 1]
        prof = _bilinear(img, px, py)
        der = np.abs(np.gradient(prof, step, axis=1))
        i = np.argmax(der[:, 1:-1], axis=1) + 1
        rows = np.arange(len(ts))
        y0, y1, y2 = der[rows, i - 1], der[rows, i], der[rows, i + 1]
        den = y0 - 2 * y1 + y2
        frac = np.where(den < 0, 0.5 * (y0 - y2) / np.where(den < 0, den, -1.0), 0.0)
        strong = y1 > 0.5 * np.median(y1)
        pts = base + ((offs[i] + frac * step)[:, None]) * n[None, :]
        pts = pts[strong]
        if len(pts) < 4:
            return given
        centre = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - centre)
        lines.append((centre, vt[0]))
    out = np.empty((4, 2))
    for k in range(4):
        # corner k joins side k - 1 (from corner k - 1) and side k (to corner k + 1)
        (p1, d1), (p2, d2) = lines[(k - 1) % 4], lines[k]
        m = np.array([d1, -d2]).T
        if abs(np.linalg.det(m)) < 1e-9:
            return given
        s = np.linalg.solve(m, p2 - p1)
        out[k] = p1 + s[0] * d1
    if np.abs(out - c).max() > 2 * reach:
        return given
    return lens.distort_points(out) if lens else out
