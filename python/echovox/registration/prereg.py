"""Pre-registration for the first frame: a pose without a starting guess (landmarks in model
regions), or from a rough one (multi-start ICP). The work runs in Rust, echovox._core."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import _core
from .._checks import as_float_array, as_int, as_weights
from .icp import _icp_options, _model_and_pose, _points
from .surface import SurfaceModel
from .._repr import summarised
from .._checks import ArrayLike
from collections.abc import Sequence

__all__ = ["landmark_preregister", "LandmarkCandidate", "multistart_icp", "StartCandidate", "region_points"]


@summarised
@dataclass(frozen=True)
class LandmarkCandidate:
    """A pose from :func:`landmark_preregister`: ``transform`` (4x4 PointsToModel), ``fre`` the
    weighted RMS distance of the moved landmarks from their matches (mm), ``matches`` (K,) the
    index of each landmark's match in its region and ``model_points`` (K, 3) those matches."""

    transform: np.ndarray
    fre: float
    matches: np.ndarray
    model_points: np.ndarray


def region_points(model: SurfaceModel, centre: ArrayLike, radius: float) -> np.ndarray:
    """The model's distinct vertices within ``radius`` mm of ``centre`` (model frame): a
    named anatomical region (e.g. around the medial malleolus) as candidate landmark matches."""
    if not isinstance(model, SurfaceModel):
        raise TypeError(f"model must be an echovox.SurfaceModel, got {type(model).__name__}")
    c = as_float_array(centre, "centre", ndim=1)
    if c.shape != (3,):
        raise ValueError(f"centre must be one point (3,), got shape {c.shape}")
    v = model.distinct_vertices
    return v[np.linalg.norm(v - c, axis=1) <= float(radius)]


def landmark_preregister(
    points: ArrayLike,
    regions: Sequence[ArrayLike],
    weights: ArrayLike | None = None,
    grid: float = 3.0,
    tolerance: float = 3.0,
    refine_radius: float = 4.0,
    keep: int = 10,
    max_combinations: int = 2_000_000,
) -> list[LandmarkCandidate]:
    """Poses of K >= 3 measured landmark ``points`` ((K, 3), their own frame, e.g. echoes of
    chosen transducers of a brace) from the model region each lies in (``regions``: K arrays
    of candidate model points, (M_k, 3), e.g. from :func:`region_points`), best first.

    Each region is thinned to one point per ``grid`` mm cell; combinations of one candidate per
    landmark are searched, a partial one dropped as soon as one of its model distances differs
    from the measured distance between the same landmarks by more than ``tolerance`` mm (plus
    what thinning moves a point); each complete one is fitted by weighted Horn
    (:func:`echovox.rigid_register`), and the ``keep`` best by fiducial error are searched again
    among all region points within ``refine_radius`` mm of their matches (at least as far as
    thinning moved a point). Collinear matches
    are no candidate. ValueError when the search would fit more than ``max_combinations``
    combinations (smaller regions, a coarser grid or a tighter tolerance help)."""
    p = as_float_array(points, "points", ndim=2)
    if p.shape[1:] != (3,):
        raise ValueError(f"points must have shape (K, 3), got {p.shape}")
    if isinstance(regions, np.ndarray) and regions.ndim != 1:
        regions = list(regions)
    r = []
    for k, region in enumerate(regions):
        a = as_float_array(region, f"regions[{k}]", ndim=2)
        if a.shape[1:] != (3,):
            raise ValueError(f"regions[{k}] must have shape (M, 3), got {a.shape}")
        r.append(a)
    w = as_weights(weights, len(p))
    found = _core.landmark_preregister(
        p,
        r,
        w,
        float(grid),
        float(tolerance),
        float(refine_radius),
        as_int(keep, "keep", minimum=1),
        as_int(max_combinations, "max_combinations", minimum=1),
    )
    return [
        LandmarkCandidate(
            transform=t,
            fre=float(fre),
            matches=np.asarray(m, dtype=np.int64),
            model_points=np.stack([r[k][i] for k, i in enumerate(m)]),
        )
        for t, fre, m in found
    ]


@summarised
@dataclass(frozen=True)
class StartCandidate:
    """A pose from :func:`multistart_icp`: ``transform`` (4x4 PointsToModel), ``rms`` ICP's RMS
    point-to-surface distance of the paired points (mm), ``inlier_fraction`` the share of the
    points paired, ``votes`` how many starts ended there."""

    transform: np.ndarray
    rms: float
    inlier_fraction: float
    votes: int


def multistart_icp(
    model: SurfaceModel,
    points: ArrayLike,
    init: ArrayLike,
    weights: ArrayLike | None = None,
    max_angle: float = 30.0,
    angle_steps: int = 2,
    max_shift: float = 10.0,
    shift_steps: int = 1,
    merge: float = 0.1,
    keep: int = 5,
    max_iterations: int = 30,
    max_distance: float = 10.0,
    kernel: str = "l2",
    kernel_scale: float = 1.0,
    trim_fraction: float = 0.0,
    correspondence: str = "mesh",
    tolerance: float = 1e-6,
) -> list[StartCandidate]:
    """ICP (:func:`echovox.icp`, same options) from many starts around a rough ``init`` (4x4
    PointsToModel): ``init`` itself, rotated about the points' centre about 26 axes (a cube's
    faces, edges and corners) by ``angle_steps`` angles up to ``max_angle`` degrees, and
    shifted along the model's +-x, +-y, +-z by ``shift_steps`` steps up to ``max_shift`` mm
    (1 + 26 * angle_steps + 6 * shift_steps starts, run on all cores). Results that put every
    point within ``merge`` mm of each other are one candidate; the ``keep`` best are returned,
    most points paired first, then lowest RMS."""
    model, m = _model_and_pose(model, init)
    p = _points(points)
    w = as_weights(weights, len(p))
    opts = _icp_options(max_iterations, max_distance, kernel, kernel_scale, trim_fraction, correspondence, tolerance)
    found = _core.multistart_icp(
        model._core,
        p,
        m,
        w,
        opts,
        np.radians(float(max_angle)),
        as_int(angle_steps, "angle_steps"),
        float(max_shift),
        as_int(shift_steps, "shift_steps"),
        float(merge),
        as_int(keep, "keep", minimum=1),
    )
    return [
        StartCandidate(transform=t, rms=float(rms), inlier_fraction=float(f), votes=int(v)) for t, rms, f, v in found
    ]
