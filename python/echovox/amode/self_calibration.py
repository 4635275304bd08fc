"""A brace that calibrates itself: each holder's pose on the brace refined from a recording and
the bone model, where the CAD's holder poses are only partly true (seed 004)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .. import transforms as tf
from .._checks import ArrayLike, as_float_array, as_poses
from .._repr import summarised
from ..registration import icp
from ..registration.uncertainty import _KERNELS
from .brace import Brace

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # names used in annotations only
    from ..registration.surface import SurfaceModel

__all__ = ["SelfCalibration", "self_calibrate"]


@summarised
@dataclass(frozen=True)
class SelfCalibration:
    """The result of :func:`self_calibrate`.

    ``brace``: the brace with each holder's transducers moved by its correction;
    ``corrections``: per group, the 4x4 correction applied to its CAD poses in the brace frame
    (``local_to_brace <- correction @ local_to_brace``; the ``reference`` group's is the
    identity: the brace frame is that holder's, the others are placed relative to it);
    ``points_to_model`` (F, 4, 4): each frame's pose with the refined brace; ``rms_before`` /
    ``rms``: the point-to-plane residual over all frames with the CAD and with the refined brace
    (mm); ``iterations``: the rounds of tracking and refinement run; ``converged``: whether the
    last round moved no holder by more than the tolerance."""

    brace: Brace
    corrections: dict[str, np.ndarray]
    points_to_model: np.ndarray
    rms_before: float
    rms: float
    iterations: int
    converged: bool
    reference: str


def _rotation(w: np.ndarray) -> np.ndarray:
    return tf.from_rotvec(w, [0.0, 0.0, 0.0])[:3, :3]


def _track(
    model, points: np.ndarray, poses: np.ndarray, kernel: str, scale: float, max_distance: float
) -> tuple[np.ndarray, float]:
    """Each frame's pose by ICP from its previous estimate; the RMS residual over all."""
    out = poses.copy()
    ss, n = 0.0, 0
    for f in range(len(points)):
        p = points[f]
        ok = np.isfinite(p).all(1)
        if ok.sum() < 6:
            continue
        r = icp(
            model,
            p[ok],
            out[f],
            kernel=kernel,
            kernel_scale=scale,
            max_distance=max_distance,
            tolerance=1e-4,
            max_iterations=30,
        )
        if r.stop in ("too_few_correspondences", "degenerate"):
            continue
        out[f] = r.transform
        ss += r.rms_plane**2 * int(r.inliers.sum())
        n += int(r.inliers.sum())
    return out, float(np.sqrt(ss / n)) if n else float("nan")


def _weights(r: np.ndarray, kernel: str, scale: float) -> np.ndarray:
    """IRLS weights psi(r) / r of the robust kernel (1 where r is 0; Tukey's 0 beyond its scale)."""
    psi, _ = _KERNELS[kernel]
    small = np.abs(r) <= 1e-12
    return np.where(small, 1.0, psi(r, scale) / np.where(small, 1.0, r))


#: the robust kernels' costs rho(r) at scale c (whose derivatives are uncertainty._KERNELS' psi)
_RHO = {
    "l2": lambda r, c: r * r / 2,
    "huber": lambda r, c: np.where(np.abs(r) <= c, r * r / 2, c * np.abs(r) - c * c / 2),
    "tukey": lambda r, c: np.where(np.abs(r) < c, c * c / 6 * (1 - (1 - (r / c) ** 2) ** 3), c * c / 6),
    "cauchy": lambda r, c: c * c / 2 * np.log1p((r / c) ** 2),
}


def _cost(r: np.ndarray, kernel: str, scale: float) -> float:
    """The robust cost of the residuals."""
    return float(np.sum(_RHO[kernel](r, scale)))


def _residuals(model, pts: np.ndarray, poses: np.ndarray, max_distance: float):
    """The point-to-plane residual of every finite point (F, n, 3) at the frames' poses, with
    its frame, its transducer, its model-frame point and normal; rows without a surface point
    within ``max_distance`` are left out."""
    f_idx, t_idx = np.nonzero(np.isfinite(pts).all(2))
    p = pts[f_idx, t_idx]
    q = np.einsum("nij,nj->ni", poses[f_idx, :3, :3], p) + poses[f_idx, :3, 3]
    c = model.closest_points(q, max_distance)
    k = c.found
    n = c.smooth_normal[k]
    return f_idx[k], t_idx[k], p[k], q[k], n, np.einsum("ni,ni->n", q[k] - c.points[k], n)


def _joint_step(model, pts, poses, holder, free, kernel, scale, max_distance):
    """One Gauss-Newton step of every frame's pose and every free holder's pose together (the
    frames' 6 x 6 blocks eliminated, the holders' system solved, the frames' poses back
    substituted): (pose steps (F, 6): rotation about the frame's points' centre then
    translation, model frame; holder steps (H, 6) about each holder's centre, brace frame;
    the frames' centres; the holders' centres), or None."""
    F = len(poses)
    f, t, p, q, n, r = _residuals(model, pts, poses, max_distance)
    w = _weights(r, kernel, scale)
    use = w > 0
    f, t, p, q, n, r, w = f[use], t[use], p[use], q[use], n[use], r[use], w[use]
    if len(r) < 12:
        return None
    h = holder[t]
    H = int(holder.max()) + 1
    cf = np.zeros((F, 3))
    np.add.at(cf, f, q)
    cnt = np.bincount(f, minlength=F).astype(float)
    cf /= np.maximum(cnt, 1)[:, None]
    ch = np.zeros((H, 3))
    np.add.at(ch, h, p)
    ch /= np.maximum(np.bincount(h, minlength=H), 1)[:, None]
    Jp = np.hstack([np.cross(q - cf[f], n), n])
    m = np.einsum("nji,nj->ni", poses[f, :3, :3], n)
    Jh = np.hstack([np.cross(p - ch[h], m), m])
    Jh[~free[h]] = 0.0
    # blocks: A (F, 6, 6) frames, B (F, 6, 6H) coupling, C (6H, 6H) holders; gradients
    wJp = Jp * w[:, None]
    A = np.zeros((F, 6, 6))
    np.add.at(A, f, wJp[:, :, None] * Jp[:, None, :])
    gp = np.zeros((F, 6))
    np.add.at(gp, f, wJp * r[:, None])
    Bfull = np.zeros((F, 6, H, 6))
    np.add.at(Bfull, (f, slice(None), h), wJp[:, :, None] * Jh[:, None, :])
    B = Bfull.reshape(F, 6, 6 * H)
    wJh = Jh * w[:, None]
    C = np.zeros((H, 6, H, 6))
    np.add.at(C, (h, slice(None), h), wJh[:, :, None] * Jh[:, None, :])
    C = C.reshape(6 * H, 6 * H)
    gh = np.zeros((H, 6))
    np.add.at(gh, h, wJh * r[:, None])
    gh = gh.reshape(-1)
    ok = cnt >= 6
    # a frame's block (tiny damping keeps frames of few points solvable)
    Ai = np.zeros_like(A)
    Ai[ok] = np.linalg.inv(A[ok] + np.eye(6) * 1e-9 * np.trace(A[ok], axis1=1, axis2=2)[:, None, None])
    S = C - np.einsum("fai,fab,fbj->ij", B[ok], Ai[ok], B[ok])
    rhs = gh - np.einsum("fai,fab,fb->i", B[ok], Ai[ok], gp[ok])
    keep = np.repeat(free, 6)
    if not keep.any():
        dh = np.zeros(6 * H)
    else:
        Sk = S[np.ix_(keep, keep)]
        if not np.isfinite(Sk).all() or np.linalg.cond(Sk) > 1e12:
            return None
        dh = np.zeros(6 * H)
        dh[keep] = -np.linalg.solve(Sk, rhs[keep])
    dp = np.zeros((F, 6))
    dp[ok] = -np.einsum("fab,fb->fa", Ai[ok], gp[ok] + np.einsum("fai,i->fa", B[ok], dh))
    return dp, dh.reshape(H, 6), cf, ch


def _about(w: np.ndarray, t: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """The 4x4 of a rotation vector ``w`` about ``centre`` followed by a translation ``t``."""
    m = np.eye(4)
    m[:3, :3] = _rotation(w)
    m[:3, 3] = centre - m[:3, :3] @ centre + t
    return m


def self_calibrate(
    brace: Brace,
    model: "SurfaceModel",
    depths: ArrayLike,
    init: ArrayLike,
    *,
    reference: str | None = None,
    iterations: int = 30,
    tolerance: float = 1e-3,
    kernel: str = "tukey",
    kernel_scale: float = 2.0,
    max_distance: float = 10.0,
) -> SelfCalibration:
    """Refines the pose of each holder of ``brace`` (its transducer groups) on the brace from a
    recording: ``depths`` (F, n) mm, each frame's echo depths (NaN where no valid echo, e.g.
    ``EchoDetector.detect_many``'s depths where valid) and ``init``, the first frame's
    PointsToModel pose (4x4) or every frame's (F, 4, 4), against the bone ``model``.

    Every frame is first tracked with the CAD (ICP from its last estimate, under ``kernel`` at
    ``kernel_scale`` mm); then the frames' poses and the pose of each holder but ``reference``
    (default: the group with the most transducers, its CAD pose kept: a rigid motion of the
    whole brace is not observable apart from the frames' poses) are refined together by
    Gauss-Newton steps on the point-to-plane residuals of every echo (a bundle adjustment: each
    frame's 6 x 6 block eliminated, the holders' system solved, the frames back-substituted;
    each step halved until it lowers the robust cost), until no holder moves by more than
    ``tolerance`` mm (a rotation counted at the holder's extent) or ``iterations`` steps.

    The recording must move the bone against the brace in more than one direction (the
    holders' poses are seen only through the bone's shape at different poses); a group of fewer
    than three transducers is refined with the others but fixed by too little to trust."""
    if not isinstance(brace, Brace):
        raise TypeError(f"brace must be an echovox.amode.Brace, got {type(brace).__name__}")
    d = as_float_array(depths, "depths", ndim=2, finite=False)
    if d.shape[1] != len(brace):
        raise ValueError(f"depths must hold one column per transducer ({len(brace)}), got shape {d.shape}")
    if len(d) < 2:
        raise ValueError(f"self-calibration needs a recording of many frames, got {len(d)}")
    if kernel not in _KERNELS:
        raise ValueError(f"kernel must be one of {tuple(_KERNELS)}, got {kernel!r}")
    m, one = as_poses(init, "init")
    poses = np.repeat(m, len(d), axis=0) if one else m
    if len(poses) != len(d):
        raise ValueError(f"init must be one pose or one per frame ({len(d)}), got {len(poses)}")
    groups = np.array(brace.groups)
    names, counts = np.unique(groups, return_counts=True)
    if len(names) < 2:
        raise ValueError("self-calibration places holders relative to each other: the brace needs at least two groups")
    if reference is None:
        reference = str(names[np.argmax(counts)])
    elif reference not in names:
        raise ValueError(f"reference must be one of the brace's groups {names.tolist()}, got {reference!r}")
    corrections = {str(g): np.eye(4) for g in names}
    o0, u0 = brace.origins, brace.directions

    def points_now():
        o, u = o0.copy(), u0.copy()
        for g, c in corrections.items():
            k = groups == g
            o[k] = o0[k] @ c[:3, :3].T + c[:3, 3]
            u[k] = u0[k] @ c[:3, :3].T
        return o[None] + d[..., None] * u[None]

    poses, rms_before = _track(model, points_now(), poses, kernel, kernel_scale, max_distance)
    order = [str(g) for g in names]
    holder = np.array([order.index(g) for g in groups])
    free = np.array([g != reference for g in order])
    extent = np.array([np.linalg.norm(o0[groups == g] - o0[groups == g].mean(0), axis=1).max() for g in order])

    def total(pts, ps):
        return _cost(_residuals(model, pts, ps, max_distance)[-1], kernel, kernel_scale)

    pts = points_now()
    cost = total(pts, poses)
    converged, done = False, 0
    for done in range(1, iterations + 1):  # noqa: B007 (the count is reported after the loop)
        step = _joint_step(model, pts, poses, holder, free, kernel, kernel_scale, max_distance)
        if step is None:
            break
        dp, dh, cf, ch = step
        accepted = False
        for scale in (1.0, 0.5, 0.25, 0.125):
            new_poses = np.array(
                [_about(scale * dp[k, :3], scale * dp[k, 3:], cf[k]) @ poses[k] for k in range(len(poses))]
            )
            trial = {
                g: _about(scale * dh[i, :3], scale * dh[i, 3:], ch[i]) @ corrections[g] for i, g in enumerate(order)
            }
            saved = dict(corrections)
            corrections.update(trial)
            new_pts = points_now()
            new_cost = total(new_pts, new_poses)
            if new_cost <= cost * (1 + 1e-9):
                poses, pts, cost, accepted = new_poses, new_pts, new_cost, True
                break
            corrections.clear()
            corrections.update(saved)
        moved = float(np.max(np.linalg.norm(dh[:, :3], axis=1) * extent + np.linalg.norm(dh[:, 3:], axis=1)))
        if not accepted or moved < tolerance:
            converged = accepted or moved < tolerance
            break
    poses, rms = _track(model, points_now(), poses, kernel, kernel_scale, max_distance)
    refined = Brace(
        [replace(t, local_to_brace=corrections[t.group] @ t.local_to_brace) for t in brace.transducers],
        brace.name,
        brace.frequency,
    )
    return SelfCalibration(refined, corrections, poses, rms_before, rms, done, converged, reference)
