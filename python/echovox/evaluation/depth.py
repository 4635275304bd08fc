"""Depth maps of posed surface models through a camera, and RGB-D depth maps to point clouds
and back. Depths are z-depths in mm (the distance along the camera's optical axis); pixel
centres sit at integer coordinates (OpenCV's convention); NaN marks a pixel without depth."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._checks import ArrayLike, as_float_array
from .._repr import summarised
from ..registration.render import render_models
from ..tracking.camera import Camera

__all__ = ["render_surface", "SurfaceRender", "render_depth", "depth_to_points", "DepthCloud", "points_to_depth"]


@summarised
@dataclass(frozen=True)
class SurfaceRender:
    """What each pixel sees: ``depth`` (H, W) float64 z-depth in mm (NaN for no surface),
    ``target`` (H, W) int32 the index of the (model, pose) pair hit (-1 for none), ``triangle``
    (H, W) int32 the triangle hit, as numbered in that model's faces (-1 for none), and
    ``normal`` (H, W, 3) its unit face normal in the camera frame (NaN for none; None unless
    asked for)."""

    depth: np.ndarray
    target: np.ndarray
    triangle: np.ndarray
    normal: np.ndarray | None

    @property
    def hit(self) -> np.ndarray:
        """(H, W) bool: where a surface was seen."""
        return self.target >= 0


def render_surface(
    camera: Camera, targets: list, max_depth: float | None = None, normals: bool = False
) -> SurfaceRender:
    """Renders the ``targets``, a list of (:class:`echovox.SurfaceModel`, model_to_camera 4x4)
    pairs, into one depth buffer as ``camera`` (an :class:`echovox.tracking.Camera`, its lens
    distortion included) sees them: at each pixel the nearest surface within ``max_depth`` mm
    (then the first target, then the lowest triangle), with its exact depth (the pixel's ray met
    with the triangle's plane in float64). Rasterised in Rust on all cores, GIL released."""
    depth, target, triangle, normal = render_models(camera, targets, max_depth, normals)
    return SurfaceRender(depth, target, triangle, normal)


def render_depth(camera: Camera, targets: list, max_depth: float | None = None) -> np.ndarray:
    """(H, W) float32 z-depth in mm of the ``targets`` (a list of (SurfaceModel,
    model_to_camera) pairs) through ``camera``, the nearest surface at each pixel, NaN where
    none is within ``max_depth``: :func:`render_surface`'s depth, as a depth sensor reports it."""
    return render_models(camera, targets, max_depth, False)[0].astype(np.float32)


@summarised
class DepthCloud(NamedTuple):
    """Points (N, 3) float64 in the camera frame (mm) of the pixels (N, 2) int64 (u, v) that had
    a depth, row by row, and their colours (N, C) when an image was given (else None)."""

    points: np.ndarray
    pixels: np.ndarray
    colours: np.ndarray | None


def _depth_image(depth, camera, name: str = "depth") -> np.ndarray:
    d = np.asarray(depth)
    if d.dtype.kind not in "fiu" or d.ndim != 2:
        raise TypeError(f"{name} must be an (H, W) array of numbers, got {d.dtype} {d.shape}")
    w, h = camera.size
    if d.shape != (h, w):
        raise ValueError(f"{name} is {d.shape[1]} x {d.shape[0]} px but the camera's images are {w} x {h}")
    return d.astype(np.float64, copy=False)


def depth_to_points(
    depth: ArrayLike, camera: Camera, mask: ArrayLike | None = None, colour: ArrayLike | None = None
) -> DepthCloud:
    """The point cloud of a z-depth map (H, W) in mm (NaN, infinite, zero and negative depths
    are no depth, as RGB-D sensors write 0) seen by ``camera``: each pixel's ray (its lens
    distortion included) scaled to its depth; only where ``mask`` (H, W) is True when given;
    with each point's ``colour`` (an (H, W) or (H, W, C) image registered to the depth map)."""
    d = _depth_image(depth, camera)
    ok = np.isfinite(d) & (d > 0)
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != d.shape or m.dtype != bool:
            raise ValueError(
                f"mask must be a boolean array of the depth map's shape {d.shape}, got {m.dtype} {m.shape}"
            )
        ok &= m
    v, u = np.nonzero(ok)
    rays = camera.rays()[v, u]
    z = d[v, u]
    points = np.column_stack([rays[:, 0] * z, rays[:, 1] * z, z])
    colours = None
    if colour is not None:
        c = np.asarray(colour)
        if c.shape[:2] != d.shape or c.ndim not in (2, 3):
            raise ValueError(
                f"colour must be an (H, W) or (H, W, C) image of the depth map's size {d.shape}, got {c.shape}"
            )
        colours = c[v, u].reshape(len(v), -1)
    return DepthCloud(points, np.column_stack([u, v]).astype(np.int64), colours)


def points_to_depth(points: ArrayLike, camera: Camera) -> np.ndarray:
    """(H, W) float32 z-depth map in mm of the (N, 3) ``points`` (camera frame, mm) seen by
    ``camera``: each point at the pixel nearest its projection (lens distortion included), the
    nearest point where several meet; NaN where none does. Points behind the camera or off the
    image are left out. The inverse of :func:`depth_to_points`."""
    p = as_float_array(points, "points", ndim=2, finite=False)
    if p.shape[1:] != (3,):
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    p = p[np.isfinite(p).all(axis=1) & (p[:, 2] > 0)]
    w, h = camera.size
    out = np.full(h * w, np.inf)
    if len(p):
        k = camera.matrix
        x, y = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
        ideal = np.column_stack([k[0, 0] * x + k[0, 1] * y + k[0, 2], k[1, 1] * y + k[1, 2]])
        px = camera.distort_points(ideal) if camera.distorted else ideal
        uv = np.floor(px + 0.5)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        flat = (uv[inside, 1] * w + uv[inside, 0]).astype(np.int64)
        np.minimum.at(out, flat, p[inside, 2])
    out[np.isinf(out)] = np.nan
    return out.reshape(h, w).astype(np.float32)
