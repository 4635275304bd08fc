"""Point-to-plane ICP of measured points against a surface model (the work runs in Rust, echovox._core)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .. import _core
from .._checks import as_float_array, as_int, as_poses, as_weights
from .surface import SurfaceModel
from .._repr import summarised
from .._checks import ArrayLike

__all__ = ["icp", "IcpResult", "KERNELS"]


@summarised
class IcpResult(NamedTuple):
    """The result of :func:`icp` (a named tuple: light to make on every call).

    ``transform`` is the 4x4 PointsToModel pose found; ``iterations`` the Gauss–Newton steps
    taken; ``stop`` one of "converged", "max_iterations", "too_few_correspondences" (fewer than
    6 usable pairs) and "degenerate" (the normal equations have no solution). ``rms_plane`` is
    the weighted RMS point-to-plane residual and ``rms_surface`` the weighted RMS true distance to
    the surface of the inliers at that pose (mm); ``inliers`` (N,) marks the points paired within
    ``max_distance`` (and kept by trimming). ``condition`` is the condition number of the 6x6
    normal equations (rotations scaled by the points' RMS radius about their centroid) and
    ``weakest`` their least constrained direction: a unit 6-vector (rotation axis part, then
    translation part, in the model frame). A large condition number with a rotational weakest
    direction means the points cannot pin the rotation about that axis (e.g. points on a bone
    shaft, about its long axis)."""

    transform: np.ndarray
    iterations: int
    stop: str
    rms_plane: float
    rms_surface: float
    inliers: np.ndarray
    condition: float
    weakest: np.ndarray

    @property
    def weakest_rotation_axis(self) -> np.ndarray:
        """The rotation part of ``weakest``, normalised (zero if it has none)."""
        r = self.weakest[:3]
        n = np.linalg.norm(r)
        return r / n if n > 0 else np.zeros(3)


KERNELS = ("l2", "huber", "tukey", "cauchy")
#: the ways to pair a point, in the engine's code order
CORRESPONDENCES = ("mesh", "vertex", "walk")


def _model_and_pose(model, init) -> tuple[SurfaceModel, np.ndarray]:
    """The checked model and one 4x4 start pose (C-contiguous) of the ICP-based calls."""
    if not isinstance(model, SurfaceModel):
        raise TypeError(f"model must be an echovox.SurfaceModel, got {type(model).__name__}")
    m, single = as_poses(init, "init")
    if not single:
        raise ValueError(f"init must be one 4x4 pose, got shape {m.shape}")
    return model, np.ascontiguousarray(m[0])


#: checked options by their arguments (a dictionary lookup is the cheapest check there is)
_OPTIONS: dict = {}
_new = tuple.__new__


def _options(*args) -> tuple:
    """The checked options, remembered by their arguments (integer iteration counts only, so
    that True is not taken for 1); unhashable arguments are checked, and refused, every time."""
    remember = type(args[0]) is int
    try:
        opts = _OPTIONS.get(args) if remember else None
    except TypeError:
        remember, opts = False, None
    if opts is None:
        opts = _icp_options(*args)
        if remember and len(_OPTIONS) < 256:
            _OPTIONS[args] = opts
    return opts


def _icp_options(max_iterations, max_distance, kernel, kernel_scale, trim_fraction, correspondence, tolerance) -> tuple:
    """The ICP options checked and in the engine's order (its bindings take them as they are)."""
    if kernel not in KERNELS:
        raise ValueError(f"kernel must be one of {KERNELS}, got {kernel!r}")
    if correspondence not in CORRESPONDENCES:
        raise ValueError(f"correspondence must be 'mesh', 'vertex' or 'walk', got {correspondence!r}")
    return (
        as_int(max_iterations, "max_iterations", minimum=1),
        float(max_distance),
        KERNELS.index(kernel),
        float(kernel_scale),
        float(trim_fraction),
        CORRESPONDENCES.index(correspondence),
        float(tolerance),
    )


def _points(points) -> np.ndarray:
    p = as_float_array(points, "points", ndim=2, finite=False)
    if p.shape[1:] != (3,):
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    return p


def icp(
    model: SurfaceModel,
    points: ArrayLike,
    init: ArrayLike,
    weights: ArrayLike | None = None,
    max_iterations: int = 30,
    max_distance: float = 10.0,
    kernel: str = "l2",
    kernel_scale: float = 1.0,
    trim_fraction: float = 0.0,
    correspondence: str = "mesh",
    tolerance: float = 1e-6,
) -> IcpResult:
    """Weighted point-to-plane ICP of the (N, 3) ``points`` (in their own frame, e.g. a brace's)
    against a :class:`echovox.SurfaceModel`, starting from ``init`` (4x4 PointsToModel).

    Each iteration pairs every point with its closest point on the surface
    (``correspondence="mesh"``, exact) or its nearest vertex (``"vertex"``), or walks to the
    closest point from the triangle of the point's last one (``"walk"``: across the edges and
    corners towards a closer neighbour; when ICP stops, every point is paired exactly, and where
    a pair differs ICP goes on from there with exact pairs, so the result is always a pose exact
    ICP stops at too, and most often the same bits; the walk pays where points move little
    between pairings, as a :class:`BoneTracker`'s do, and costs time on single calls from
    millimetres off: benches/RESULTS.md), keeps pairs within
    ``max_distance`` mm (and the best ``1 - trim_fraction`` of them), weighs them by ``weights``
    times the robust ``kernel`` ("l2", "huber", "tukey", "cauchy" with ``kernel_scale`` mm),
    and takes one Gauss–Newton step of the point-to-plane residuals; it stops when the next step
    would move the points by less than ``tolerance`` mm. Non-finite points and points of weight 0 are left
    out (not inliers). Deterministic: the same input gives the same bits."""
    opts = _options(max_iterations, max_distance, kernel, kernel_scale, trim_fraction, correspondence, tolerance)
    try:
        # as given, when the engine takes it as it is (float64 C-contiguous arrays); it checks
        # shapes, rigidity and weights itself
        out = _core.icp_register(model._core, points, init, weights, opts)
    except (TypeError, ValueError, AttributeError):
        # anything else is converted, or refused with the reason, here
        model, m = _model_and_pose(model, init)
        p = _points(points)
        out = _core.icp_register(model._core, np.ascontiguousarray(p), m, as_weights(weights, len(p)), opts)
    return _new(IcpResult, out)
