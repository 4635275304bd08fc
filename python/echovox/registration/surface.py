"""A bone surface model over a triangle mesh (the work runs in Rust, echovox._core)."""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import _core
from .._checks import as_float_array
from .._repr import summarised
from .._checks import ArrayLike, PathLike

if TYPE_CHECKING:
    from ..tracking.camera import Camera

__all__ = ["SurfaceModel", "ClosestPoints", "NearestVertices", "RayHits", "BandStats", "FACE", "EDGE", "VERTEX"]

#: values of ``ClosestPoints.feature``
FACE, EDGE, VERTEX = 0, 1, 2


@summarised
@dataclass(frozen=True)
class ClosestPoints:
    """Closest points on the surface, one row per query point.

    ``found`` (N,) is False where no surface point lies within the maximum distance or the
    query was not finite; those rows hold NaN, triangle -1 and feature -1. ``distance`` is
    signed: negative behind the surface (against ``normal``). ``feature`` says where on its
    triangle the point fell (FACE, EDGE or VERTEX) and ``normal`` is that feature's unit normal:
    the face normal, or the angle-weighted pseudo-normal of the edge or vertex.
    ``smooth_normal`` is the normal of the smooth surface the mesh samples, which
    :func:`echovox.icp` uses for its tangent planes: the triangle's corner normals (at each
    corner, the angle-weighted normals of the triangles there that meet this one at less than
    30 degrees, so that a creased model such as a box keeps its flat faces flat) interpolated
    barycentrically at the point and normalised."""

    points: np.ndarray
    distance: np.ndarray
    triangle: np.ndarray
    feature: np.ndarray
    normal: np.ndarray
    found: np.ndarray
    smooth_normal: np.ndarray


@summarised
@dataclass(frozen=True)
class NearestVertices:
    """The nearest model vertex to each query point (the fast, approximate correspondence):
    ``vertex`` (N,) indexes the model's vertices (the first of those at that position; -1 where
    nothing lies within the maximum distance or the query was not finite), ``normal`` is the
    vertex's angle-weighted pseudo-normal."""

    points: np.ndarray
    distance: np.ndarray
    vertex: np.ndarray
    normal: np.ndarray
    found: np.ndarray


@summarised
@dataclass(frozen=True)
class RayHits:
    """Where rays first meet the surface, one row per ray: ``found`` (N,) is False for rays
    that meet nothing within the maximum distance (or are not finite, or have a zero
    direction); those rows hold NaN and triangle -1. ``distance`` is measured along the unit
    direction, ``normal`` is the hit triangle's unit face normal and ``front`` says whether the
    ray met its front (travelling against the normal)."""

    points: np.ndarray
    distance: np.ndarray
    triangle: np.ndarray
    normal: np.ndarray
    front: np.ndarray
    found: np.ndarray


@summarised
@dataclass(frozen=True)
class BandStats:
    """What a model's narrow band holds (see :class:`SurfaceModel`): its settings (``reach``,
    ``cell`` in mm, ``memory_limit`` in bytes, ``build_after`` queries), its blocks of 8 x 8 x 8 cells (``blocks`` in
    all,
    ``blocks_built`` so far, ``blocks_over_budget`` built but not kept for the memory limit),
    the ``cells`` of the built blocks within the band, the triangles they list
    (``candidates`` in all, ``max_candidates`` in one cell) and the ``bytes`` they take."""

    reach: float
    cell: float
    memory_limit: int
    build_after: int
    blocks: int
    blocks_built: int
    blocks_over_budget: int
    cells: int
    candidates: int
    max_candidates: int
    bytes: int

    @property
    def mean_candidates(self) -> float:
        """Triangles listed per cell, on average."""
        return self.candidates / self.cells if self.cells else 0.0


#: The narrow band's default memory limit, bytes.
BAND_MEMORY = 1 << 30

#: Queries of a band block answered by the tree before the block is built (in the background).
#: On the VHF tibia a block takes about as long to build as this many queries save when the
#: band rather than the tree answers them (benches/band.py), so that the builds never cost more
#: than twice what they could save, and a call that reaches a block a few times never waits.
BAND_BUILD_AFTER = 2048


def mesh_arrays(vertices: ArrayLike, faces: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Checked (N, 3) float64 vertices and (M, 3) integer faces indexing them (ValueError or
    TypeError naming the fault)."""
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
    return v, f


class SurfaceModel:
    """A triangle mesh kept in Rust for exact closest-point queries, built once and queried many
    times.

    ``vertices`` (N, 3) in mm, ``faces`` (M, 3) vertex indices, wound consistently (outward
    normals for a closed bone model: distances are then negative inside the bone). Vertices at
    the same position are merged for the normals; triangles without area are left out of the
    queries and counted in ``degenerate_triangles``.

    Closest points come from a narrow band around the surface: cubic cells of ``band_cell`` mm
    (default: the mesh's mean edge length) covering every point within ``band`` mm of the
    surface, each listing the few triangles that can be closest to some point in it; a query
    is one cell lookup and exact tests of those triangles (most ruled out by a bound stored with
    each). Points outside the band, and every point with ``band=None``, descend a bounding-box
    tree over the triangles (split along their Morton curve). Both give the same answer bit for
    bit. The band is built block by block (8 x 8 x 8 cells): a block once queries have asked for
    it ``band_build_after`` times (the tree answers them until then; the block is built by a
    thread of the band's own, so no query waits for it; 0 builds a block at its first query,
    which waits), or all at once, on all cores, by :meth:`build_band` (for the band's full speed
    from the first query on). It keeps at most ``band_memory`` bytes (blocks beyond it are
    answered by the tree). Ray casts use parry's BVH, built on the first ray cast.

    Smaller cells list fewer triangles and answer sooner, for more memory and a longer build:
    on the VHF tibia, cells of 0.7 times the mean edge make ICP calls and the tracker 8-30%
    faster once built, for 1.75 times the memory and twice the build (benches/band.py
    --cells), paid in the background (or by :meth:`build_band`).

    The model itself is made in about 0.1 s for the tibia's 59,456 triangles; the kd-tree of
    its vertices (for :meth:`nearest_vertices` and vertex ICP) on their first query."""

    def __init__(
        self,
        vertices: ArrayLike,
        faces: ArrayLike,
        band: float | None = 5.0,
        band_cell: float | None = None,
        band_memory: int = BAND_MEMORY,
        band_build_after: int = BAND_BUILD_AFTER,
    ):
        v, f = mesh_arrays(vertices, faces)
        options = _band_options(band, band_cell, band_memory, band_build_after, len(f))
        self._core = _core.SurfaceModel(v, np.ascontiguousarray(f, dtype=np.uint32), options)
        self.vertices = v
        self.faces = f.astype(np.int64)

    @classmethod
    def from_file(
        cls,
        path: PathLike,
        band: float | None = 5.0,
        band_cell: float | None = None,
        band_memory: int = BAND_MEMORY,
        band_build_after: int = BAND_BUILD_AFTER,
    ) -> "SurfaceModel":
        """The model of a mesh file (STL ascii or binary, PLY, OBJ; see echovox.io.read_mesh);
        the band settings as for the constructor."""
        from ..io.mesh import read_mesh

        mesh = read_mesh(path)
        model = cls(
            mesh.vertices,
            mesh.faces,
            band=band,
            band_cell=band_cell,
            band_memory=band_memory,
            band_build_after=band_build_after,
        )
        model.path = os.fspath(path)
        return model

    @classmethod
    def from_points(cls, points: ArrayLike, normals: ArrayLike) -> "SurfaceModel":
        """The model of a plain point cloud with normals (N, 3) each, e.g. a reconstructed
        ultrasound or RGB-D surface: its points are the model's vertices (``faces`` is empty),
        kept in a kd-tree for :meth:`nearest_vertices` and for :func:`echovox.icp` with
        ``correspondence="vertex"``. Closest points on a surface and ray casts need triangles
        and raise ValueError here. Normals are made unit length; zero or non-finite ones raise."""
        p = as_float_array(points, "points", ndim=2)
        n = as_float_array(normals, "normals", ndim=2)
        if p.shape[1:] != (3,) or n.shape[1:] != (3,):
            raise ValueError(f"points and normals must have shape (N, 3), got {p.shape} and {n.shape}")
        model = cls.__new__(cls)
        model._core = _core.SurfaceModel.from_points(p, n)
        model.vertices = p
        model.faces = np.zeros((0, 3), dtype=np.int64)
        return model

    @property
    def has_surface(self) -> bool:
        """Whether the model has triangles (False for one made :meth:`from_points`)."""
        return self._core.has_surface

    def build_band(self) -> BandStats | None:
        """Builds the whole narrow band now, on all cores (GIL released), rather than block by
        block as queries reach it; what it holds, or None for a model without a band."""
        return self._band_stats(self._core.build_band())

    @property
    def band_stats(self) -> BandStats | None:
        """What the band's blocks built so far hold, or None for a model without a band."""
        return self._band_stats(self._core.band_stats)

    def _band_stats(self, counts) -> BandStats | None:
        options = self._core.band_options
        return None if counts is None or options is None else BandStats(*options, *counts)

    @functools.cached_property
    def distinct_vertices(self) -> np.ndarray:
        """The distinct vertex positions (K, 3), sorted (STL files repeat each vertex for every
        triangle)."""
        return np.unique(self.vertices, axis=0)

    @property
    def degenerate_triangles(self) -> int:
        """Zero-area triangles of the mesh, left out of every query."""
        return self._core.degenerate_triangles

    def closest_points(self, points: ArrayLike, max_distance: float = np.inf) -> ClosestPoints:
        """The closest surface point to each of the (N, 3) ``points`` within ``max_distance``
        mm (exact: the nearest point over all triangles). Non-finite points are not found,
        never an error. Releases the GIL and runs on all cores; the result does not depend on
        the thread count."""
        p, single = _rows(points, "points")
        return _result(ClosestPoints, self._core.closest_points(p, _max_distance(max_distance)), single)

    def nearest_vertices(self, points: ArrayLike, max_distance: float = np.inf) -> NearestVertices:
        """The nearest vertex to each of the (N, 3) ``points`` within ``max_distance`` mm, from a
        kd-tree over the distinct vertex positions (faster than ``closest_points``; exact only at
        the vertices). Releases the GIL and runs on all cores."""
        p, single = _rows(points, "points")
        return _result(NearestVertices, self._core.nearest_vertices(p, _max_distance(max_distance)), single)

    def render_depth(self, camera: "Camera", model_to_camera: ArrayLike, max_depth: float | None = None) -> np.ndarray:
        """(H, W) float32 z-depth in mm of the surface posed by ``model_to_camera`` (4x4
        ModelToCamera) as ``camera`` (an :class:`echovox.tracking.Camera`, its distortion
        included) sees it, NaN where no surface is within ``max_depth``. Pixel centres sit at
        integer coordinates (OpenCV's convention); each depth is exact (the pixel's ray met with
        the triangle's plane in float64). Several models in one depth buffer, triangle ids and
        normals: :func:`echovox.evaluation.render_surface`. Releases the GIL, runs on all cores."""
        from .render import render_models

        return render_models(camera, [(self, model_to_camera)], max_depth, False)[0].astype(np.float32)

    def raycast(
        self, origins: ArrayLike, directions: ArrayLike, max_distance: float = np.inf, cull_back_faces: bool = False
    ) -> RayHits:
        """The first point where each ray (origins and directions (N, 3) or (3,), directions of
        any non-zero length; one origin or one direction is shared by all rays) meets the surface
        within ``max_distance`` mm: for A-mode beams and depth maps. With ``cull_back_faces``
        triangles met from behind are passed through. Releases the GIL and runs on all cores."""
        (o, one_o), (d, one_d) = _rows(origins, "origins"), _rows(directions, "directions")
        if len(o) != len(d) and 1 in (len(o), len(d)):
            o, d = (np.ascontiguousarray(a) for a in np.broadcast_arrays(o, d))
        if o.shape != d.shape:
            raise ValueError(f"origins and directions must pair up, got {o.shape} and {d.shape}")
        out = self._core.raycast(o, d, _max_distance(max_distance), bool(cull_back_faces))
        return _result(RayHits, out, one_o and one_d)

    def __repr__(self) -> str:
        return f"SurfaceModel({len(self.vertices)} vertices, {len(self.faces)} triangles)"


def _band_options(band, cell, memory, build_after, n_faces) -> tuple[float, float, int, int] | None:
    """The engine's (reach, cell or 0 for the mean edge, memory limit, build after), checked."""
    if band is None or n_faces == 0:
        return None
    try:
        reach = float(band)
        size = 0.0 if cell is None else float(cell)
    except (TypeError, ValueError):
        raise TypeError(f"band and band_cell must be numbers (mm) or None, got {band!r} and {cell!r}") from None
    if not (np.isfinite(reach) and reach >= 0):
        raise ValueError(f"band must be a finite distance >= 0 mm or None, got {band!r}")
    if cell is not None and not (np.isfinite(size) and size > 0):
        raise ValueError(f"band_cell must be a finite size > 0 mm or None, got {cell!r}")
    if isinstance(memory, bool) or not isinstance(memory, (int, np.integer)) or memory < 0:
        raise ValueError(f"band_memory must be a number of bytes >= 0, got {memory!r}")
    if isinstance(build_after, bool) or not isinstance(build_after, (int, np.integer)) or not 0 <= build_after < 2**32:
        raise ValueError(f"band_build_after must be a number of queries from 0 to 2**32 - 1, got {build_after!r}")
    return reach, size, int(memory), int(build_after)


def _rows(points, name: str) -> tuple[np.ndarray, bool]:
    """(3,) or (N, 3) points as a contiguous (N, 3) float64 array, and whether one was given."""
    p = as_float_array(points, name, ndim=(1, 2), finite=False)
    if p.shape[-1:] != (3,):
        raise ValueError(f"{name} must have shape (3,) or (N, 3), got {p.shape}")
    return np.ascontiguousarray(p.reshape(-1, 3)), p.ndim == 1


def _max_distance(value) -> float:
    try:
        md = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"max_distance must be a number, got {value!r}") from None
    if not md >= 0:
        raise ValueError(f"max_distance must be >= 0, got {value!r}")
    return md


def _result(kind, arrays, single: bool):
    """The engine's arrays as a result of ``kind``; its rows' first entries for one query."""
    return kind(*(a[0] for a in arrays)) if single else kind(*arrays)
