"""Depth maps of posed surface models through a camera (the work runs in Rust): the shared core
of :meth:`SurfaceModel.render_depth` and :func:`echovox.evaluation.render_surface`."""

from __future__ import annotations

import numpy as np

from .. import _core
from .._checks import as_poses


# the last camera's pixel grid (its pixels sorted for rasterisation, with their rays)
_GRIDS: dict = {}


def pixel_grid(camera):
    """The engine's pixel grid of an :class:`echovox.tracking.Camera` (the last one is kept: the
    frames of a sequence share it)."""
    try:
        matrix, distortion, size, distorted = camera.matrix, camera.distortion, camera.size, camera.distorted
    except AttributeError:
        raise TypeError(f"camera must be an echovox.tracking.Camera, got {type(camera).__name__}") from None
    key = (matrix.tobytes(), distortion.tobytes(), size)
    if _GRIDS.get("key") != key:
        k = (float(matrix[0, 0]), float(matrix[1, 1]), float(matrix[0, 2]), float(matrix[1, 2]), float(matrix[0, 1]))
        rays = camera.rays().reshape(-1, 2) if distorted else None
        grid = _core.PixelGrid(size[0], size[1], k, rays)
        _GRIDS.clear()
        _GRIDS.update(key=key, grid=grid)
    return _GRIDS["grid"]


def render_models(camera, targets, max_depth: float | None, normals: bool):
    """(depth float64, target int32, triangle int32, normals or None) of the (model,
    model_to_camera) pairs; the nearest surface wins, then the first target, then the lowest
    triangle."""
    from .surface import SurfaceModel

    try:
        pairs = [(m, p) for m, p in targets]
    except (TypeError, ValueError):
        raise TypeError("targets must be a list of (SurfaceModel, model_to_camera) pairs") from None
    if not pairs:
        raise ValueError("targets must hold at least one (SurfaceModel, model_to_camera) pair")
    for i, (m, _) in enumerate(pairs):
        if not isinstance(m, SurfaceModel):
            raise TypeError(f"targets[{i}] must pair a SurfaceModel with its pose, got {type(m).__name__}")
    poses = []
    for i, (_, p) in enumerate(pairs):
        m, single = as_poses(p, f"targets[{i}]'s model_to_camera")
        if not single:
            raise ValueError(f"targets[{i}]'s model_to_camera must be one 4x4 pose, got shape {m.shape}")
        poses.append(m[0])
    poses = np.stack(poses)
    if max_depth is None:
        max_depth = np.inf
    if not (isinstance(max_depth, (int, float, np.floating, np.integer)) and max_depth > 0):
        raise ValueError(f"max_depth must be a number > 0 mm (or None), got {max_depth!r}")
    return _core.render_depth(
        [m._core for m, _ in pairs], np.ascontiguousarray(poses), pixel_grid(camera), float(max_depth), bool(normals)
    )
