"""Finding an N-wire phantom's wires in an ultrasound image: the bright dots where the wires
cross the image plane, and the pattern of P lines of three dots they form."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import cv2
import numpy as np

from .._repr import summarised
from ..io.plus_phantom import NWirePhantom
from .nwire_geometry import intersections

__all__ = ["WireSegmentation", "segment_wires"]


@summarised
@dataclass(frozen=True)
class WireSegmentation:
    """How wire dots are found, with PLUS fCal's meaning and defaults (its ``<Segmentation>``
    attribute names in brackets). ``spacing_mm`` the approximate pixel size, mm/px
    (ApproximateSpacingMmPerPixel), which turns the millimetre tolerances into pixels;
    ``clip_rectangle`` (x, y, width, height) pixels searched, None for the whole image
    (ClipRectangleOrigin / Size); ``threshold_percent`` dots are the pixels above this percentage
    of the frame's brightest (ThresholdImagePercent); ``opening_radius_mm`` a grey opening with
    a disc this size removes speckle smaller than a wire (MorphologicalOpeningCircleRadiusMm);
    ``collinear_mm`` how far a dot may lie off its line (CollinearPointsMaxDistanceFromLineMm);
    ``max_angle_difference_deg`` between the lines of one pattern (MaxAngleDifferenceDegrees);
    ``min_theta_deg`` / ``max_theta_deg`` the lines' slope against the image rows
    (Min/MaxThetaDegrees); ``max_line_shift_mm`` how far the lines' middles may be offset along
    them (MaxLineShiftMm); ``line_distance_error_percent`` the tolerance on the spacing of the
    lines against the phantom's plane spacing (MaxLinePairDistanceErrorPercent);
    ``max_candidates`` the brightest dots kept (NumberOfMaximumFiducialPointCandidates)."""

    spacing_mm: float = 0.078
    clip_rectangle: tuple | None = None
    threshold_percent: float = 10.0
    opening_radius_mm: float = 0.27
    collinear_mm: float = 0.6
    max_angle_difference_deg: float = 10.0
    min_theta_deg: float = -70.0
    max_theta_deg: float = 70.0
    max_line_shift_mm: float = 10.0
    line_distance_error_percent: float = 10.0
    max_candidates: int = 20

    def __post_init__(self):
        for name in ("spacing_mm", "collinear_mm", "max_line_shift_mm"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        for name in (
            "threshold_percent",
            "opening_radius_mm",
            "max_angle_difference_deg",
            "line_distance_error_percent",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {v!r}")
        if not self.threshold_percent < 100:
            raise ValueError(f"threshold_percent must be below 100, got {self.threshold_percent}")
        if not (-90 <= self.min_theta_deg < self.max_theta_deg <= 90):
            raise ValueError(
                f"need -90 <= min_theta_deg < max_theta_deg <= 90, got {self.min_theta_deg}, {self.max_theta_deg}"
            )
        if not (isinstance(self.max_candidates, (int, np.integer)) and self.max_candidates >= 3):
            raise ValueError(f"max_candidates must be a whole number >= 3, got {self.max_candidates!r}")
        if self.clip_rectangle is not None:
            r = tuple(self.clip_rectangle)
            if len(r) != 4 or not all(np.isfinite(v) for v in r) or r[2] <= 0 or r[3] <= 0 or r[0] < 0 or r[1] < 0:
                raise ValueError(
                    f"clip_rectangle must be (x >= 0, y >= 0, width > 0, height > 0), got {self.clip_rectangle!r}"
                )
            object.__setattr__(self, "clip_rectangle", tuple(int(round(v)) for v in r))

    @classmethod
    def from_plus(cls, attributes: dict) -> "WireSegmentation":
        """The settings of a PLUS ``<Segmentation>`` element (:attr:`echovox.io.PlusConfig.segmentation`);
        attributes it does not give keep their defaults."""
        keys = {
            "ApproximateSpacingMmPerPixel": "spacing_mm",
            "ThresholdImagePercent": "threshold_percent",
            "MorphologicalOpeningCircleRadiusMm": "opening_radius_mm",
            "CollinearPointsMaxDistanceFromLineMm": "collinear_mm",
            "MaxAngleDifferenceDegrees": "max_angle_difference_deg",
            "MinThetaDegrees": "min_theta_deg",
            "MaxThetaDegrees": "max_theta_deg",
            "MaxLineShiftMm": "max_line_shift_mm",
            "MaxLinePairDistanceErrorPercent": "line_distance_error_percent",
        }
        out = cls()
        for key, name in keys.items():
            if key in attributes:
                out = replace(out, **{name: float(attributes[key])})
        if "NumberOfMaximumFiducialPointCandidates" in attributes:
            out = replace(out, max_candidates=int(attributes["NumberOfMaximumFiducialPointCandidates"]))
        if "ClipRectangleOrigin" in attributes and "ClipRectangleSize" in attributes:
            size = attributes["ClipRectangleSize"]
            if size[0] > 0 and size[1] > 0:
                out = replace(out, clip_rectangle=tuple(attributes["ClipRectangleOrigin"]) + tuple(size))
        return out


def _dots(image: np.ndarray, s: WireSegmentation) -> np.ndarray:
    """(K, 3): x, y (pixels, intensity-weighted centroids) and total intensity of the brightest
    blobs, brightest first."""
    x0, y0 = 0, 0
    if s.clip_rectangle is not None:
        x0, y0, w, h = s.clip_rectangle
        image = image[y0 : y0 + h, x0 : x0 + w]
    sub = image.astype(np.float32)
    if sub.size == 0:
        return np.zeros((0, 3))
    r = int(round(s.opening_radius_mm / s.spacing_mm))
    if r > 0:
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        sub = cv2.morphologyEx(sub, cv2.MORPH_OPEN, disc)
    top = float(sub.max())
    if top <= 0:
        return np.zeros((0, 3))
    mask = (sub > top * s.threshold_percent / 100).astype(np.uint8)
    n, labels = cv2.connectedComponents(mask, connectivity=8)
    if n <= 1:
        return np.zeros((0, 3))
    lab = labels.reshape(-1)
    w = sub.reshape(-1)
    keep = lab > 0
    lab, w = lab[keep], w[keep]
    ys, xs = np.divmod(np.flatnonzero(keep), sub.shape[1])
    total = np.bincount(lab, w, n)[1:]
    cx = np.bincount(lab, w * xs, n)[1:] / total + x0
    cy = np.bincount(lab, w * ys, n)[1:] / total + y0
    order = np.argsort(-total, kind="stable")[: s.max_candidates]
    return np.column_stack([cx, cy, total])[order]


def _plane_spacings(phantom: NWirePhantom) -> np.ndarray:
    """(P-1,) distances between consecutive patterns' planes, mm."""
    out = []
    for a in range(phantom.patterns - 1):
        f = phantom.front[a]
        normal = np.cross(phantom.back[a, 0] - f[0], f[2] - f[0])
        normal /= np.linalg.norm(normal)
        out.append(abs((phantom.front[a + 1, 0] - f[0]) @ normal))
    return np.array(out)


def _lines(dots: np.ndarray, s: WireSegmentation) -> list:
    """Every triple of dots on one straight line within the tolerances: (indices, direction,
    normal offset, middle, intensity)."""
    tol = s.collinear_mm / s.spacing_mm
    out = []
    for tri in itertools.combinations(range(len(dots)), 3):
        p = dots[list(tri), :2]
        c = p.mean(axis=0)
        _, _, vt = np.linalg.svd(p - c)
        d = vt[0] if vt[0, 0] >= 0 else -vt[0]
        normal = np.array([-d[1], d[0]])
        if np.max(np.abs((p - c) @ normal)) > tol:
            continue
        theta = np.degrees(np.arctan2(d[1], d[0]))
        if not (s.min_theta_deg <= theta <= s.max_theta_deg):
            continue
        out.append((tri, d, c, float(dots[list(tri), 2].sum())))
    return out


def segment_wires(
    image: np.ndarray, phantom: NWirePhantom, settings: WireSegmentation | None = None
) -> np.ndarray | None:
    """The phantom's wires in one MF-oriented B-mode ``image`` (H, W): (3P, 2) pixel positions
    (x right, y down) in the phantom's wire order, or None when the pattern is not found.

    Dots are found as in PLUS fCal (grey opening, a threshold relative to the brightest pixel,
    connected components, intensity-weighted centroids); the pattern is the set of P disjoint
    straight lines of three dots whose directions agree, whose spacings match the phantom's
    plane spacings and whose middles line up, with the most intensity. Lines are ordered top
    to bottom (the first pattern nearest the transducer) and the dots of each from right to
    left, the order fCal assigns to the wires of an MF image."""
    s = settings or WireSegmentation()
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img[..., :3].astype(np.uint8) if img.dtype != np.uint8 else img[..., :3], cv2.COLOR_RGB2GRAY)
    if img.ndim != 2:
        raise ValueError(f"image must be (H, W) grey or (H, W, 3) colour, got shape {img.shape}")
    p = phantom.patterns
    dots = _dots(img, s)
    if len(dots) < 3 * p:
        return None
    lines = _lines(dots, s)
    if len(lines) < p:
        return None
    spacing = _plane_spacings(phantom) / s.spacing_mm
    slack = s.line_distance_error_percent / 100
    max_shift = s.max_line_shift_mm / s.spacing_mm
    candidates = []
    for combo in itertools.combinations(range(len(lines)), p):
        ls = [lines[i] for i in combo]
        used = [k for ln in ls for k in ln[0]]
        if len(set(used)) != len(used):
            continue
        d0 = ls[0][1]
        if any(np.degrees(np.arccos(min(1.0, abs(ln[1] @ d0)))) > s.max_angle_difference_deg for ln in ls[1:]):
            continue
        mean_d = np.mean([ln[1] if ln[1] @ d0 >= 0 else -ln[1] for ln in ls], axis=0)
        mean_d /= np.linalg.norm(mean_d)
        normal = np.array([-mean_d[1], mean_d[0]])
        if normal[1] < 0:
            normal = -normal
        ls.sort(key=lambda ln: ln[2] @ normal)
        gaps = np.diff([ln[2] @ normal for ln in ls])
        if np.any(np.abs(gaps - spacing) > slack * spacing):
            continue
        if np.ptp([ln[2] @ mean_d for ln in ls]) > max_shift:
            continue
        candidates.append((sum(ln[3] for ln in ls), ls))
    candidates.sort(key=lambda c: -c[0])
    for _, ls in candidates:
        pts = np.vstack([dots[list(ln[0]), :2][np.argsort(-dots[list(ln[0]), 0], kind="stable")] for ln in ls])
        if _fits_phantom(pts, phantom, s):
            return pts
    return None


def _fits_phantom(pts: np.ndarray, phantom: NWirePhantom, s: WireSegmentation) -> bool:
    """Whether the labelled dots (3P, 2) are a plane's section of the phantom: the diagonal
    wires' positions between the side wires fix a point of each pattern, those points the
    plane, the plane every wire's crossing; the dots must be those crossings under one affine
    map of the plane onto the image, to within ``collinear_mm``. A clutter dot standing in
    for a missing wire, or dots labelled in the wrong order, fail it."""
    n = phantom.patterns
    side = np.linalg.norm(pts[2::3] - pts[0::3], axis=1)
    if np.any(side <= 0):
        return False
    # the side wires are parallel: one plane cuts every pattern's pair at the same obliquity
    perpendicular = np.array(
        [
            np.linalg.norm(np.cross(f[2] - f[0], (b[0] - f[0]) / np.linalg.norm(b[0] - f[0])))
            for f, b in zip(phantom.front, phantom.back)
        ]
    )
    ratio = side * s.spacing_mm / perpendicular
    slack = s.line_distance_error_percent / 100
    if ratio.max() > ratio.min() * (1 + slack) or ratio.min() < 1 - slack:
        return False
    if n < 3:
        return True
    alpha = np.linalg.norm(pts[1::3] - pts[0::3], axis=1) / side
    w12, w32 = intersections(phantom)
    middle = w12 + alpha[:, None] * (w32 - w12)
    c = middle.mean(axis=0)
    _, sv, vt = np.linalg.svd(middle - c)
    if sv[1] < 1e-6:
        return False
    normal = vt[2]
    crossings = []
    for f, b in zip(phantom.front.reshape(-1, 3), phantom.back.reshape(-1, 3)):
        d = b - f
        den = d @ normal
        if abs(den) < 1e-9 * np.linalg.norm(d):
            return False
        crossings.append(f + ((c - f) @ normal) / den * d)
    local = (np.array(crossings) - c) @ vt[:2].T
    a = np.column_stack([local, np.ones(len(local))])
    coef, *_ = np.linalg.lstsq(a, pts, rcond=None)
    misfit = np.linalg.norm(a @ coef - pts, axis=1).max() * s.spacing_mm
    return bool(misfit <= s.collinear_mm)
