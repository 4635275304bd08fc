"""A corner refinement of our own: each side of a detected marker is located to a fraction of a
pixel where the image falls from the white quiet zone to the black border (the gradient of
that sign peaks), a line is fitted through those edge points, and the corners are where
adjacent lines cross. Unlike corner-based refinements it is not pulled inward by the blurred,
rounded corner itself. Through a distorting lens the sides are curved in the image, so with
the camera given they are located and fitted in ideal (undistorted) pixels, where they are
straight.

Where the marker's own bits are known (its dictionary and id), the points beside white inner
cells get an offset of their own: there the black border is a bar one cell wide, and on a
small, soft marker the blur of its inner edge pushes the outer edge outwards; beside a black
inner cell the border is two cells wide and the edge stands alone."""

from __future__ import annotations

import numpy as np

__all__ = ["refine_edges", "refine_edges_many", "marker_bits"]

_BITS: dict = {}
#: half-width (px) of the window about the gradient's peak whose centre of mass is the edge
WINDOW = 1.5


def marker_bits(dictionary, marker_id: int) -> np.ndarray:
    """(n, n) bool: which inner cells of marker ``marker_id`` of ``dictionary`` (a
    cv2.aruco.Dictionary) are black, in the marker's own orientation (row 0 along its first
    side, from corner 0 to corner 1)."""
    import cv2

    n = int(dictionary.markerSize)
    key = (id(dictionary), n, int(marker_id))
    if key not in _BITS:
        img = cv2.aruco.generateImageMarker(dictionary, int(marker_id), n + 2, borderBits=1)
        _BITS[key] = img[1:-1, 1:-1] < 128
    return _BITS[key]


def _side_cells(bits: np.ndarray) -> np.ndarray:
    """(M, 4, n): the inner cells along each side, in the side's direction (side k runs from
    corner k to corner k + 1: top left to right, right top to bottom, bottom right to left,
    left bottom to top)."""
    return np.stack([bits[:, 0, :], bits[:, :, -1], bits[:, -1, ::-1], bits[:, ::-1, 0]], axis=1)


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    h, w = img.shape
    x = np.clip(x, 0, w - 1.001)
    y = np.clip(y, 0, h - 1.001)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    a, b = img[y0, x0], img[y0, x0 + 1]
    c, d = img[y0 + 1, x0], img[y0 + 1, x0 + 1]
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


def _fit_with_bar_offset(where, strong, ts, a, d, n, bits):
    """Each side's line as offsets along its initial normal, linear along it (a_k + b_k (t - 1/2)),
    fitted jointly for a marker's four sides with one more unknown: the offset c of the edge
    points beside white inner cells, where the border is a one-cell bar whose blurred inner edge
    pushes the measured edge outwards. The black-side points fix the sides, all points their
    directions. Returns each side's point at its middle and its unit direction, (M, 4, 2)."""
    cells = _side_cells(bits)  # (M, 4, n)
    k = cells.shape[-1] + 2
    pos = ts * k - 1  # sample position in inner-cell units along the side
    j = np.clip(np.floor(pos).astype(int), 0, k - 3)
    inner = (pos >= 0) & (pos < k - 2)
    white = ~cells[:, :, j] & inner  # (M, 4, S)
    m, _, s = where.shape
    w = strong.astype(np.float64)
    tt = np.broadcast_to(ts - 0.5, (m, 4, s))
    design = np.zeros((m, 4, s, 9))
    for side in range(4):
        design[:, side, :, side] = 1.0
        design[:, side, :, 4 + side] = tt[:, side]
    design[..., 8] = white
    x = design.reshape(m, 4 * s, 9)
    wf = w.reshape(m, 4 * s)
    lhs = np.einsum("mri,mr,mrj->mij", x, wf, x)
    lhs[:, 8, 8] += 1e-6 * wf.sum(axis=1)  # c stays 0 when no point (or every point) is beside white
    rhs = np.einsum("mri,mr,mr->mi", x, wf, where.reshape(m, 4 * s))
    sol = np.linalg.solve(lhs + 1e-12 * np.eye(9), rhs[..., None])[..., 0]
    off, slope = sol[:, :4], sol[:, 4:8]
    centre = a + 0.5 * d + off[..., None] * n
    direction = d + slope[..., None] * n
    return centre, direction / np.linalg.norm(direction, axis=-1, keepdims=True)


def refine_edges(
    gray,
    corners,
    camera=None,
    samples: int = 24,
    reach: float = 2.5,
    step: float = 0.1,
    margin: float = 0.05,
    bits=None,
) -> np.ndarray:
    """Refined (4, 2) corners of one marker in the grey image ``gray`` from its approximate
    ``corners`` (OpenCV order): along each side, at ``samples`` points between ``margin`` and
    1 - ``margin`` of its length, the intensity profile across the side is sampled every ``step``
    px within ``reach`` px; the edge point is where the profile falls fastest from white to
    black: the centre of mass of that (signed) derivative within 1.5 px of its peak. A
    total-least-squares line through a side's points, and the corners as the crossings of
    adjacent lines. A marker with a side too short or with too few usable points keeps its
    input corners.

    With a ``camera`` (echovox.tracking.Camera) whose lens distorts, the profiles, lines and
    crossings are in its ideal pixels (the image sampled through the distortion), and the
    corners are returned in image pixels. With ``bits`` ((n, n) bool, :func:`marker_bits`) the
    four lines are fitted together with one more unknown, the outward offset of the points
    beside white inner cells (see the module's note), so that the points beside black cells
    place the sides and all of them their directions. :func:`refine_edges_many` does many markers at once."""
    b = None if bits is None else np.asarray(bits, bool)[None]
    return refine_edges_many(
        gray, np.asarray(corners, np.float64).reshape(1, 4, 2), camera, samples, reach, step, margin, b
    )[0]


def refine_edges_many(
    gray,
    corners,
    camera=None,
    samples: int = 24,
    reach: float = 2.5,
    step: float = 0.1,
    margin: float = 0.05,
    bits=None,
) -> np.ndarray:
    """:func:`refine_edges` for (M, 4, 2) corners of M markers, in one vectorised pass; ``bits``
    (M, n, n) bool or None."""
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
        ends = lens.distort_points(
            base[..., None, :] + np.array([-reach, 0.0, reach])[:, None] * n[:, :, None, None, :]
        )
        q = offs / reach
        wts = np.stack([q * (q - 1) / 2, 1 - q * q, q * (q + 1) / 2])
        at = np.einsum("kj,mlskd->mlsjd", wts, ends)
    else:
        at = base[..., None, :] + offs[:, None] * n[:, :, None, None, :]  # (M, 4, S, O, 2)
    prof = _bilinear(img, at[..., 0], at[..., 1])
    # the normal points into the marker (OpenCV's corners run clockwise in the image): the
    # side is where the image falls from the white quiet zone to the black border
    der = np.maximum(-np.gradient(prof, step, axis=-1), 0.0)
    i = np.argmax(der[..., 1:-1], axis=-1) + 1
    y0, y1, y2 = (np.take_along_axis(der, (i + j)[..., None], axis=-1)[..., 0] for j in (-1, 0, 1))
    den = y0 - 2 * y1 + y2
    frac = np.where(den < 0, 0.5 * (y0 - y2) / np.where(den < 0, den, -1.0), 0.0)
    strong = y1 > 0.5 * np.median(y1, axis=-1, keepdims=True)
    where = offs[i] + frac * step  # (M, 4, S) the edge's offset along the normal
    # the gradient's centre of mass within WINDOW px of its peak: steadier than the peak alone
    # on soft, JPEG-compressed edges
    wgt = der * (np.abs(offs - where[..., None]) <= WINDOW)
    where = (wgt * offs).sum(axis=-1) / np.maximum(wgt.sum(axis=-1), 1e-12)
    count = strong.sum(axis=-1)
    ok &= (count >= 4).all(axis=1)
    if bits is None:
        pts = base + where[..., None] * n[:, :, None, :]
        w = strong / np.maximum(count, 1)[..., None]
        centre = np.einsum("mls,mlsd->mld", w, pts)
        r = pts - centre[:, :, None, :]
        sxx, syy, sxy = (np.einsum("mls,mls->ml", w, r[..., i0] * r[..., i1]) for i0, i1 in ((0, 0), (1, 1), (0, 1)))
        ang = 0.5 * np.arctan2(2 * sxy, sxx - syy)  # the principal direction of the side's points
        direction = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    else:
        centre, direction = _fit_with_bar_offset(where, strong, ts, a, d, n, np.asarray(bits, bool))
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
