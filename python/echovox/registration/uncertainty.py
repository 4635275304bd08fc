"""How well a registered pose is known: its covariance from the point-to-plane normal
equations at the pose and the residuals there, and its least constrained direction."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import ArrayLike, as_float_array, as_poses, as_weights
from .._repr import summarised
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # names used in annotations only
    from .surface import SurfaceModel

__all__ = ["PoseUncertainty", "pose_uncertainty"]

#: robust kernels' influence psi(r) and its derivative psi'(r) at scale c (the kernels of
#: echovox.icp: l2, Huber, Tukey's biweight, Cauchy)
_KERNELS = {
    "l2": (lambda r, c: r, lambda r, c: np.ones_like(r)),
    "huber": (lambda r, c: np.clip(r, -c, c), lambda r, c: (np.abs(r) <= c).astype(float)),
    "tukey": (
        lambda r, c: np.where(np.abs(r) < c, r * (1.0 - (r / c) ** 2) ** 2, 0.0),
        lambda r, c: np.where(np.abs(r) < c, (1.0 - (r / c) ** 2) * (1.0 - 5.0 * (r / c) ** 2), 0.0),
    ),
    "cauchy": (lambda r, c: r / (1.0 + (r / c) ** 2), lambda r, c: (1.0 - (r / c) ** 2) / (1.0 + (r / c) ** 2) ** 2),
}


@summarised
@dataclass(frozen=True)
class PoseUncertainty:
    """The uncertainty of a PointsToModel pose.

    ``covariance`` (6, 6): of a small correction applied in the model frame about ``centre``
    (the weighted centroid of the paired points there), a rotation vector (rad) then a
    translation (mm): ``q -> q + w x (q - centre) + t``. ``sigma``: the residuals' effective
    standard deviation along the surface normals (mm; see :func:`pose_uncertainty`).
    ``uncertainty``: the standard deviation (mm) along the pose's least constrained
    direction, rotations counted at ``radius`` (the points' RMS distance from the centre):
    how far the points themselves are uncertain in that direction; ``weakest`` that direction
    (a unit 6-vector: rotation axis part at ``radius``, then translation part) and
    ``stds`` (6,) the standard deviations along the covariance's principal directions, largest
    first (mm, the same scaling). ``points`` the pairs used. Infinite (``uncertainty`` inf)
    when the pairs cannot fix a pose (fewer than 7, or a singular geometry)."""

    covariance: np.ndarray
    centre: np.ndarray
    radius: float
    sigma: float
    uncertainty: float
    weakest: np.ndarray
    stds: np.ndarray
    points: int

    def exceeds(self, bound: float) -> bool:
        """Whether the uncertainty is above ``bound`` mm (or not finite)."""
        return not self.uncertainty <= bound


def _infinite(points: int) -> PoseUncertainty:
    inf = np.full((6, 6), np.inf)
    return PoseUncertainty(
        inf,
        np.full(3, np.nan),
        float("nan"),
        float("nan"),
        float("inf"),
        np.full(6, np.nan),
        np.full(6, np.inf),
        points,
    )


def pose_uncertainty(
    model: "SurfaceModel",
    points: ArrayLike,
    transform: ArrayLike,
    weights: ArrayLike | None = None,
    max_distance: float = 10.0,
    kernel: str = "l2",
    kernel_scale: float = 1.0,
) -> PoseUncertainty:
    """The uncertainty of ``transform`` (4x4 PointsToModel, e.g. :func:`echovox.icp`'s or a
    :class:`BoneTracker`'s pose) registering ``points`` (N, 3; NaN rows left out) to
    ``model``: the points paired with their closest surface points within ``max_distance``
    (mm), weighted by ``weights``; the covariance ``sigma^2 H^-1`` of the Gauss-Newton normal
    equations ``H`` (ICP's, at the pose), with ``sigma^2`` Huber's variance of an M-estimate
    under the robust ``kernel`` at ``kernel_scale`` (ICP's): the mean squared influence of the
    point-to-plane residuals over the pairs less six, over the squared mean slope of the
    influence (with ``kernel="l2"``: the residuals' variance). Give the kernel ICP used.

    It assumes independent residuals of one spread (the echoes' noise); a pose that has not
    converged, or pairs with the wrong surface, make it too small."""
    p = as_float_array(points, "points", ndim=2, finite=False)
    if p.shape[1:] != (3,):
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    m, one = as_poses(transform, "transform")
    if not one:
        raise ValueError(f"transform must be one 4x4 pose, got shape {m.shape}")
    if kernel not in _KERNELS:
        raise ValueError(f"kernel must be one of {tuple(_KERNELS)}, got {kernel!r}")
    if not (np.isfinite(kernel_scale) and kernel_scale > 0):
        raise ValueError(f"kernel_scale must be > 0 mm, got {kernel_scale!r}")
    w = as_weights(weights, len(p))
    w = np.ones(len(p)) if w is None else np.asarray(w, float)
    ok = np.isfinite(p).all(1) & (w > 0)
    if ok.sum() < 7:
        return _infinite(int(ok.sum()))
    q = p[ok] @ m[0][:3, :3].T + m[0][:3, 3]
    c = model.closest_points(q, max_distance)
    found = c.found
    if found.sum() < 7:
        return _infinite(int(found.sum()))
    q, n = q[found], c.smooth_normal[found]
    r = np.einsum("ij,ij->i", q - c.points[found], n)
    psi, dpsi = _KERNELS[kernel]
    wt = w[ok][found]
    # the pairs the kernel keeps (Tukey's drops residuals beyond its scale)
    use = np.abs(r) < kernel_scale if kernel == "tukey" else np.ones(len(r), bool)
    k = int(use.sum())
    if k < 7:
        return _infinite(k)
    q, n, r, wt = q[use], n[use], r[use], wt[use] / wt[use].mean()
    centre = (wt[:, None] * q).sum(0) / wt.sum()
    radius = float(np.sqrt((wt * ((q - centre) ** 2).sum(1)).sum() / wt.sum()))
    radius = max(radius, 1e-9)
    J = np.hstack([np.cross(q - centre, n) / radius, n])
    H = (J * wt[:, None]).T @ J
    # Huber's covariance of an M-estimate: the mean squared influence over the pairs less six,
    # over the squared mean slope of the influence (for l2: the residuals' variance)
    slope = float((wt * dpsi(r, kernel_scale)).sum() / wt.sum())
    if not slope > 0:
        return _infinite(k)
    sigma2 = float((wt * psi(r, kernel_scale) ** 2).sum() / (k - 6)) / slope**2
    try:
        scaled = sigma2 * np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return _infinite(k)
    scaled = (scaled + scaled.T) / 2
    vals, vecs = np.linalg.eigh(scaled)
    if not np.isfinite(vals).all() or vals.min() < -1e-12 * max(vals.max(), 1e-300) or np.linalg.cond(H) > 1e12:
        return _infinite(k)
    order = np.argsort(vals)[::-1]
    vals, vecs = np.clip(vals[order], 0, None), vecs[:, order]
    s = np.r_[np.full(3, 1.0 / radius), np.ones(3)]
    weakest = vecs[:, 0] * np.sign(vecs[np.argmax(np.abs(vecs[:, 0])), 0])
    return PoseUncertainty(
        scaled * s[:, None] * s[None, :],
        centre,
        radius,
        float(np.sqrt(sigma2)),
        float(np.sqrt(vals[0])),
        weakest,
        np.sqrt(vals),
        k,
    )
