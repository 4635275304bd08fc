"""Plain ArUco marker detection (OpenCV's ArucoDetector), with the corner refinement chosen by
name."""

from __future__ import annotations

import numpy as np

from .dictionary import dictionary as get_dictionary
from .._checks import ArrayLike
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # names used in annotations only
    from ..tracking.camera import Camera
    import cv2

__all__ = ["detect_markers", "REFINEMENTS", "detector_parameters", "refine_corners"]

#: corner refinements by name: OpenCV's CORNER_REFINE_*, and "edges", echovox's own (the
#: marker's sides located where the gradient peaks, lines fitted, corners where they cross)
REFINEMENTS = ("none", "subpix", "contour", "apriltag", "edges")
#: edge points per side for "edges" (enough that each inner cell holds a few)
EDGE_SAMPLES = 40


def detector_parameters(refine: str = "none"):
    """OpenCV DetectorParameters with the corner refinement ``refine``."""
    import cv2

    if refine not in REFINEMENTS:
        raise ValueError(f"refine must be one of {REFINEMENTS}, got {refine!r}")
    p = cv2.aruco.DetectorParameters()
    # "edges" refines OpenCV's unrefined corners afterwards (see refine_corners)
    p.cornerRefinementMethod = getattr(cv2.aruco, f"CORNER_REFINE_{'NONE' if refine == 'edges' else refine.upper()}")
    return p


def refine_corners(gray, found: dict, refine: str, camera=None, dictionary=None) -> dict:
    """Detected corners {id: (4, 2)} after echovox's own refinement when ``refine`` is "edges"
    (OpenCV's refinements are applied by the detector itself); with a distorting ``camera``
    the sides are fitted in its ideal pixels, where they are straight; with the markers'
    ``dictionary`` (cv2.aruco.Dictionary) each side is measured beside its black inner cells."""
    if refine != "edges":
        return found
    from .edges import marker_bits, refine_edges_many

    if not found:
        return found
    bits = None if dictionary is None else np.stack([marker_bits(dictionary, i) for i in found])
    refined = refine_edges_many(gray, np.stack(list(found.values())), camera, samples=EDGE_SAMPLES, bits=bits)
    return dict(zip(found, refined))


def gray_image(image) -> np.ndarray:
    """A camera image as one 8-bit channel (OpenCV's detector works on grey levels)."""
    import cv2

    a = np.asarray(image)
    if a.dtype == np.uint16:
        a = (a >> 8).astype(np.uint8)
    if a.dtype != np.uint8:
        raise TypeError(f"image must be uint8 or uint16 (a camera image), got {a.dtype}")
    if a.ndim == 3 and a.shape[2] in (3, 4):
        return cv2.cvtColor(a, cv2.COLOR_BGR2GRAY if a.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if a.ndim == 3 and a.shape[2] == 1:
        return a[:, :, 0]
    if a.ndim != 2:
        raise ValueError(f"image must have shape (H, W) or (H, W, 1|3|4), got {a.shape}")
    return a


def detect_markers(
    image: ArrayLike,
    dictionary: str | cv2.aruco.Dictionary,
    refine: str = "none",
    parameters: cv2.aruco.DetectorParameters | None = None,
    camera: Camera | None = None,
) -> dict[int, np.ndarray]:
    """The markers of ``dictionary`` (a name, a file or a cv2.aruco.Dictionary) in ``image``
    (BGR or grey, uint8 or uint16): {marker id: (4, 2) corners in pixels, OpenCV order}, with
    the corner ``refine``-ment ("none" as OpenCV's default, "subpix", "contour", "apriltag", or
    "edges", echovox's own, which fits the sides in ideal pixels when given the ``camera`` and
    its lens distorts). A marker seen twice keeps its first detection."""
    import cv2

    params = parameters if parameters is not None else detector_parameters(refine)
    d = get_dictionary(dictionary)
    det = cv2.aruco.ArucoDetector(d, params)
    gray = gray_image(image)
    return refine_corners(gray, detected(det, gray), refine if parameters is None else "none", camera, d)


def detected(detector, gray) -> dict[int, np.ndarray]:
    """OpenCV's detections as {marker id: (4, 2) corners}, reshaped whatever the OpenCV
    version returns (1-D or 2-D ids); a marker seen twice keeps its first detection."""
    corners, ids, _ = detector.detectMarkers(gray)
    out: dict[int, np.ndarray] = {}
    if ids is None:
        return out
    for c, i in zip(corners, np.asarray(ids).ravel()):
        out.setdefault(int(i), np.asarray(c, float).reshape(4, 2))
    return out
