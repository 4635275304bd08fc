"""Distances between two surfaces from exact closest points (mean, RMSE, Hausdorff,
percentiles, per-vertex distances both ways), and the ICP of one mesh onto another (as a
reconstructed mass is aligned to its CT mesh before its RMSE is reported)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._checks import ArrayLike
from .._repr import summarised
from ._checks import percentile_list
from ..registration.icp import IcpResult, icp
from .. import _core
from ..registration.surface import SurfaceModel, mesh_arrays

__all__ = ["mesh_distance", "MeshDistance", "register_meshes", "MeshRegistration"]

PERCENTILES = (50.0, 90.0, 95.0, 99.0)
#: a surface: a SurfaceModel, an echovox.io.Mesh or (vertices, faces)
MeshLike = "SurfaceModel | Mesh | tuple[ArrayLike, ArrayLike]"


@summarised
@dataclass(frozen=True)
class MeshDistance:
    """Surface distances between meshes a and b (mm), from each vertex to the exact closest
    point of the other surface: ``distances_ab`` (Na,) a's vertices to b, ``distances_ba``
    (Nb,) b's to a (unsigned). ``mean``, ``rmse``, ``hausdorff`` (the largest) and
    ``percentiles`` {p: value} are symmetric (over both sets together); ``mean_ab``,
    ``mean_ba``, ``rmse_ab``, ``rmse_ba``, ``hausdorff_ab``, ``hausdorff_ba`` one way each."""

    mean: float
    rmse: float
    hausdorff: float
    mean_ab: float
    mean_ba: float
    rmse_ab: float
    rmse_ba: float
    hausdorff_ab: float
    hausdorff_ba: float
    percentiles: dict = field(repr=False)
    distances_ab: np.ndarray = field(repr=False)
    distances_ba: np.ndarray = field(repr=False)


def _arrays(mesh, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The checked (vertices, faces) of an io.Mesh or (vertices, faces)."""
    if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        v, f = mesh.vertices, mesh.faces
    else:
        try:
            v, f = mesh
        except (TypeError, ValueError):
            raise TypeError(
                f"{name} must be a SurfaceModel, an echovox.io.Mesh or (vertices, faces), got {type(mesh).__name__}"
            ) from None
    return mesh_arrays(v, f)


def _surface(mesh, name: str) -> SurfaceModel:
    """A SurfaceModel of ``mesh`` (a SurfaceModel, an io.Mesh or (vertices, faces))."""
    if isinstance(mesh, SurfaceModel):
        if not mesh.has_surface:
            raise ValueError(f"{name} must have triangles; this SurfaceModel is a point cloud")
        return mesh
    # one query set: no narrow band to build (its build costs more than these queries save)
    return SurfaceModel(*_arrays(mesh, name), band=None)


class _Distances:
    """What one way of a mesh distance needs of a surface: its distinct vertex positions and
    the unsigned distance of points to it. A SurfaceModel answers from its band when that is
    built whole (a band built block by block as queries reach it would cost more here than the
    queries save), else from its tree; a mesh given as arrays gets a distance-only model (the
    triangles and the tree, none of a SurfaceModel's normals): the same distances, bit for bit."""

    def __init__(self, mesh, name: str):
        if isinstance(mesh, SurfaceModel):
            _surface(mesh, name)
            stats = mesh.band_stats
            built = stats is not None and stats.blocks_built == stats.blocks and stats.blocks_over_budget == 0
            self.positions = mesh._core.distinct_positions
            self.distances = lambda p: np.abs(mesh._core.closest_points(p, np.inf, built)[1])
        else:
            v, f = _arrays(mesh, name)
            model = _core.DistanceModel(v, np.ascontiguousarray(f, dtype=np.uint32))
            self.positions = model.distinct_positions
            self.distances = lambda p: model.distances(p, np.inf)


def _one_way(source: _Distances, target: _Distances) -> np.ndarray:
    """The unsigned distance of each of source's vertices to target's surface (each distinct
    position queried once: STL files repeat a vertex for each of its triangles)."""
    positions, ids = source.positions()
    return target.distances(positions)[ids]


def mesh_distance(a: MeshLike, b: MeshLike, percentiles: tuple = PERCENTILES) -> MeshDistance:
    """The distances between surfaces ``a`` and ``b`` (each a :class:`echovox.SurfaceModel`,
    an :class:`echovox.io.Mesh` or (vertices, faces), in one frame and unit): every vertex of
    each to its exact closest point on the other (Rust, all cores). A SurfaceModel's narrow band
    is used when it is built whole (:meth:`SurfaceModel.build_band`); otherwise, and for meshes
    given as meshes or arrays, a distance-only model of the triangles (no normals) is built and
    its tree answers (the same distances). Each distinct vertex position is queried once; the
    per-vertex distances follow the vertices as given."""
    ma, mb = _Distances(a, "a"), _Distances(b, "b")
    ps = percentile_list(percentiles)
    ab, ba = _one_way(ma, mb), _one_way(mb, ma)
    both = np.concatenate([ab, ba])
    rms = lambda d: float(np.sqrt(np.mean(d * d)))  # noqa: E731
    return MeshDistance(
        mean=float(both.mean()),
        rmse=rms(both),
        hausdorff=float(both.max()),
        mean_ab=float(ab.mean()),
        mean_ba=float(ba.mean()),
        rmse_ab=rms(ab),
        rmse_ba=rms(ba),
        hausdorff_ab=float(ab.max()),
        hausdorff_ba=float(ba.max()),
        percentiles={p: float(np.percentile(both, p)) for p in ps},
        distances_ab=ab,
        distances_ba=ba,
    )


@summarised
@dataclass(frozen=True)
class MeshRegistration:
    """``transform`` (4x4 MovingToFixed) from ICP of the moving mesh's vertices onto the fixed
    surface (``icp``, the full result), and ``distance`` the :class:`MeshDistance` of the moved
    mesh to the fixed one."""

    transform: np.ndarray
    icp: IcpResult = field(repr=False)
    distance: MeshDistance


def register_meshes(
    moving: MeshLike,
    fixed: MeshLike,
    init: ArrayLike | None = None,
    max_distance: float = 10.0,
    tolerance: float = 1e-6,
    max_iterations: int = 100,
    **icp_options,
) -> MeshRegistration:
    """Aligns ``moving`` onto ``fixed`` (each a SurfaceModel, an io.Mesh or (vertices, faces)):
    point-to-plane ICP (:func:`echovox.icp`, exact closest points) of moving's distinct vertices
    against fixed's surface from ``init`` (4x4 MovingToFixed, identity by default), then the
    symmetric distances of the aligned meshes."""
    mf = _surface(fixed, "fixed")
    if isinstance(moving, SurfaceModel):
        _surface(moving, "moving")
        vertices, faces = moving.vertices, moving.faces
    else:
        vertices, faces = _arrays(moving, "moving")
    start = np.eye(4) if init is None else init
    points = _Distances(moving, "moving").positions()[0]
    result = icp(
        mf, points, start, max_distance=max_distance, tolerance=tolerance, max_iterations=max_iterations, **icp_options
    )
    t = result.transform
    moved = (vertices @ t[:3, :3].T + t[:3, 3], faces)
    return MeshRegistration(transform=t, icp=result, distance=mesh_distance(moved, mf))
