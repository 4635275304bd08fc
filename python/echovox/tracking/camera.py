"""A pinhole camera with OpenCV's distortion model: intrinsics, distortion and image size,
read and written as OpenCV FileStorage (YAML/JSON) files."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._checks import as_float_array
from ..io.errors import FormatError
from .._repr import summarised
from .._checks import ArrayLike, PathLike

__all__ = ["Camera"]

DISTORTION_LENGTHS = (0, 4, 5, 8, 12, 14)
# the last camera's rays (Camera.rays)
_RAYS: dict = {}


@summarised
@dataclass(frozen=True)
class Camera:
    """``matrix`` (3, 3) intrinsics in pixels, ``distortion`` OpenCV coefficients (k1, k2, p1,
    p2[, k3[, k4, k5, k6[, s1..s4[, tx, ty]]]]), ``size`` (width, height) in pixels."""

    matrix: np.ndarray
    distortion: np.ndarray
    size: tuple[int, int]

    def __post_init__(self):
        m = as_float_array(self.matrix, "matrix", ndim=2)
        if m.shape != (3, 3) or not (m[0, 0] > 0 and m[1, 1] > 0) or np.any(m[2] != [0, 0, 1]) or m[1, 0] != 0:
            raise ValueError(
                f"matrix must be a 3x3 camera matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, got "
                f"{m.tolist()}"
            )
        d = as_float_array(self.distortion, "distortion").ravel()
        if len(d) not in DISTORTION_LENGTHS:
            raise ValueError(f"distortion must hold {DISTORTION_LENGTHS[1:]} coefficients (or none), got {len(d)}")
        try:
            w, h = (int(v) for v in self.size)
        except (TypeError, ValueError):
            raise TypeError(f"size must be (width, height), got {self.size!r}") from None
        if w <= 0 or h <= 0:
            raise ValueError(f"size must be positive (width, height), got {self.size!r}")
        object.__setattr__(self, "matrix", m)
        object.__setattr__(self, "distortion", d)
        object.__setattr__(self, "size", (w, h))

    @property
    def focal(self) -> tuple[float, float]:
        """(fx, fy) in pixels."""
        return float(self.matrix[0, 0]), float(self.matrix[1, 1])

    @property
    def centre(self) -> tuple[float, float]:
        """The principal point (cx, cy) in pixels."""
        return float(self.matrix[0, 2]), float(self.matrix[1, 2])

    @property
    def distorted(self) -> bool:
        """Whether the lens distortion is not zero (ideal and image pixels differ)."""
        return bool(np.any(self.distortion != 0))

    def undistort_points(self, points: ArrayLike) -> np.ndarray:
        """Image pixels (..., 2) of this camera mapped to ideal pixels: where a pinhole camera
        with the same matrix and no distortion would see the same rays (straight lines in the
        scene are straight there). Iterated to convergence (OpenCV's default stops after five
        steps, which leaves errors towards the corners of a strongly distorted image)."""
        import cv2

        p = np.asarray(points, np.float64)
        if not self.distorted:
            return p.copy()
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 50, 1e-10)
        out = cv2.undistortPoints(p.reshape(-1, 1, 2), self.matrix, self.distortion, P=self.matrix, criteria=crit)
        return out.reshape(p.shape)

    def distort_points(self, points: ArrayLike) -> np.ndarray:
        """Ideal pixels (..., 2) mapped to this camera's image pixels (the inverse of
        :meth:`undistort_points`, exact: OpenCV's forward distortion model)."""
        import cv2

        p = np.asarray(points, np.float64)
        if not self.distorted:
            return p.copy()
        flat = p.reshape(-1, 2)
        rays = np.column_stack([flat, np.ones(len(flat))]) @ np.linalg.inv(self.matrix).T
        out, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), self.matrix, self.distortion)
        return out.reshape(p.shape)

    def rays(self) -> np.ndarray:
        """(H, W, 2) the ray of each pixel centre (pixel centres at integer coordinates,
        OpenCV's convention): (x, y) for the ray (x, y, 1) in the camera frame, through the lens
        distortion (:meth:`undistort_points`) when there is any. The last camera's rays are
        kept (a sequence of renders shares them); the array is read-only."""
        key = (self.matrix.tobytes(), self.distortion.tobytes(), self.size)
        if _RAYS.get("key") != key:
            w, h = self.size
            grid = np.stack(np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64)), axis=-1)
            ideal = self.undistort_points(grid) if self.distorted else grid
            (fx, s, cx), (fy, cy) = self.matrix[0], self.matrix[1, 1:]
            y = (ideal[..., 1] - cy) / fy
            rays = np.ascontiguousarray(np.stack([(ideal[..., 0] - cx - s * y) / fx, y], axis=-1))
            if not np.isfinite(rays).all():
                raise ValueError("the camera's distortion does not map every pixel to a ray")
            rays.flags.writeable = False
            _RAYS.clear()
            _RAYS.update(key=key, rays=rays)
        return _RAYS["rays"]

    def check_image(self, image: ArrayLike) -> np.ndarray:
        """``image`` as an array this camera took: (H, W) or (H, W, 3|4) uint8/uint16 of the
        camera's size, or a clear error."""
        a = np.asarray(image)
        if a.dtype not in (np.uint8, np.uint16):
            raise TypeError(f"image must be uint8 or uint16 (a camera image), got {a.dtype}")
        if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (1, 3, 4)):
            raise ValueError(f"image must have shape (H, W) or (H, W, 1|3|4), got {a.shape}")
        if (a.shape[1], a.shape[0]) != self.size:
            raise ValueError(
                f"image is {a.shape[1]} x {a.shape[0]} px but the camera was calibrated at {self.size[0]} x "
                f"{self.size[1]}"
            )
        return a

    # --- files ---------------------------------------------------------------------------

    @classmethod
    def read(cls, path: PathLike, size: tuple[int, int] | None = None) -> "Camera":
        """An OpenCV FileStorage calibration (YAML, XML or JSON, read by echovox's own parser:
        :mod:`echovox.tracking.storage`) with ``camera_matrix`` (or
        ``cameraMatrix``), ``distortion_coefficients`` (or ``dist_coeffs``/``distCoeffs``) and
        ``image_width``/``image_height`` (or ``image_size``); ``size`` (width, height) for files
        that do not say it."""
        from .storage import read_storage

        p = Path(path)
        if not p.is_file():
            raise FormatError(p, None, "no such camera file")
        nodes = read_storage(p)

        def first(*names):
            for n in names:
                if n in nodes:
                    return n, nodes[n]
            return None, None

        name, matrix = first("camera_matrix", "cameraMatrix", "K")
        if matrix is None:
            raise FormatError(p, "camera_matrix", "missing")
        if not isinstance(matrix, np.ndarray):
            raise FormatError(p, name, "not a matrix")
        dname, dist = first("distortion_coefficients", "dist_coeffs", "distCoeffs", "D")
        if dist is None:
            dist = np.zeros(5)
        elif not isinstance(dist, (np.ndarray, list)):
            raise FormatError(p, dname, "not a matrix or a sequence of numbers")
        _, width = first("image_width")
        _, height = first("image_height")
        if width is not None and height is not None:
            dims = [width, height]
        else:
            sname, dims = first("image_size", "imageSize")
            if dims is None and size is None:
                raise FormatError(
                    p, "image_width", "missing (image_width and image_height, or image_size): give size=(width, height)"
                )
        if dims is not None:
            try:
                values = np.ravel(np.asarray(dims, dtype=float))[:2]
                if (
                    values.size != 2
                    or not np.all((values >= 1) & (values <= 1 << 16))
                    or np.any(values != np.round(values))
                ):
                    raise ValueError
            except (TypeError, ValueError):
                raise FormatError(
                    p, "image_width", f"the image size must be two whole numbers of pixels, got {dims!r}"
                ) from None
            size = (int(values[0]), int(values[1]))
        try:
            return cls(matrix, np.asarray(dist, dtype=float), size)
        except (TypeError, ValueError) as exc:
            raise FormatError(p, name, str(exc)) from None

    def write(self, path: PathLike) -> None:
        """Writes the tutorial layout (``image_width``, ``image_height``, ``camera_matrix``,
        ``distortion_coefficients``); YAML or JSON by the suffix."""
        import cv2

        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        if not fs.isOpened():
            raise OSError(f"cannot write {path}")
        fs.write("image_width", int(self.size[0]))
        fs.write("image_height", int(self.size[1]))
        fs.write("camera_matrix", self.matrix)
        fs.write("distortion_coefficients", self.distortion.reshape(1, -1))
        fs.release()

    @classmethod
    def from_realsense(cls, intrinsics: dict) -> "Camera":
        """From a RealSense-style intrinsics dict: ``fx``, ``fy``, ``ppx``, ``ppy``, ``width``,
        ``height`` and ``coeffs`` (Brown-Conrady k1, k2, p1, p2, k3; "inverse_brown_conrady" and
        other models are refused rather than misread)."""
        need = ("fx", "fy", "ppx", "ppy", "width", "height")
        missing = [k for k in need if k not in intrinsics]
        if missing:
            raise ValueError(f"RealSense intrinsics lack {missing}")
        model = str(intrinsics.get("model", "brown_conrady")).lower().replace(" ", "_")
        if model not in ("brown_conrady", "none", "distortion.brown_conrady", "distortion.none"):
            raise ValueError(
                f"distortion model {intrinsics.get('model')!r} is not OpenCV's; only brown_conrady (or none) maps "
                f"directly"
            )
        m = np.array(
            [[intrinsics["fx"], 0, intrinsics["ppx"]], [0, intrinsics["fy"], intrinsics["ppy"]], [0, 0, 1]], float
        )
        coeffs = np.asarray(intrinsics.get("coeffs", [0, 0, 0, 0, 0]), float)
        return cls(m, coeffs, (int(intrinsics["width"]), int(intrinsics["height"])))

    @classmethod
    def from_matrix_file(cls, path: PathLike, size: tuple[int, int] | None) -> "Camera":
        """A plain-text calibration: three rows of the camera matrix, then one row of
        distortion coefficients (the scikit-surgery layout), for images of ``size`` (w, h)."""
        p = Path(path)
        try:
            rows = [[float(v) for v in line.split()] for line in p.read_text().splitlines() if line.strip()]
        except (OSError, ValueError) as exc:
            raise FormatError(p, None, f"cannot read a matrix: {exc}") from None
        if len(rows) < 3 or any(len(r) != 3 for r in rows[:3]):
            raise FormatError(p, "line 1", "expected three rows of three numbers (the camera matrix)")
        try:
            return cls(np.array(rows[:3]), np.array(rows[3] if len(rows) > 3 else []), size)
        except (TypeError, ValueError) as exc:
            raise FormatError(p, None, str(exc)) from None
