"""A mass (a lesion, an inclusion) segmented in one ultrasound frame: found at a coarse scale
(speckle smoothed, the edge sharpened, Otsu's two- and three-class thresholds within the
search rectangle, the component that stands out most near its centre), its boundary placed at
a fine scale halfway between the tissue's local level and the mass's; or the plain baseline
(Otsu, the component nearest the centre)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._checks import ArrayLike
from .._repr import summarised

__all__ = ["segment_mass", "MassSegmentation", "POLARITIES", "METHODS", "compression_of"]

POLARITIES = ("bright", "dark")
#: segment_mass's methods: its own, and the plain baseline it is measured beside
METHODS = ("refined", "otsu")


@summarised
@dataclass(frozen=True)
class MassSegmentation:
    """``mask`` (H, W) bool the mass's pixels (all False when none was found), ``found``,
    ``area`` in pixels, ``ellipse`` ((cx, cy), (width, height), angle in degrees) fitted to its
    contour (OpenCV's convention; None when not found), ``contrast`` (the difference of the
    smoothed image's means inside the mass and in a ring around it, over the ring's standard
    deviation) and ``confidence`` in [0, 1]: the contrast's share of 3, times the share of the
    fitted ellipse the mask fills (a round, well separated blob scores near 1). ``membership``
    (H, W) float32 (the "refined" method, found frames): each pixel's echo intensity's share of
    the way from the tissue's local level to the mass's, 0 the tissue and 1 the mass, noisy
    (linear, so it averages out over frames; clipped to -2..4), 0 away from the mass; ``mask``
    is the filled piece where the grey levels pass halfway."""

    found: bool
    area: int
    ellipse: tuple | None
    contrast: float
    confidence: float
    mask: np.ndarray = field(repr=False)
    contour: np.ndarray | None = field(repr=False, default=None)
    membership: np.ndarray | None = field(repr=False, default=None)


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


def _number(name, v, low=0.0):
    if isinstance(v, bool) or not (
        isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v >= low
    ):
        raise ValueError(f"{name} must be a finite number >= {low:g}, got {v!r}")


def _disc(radius: int):
    import cv2

    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def _filled(blob: np.ndarray):
    """The blob's outer contour, filled (speckle holes inside the mass are the mass's too)."""
    import cv2

    contours, _ = cv2.findContours(blob.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=cv2.contourArea)
    filled = np.zeros(blob.shape, np.uint8)
    cv2.drawContours(filled, [contour], -1, 1, thickness=cv2.FILLED)
    return filled.astype(bool), contour


def _components(binary: np.ndarray, min_area: int):
    import cv2

    count, labels, stats, centroids = cv2.connectedComponentsWithStats(binary.astype(np.uint8), connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    big = np.nonzero(areas >= min_area)[0] + 1
    return labels, big, areas[big - 1], centroids[big]


def _local_mean(values: np.ndarray, where: np.ndarray, sigma: float, fallback: float) -> np.ndarray:
    """The mean of ``values`` over ``where`` near each pixel (Gaussian-weighted, normalised
    convolution), ``fallback`` where no such pixel is near."""
    import cv2

    w = cv2.GaussianBlur(where.astype(np.float32), (0, 0), sigma)
    v = cv2.GaussianBlur(np.where(where, values, 0).astype(np.float32), (0, 0), sigma)
    out = np.full(values.shape, np.float32(fallback))
    ok = w > 1e-3
    out[ok] = v[ok] / w[ok]
    return out


def _tissue_ring(g: np.ndarray, mask: np.ndarray, gap: int, ring: int):
    """The ring from ``gap`` to ``ring`` px around ``mask`` (and the mask grown by ``ring``), its
    grey levels' median and robust spread, and its tissue: the ring's pixels within three
    spreads of the median (a shadow or a reflector left out)."""
    import cv2

    near = cv2.dilate(mask.astype(np.uint8), _disc(ring)).astype(bool)
    band = near & ~cv2.dilate(mask.astype(np.uint8), _disc(gap)).astype(bool)
    if band.sum() < 10:
        return near, band, 0.0, 0.0, band
    values = g[band]
    median = float(np.median(values))
    spread = 1.4826 * float(np.median(np.abs(values - median))) + 1e-6
    return near, band, median, spread, band & (np.abs(g - median) < 3 * spread)


def _refine(g: np.ndarray, echo: np.ndarray, mask: np.ndarray, allowed: np.ndarray, gap: int, ring: int, sigma: float):
    """One pass of the mass's boundary on the smoothed grey levels ``g`` (the mass the higher)
    and their ``echo`` intensity: the levels inside the mass and in a ring around it, each
    local (a depth's attenuation, a shadow beside it), and every pixel's membership, its echo
    intensity between the two mapped to 0..1 and beyond (a blurred edge is halfway where the boundary
    is, and stays so under more blur). Ring pixels that are no tissue for the mass to stand
    out of (a shadow, a reflector: beyond three robust spreads of the ring's grey levels) are
    left out, and pixels beyond the mass by twice its contrast are no mass."""
    import cv2

    core = cv2.erode(mask.astype(np.uint8), _disc(gap)).astype(bool)
    if core.sum() < 10:
        core = mask
    near, band, median, spread, tissue = _tissue_ring(g, mask, gap, ring)
    if band.sum() < 10:
        return None
    inside = float(np.median(g[core]))
    if tissue.sum() < 10 or not inside > median:
        return None
    echo_in = _local_mean(echo, core, sigma, float(np.mean(echo[core])))
    echo_out = _local_mean(echo, tissue, sigma, float(np.mean(echo[tissue])))
    step = echo_in - echo_out
    floor = 0.25 * abs(float(np.mean(echo[core]) - np.mean(echo[tissue]))) + 1e-12
    step = np.where(np.abs(step) < floor, np.copysign(floor, np.where(step == 0, 1.0, step)), step)
    # linear in the echo (its noise averages out over frames and voxels), clipped far out
    membership = np.clip((echo - echo_out) / step, -2.0, 4.0).astype(np.float32)
    membership[(g - median) > 3.0 * (inside - median)] = 0.0
    membership[~(near & allowed)] = 0.0
    return membership


def _otsu(values: np.ndarray) -> float:
    import cv2

    lo, hi = float(values.min()), float(values.max())
    if hi <= lo:
        return hi
    scaled = np.clip((values - lo) * (255.0 / (hi - lo)), 0, 255).astype(np.uint8).reshape(-1, 1)
    t, _ = cv2.threshold(scaled, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return lo + (t + 0.5) * (hi - lo) / 255.0


def _embed(part: np.ndarray, shape: tuple, x: int, y: int) -> np.ndarray:
    out = np.zeros(shape, bool)
    out[y : y + part.shape[0], x : x + part.shape[1]] = part
    return out


def _contrast(image: np.ndarray, mask: np.ndarray, ring: int = 7) -> float:
    """The difference of ``image``'s means inside ``mask`` and in a ring of ``ring`` px around
    it, over the ring's standard deviation."""
    import cv2

    around = image[cv2.dilate(mask.astype(np.uint8), _disc(ring)).astype(bool) & ~mask]
    inside = image[mask]
    if around.size < 2 or inside.size == 0:
        return float("nan")
    return float((inside.mean() - around.mean()) / (around.std() + 1e-9))


def _otsu3(values: np.ndarray, bins: int = 128) -> tuple[float, float]:
    """Otsu's two thresholds splitting ``values`` into three classes (between-class variance
    at its largest, over a ``bins`` histogram)."""
    lo, hi = float(values.min()), float(values.max())
    if hi <= lo:
        return hi, hi
    p, _ = np.histogram(values, bins, (lo, hi))
    p = p / p.sum()
    centres = lo + (np.arange(bins) + 0.5) * (hi - lo) / bins
    w, m = np.cumsum(p), np.cumsum(p * centres)
    i, j = np.meshgrid(np.arange(bins - 2), np.arange(bins - 1), indexing="ij")
    with np.errstate(divide="ignore", invalid="ignore"):
        w0, m0 = w[i], m[i]
        w1, m1 = w[j] - w[i], m[j] - m[i]
        w2, m2 = 1 - w[j], m[-1] - m[j]
        score = m0**2 / w0 + m1**2 / w1 + m2**2 / w2
    score = np.where((j > i) & (w0 > 0) & (w1 > 0) & (w2 > 0), score, -np.inf)
    k = np.unravel_index(int(np.argmax(score)), score.shape)
    edge = lambda n: lo + (n + 1) * (hi - lo) / bins  # noqa: E731
    return edge(k[0]), edge(k[1])


#: the log-intensity spread (dB) of fully developed speckle: 10 log10 of an exponential variable
SPECKLE_DB = 5.57


def _full_scale(raw: np.ndarray, dtype) -> float:
    if dtype == np.uint8:
        return 255.0
    if dtype == np.uint16:
        return 65535.0
    return float(max(raw.max() - min(raw.min(), 0.0), 1e-9))


def compression_of(image: ArrayLike, tissue: ArrayLike) -> tuple[str, float]:
    """How ``image``'s grey levels relate to the echo, judged from its speckle over the
    ``tissue`` pixels (an (H, W) bool mask of plain tissue): ("amplitude", 0) when the grey
    level is the envelope itself (the speckle's spread grows with its mean: standard deviation
    over mean near 0.52 for fully developed speckle, taken when above 0.4), else ("log", dB),
    the log compression's dynamic range over the full grey scale, from the speckle's spread of
    5.57 dB, kept to 30..100 dB. It assumes fully developed speckle that the scanner has not
    smoothed; give ``segment_mass(compression=...)`` the scanner's setting when known."""
    img = np.asarray(image)
    where = np.asarray(tissue, bool)
    values = img[where].astype(np.float64)
    if values.size < 20 or not values.mean() > 0:
        return "log", 60.0
    spread = values.std()
    if spread / values.mean() > 0.4:
        return "amplitude", 0.0
    return "log", float(
        np.clip(SPECKLE_DB * _full_scale(img.astype(np.float32), img.dtype) / max(spread, 1e-9), 30.0, 100.0)
    )


def _compression(
    image: np.ndarray, smoothed: np.ndarray, mask: np.ndarray, gap: int, ring: int, compression
) -> tuple[str, float]:
    """``compression`` as (kind, dB): "auto" judged from ``image``'s speckle in the tissue around
    ``mask`` (:func:`compression_of`)."""
    if compression == "none":
        return "none", 0.0
    if compression == "amplitude":
        return "amplitude", 0.0
    if compression != "auto":
        return "log", float(compression)
    _, band, _, _, tissue = _tissue_ring(smoothed, mask, gap, ring)
    if band.sum() < 20:
        return "none", 0.0
    return compression_of(image, tissue)


def _echo(smoothed: np.ndarray, kind: str, db: float, full_scale: float) -> np.ndarray:
    """The smoothed grey levels as the echo's mean intensity (up to a factor): squared for an
    envelope, exponentiated for log compression of ``db`` over ``full_scale``, as they are for
    "none"."""
    if kind == "none":
        return smoothed
    if kind == "amplitude":
        return smoothed * smoothed
    k = db / full_scale / 10.0
    return np.power(10.0, (smoothed - float(smoothed.max())) * k).astype(np.float32)


def segment_mass(
    image: ArrayLike,
    roi: tuple | None = None,
    polarity: str = "bright",
    smooth: float = 2.0,
    sharpen: float = 1.0,
    threshold: float | None = None,
    min_area: int = 50,
    min_contrast: float = 1.5,
    method: str = "refined",
    compression: "str | float" = "auto",
) -> MassSegmentation:
    """Segments the mass in one B-mode ``image`` (H, W) uint8 / uint16 / float, searching the
    ``roi`` (x, y, width, height) in pixels (the whole image by default). ``polarity``: "bright"
    for a mass that echoes more than its surroundings, "dark" for one that echoes less.

    ``method`` "refined" (the default): found at a coarse scale (a Gaussian of four times
    ``smooth`` px, the high-pass gain ``sharpen`` steepening its edge), cut within the roi at
    Otsu's two-class threshold and at the three-class pair (a shadow beside a dark mass or a
    reflector beside a bright one takes the two-class split for itself), or at ``threshold``
    (of that image scaled to 0..255 in the roi); of the components of at least ``min_area``
    pixels, the one scoring most by how far it stands out of the ring around it, times the
    square root of its area, over its squared distance from the roi's centre in tenths of
    the roi's size. Its boundary is then placed on the image smoothed by ``smooth``: the local
    levels inside the mass and of the tissue around it (following depth, attenuation and
    shadows; shadows and reflectors left out of the tissue), the mask where a pixel is more
    than halfway, twice over; and each pixel's ``membership``, its echo intensity's share of
    the way from the tissue's to the mass's (0 the tissue, 1 the mass, noisy: linear, so it
    averages out over frames). The echo intensity comes from the grey levels by
    ``compression``: "auto" judges it from the tissue's speckle (:func:`compression_of`: an
    envelope shown linearly is squared, log compression of so many dB undone), "amplitude"
    or a dynamic range in dB say it, "none" takes the grey levels as they are. A blurred edge
    lies where the intensity is halfway, so a bright mass's boundary in log-compressed grey
    levels would lie outside it and a dark one's inside. "otsu": the plain baseline, Otsu's
    threshold inside the roi on the image smoothed by ``smooth``, the component nearest the
    roi's centre, filled.

    The mass is found if its ``contrast`` (measured at the coarse scale against the ring
    around it) reaches ``min_contrast``; a frame that does not see it gives found False and an
    empty mask."""
    import cv2

    img = np.asarray(image)
    if img.ndim != 2 or img.dtype.kind not in "uif":
        raise TypeError(f"image must be an (H, W) greyscale array of numbers, got {img.dtype} {img.shape}")
    if polarity not in POLARITIES:
        raise ValueError(f"polarity must be one of {POLARITIES}, got {polarity!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if not (
        compression in ("auto", "none", "amplitude")
        or (
            isinstance(compression, (int, float, np.integer, np.floating))
            and not isinstance(compression, bool)
            and 0 < compression <= 200
        )
    ):
        raise ValueError(
            f"compression must be 'auto', 'none', 'amplitude' or a log compression's dynamic range in dB (0..200], got "
            f"{compression!r}"
        )
    _number("smooth", smooth)
    _number("sharpen", sharpen)
    if not (isinstance(min_contrast, (int, float, np.floating, np.integer)) and np.isfinite(min_contrast)):
        raise ValueError(f"min_contrast must be a finite number, got {min_contrast!r}")
    if isinstance(min_area, bool) or not isinstance(min_area, (int, np.integer)) or min_area < 1:
        raise ValueError(f"min_area must be a whole number of pixels >= 1, got {min_area!r}")
    if threshold is not None and not (
        isinstance(threshold, (int, float, np.floating, np.integer)) and 0 <= threshold <= 255
    ):
        raise ValueError(
            f"threshold must be a number in 0..255 (of the processed image scaled to 0..255), got {threshold!r}"
        )
    x, y, w, h = _rect(roi, img.shape)
    f = img.astype(np.float32)
    if not np.isfinite(f).all():
        raise ValueError("image holds non-finite values")
    raw = f
    if polarity == "dark":
        f = f.max() - f
    inroi = np.zeros(img.shape, bool)
    inroi[y : y + h, x : x + w] = True
    fine = cv2.GaussianBlur(f, (0, 0), float(smooth)) if smooth > 0 else f
    if method == "otsu":
        coarse = fine
    else:
        coarse = blurred = cv2.GaussianBlur(f, (0, 0), 4.0 * float(smooth)) if smooth > 0 else f
        if sharpen > 0:
            wide = cv2.GaussianBlur(coarse, (0, 0), 4.0 * max(4.0 * float(smooth), 1.0))
            coarse = coarse + float(sharpen) * (coarse - wide)
    part = coarse[y : y + h, x : x + w]
    if threshold is not None:
        lo, hi = float(part.min()), float(part.max())
        levels = [lo + threshold * (hi - lo) / 255.0]
    elif method == "otsu":
        levels = [_otsu(part)]
    else:
        # Otsu's two-class threshold and the three-class pair: a shadow beside a dark mass or a
        # reflector beside a bright one takes the two-class split for itself, the mass is a
        # component of the three-class one's lower cut
        levels = [_otsu(part), *_otsu3(part)]
    nothing = MassSegmentation(False, 0, None, float("nan"), 0.0, np.zeros(img.shape, bool))
    candidates = []
    for level in levels:
        binary = (part > level).astype(np.uint8)
        if method != "otsu":
            binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, _disc(1))
        labels, big, areas, centroids = _components(binary, min_area)
        candidates += [(labels == k, a, c) for k, a, c in zip(big, areas, centroids)]
    if not candidates:
        return nothing
    areas = np.array([a for _, a, _ in candidates], float)
    centroids = np.array([c for _, _, c in candidates])
    d = np.linalg.norm(centroids - [w / 2, h / 2], axis=1)
    if method == "otsu":
        best = int(np.argmin(d))
    else:
        # how far each stands out of the ring around it, times its size's square root (a
        # t-statistic's growth), over its squared distance from the centre in tenths of the roi
        standing = np.array([_contrast(coarse, _embed(c, inroi.shape, x, y)) for c, _, _ in candidates])
        score = np.maximum(np.nan_to_num(standing), 0.0) * np.sqrt(areas) / (1.0 + (d / (0.1 * min(w, h))) ** 2)
        best = int(np.argmax(score))
    blob = np.zeros(img.shape, bool)
    blob[y : y + h, x : x + w] = candidates[best][0]
    mask, contour = _filled(blob)
    membership = None
    if method == "refined":
        gap, ring = max(2, int(round(smooth))), max(8, int(round(6 * smooth)))
        allowed = cv2.dilate(inroi.astype(np.uint8), _disc(gap)).astype(bool)
        # the boundary is where the echo's mean intensity is halfway between the mass's and the
        # tissue's (where a blurred edge lies), found through the grey levels' compression
        smoothed = cv2.GaussianBlur(raw, (0, 0), float(smooth)) if smooth > 0 else raw
        kind, db = _compression(img, smoothed, mask, gap, ring, compression)
        echo = _echo(smoothed, kind, db, _full_scale(raw, img.dtype))
        sigma = max(4.0 * float(smooth), 4.0)
        # the mask settled on the grey levels (their noise even on both sides of the edge) ...
        for _ in range(2):
            m = _refine(fine, fine, mask, allowed, gap, ring, sigma)
            if m is None:
                break
            binary = m > 0.5
            count, labels = cv2.connectedComponents(binary.astype(np.uint8), connectivity=8)
            overlap = np.bincount(labels[mask & binary], minlength=count)
            overlap[0] = 0
            if overlap.max() < min_area:
                break
            membership = m
            mask, contour = _filled(labels == int(np.argmax(overlap)))
        if membership is not None:
            # ... the membership then taken on the echo's intensity, around that mask
            if kind != "none":
                membership = _refine(fine, echo, mask, allowed, gap, ring, sigma)
            if membership is not None:
                near = cv2.dilate(mask.astype(np.uint8), _disc(ring)).astype(bool)
                membership = np.where(near, membership, 0.0).astype(np.float32)
    ellipse = None
    if len(contour) >= 5:
        ellipse = cv2.fitEllipse(contour)
    contrast_image = fine if method == "otsu" else blurred
    contrast = _contrast(contrast_image, mask)
    area = int(mask.sum())
    fill = (
        float(area / (np.pi * ellipse[1][0] * ellipse[1][1] / 4))
        if ellipse and ellipse[1][0] * ellipse[1][1] > 0
        else 0.0
    )
    confidence = (
        float(np.clip(contrast / 3.0, 0, 1) * np.clip(min(fill, 1 / max(fill, 1e-9)), 0, 1))
        if np.isfinite(contrast)
        else 0.0
    )
    if not (contrast >= min_contrast):
        return MassSegmentation(False, 0, None, contrast, confidence, np.zeros(img.shape, bool))
    return MassSegmentation(True, area, ellipse, contrast, confidence, mask, contour.reshape(-1, 2), membership)
