"""A mass (a lesion, an inclusion) segmented in one ultrasound frame: high-pass sharpening,
speckle smoothing, a threshold (Otsu's within the search rectangle by default), connected
components of a least area, the chosen component's contour and the ellipse fitted to it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._checks import ArrayLike
from .._repr import summarised

__all__ = ["segment_mass", "MassSegmentation", "POLARITIES"]

POLARITIES = ("bright", "dark")


@summarised
@dataclass(frozen=True)
class MassSegmentation:
    """``mask`` (H, W) bool the mass's pixels (all False when none was found), ``found``,
    ``area`` in pixels, ``ellipse`` ((cx, cy), (width, height), angle in degrees) fitted to its
    contour (OpenCV's convention; None when not found), ``contrast`` (the difference of the
    smoothed image's means inside the mass and in a ring around it, over the ring's standard
    deviation) and ``confidence`` in [0, 1]: the contrast's share of 3, times the share of the
    fitted ellipse the mask fills (a round, well separated blob scores near 1)."""

    found: bool
    area: int
    ellipse: tuple | None
    contrast: float
    confidence: float
    mask: np.ndarray = field(repr=False)
    contour: np.ndarray | None = field(repr=False, default=None)


def _rect(roi, shape) -> tuple[int, int, int, int]:
    h, w = shape
    if roi is None:
        return 0, 0, w, h
    try:
        x, y, rw, rh = (int(v) for v in roi)
    except (TypeError, ValueError):
        raise TypeError(f"roi must be (x, y, width, height) in pixels, got {roi!r}") from None
    if rw <= 0 or rh <= 0 or x < 0 or y < 0 or x + rw > w or y + rh > h:
        raise ValueError(f"roi must be a rectangle of positive size inside the {w} x {h} image, got {roi!r}")
    return x, y, rw, rh


def segment_mass(image: ArrayLike, roi: tuple | None = None, polarity: str = "bright", smooth: float = 2.0, sharpen: float = 1.0,
                 threshold: float | None = None, min_area: int = 50, min_contrast: float = 3.0) -> MassSegmentation:
    """Segments the mass in one B-mode ``image`` (H, W) uint8 / uint16 / float, searching the
    ``roi`` (x, y, width, height) in pixels (the whole image by default). ``polarity``: "bright"
    for a mass that echoes more than its surroundings, "dark" for one that echoes less.
    ``smooth``: the Gaussian sigma (px) that evens out speckle; ``sharpen``: the high-pass
    (unsharp mask over 4 sigma) gain that steepens the mass's edge; ``threshold``: on the
    processed image scaled to 0..255 (Otsu's within the roi by default); components smaller than
    ``min_area`` pixels are noise. Of the rest, the one with the most area whose centroid lies
    nearest the roi's centre (area over distance) is the mass, if its ``contrast`` reaches
    ``min_contrast`` (a frame that does not see the mass gives found False, an empty mask)."""
    import cv2

    img = np.asarray(image)
    if img.ndim != 2 or img.dtype.kind not in "uif":
        raise TypeError(f"image must be an (H, W) greyscale array of numbers, got {img.dtype} {img.shape}")
    if polarity not in POLARITIES:
        raise ValueError(f"polarity must be one of {POLARITIES}, got {polarity!r}")
    for name, v in (("smooth", smooth), ("sharpen", sharpen)):
        if not (isinstance(v, (int, float, np.floating, np.integer)) and v >= 0 and np.isfinite(v)):
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    if not (isinstance(min_contrast, (int, float, np.floating, np.integer)) and np.isfinite(min_contrast)):
        raise ValueError(f"min_contrast must be a finite number, got {min_contrast!r}")
    if isinstance(min_area, bool) or not isinstance(min_area, (int, np.integer)) or min_area < 1:
        raise ValueError(f"min_area must be a whole number of pixels >= 1, got {min_area!r}")
    x, y, w, h = _rect(roi, img.shape)
    f = img.astype(np.float32)
    if not np.isfinite(f).all():
        raise ValueError("image holds non-finite values")
    if polarity == "dark":
        f = f.max() - f
    if smooth > 0:
        f = cv2.GaussianBlur(f, (0, 0), float(smooth))
    if sharpen > 0:
        wide = cv2.GaussianBlur(f, (0, 0), 4.0 * max(float(smooth), 1.0))
        f = f + float(sharpen) * (f - wide)
    part = f[y:y + h, x:x + w]
    lo, hi = float(part.min()), float(part.max())
    scaled = np.zeros(part.shape, np.uint8) if hi <= lo else np.clip((part - lo) * (255.0 / (hi - lo)), 0, 255).astype(np.uint8)
    if threshold is None:
        _, binary = cv2.threshold(scaled, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    else:
        if not (isinstance(threshold, (int, float, np.floating, np.integer)) and 0 <= threshold <= 255):
            raise ValueError(f"threshold must be a number in 0..255 (of the processed image scaled to 0..255), got {threshold!r}")
        binary = np.where(scaled > threshold, 255, 0).astype(np.uint8)
    binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3)))
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(binary, connectivity=8)
    mask = np.zeros(img.shape, bool)
    nothing = MassSegmentation(False, 0, None, float("nan"), 0.0, mask)
    areas = stats[1:, cv2.CC_STAT_AREA]
    big = np.nonzero(areas >= min_area)[0] + 1
    if len(big) == 0:
        return nothing
    centre = np.array([w / 2, h / 2])
    score = areas[big - 1] / (1.0 + np.linalg.norm(centroids[big] - centre, axis=1))
    best = big[int(np.argmax(score))]
    blob = (labels == best).astype(np.uint8)
    # holes inside the blob (speckle) are the mass's too
    contours, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=cv2.contourArea)
    filled = np.zeros_like(blob)
    cv2.drawContours(filled, [contour], -1, 1, thickness=cv2.FILLED)
    mask[y:y + h, x:x + w] = filled.astype(bool)
    ellipse = None
    if len(contour) >= 5:
        (cx, cy), (ew, eh), angle = cv2.fitEllipse(contour)
        ellipse = ((cx + x, cy + y), (ew, eh), angle)
    ring = cv2.dilate(filled, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (15, 15))).astype(bool) & ~filled.astype(bool)
    inside = part[filled.astype(bool)]
    around = part[ring]
    contrast = float((inside.mean() - around.mean()) / (around.std() + 1e-9)) if around.size > 1 else float("nan")
    fill = float(filled.sum() / (np.pi * ellipse[1][0] * ellipse[1][1] / 4)) if ellipse and ellipse[1][0] * ellipse[1][1] > 0 else 0.0
    confidence = float(np.clip(contrast / 3.0, 0, 1) * np.clip(min(fill, 1 / max(fill, 1e-9)), 0, 1)) if np.isfinite(contrast) else 0.0
    if not (contrast >= min_contrast):
        return MassSegmentation(False, 0, None, contrast, confidence, np.zeros(img.shape, bool))
    return MassSegmentation(True, int(filled.sum()), ellipse, contrast, confidence, mask, contour.reshape(-1, 2) + [x, y])
