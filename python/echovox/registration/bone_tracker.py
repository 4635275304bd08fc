"""Frame-by-frame bone tracking against a surface model (the work runs in Rust, echovox._core)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .. import _core
from .. import transforms as tf
from .._checks import as_float_array, as_int, as_poses, as_positive, as_weights
from .icp import _icp_options, _model_and_pose, _new
from .uncertainty import PoseUncertainty, pose_uncertainty
from .._repr import summarised
from .._checks import ArrayLike
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # names used in annotations only
    from ..registration.surface import SurfaceModel

__all__ = ["BoneTracker", "TrackState", "TrackStates", "STATUSES", "anatomical_frame"]

#: The statuses of a frame, by the codes :meth:`BoneTracker.update_many` returns.
STATUSES: tuple[str, ...] = tuple(_core.track_status_names())


@summarised
class TrackState(NamedTuple):
    """One frame's result of :class:`BoneTracker` (a named tuple: light to make every frame).

    ``transform`` is the 4x4 PointsToModel pose given for the frame. ``status``:

    - "tracked": ICP's pose, at a plausible bone speed;
    - "speed_limited": an earlier pose of this frame's ICP (the lowest-cost one whose implied
      speed is plausible); its later ones moved the bone too fast;
    - "implausible": every pose ICP found implied an implausible speed; the last pose is kept;
      (plausible: the frame's points move at most ``max_speed`` times the time step plus
      ``jitter``);
    - "too_few_points", "too_few_correspondences", "degenerate", "bad_timestamp": a bad frame
      (fewer than ``min_points`` finite points of positive weight; fewer than 6 points within
      ``max_distance`` of the surface; points that cannot fix a pose, i.e. normal equations
      without solution or with a condition number above 1e8; a timestamp not finite or
      not after the last accepted frame's): the last pose is kept.

    ``kept_previous`` says whether ``transform`` is the last accepted pose. ``rms`` is the
    weighted RMS point-to-plane residual at the pose given (mm; NaN when no ICP ran),
    ``iterations`` the ICP steps taken, ``speed`` the bone speed ICP's final pose implied (mm/s:
    the largest displacement of the frame's points from the last accepted pose over the time
    since it; 0 on the first frame), ``inliers`` the points paired, ``converged`` whether ICP
    met its tolerance. ``anatomy_to_points`` is the tracker's anatomical frame in the points'
    frame (None without one); its translation is the tracked origin. ``uncertainty`` (with the
    tracker's ``uncertainty=True`` or ``max_uncertainty``): the :class:`PoseUncertainty` of an
    accepted frame's pose (None otherwise); ``uncertain``: its uncertainty exceeds the
    tracker's ``max_uncertainty``."""

    transform: np.ndarray
    status: str
    timestamp: float
    rms: float
    iterations: int
    kept_previous: bool
    speed: float
    inliers: int
    converged: bool
    anatomy_to_points: np.ndarray | None = None
    uncertainty: PoseUncertainty | None = None
    uncertain: bool = False


@summarised
@dataclass(frozen=True)
class TrackStates:
    """A series' results of :meth:`BoneTracker.update_many`, one row per frame: the fields of
    :class:`TrackState` as arrays (``status`` as codes into :data:`STATUSES`; ``statuses``
    gives the names)."""

    transform: np.ndarray
    status: np.ndarray
    timestamp: np.ndarray
    rms: np.ndarray
    iterations: np.ndarray
    kept_previous: np.ndarray
    speed: np.ndarray
    inliers: np.ndarray
    converged: np.ndarray
    anatomy_to_points: np.ndarray | None = None
    #: per frame, with the tracker's ``uncertainty``: the pose's uncertainty (mm; NaN for a frame
    #: not accepted), its 6x6 covariance and whether it exceeds ``max_uncertainty``
    uncertainty: np.ndarray | None = None
    covariance: np.ndarray | None = None
    uncertain: np.ndarray | None = None

    @property
    def statuses(self) -> list[str]:
        """Each frame's status as its name (see :data:`STATUSES`)."""
        return [STATUSES[c] for c in self.status]

    @property
    def origins(self) -> np.ndarray | None:
        """The anatomical frame's origin in the points' frame per frame (F, 3), or None."""
        return None if self.anatomy_to_points is None else self.anatomy_to_points[:, :3, 3]

    def __len__(self) -> int:
        return len(self.status)


def anatomical_frame(origin: ArrayLike, axis_point: ArrayLike, reference_point: ArrayLike) -> np.ndarray:
    """A bone's anatomical frame from three model landmarks (mm, model frame), as the 4x4
    AnatomyToModel transform: the origin at ``origin``, z towards ``axis_point`` (e.g. from the
    ankle centre to the knee centre along a tibia), x towards ``reference_point`` made
    perpendicular to z (e.g. the lateral malleolus), y = z x x. ValueError when the three
    points are (nearly) collinear."""
    o, a, r = (
        as_float_array(v, n, ndim=1)
        for v, n in ((origin, "origin"), (axis_point, "axis_point"), (reference_point, "reference_point"))
    )
    for v, n in ((o, "origin"), (a, "axis_point"), (r, "reference_point")):
        if v.shape != (3,):
            raise ValueError(f"{n} must be one point (3,), got shape {v.shape}")
    z = a - o
    if np.linalg.norm(z) == 0:
        raise ValueError("axis_point must differ from origin")
    z /= np.linalg.norm(z)
    x = (r - o) - np.dot(r - o, z) * z
    if np.linalg.norm(x) <= 1e-6 * np.linalg.norm(r - o):
        raise ValueError("reference_point must not lie on the axis through origin and axis_point")
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, np.cross(z, x), z, o
    return m


class BoneTracker:
    """Follows a bone frame by frame: each frame's points (e.g. the echoes of an A-mode brace,
    in the brace frame) are registered to ``model`` (a :class:`echovox.SurfaceModel`) by
    :func:`echovox.icp`, warm-started from the last accepted pose (``init`` for the first
    frame; 4x4 PointsToModel).

    A speed gate keeps the bone plausible: ICP's pose is taken when the largest displacement
    of the frame's points from the last accepted pose is at most ``max_speed`` (mm/s) times the
    time since it plus ``jitter`` (mm, the estimate's own frame-to-frame noise: 0.3 mm of echo
    noise moves a 25-point pose by up to about 0.5 mm, which at 100 frames/s alone reads as
    50 mm/s); otherwise the lowest-cost pose ICP went through that is plausible
    ("speed_limited"), and if that is only its start, the last pose is kept ("implausible").
    A bad frame (NaN points, too few valid points or pairs, degenerate geometry, a timestamp
    not after the last accepted one) never raises: it keeps the last pose and says why in the
    :class:`TrackState`. Only accepted frames move the clock the speed is measured from.

    The ICP options are those of :func:`echovox.icp`; here ``max_iterations`` defaults to 20,
    ``tolerance`` to 0.01 mm (a frame's pose is no better than its echoes' noise, tenths of a
    millimetre; a tighter tolerance costs iterations and changes no pose by more than it) and
    ``correspondence`` to "walk": each point's closest point is followed across the mesh from
    frame to frame and step to step, and paired exactly where ICP stops, so every pose is one
    exact ICP (``correspondence="mesh"``) stops at too; on benches/band.py's swinging tibia it
    tracks 1.3x as many frames a second, with the same errors (benches/RESULTS.md). Within the
    tolerance the two can stop at different poses.
    ``anatomy``, a 4x4 AnatomyToModel frame (see :func:`anatomical_frame`), adds its pose in
    the points' frame to every state. ``uncertainty=True`` adds each accepted pose's
    :class:`PoseUncertainty` (:func:`pose_uncertainty` under the tracker's kernel: its
    covariance, its weakest direction; one more pairing of the points a frame); with
    ``max_uncertainty`` (mm) a pose whose uncertainty exceeds it is flagged ``uncertain`` (it
    is still the pose given: what to do with it is the caller's). Deterministic: the same
    frames give the same bits."""

    def __init__(
        self,
        model: SurfaceModel,
        init: ArrayLike,
        max_speed: float = 100.0,
        jitter: float = 1.0,
        max_iterations: int = 20,
        max_distance: float = 10.0,
        kernel: str = "l2",
        kernel_scale: float = 1.0,
        trim_fraction: float = 0.0,
        correspondence: str = "walk",
        tolerance: float = 0.01,
        min_points: int = 6,
        anatomy: ArrayLike | None = None,
        uncertainty: bool = False,
        max_uncertainty: float | None = None,
    ):
        model, m = _model_and_pose(model, init)
        if not isinstance(uncertainty, (bool, np.bool_)):
            raise TypeError(f"uncertainty must be True or False, got {uncertainty!r}")
        if max_uncertainty is not None:
            max_uncertainty = as_positive(max_uncertainty, "max_uncertainty")
        self.max_uncertainty = max_uncertainty
        self.uncertainty = bool(uncertainty) or max_uncertainty is not None
        self._pairing = dict(max_distance=float(max_distance), kernel=kernel, kernel_scale=float(kernel_scale))
        opts = _icp_options(
            max_iterations, max_distance, kernel, kernel_scale, trim_fraction, correspondence, tolerance
        )
        if correspondence in ("mesh", "walk") and not model.has_surface:
            raise ValueError(
                f"correspondence {correspondence!r} needs a model with triangles; this one is a point cloud: use "
                "correspondence='vertex'"
            )
        self.anatomy = None
        if anatomy is not None:
            a, one = as_poses(anatomy, "anatomy")
            if not one:
                raise ValueError(f"anatomy must be one 4x4 frame, got shape {a.shape}")
            self.anatomy = a[0]
        self.model = model
        self._core = _core.BoneTracker(
            model._core,
            m,
            as_positive(max_speed, "max_speed"),
            float(jitter),
            as_int(min_points, "min_points", minimum=6),
            opts,
        )

    @property
    def pose(self) -> np.ndarray:
        """The last accepted pose (4x4 PointsToModel)."""
        return self._core.pose

    @property
    def last_time(self) -> float | None:
        """The time of the last accepted frame (None before the first)."""
        return self._core.last_time

    def reset(self, pose: ArrayLike) -> None:
        """Starts again from ``pose`` (4x4 PointsToModel), forgetting the clock."""
        m, single = as_poses(pose, "pose")
        if not single:
            raise ValueError(f"pose must be one 4x4 pose, got shape {m.shape}")
        self._core.reset(np.ascontiguousarray(m[0]))

    def _anatomy(self, transforms: np.ndarray) -> np.ndarray | None:
        return None if self.anatomy is None else tf.compose(tf.invert(transforms), self.anatomy)

    def update(self, points: ArrayLike, weights: ArrayLike | None = None, timestamp: float = 0.0) -> TrackState:
        """One frame: (N, 3) points (NaN rows are left out), optional (N,) weights >= 0 and its
        time in seconds."""
        try:
            # as given, when the engine takes it as it is (float64 C-contiguous arrays, a number)
            state = self._core.update(points, weights, timestamp)
        except (TypeError, ValueError):
            # anything else is converted, or refused with the reason, here
            p = as_float_array(points, "points", ndim=2, finite=False)
            if p.shape[1:] != (3,):
                raise ValueError(f"points must have shape (N, 3), got {p.shape}") from None
            state = self._core.update(np.ascontiguousarray(p), as_weights(weights, len(p)), float(timestamp))
        anatomy = None if self.anatomy is None else self._anatomy(state[0])
        u = self._uncertainty(points, weights, state[0], state[1]) if self.uncertainty else None
        return _new(TrackState, tuple(state[:9]) + (anatomy, u, u is not None and self._exceeds(u)))

    def _uncertainty(self, points, weights, transform, status) -> PoseUncertainty | None:
        if status not in ("tracked", "speed_limited"):
            return None
        return pose_uncertainty(self.model, points, transform, weights, **self._pairing)

    def _exceeds(self, u: PoseUncertainty) -> bool:
        return self.max_uncertainty is not None and u.exceeds(self.max_uncertainty)

    def update_many(self, points: ArrayLike, timestamps: ArrayLike, weights: ArrayLike | None = None) -> TrackStates:
        """A recorded series in one call: (F, N, 3) points, (F,) timestamps (s) and optional
        (F, N) weights; the same as calling :meth:`update` frame by frame."""
        p = as_float_array(points, "points", ndim=3, finite=False)
        if p.shape[2:] != (3,):
            raise ValueError(f"points must have shape (F, N, 3), got {p.shape}")
        t = as_float_array(timestamps, "timestamps", ndim=1, finite=False)
        if len(t) != len(p):
            raise ValueError(f"timestamps must hold one time per frame ({len(p)}), got {len(t)}")
        w = None
        if weights is not None:
            w = as_float_array(weights, "weights", ndim=2)
            if w.shape != p.shape[:2]:
                raise ValueError(f"weights must have shape {p.shape[:2]}, got {w.shape}")
            if np.any(w < 0):
                raise ValueError("weights must be >= 0")
            w = np.ascontiguousarray(w)
        m, status, rms, it, kept, speed, inl, conv = self._core.update_many(
            np.ascontiguousarray(p), w, np.ascontiguousarray(t)
        )
        extra = {}
        if self.uncertainty:
            us = [self._uncertainty(p[i], None if w is None else w[i], m[i], STATUSES[c]) for i, c in enumerate(status)]
            extra = dict(
                uncertainty=np.array([np.nan if u is None else u.uncertainty for u in us]),
                covariance=np.array([np.full((6, 6), np.nan) if u is None else u.covariance for u in us]).reshape(
                    -1, 6, 6
                ),
                uncertain=np.array([u is not None and self._exceeds(u) for u in us], bool),
            )
        return TrackStates(
            transform=m,
            status=status,
            timestamp=t.copy(),
            rms=rms,
            iterations=it,
            kept_previous=kept,
            speed=speed,
            inliers=inl,
            converged=conv,
            anatomy_to_points=self._anatomy(m) if len(m) else None,
            **extra,
        )
