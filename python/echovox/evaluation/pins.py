"""Fiducials (push-pins: small bright or dark round blobs) found in the images of a stereo
camera and triangulated: the measured targets of a TRE protocol."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._checks import ArrayLike
from .._repr import summarised
from ..tracking.stereo import StereoCamera

__all__ = ["detect_pins", "triangulate_pins", "PinTriangulation"]


def detect_pins(
    image: ArrayLike,
    polarity: str = "bright",
    min_area: int = 6,
    max_area: int = 5000,
    min_circularity: float = 0.6,
    threshold: float | None = None,
) -> np.ndarray:
    """The centres (N, 2) in pixels (OpenCV's convention) of the round blobs in a greyscale or
    colour ``image``, brighter ("bright") or darker ("dark") than the background: the image
    thresholded (``threshold`` in image units; by default half way from the background's median
    to the brightest pixel, and at least 6 robust standard deviations above the median),
    components of ``min_area`` to ``max_area``
    pixels whose circularity (4 pi area / perimeter^2) reaches ``min_circularity``, each centre
    the contrast-weighted centroid of its blob (sub-pixel). Sorted by row, then column."""
    import cv2

    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img[..., :3].astype(np.float32), cv2.COLOR_BGR2GRAY)
    if img.ndim != 2 or img.dtype.kind not in "uif":
        raise TypeError(f"image must be an (H, W) or (H, W, 3) array of numbers, got {img.dtype} {img.shape}")
    if polarity not in ("bright", "dark"):
        raise ValueError(f"polarity must be 'bright' or 'dark', got {polarity!r}")
    if not (
        isinstance(min_area, (int, np.integer))
        and isinstance(max_area, (int, np.integer))
        and 1 <= min_area <= max_area
    ):
        raise ValueError(
            f"min_area and max_area must be whole pixel counts with 1 <= min_area <= max_area, got {min_area!r}, "
            f"{max_area!r}"
        )
    f = img.astype(np.float32)
    if polarity == "dark":
        f = f.max() - f
    if threshold is None:
        # pins cover a tiny part of the image: the background's median and spread (MAD), and a
        # level half way to the brightest pixel but clear of the noise
        median = float(np.median(f))
        spread = 1.4826 * float(np.median(np.abs(f - median)))
        background = median + max(6.0 * spread, 0.5 * (float(f.max()) - median))
    else:
        if not (isinstance(threshold, (int, float, np.floating, np.integer)) and np.isfinite(threshold)):
            raise ValueError(f"threshold must be a finite number (image units), got {threshold!r}")
        background = float(threshold)
    binary = (f > background).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    centres = []
    for k in range(1, count):
        area = stats[k, cv2.CC_STAT_AREA]
        if not (min_area <= area <= max_area):
            continue
        x, y, w, h = stats[k, :4]
        blob = (labels[y : y + h, x : x + w] == k).astype(np.uint8)
        contours, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        perimeter = cv2.arcLength(contours[0], True)
        if perimeter <= 0 or 4 * np.pi * area / perimeter**2 < min_circularity:
            continue
        # the blob and a one-pixel margin, weighted by its contrast over the threshold
        x0, y0, x1, y1 = max(x - 1, 0), max(y - 1, 0), min(x + w + 1, f.shape[1]), min(y + h + 1, f.shape[0])
        weight = np.clip(f[y0:y1, x0:x1] - background, 0, None)
        own = np.zeros_like(weight, bool)
        own[y - y0 : y - y0 + h, x - x0 : x - x0 + w] = blob.astype(bool)
        own = cv2.dilate(own.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & (
            (labels[y0:y1, x0:x1] == k) | (labels[y0:y1, x0:x1] == 0)
        )
        weight = np.where(own, weight, 0.0)
        total = weight.sum()
        if total <= 0:
            continue
        gy, gx = np.mgrid[y0:y1, x0:x1]
        centres.append([(weight * gx).sum() / total, (weight * gy).sum() / total])
    c = np.array(centres, dtype=np.float64).reshape(-1, 2)
    return c[np.lexsort((c[:, 0], c[:, 1]))]


@summarised
@dataclass(frozen=True)
class PinTriangulation:
    """``points`` (N, 3) the pins in the left camera's frame (mm), from the matched centres
    ``left`` and ``right`` (N, 2) px, with each match's ``epipolar`` distance (px, in the right
    image); ``unmatched_left`` and ``unmatched_right`` count the blobs left without a match."""

    points: np.ndarray
    unmatched_left: int
    unmatched_right: int
    left: np.ndarray = field(repr=False)
    right: np.ndarray = field(repr=False)
    epipolar: np.ndarray = field(repr=False)


def triangulate_pins(
    stereo: "StereoCamera", left_image: ArrayLike, right_image: ArrayLike, max_epipolar: float = 2.0, **detection
) -> PinTriangulation:
    """The pins seen by both cameras of ``stereo`` (an :class:`echovox.tracking.StereoCamera`):
    :func:`detect_pins` in each image (``detection`` options), matched across the two by the
    epipolar constraint (each left blob to the right blob nearest its epipolar line within
    ``max_epipolar`` px, one to one, nearest first, in front of both cameras), triangulated."""
    from ..tracking.stereo import triangulate

    try:
        left_cam, right_cam, l2r = stereo.left, stereo.right, np.asarray(stereo.left_to_right, float)
    except AttributeError:
        raise TypeError(f"stereo must be an echovox.tracking.StereoCamera, got {type(stereo).__name__}") from None
    a, b = detect_pins(left_image, **detection), detect_pins(right_image, **detection)
    empty = PinTriangulation(np.zeros((0, 3)), len(a), len(b), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
    if len(a) == 0 or len(b) == 0:
        return empty

    def rays(cam, pts):
        ideal = cam.undistort_points(pts)
        return np.column_stack([ideal, np.ones(len(ideal))]) @ np.linalg.inv(cam.matrix).T

    ra, rb = rays(left_cam, a), rays(right_cam, b)
    r, t = l2r[:3, :3], l2r[:3, 3]
    essential = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ r
    lines = ra @ essential.T  # epipolar lines in the right's normalised plane
    k = right_cam.matrix
    # distances in right-image pixels (the normalised distance scaled by the focal length)
    cost = np.abs(rb @ lines.T).T / np.linalg.norm(lines[:, :2], axis=1)[:, None] * np.sqrt(k[0, 0] * k[1, 1])
    pairs, used_a, used_b = [], set(), set()
    for i, j in zip(*np.unravel_index(np.argsort(cost, axis=None), cost.shape)):
        if cost[i, j] > max_epipolar:
            break
        if i in used_a or j in used_b:
            continue
        p = triangulate(left_cam, right_cam, l2r, a[i : i + 1], b[j : j + 1])[0]
        if p[2] <= 0 or (l2r[:3, :3] @ p + l2r[:3, 3])[2] <= 0:
            continue
        pairs.append((i, j, p, cost[i, j]))
        used_a.add(i)
        used_b.add(j)
    if not pairs:
        return empty
    pairs.sort(key=lambda q: (a[q[0], 1], a[q[0], 0]))
    i, j = np.array([q[0] for q in pairs]), np.array([q[1] for q in pairs])
    return PinTriangulation(
        np.array([q[2] for q in pairs]), len(a) - len(i), len(b) - len(j), a[i], b[j], np.array([q[3] for q in pairs])
    )
