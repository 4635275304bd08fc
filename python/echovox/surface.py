"""A bone surface model over a triangle mesh (the work runs in Rust, echovox._core)."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from . import _core
from ._checks import as_float_array

__all__ = ["SurfaceModel", "ClosestPoints", "FACE", "EDGE", "VERTEX"]

#: values of ``ClosestPoints.feature``
FACE, EDGE, VERTEX = 0, 1, 2


@dataclass(frozen=True)
class ClosestPoints:
    """Closest points on the surface, one row per query point.

    ``found`` (N,) is False where no surface point lies within the maximum distance or the
    query was not finite; those rows hold NaN, triangle -1 and feature -1. ``distance`` is
    signed: negative behind the surface (against ``normal``). ``feature`` says where on its
    triangle the point fell (FACE, EDGE or VERTEX) and ``normal`` is that feature's unit normal:
    the face normal, or the angle-weighted pseudo-normal of the edge or vertex."""

    points: np.ndarray
    distance: np.ndarray
    triangle: np.ndarray
    feature: np.ndarray
    normal: np.ndarray
    found: np.ndarray


class SurfaceModel:
    """A triangle mesh kept in Rust for exact closest-point queries (a parry BVH over the
    triangles), built once and queried many times.

    ``vertices`` (N, 3) in mm, ``faces`` (M, 3) vertex indices, wound consistently (outward
    normals for a closed bone model: distances are then negative inside the bone). Vertices at
    the same position are merged for the normals; triangles without area are left out of the
    queries and counted in ``degenerate_triangles``."""

    def __init__(self, vertices, faces):
        v = as_float_array(vertices, "vertices", ndim=2)
        if v.shape[1:] != (3,):
            raise ValueError(f"vertices must have shape (N, 3), got {v.shape}")
        try:
            f = np.asarray(faces)
        except Exception as exc:
            raise TypeError(f"faces must be an array of integers: {exc}") from None
        if not np.issubdtype(f.dtype, np.integer):
            raise TypeError(f"faces must be an array of integers, got dtype {f.dtype}")
        if f.ndim != 2 or f.shape[1:] != (3,):
            raise ValueError(f"faces must have shape (M, 3), got {f.shape}")
        if len(f) and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError(f"faces must index vertices 0..{len(v) - 1}, got values {f.min()}..{f.max()}")
        self._core = _core.SurfaceModel(v, np.ascontiguousarray(f, dtype=np.uint32))
        self.vertices = v
        self.faces = f.astype(np.int64)

    @classmethod
    def from_file(cls, path) -> "SurfaceModel":
        """The model of a mesh file (STL ascii or binary, PLY, OBJ; see echovox.io.read_mesh)."""
        from .io.mesh import read_mesh

        mesh = read_mesh(path)
        model = cls(mesh.vertices, mesh.faces)
        model.path = os.fspath(path)
        return model

    @property
    def degenerate_triangles(self) -> int:
        return self._core.degenerate_triangles

    def closest_points(self, points, max_distance: float = np.inf) -> ClosestPoints:
        """The closest surface point to each of the (N, 3) ``points`` within ``max_distance``
        mm (exact: the nearest point over all triangles). Non-finite points are not found,
        never an error. Releases the GIL and runs on all cores; the result does not depend on
        the thread count."""
        p = as_float_array(points, "points", ndim=(1, 2), finite=False)
        single = p.ndim == 1
        p = p.reshape(-1, 3) if p.shape[-1:] == (3,) else None
        if p is None:
            raise ValueError(f"points must have shape (3,) or (N, 3), got {np.shape(points)}")
        try:
            md = float(max_distance)
        except (TypeError, ValueError):
            raise TypeError(f"max_distance must be a number, got {max_distance!r}") from None
        if not md >= 0:
            raise ValueError(f"max_distance must be >= 0, got {max_distance!r}")
        q, d, t, f, n, ok = self._core.closest_points(np.ascontiguousarray(p), md)
        out = ClosestPoints(points=q, distance=d, triangle=t, feature=f, normal=n, found=ok)
        if single:
            out = ClosestPoints(*(a[0] for a in (q, d, t, f, n, ok)))
        return out

    def __repr__(self) -> str:
        return f"SurfaceModel({len(self.vertices)} vertices, {len(self.faces)} triangles)"
