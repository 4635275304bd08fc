"""Evaluating a tracked trajectory: detection success, frame-to-frame jitter, and the error
against a reference tracker after time alignment, spatial registration and resampling, at
the corners of the ultrasound image (as the freehand studies report it)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import as_float_array, as_poses
from ..registration.rigid import rigid_register
from ..resample import resample_poses
from .._repr import summarised
from .._checks import ArrayLike

__all__ = [
    "success_rate",
    "consecutive_motion",
    "time_offset",
    "compare_trajectories",
    "TrajectoryError",
    "image_corners",
]


def success_rate(valid: ArrayLike) -> float:
    """The fraction of frames tracked."""
    v = np.asarray(valid, bool)
    if v.size == 0:
        raise ValueError("no frames")
    return float(v.mean())


def consecutive_motion(poses: ArrayLike, valid: ArrayLike | None = None) -> dict:
    """Displacement (mm) and rotation (degrees) between consecutive frames that are both valid:
    their means and standard deviations (for a still rig: the tracking's jitter)."""
    p, _ = as_poses(poses, "poses", finite=False)
    v = np.isfinite(p).all(axis=(1, 2)) if valid is None else np.asarray(valid, bool) & np.isfinite(p).all(axis=(1, 2))
    pairs = np.flatnonzero(v[:-1] & v[1:])
    if not len(pairs):
        raise ValueError("no two consecutive valid frames")
    a, b = p[pairs], p[pairs + 1]
    d = np.linalg.norm(b[:, :3, 3] - a[:, :3, 3], axis=1)
    r = np.einsum("nij,nkj->nik", b[:, :3, :3], a[:, :3, :3])
    ang = np.degrees(np.arccos(np.clip((np.trace(r, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    return dict(
        displacement_mean=float(d.mean()),
        displacement_std=float(d.std()),
        rotation_mean=float(ang.mean()),
        rotation_std=float(ang.std()),
        pairs=int(len(pairs)),
    )


def _speed(times, poses, grid, window: int = 9):
    """The speed of the stream at ``grid``: a local quadratic fit (Savitzky-Golay over
    ``window`` samples, so that noise does not dominate) differentiated at each sample, then
    interpolated."""
    from ..filter import savgol

    x = poses[:, :3, 3]
    w = min(window, len(x) - (1 - len(x) % 2))
    if w >= 3:
        dt = float(np.median(np.diff(times)))
        v = savgol(x, w, 2, deriv=1, axis=0, delta=dt)
    else:
        v = np.gradient(x, times, axis=0)
    return np.interp(grid, times, np.linalg.norm(v, axis=1))


def time_offset(
    times: ArrayLike,
    poses: ArrayLike,
    ref_times: ArrayLike,
    ref_poses: ArrayLike,
    search: float = 0.5,
    step: float = 0.001,
) -> float:
    """The shift ``dt`` (s) that best aligns the tracked stream with the reference in time
    (reference time = tracked time + dt), from their speed profiles (which do not depend on
    either tracker's frame): the ``dt`` in [-search, search] minimising the squared difference
    of the speeds on the common span."""
    t, p = as_float_array(times, "times", ndim=1), as_poses(poses, "poses")[0]
    rt, rp = as_float_array(ref_times, "ref_times", ndim=1), as_poses(ref_poses, "ref_poses")[0]
    grid = np.arange(max(t[0], rt[0] - search) + search, min(t[-1], rt[-1] + search) - search, step)
    if len(grid) < 10:
        raise ValueError("the streams overlap too little in time to align them")
    s = _speed(t, p, grid)
    best, cost = 0.0, np.inf
    for dt in np.arange(-search, search + step / 2, step):
        c = np.mean((s - _speed(rt, rp, grid + dt)) ** 2)
        if c < cost:
            best, cost = float(dt), c
    return best


def image_corners(width: float, depth: float, near: float = 0.0) -> np.ndarray:
    """The four corners (mm, probe or image frame) of an ultrasound image ``width`` wide from
    depth ``near`` to ``depth`` along +z, centred on x: the points the published evaluation
    reports errors at."""
    h = width / 2
    return np.array([[-h, 0, near], [h, 0, near], [h, 0, depth], [-h, 0, depth]], float)


@summarised
@dataclass(frozen=True)
class TrajectoryError:
    """Errors of a tracked trajectory against a reference, per point evaluated (rows of
    ``points``): ``mean`` and ``std`` per axis (P, 3) mm, ``norm_mean`` and ``norm_std`` (P,) of the
    error vectors' lengths; the ``time_offset`` used (s), the ``registration`` that maps the
    tracked frame onto the reference one (4x4), and the number of ``frames`` compared."""

    points: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    norm_mean: np.ndarray
    norm_std: np.ndarray
    time_offset: float
    registration: np.ndarray
    frames: int


def compare_trajectories(
    times: ArrayLike,
    poses: ArrayLike,
    ref_times: ArrayLike,
    ref_poses: ArrayLike,
    points: ArrayLike | None = None,
    valid: ArrayLike | None = None,
    time_offset_s: float | None = None,
    register: bool = True,
    max_gap: float = 0.1,
) -> TrajectoryError:
    """The error of tracked ``poses`` (N, 4, 4, e.g. ProbeToCamera) against ``ref_poses`` (e.g.
    ProbeToTracker of an optical tracker): the reference is resampled (SLERP) at the tracked
    times shifted by ``time_offset_s`` (found by :func:`time_offset` when None); with
    ``register`` the tracked frame is mapped onto the reference frame by the rigid transform
    that best superposes the two position tracks (Horn), else they must share a frame. The
    error is evaluated at ``points`` (P, 3) of the tracked body (default its origin; e.g.
    :func:`image_corners`)."""
    t, (p, _) = as_float_array(times, "times", ndim=1), as_poses(poses, "poses", finite=False)
    rt, (rp, _) = as_float_array(ref_times, "ref_times", ndim=1), as_poses(ref_poses, "ref_poses")
    v = np.isfinite(p).all(axis=(1, 2)) if valid is None else np.asarray(valid, bool) & np.isfinite(p).all(axis=(1, 2))
    dt = time_offset(t[v], p[v], rt, rp) if time_offset_s is None else float(time_offset_s)
    ref_at, ok = resample_poses(rt, rp, t + dt, max_gap=max_gap)
    use = v & ok
    if use.sum() < 3:
        raise ValueError("fewer than 3 tracked frames fall within the reference")
    reg = rigid_register(p[use, :3, 3], ref_at[use, :3, 3]).transform if register else np.eye(4)
    pts = np.zeros((1, 3)) if points is None else as_float_array(points, "points", ndim=2)
    hom = np.c_[pts, np.ones(len(pts))]
    est = np.einsum("ij,njk,pk->npi", reg, p[use], hom)[:, :, :3]
    ref = np.einsum("njk,pk->npj", ref_at[use], hom)[:, :, :3]
    err = est - ref
    norms = np.linalg.norm(err, axis=2)
    return TrajectoryError(
        pts, err.mean(axis=0), err.std(axis=0), norms.mean(axis=0), norms.std(axis=0), dt, reg, int(use.sum())
    )
