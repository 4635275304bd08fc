"""Camera calibration from photos of a ChArUco board."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .detect import gray_image
from .dictionary import dictionary as get_dictionary
from .._repr import summarised
from .._checks import ArrayLike

__all__ = ["CharucoBoard", "calibrate_camera", "Calibration"]


@summarised
@dataclass(frozen=True)
class CharucoBoard:
    """A ChArUco board: ``squares`` (columns, rows), ``square_length`` and ``marker_length`` in
    mm, markers of ``dictionary``."""

    squares: tuple[int, int]
    square_length: float
    marker_length: float
    dictionary: object = "DICT_6X6_250"

    def __post_init__(self):
        c, r = (int(v) for v in self.squares)
        if c < 2 or r < 2:
            raise ValueError(f"a ChArUco board needs at least 2 x 2 squares, got {self.squares}")
        if not (0 < self.marker_length < self.square_length):
            raise ValueError(
                f"marker_length must be in (0, square_length), got {self.marker_length} and {self.square_length}"
            )

    def opencv(self):
        """The board as OpenCV's ``aruco.CharucoBoard``."""
        import cv2

        return cv2.aruco.CharucoBoard(
            (int(self.squares[0]), int(self.squares[1])),
            float(self.square_length),
            float(self.marker_length),
            get_dictionary(self.dictionary),
        )


@summarised
@dataclass(frozen=True)
class Calibration:
    """What :func:`calibrate_camera` found: the camera, the RMS reprojection error (px), and per
    image the number of ChArUco corners used (0: the image was left out)."""

    camera: Camera
    rms: float
    corners: list[int]


def calibrate_camera(images: ArrayLike, board: CharucoBoard, flags: int = 0, min_corners: int = 6) -> Calibration:
    """Calibrates a camera from photos of ``board`` (OpenCV's CharucoDetector, matchImagePoints
    and calibrateCamera). Images with fewer than ``min_corners`` corners are left out; at least
    three usable images are needed."""
    import cv2

    imgs = [gray_image(i) for i in images]
    if not imgs:
        raise ValueError("no images")
    sizes = {i.shape for i in imgs}
    if len(sizes) != 1:
        raise ValueError(f"the images differ in size: {sorted(sizes)}")
    b = board.opencv()
    det = cv2.aruco.CharucoDetector(b)
    obj, img, used = [], [], []
    for im in imgs:
        ch_corners, ch_ids, _, _ = det.detectBoard(im)
        n = 0 if ch_ids is None else len(np.asarray(ch_ids).ravel())
        if n >= min_corners:
            o, p = b.matchImagePoints(ch_corners, ch_ids)
            obj.append(np.asarray(o, np.float32).reshape(-1, 1, 3))
            img.append(np.asarray(p, np.float32).reshape(-1, 1, 2))
        used.append(n if n >= min_corners else 0)
    if len(obj) < 3:
        raise ValueError(f"only {len(obj)} images show at least {min_corners} board corners; calibration needs 3")
    h, w = imgs[0].shape
    rms, k, d, _, _ = cv2.calibrateCamera(obj, img, (w, h), None, None, flags=flags)
    return Calibration(Camera(k, np.asarray(d).ravel(), (w, h)), float(rms), used)
