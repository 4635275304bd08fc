"""Surfaces of reconstructed volumes: the mesh where a volume's values cross a level (a
segmented mass's label volume at 0.5, a reconstruction's echo level), in mm in the volume's
frame, optionally smoothed and reduced to its largest piece."""

from __future__ import annotations

import numpy as np

from .. import _core
from ..io.mesh import Mesh
from ..io.volume import Volume

__all__ = ["extract_mesh"]


def _largest_piece(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The connected piece with the most triangles (ties: the first), its vertices renumbered
    (the labelling in the engine: union-find over the vertices)."""
    n = len(vertices)
    faces = faces[_core.largest_piece(n, np.ascontiguousarray(faces, dtype=np.int64))]
    used = np.flatnonzero(np.bincount(faces.ravel(), minlength=n))
    renumber = np.full(n, -1, np.int64)
    renumber[used] = np.arange(len(used))
    return vertices[used], renumber[faces]


def _taubin(vertices: np.ndarray, faces: np.ndarray, steps: int) -> np.ndarray:
    """Taubin's lambda|mu smoothing (lambda 0.5, mu -0.53), ``steps`` pairs: smooths the voxel
    steps away without shrinking the surface as plain Laplacian smoothing does."""
    from scipy.sparse import coo_matrix

    n = len(vertices)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    a = coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)).tocsr()
    degree = np.asarray(a.sum(axis=1)).ravel()
    degree[degree == 0] = 1
    v = vertices.copy()
    for _ in range(steps):
        for factor in (0.5, -0.53):
            v = v + factor * (a @ v / degree[:, None] - v)
    return v


def extract_mesh(volume: Volume, level: float, smooth: int = 0, largest: bool = True) -> Mesh:
    """The surface where ``volume``'s values cross ``level`` (values at or above it inside), as a
    closed, outward-wound triangle mesh with vertices in mm in the volume's frame (its origin,
    spacing and direction): marching tetrahedra in Rust (rows of cells in parallel, the same
    mesh whatever the threads), each vertex interpolated linearly on its voxel edge. ``smooth`` Taubin steps smooth a
    label volume's voxel steps; ``largest``
    keeps only the connected piece with the most triangles. A volume whose values never cross
    the level gives ValueError."""
    if not isinstance(volume, Volume):
        raise TypeError(f"volume must be an echovox.io.Volume, got {type(volume).__name__}")
    data = volume.data
    if data.ndim == 4:
        if data.shape[3] != 1:
            raise ValueError(f"extract_mesh takes a one-component volume, got {data.shape[3]} components")
        data = data[..., 0]
    if data.dtype.kind not in "biuf":
        raise TypeError(f"the volume's data must be numbers, got {data.dtype}")
    try:
        level = float(level)
    except (TypeError, ValueError):
        raise TypeError(f"level must be a number, got {level!r}") from None
    if isinstance(smooth, bool) or not isinstance(smooth, (int, np.integer)) or smooth < 0:
        raise ValueError(f"smooth must be a whole number of steps >= 0, got {smooth!r}")
    values = np.ascontiguousarray(data, dtype=np.float32)
    # the engine refuses non-finite values (and says which voxel)
    index_vertices, faces = _core.isosurface(values, level)
    if len(faces) == 0:
        raise ValueError(
            f"the volume's values (from {values.min():g} to {values.max():g}) never cross the level {level:g}"
        )
    vertices = volume.origin + (index_vertices * volume.spacing) @ volume.direction.T
    if np.linalg.det(volume.direction) < 0:
        faces = faces[:, [0, 2, 1]]  # a mirrored frame turns the winding: outward again
    if largest:
        vertices, faces = _largest_piece(vertices, faces)
    if smooth:
        vertices = _taubin(vertices, faces, int(smooth))
    return Mesh(vertices=np.ascontiguousarray(vertices), faces=np.ascontiguousarray(faces))
