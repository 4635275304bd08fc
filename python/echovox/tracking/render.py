"""A synthetic renderer: images of a marker rig or a chessboard at a known pose, as the camera
would see it, for tests, the demo and for judging corner refinements against the truth."""

from __future__ import annotations

import numpy as np

from .camera import Camera
from .rig import MarkerRig
from .._checks import ArrayLike, as_chessboard

__all__ = ["render_rig", "render_chessboard"]


def _marker_frame(c: np.ndarray) -> np.ndarray:
    """MarkerToRig from a marker's corners (OpenCV order): origin at the centre, x from the
    top-left to the top-right corner, y from the bottom-left to the top-left corner."""
    x = c[1] - c[0]
    y = c[0] - c[3]
    x, y = x / np.linalg.norm(x), y / np.linalg.norm(y)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, np.cross(x, y), c.mean(axis=0)
    return m


_RAY_MAPS: dict = {}


def _ray_map(camera: Camera, s: int):
    """For a distorting camera and supersampling ``s``: the ideal-pixel origin (x0, y0) and size
    (cw, ch) of the pinhole canvas that covers every ray of the image, and the remap tables
    giving, for each fine image pixel, the fine canvas position its ray lands on (computed for
    the coarse pixels, which is exact, and interpolated between them, the map being smooth).
    The last camera's tables are kept: renders of a sequence share them."""
    import cv2

    key = (camera.matrix.tobytes(), camera.distortion.tobytes(), camera.size, s)
    if key in _RAY_MAPS:
        return _RAY_MAPS[key]
    w, h = camera.size
    grid = np.stack(np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float)), axis=-1)
    look = camera.undistort_points(grid).astype(np.float32)
    if not np.isfinite(look).all():
        raise ValueError("render_rig: the camera's distortion does not map every pixel to a ray")
    x0, y0 = float(np.floor(look[..., 0].min()) - 2), float(np.floor(look[..., 1].min()) - 2)
    cw, ch = int(np.ceil(look[..., 0].max() - x0)) + 3, int(np.ceil(look[..., 1].max() - y0)) + 3
    if cw * ch > 9 * w * h:
        raise ValueError(
            "render_rig: the camera's distortion spreads its image over more than 3x its size in ideal pixels "
            "(a fisheye-like lens this renderer does not model)"
        )
    fine = cv2.resize(look, (w * s, h * s), interpolation=cv2.INTER_LINEAR)
    fine -= np.array([x0, y0], np.float32)
    fine *= s
    fine += (s - 1) / 2
    maps = (np.ascontiguousarray(fine[..., 0]), np.ascontiguousarray(fine[..., 1]))
    _RAY_MAPS.clear()
    _RAY_MAPS[key] = (x0, y0, cw, ch, maps)
    return _RAY_MAPS[key]


def render_rig(
    camera: Camera,
    rig: MarkerRig,
    rig_to_camera: ArrayLike,
    *,
    background: int = 90,
    quiet_zone: float = 0.2,
    supersample: int = 4,
    blur: float = 0.0,
    noise: float = 0.0,
    light: ArrayLike | None = (0.3, -0.5, 1.0),
    ambient: float = 0.35,
    seed: int | None = None,
) -> np.ndarray:
    """The grey image (uint8, the camera's size) of ``rig`` at ``rig_to_camera`` (4x4, mm):
    each marker facing the camera drawn in its dictionary's bits on a white quiet zone
    ``quiet_zone`` times its side wide, shaded by the angle to a directional ``light`` (the
    direction the light travels, camera frame) over ``ambient``, rendered ``supersample`` times
    finer and area-averaged down (so edges are anti-aliased and sub-pixel exact), then blurred
    (Gaussian ``blur`` px) and noised (Gaussian ``noise`` grey levels). A camera with lens
    distortion sees the pinhole image warped by its distortion (OpenCV's model): each image
    pixel shows the scene along its undistorted ray."""
    import cv2

    m = np.asarray(rig_to_camera, float)
    light_dir = np.asarray(light, float) / np.linalg.norm(light)
    texture_px = 64
    d = rig.aruco_dictionary
    planes = []
    for mid, c in rig.markers.items():
        frame = m @ _marker_frame(c)
        centre, normal = frame[:3, 3], frame[:3, 2]
        if centre[2] <= 0 or np.dot(normal, centre) >= 0:
            continue  # behind the camera, or facing away
        side = float(np.linalg.norm(c[1] - c[0]))
        shade = ambient + (1 - ambient) * max(0.0, -float(np.dot(frame[:3, 2], light_dir)))
        bits = d.markerSize + 2
        cell = texture_px // bits
        img = cv2.aruco.generateImageMarker(d, int(mid), cell * bits, borderBits=1).astype(np.float32)
        pad = int(round(quiet_zone * cell * bits))
        tex = cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255.0)
        n = tex.shape[0]
        span = side * n / (cell * bits)
        # texture sample t (OpenCV coordinates) <-> marker plane x = (t + 0.5) span / n - span / 2
        a = np.array([[span / n, 0, span / 2 / n - span / 2], [0, -span / n, span / 2 - span / 2 / n], [0, 0, 1.0]])
        planes.append((centre[2], tex * shade, a, frame))
    return _render_planes(
        camera, planes, background=background, supersample=supersample, blur=blur, noise=noise, seed=seed
    )


def _render_planes(
    camera: Camera, planes: list, *, background: float, supersample: int, blur: float, noise: float, seed: int | None
) -> np.ndarray:
    """Draws textured planes, far to near: each (depth, texture (n, m) grey levels, the 3x3 map
    from texture samples (x, y, 1) to the plane's (x, y, 1) in mm, PlaneToCamera 4x4)."""
    import cv2

    s = int(supersample)
    if s < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample}")
    w, h = camera.size
    if camera.distorted:
        x0, y0, cw, ch, ray_map = _ray_map(camera, s)
    else:
        x0, y0, cw, ch, ray_map = 0.0, 0.0, w, h, None
    # the supersampled pinhole camera: its pixel (u, v) covers the coarse ideal pixel
    # (u + 0.5) / s - 0.5 + (x0, y0)
    k = camera.matrix.copy()
    k[0, 2] -= x0
    k[1, 2] -= y0
    k[:2] *= s
    k[0, 2] += (s - 1) / 2
    k[1, 2] += (s - 1) / 2
    canvas = np.full((ch * s, cw * s), float(background), np.float32)
    for _, tex, a, frame in sorted(planes, key=lambda t: -t[0]):
        rt = frame[:3, [0, 1, 3]]
        hom = k @ rt @ a
        th, tw = tex.shape
        # drawn only over the plane's bounding box in the canvas
        quad = np.array([[-0.5, -0.5, 1], [tw - 0.5, -0.5, 1], [tw - 0.5, th - 0.5, 1], [-0.5, th - 0.5, 1]]) @ hom.T
        if np.any(quad[:, 2] <= 0):
            continue  # crosses the camera's plane
        quad = quad[:, :2] / quad[:, 2:]
        bx0, by0 = (max(0, int(np.floor(v)) - 2) for v in quad.min(axis=0))
        bx1, by1 = min(cw * s, int(np.ceil(quad[:, 0].max())) + 3), min(ch * s, int(np.ceil(quad[:, 1].max())) + 3)
        if bx1 <= bx0 or by1 <= by0:
            continue
        box = np.array([[1.0, 0, -bx0], [0, 1, -by0], [0, 0, 1]]) @ hom
        roi = (bx1 - bx0, by1 - by0)
        warped = cv2.warpPerspective(
            tex, box, roi, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0
        )
        mask = cv2.warpPerspective(
            np.ones_like(tex), box, roi, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0
        )
        under = canvas[by0:by1, bx0:bx1]
        canvas[by0:by1, bx0:bx1] = np.where(mask > 0, mask * np.maximum(warped, 0) + (1 - mask) * under, under)
    if ray_map is not None:
        # each fine image pixel samples the fine pinhole canvas where its ray lands
        canvas = cv2.remap(
            canvas,
            ray_map[0],
            ray_map[1],
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=float(background),
        )
    out = cv2.resize(canvas, (w, h), interpolation=cv2.INTER_AREA) if s > 1 else canvas
    if blur > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur)
    if noise > 0:
        out = out + np.random.default_rng(seed).normal(scale=noise, size=out.shape)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def render_chessboard(
    camera: Camera,
    board: tuple,
    board_to_camera: ArrayLike,
    *,
    background: int = 90,
    margin: float = 1.0,
    supersample: int = 4,
    blur: float = 0.0,
    noise: float = 0.0,
    light: ArrayLike | None = (0.3, -0.5, 1.0),
    ambient: float = 0.35,
    seed: int | None = None,
) -> np.ndarray:
    """The grey image (uint8) of a chessboard at ``board_to_camera`` (4x4, mm), the other
    arguments as for :func:`render_rig`. ``board`` = (inner corners per row, inner corners per
    column, square size in mm); the board frame has its origin at the first inner corner, x
    along a row of corners, y down a column, z = x cross y, so corner (row i, column j) is at
    (j, i, 0) x square. The square beyond the first corner (towards -x, -y) is black; the board
    has a white border ``margin`` squares wide."""
    cols, rows, square = as_chessboard(board)
    n_x, n_y = cols + 1, rows + 1  # squares
    px = 16
    cells = (np.add.outer(np.arange(n_y), np.arange(n_x)) % 2).astype(np.float32)  # 0 = black at (0, 0)
    tex = np.kron(cells, np.ones((px, px), np.float32)) * 255.0
    pad = int(round(margin * px))
    tex = np.pad(tex, pad, constant_values=255.0)
    m = np.asarray(board_to_camera, float)
    light_dir = np.asarray(light, float) / np.linalg.norm(light)
    shade = ambient + (1 - ambient) * max(0.0, -float(np.dot(m[:3, 2], light_dir)))
    step = square / px
    # texture sample t <-> board x = (t + 0.5) step - (pad + px) step  (the first inner corner at 0)
    off = (pad + px) * step - 0.5 * step
    a = np.array([[step, 0, -off], [0, step, -off], [0, 0, 1.0]])
    planes = [(m[2, 3], tex * shade, a, m)]
    return _render_planes(
        camera, planes, background=background, supersample=supersample, blur=blur, noise=noise, seed=seed
    )
