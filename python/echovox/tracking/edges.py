"""A corner refinement of our own: each side of a detected marker is located to a fraction of a
pixel where the image gradient across it peaks, a line is fitted through those edge points,
and the corners are where adjacent lines cross. Unlike corner-based refinements it is not
pulled inward by the blurred, rounded corner itself. Through a distorting lens the sides are
curved in the image, so with the camera given they are located and fitted in ideal
(undistorted) pixels, where they are straight."""

from __future__ import annotations

import numpy as np

__all__ = ["refine_edges", "refine_edges_many"]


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
    crossings of adjacent lines. A marker with a side too short or with too few usable points
    keeps its input corners.

    With a ``camera`` (echovox.tracking.Camera) whose lens distorts, the profiles, lines and
    crossings are in its ideal pixels (the image sampled through the distortion), and the
    corners are returned in image pixels. :func:`refine_edges_many` does many markers at once."""
    return refine_edges_many(gray, np.asarray(corners, np.float64).reshape(1, 4, 2), camera, samples, reach, step, margin)[0]


def refine_edges_many(gray, corners, camera=None, samples: int = 24, reach: float = 2.5, step: float = 0.1, margin: float = 0.15) -> np.ndarray:
    """:func:`refine_edges` for (M, 4, 2) corners of M markers, in one vectorised pass."""
    img = np.asarray(gray, np.float64)
    given = np.asarray(corners, np.float64).reshape(-1, 4, 2)
    if not len(given):
        return given.copy()
    lens = camera if camera is not None and camera.distorted else None
    c = lens.undistort_points(given) if lens else given
    offs = np.arange(-reach, reach + step / 2, step)
    a = c  # (M, 4, 2): side k runs from corner k to corner k + 1
    d = np.roll(c, -1, axis=1) - a
    length = np.linalg.norm(d, axis=2)
    ok = (length >= 4).all(axis=1)
    u = d / np.maximum(length, 1e-12)[..., None]
    n = np.stack([-u[..., 1], u[..., 0]], axis=-1)
    ts = np.linspace(margin, 1 - margin, samples)
    base = a[:, :, None, :] + ts[None, None, :, None] * d[:, :, None, :]  # (M, 4, S, 2)
    if lens:
        # the profile through the lens: its image at -reach, 0 and +reach, and quadratic
        # between them (the distortion is smooth: exact to ~1e-4 px over a few pixels)
        ends = lens.distort_points(base[..., None, :] + np.array([-reach, 0.0, reach])[:, None] * n[:, :, None, None, :])
        q = offs / reach
        wts = np.stack([q * (q - 1) / 2, 1 - q * q, q * (q + 1) / 2])
        at = np.einsum("kj,mlskd->mlsjd", wts, ends)
    else:
        at = base[..., None, :] + offs[:, None] * n[:, :, None, None, :]  # (M, 4, S, O, 2)
    prof = _bilinear(img, at[..., 0], at[..., 1])
    der = np.abs(np.gradient(prof, step, axis=-1))
    i = np.argmax(der[..., 1:-1], axis=-1) + 1
    y0, y1, y2 = (np.take_along_axis(der, (i + j)[..., None], axis=-1)[..., 0] for j in (-1, 0, 1))
    den = y0 - 2 * y1 + y2
    frac = np.where(den < 0, 0.5 * (y0 - y2) / np.where(den < 0, den, -1.0), 0.0)
    strong = y1 > 0.5 * np.median(y1, axis=-1, keepdims=True)
    pts = base + ((offs[i] + frac * step)[..., None]) * n[:, :, None, :]
    count = strong.sum(axis=-1)
    ok &= (count >= 4).all(axis=1)
    w = strong / np.maximum(count, 1)[..., None]
    centre = np.einsum("mls,mlsd->mld", w, pts)
    r = pts - centre[:, :, None, :]
    sxx, syy, sxy = (np.einsum("mls,mls->ml", w, r[..., i0] * r[..., i1]) for i0, i1 in ((0, 0), (1, 1), (0, 1)))
    ang = 0.5 * np.arctan2(2 * sxy, sxx - syy)  # the principal direction of the side's points
    direction = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    # corner k joins side k - 1 (from corner k - 1) and side k (to corner k + 1)
    p1, d1 = np.roll(centre, 1, axis=1), np.roll(direction, 1, axis=1)
    p2, d2 = centre, direction
    det = -d1[..., 0] * d2[..., 1] + d1[..., 1] * d2[..., 0]
    ok &= (np.abs(det) >= 1e-9).all(axis=1)
    rhs = p2 - p1
    s1 = (-rhs[..., 0] * d2[..., 1] + rhs[..., 1] * d2[..., 0]) / np.where(np.abs(det) < 1e-9, 1.0, det)
    out = p1 + s1[..., None] * d1
    ok &= (np.abs(out - c) <= 2 * reach).all(axis=(1, 2))
    if lens:
        out = lens.distort_points(out)
    return np.where(ok[:, None, None], out, given)
