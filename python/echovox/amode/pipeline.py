"""From RF frames to bone poses: echo detection, the brace's geometry and the bone tracker."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import transforms as tf
from ..registration.bone_tracker import BoneTracker, TrackState, TrackStates
from .brace import Brace
from .detector import EchoDetector, Echoes
from .._repr import summarised
from .._checks import ArrayLike

__all__ = ["Pipeline", "PipelineResult"]


@summarised
@dataclass(frozen=True)
class PipelineResult:
    """What :meth:`Pipeline.process_many` gives for a recording: the tracker's states (poses are
    BraceToBone, i.e. the points' frame to the model's), the echoes of every frame ((F, n)
    arrays) and the brace-frame points used ((F, n, 3), NaN where no valid echo)."""

    states: TrackStates
    echoes: Echoes
    points: np.ndarray

    @property
    def bone_to_brace(self) -> np.ndarray:
        """(F, 4, 4) bone poses in the brace frame (the inverse of the tracker's)."""
        return tf.invert(self.states.transform)

    @property
    def valid_points(self) -> np.ndarray:
        """(F,) the number of valid echoes per frame."""
        return self.echoes.valid.sum(axis=1)


def check_brace_and_detector(brace: Brace, detector: EchoDetector) -> None:
    """Refuses a brace or detector of the wrong type, or a detector with another number of windows."""
    if not isinstance(brace, Brace):
        raise TypeError(f"brace must be an echovox.amode.Brace, got {type(brace).__name__}")
    if not isinstance(detector, EchoDetector):
        raise TypeError(f"detector must be an echovox.amode.EchoDetector, got {type(detector).__name__}")
    if detector.windows is not None and len(detector.windows) != len(brace):
        raise ValueError(f"the detector has {len(detector.windows)} windows for a brace of {len(brace)} transducers")


def echo_points(
    origins: np.ndarray, directions: np.ndarray, echoes: Echoes, cap: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """The valid echoes as points along their transducers' beams (NaN elsewhere) and their
    weights: 1 (0 where invalid), or with ``cap`` the confidence over ``cap``, at most 1."""
    d = np.where(echoes.valid, echoes.depth, np.nan)
    pts = origins + d[..., None] * directions
    if cap is not None:
        w = np.where(echoes.valid, np.minimum(echoes.confidence, cap) / cap, 0.0)
    else:
        w = echoes.valid.astype(np.float64)
    return pts, w


def _stack_states(states: list[TrackState], t: np.ndarray, uncertainty: bool) -> TrackStates:
    """Frame-by-frame states as one TrackStates (with the uncertainty columns when the tracker
    gives them)."""
    from ..registration.bone_tracker import STATUSES

    def col(name, dtype=float):
        return np.array([getattr(s, name) for s in states], dtype)

    n = len(states)
    extra = {}
    if uncertainty:
        extra = dict(
            uncertainty=np.array([np.nan if s.uncertainty is None else s.uncertainty.uncertainty for s in states]),
            covariance=np.array(
                [np.full((6, 6), np.nan) if s.uncertainty is None else s.uncertainty.covariance for s in states]
            ),
            uncertain=col("uncertain", bool),
        )
    return TrackStates(
        transform=np.array([s.transform for s in states]).reshape(n, 4, 4),
        status=np.array([STATUSES.index(s.status) for s in states]),
        timestamp=t.copy(),
        rms=col("rms"),
        iterations=col("iterations", np.int64),
        kept_previous=col("kept_previous", bool),
        speed=col("speed"),
        inliers=col("inliers", np.int64),
        converged=col("converged", bool),
        anatomy_to_points=None
        if not n or states[0].anatomy_to_points is None
        else np.array([s.anatomy_to_points for s in states]),
        **extra,
    )


class Pipeline:
    """Turns A-mode RF frames into bone poses: ``detector`` finds each transducer's echo, the
    ``brace`` turns the valid ones into brace-frame points, and ``tracker`` (a
    :class:`echovox.BoneTracker` started at the bone's BraceToBone pose) registers them to the
    bone model. Transducers without a valid echo are left out of the frame (weight 0). With
    ``weighted=True`` each point is weighted by its echo's confidence (capped at
    ``max_weight`` times the threshold), so that weak echoes count less.

    With ``gate`` (mm) an echo also has to agree with the registered bone model: each beam is
    cast on the model at the tracker's last accepted pose, and an echo counts only if its beam
    meets the model and its depth lies within ``gate`` of where it does (a beam that misses the
    bone, or a line that has lost its bone echo and reports a tissue interface instead, is
    dropped). Frames are then tracked one at a time (:meth:`process_many` as :meth:`process`)."""

    def __init__(
        self,
        brace: Brace,
        detector: EchoDetector,
        tracker: BoneTracker,
        weighted: bool = False,
        max_weight: float = 3.0,
        gate: float | None = None,
    ):
        check_brace_and_detector(brace, detector)
        if not isinstance(tracker, BoneTracker):
            raise TypeError(f"tracker must be an echovox.BoneTracker, got {type(tracker).__name__}")
        if gate is not None and not (np.isfinite(gate) and gate > 0):
            raise ValueError(f"gate must be > 0 mm, got {gate!r}")
        self.brace, self.detector, self.tracker = brace, detector, tracker
        self.weighted, self.max_weight = bool(weighted), float(max_weight)
        self.gate = None if gate is None else float(gate)
        self._origins, self._directions = brace.origins, brace.directions

    def predicted_depths(self) -> np.ndarray:
        """(n,) where each beam meets the bone model at the tracker's last accepted pose (mm
        from the face; NaN where it misses)."""
        m = self.tracker.pose
        o = self._origins @ m[:3, :3].T + m[:3, 3]
        u = self._directions @ m[:3, :3].T
        h = self.tracker.model.raycast(o, u, cull_back_faces=True)
        return np.where(h.found, h.distance, np.nan)

    def _gated(self, e: Echoes) -> Echoes:
        predicted = self.predicted_depths()
        agree = np.isfinite(predicted) & (np.abs(e.depth - predicted) <= self.gate)
        return Echoes(e.depth, e.confidence, e.sharpness, e.valid & agree)

    def _points(self, echoes: Echoes) -> tuple[np.ndarray, np.ndarray]:
        return echo_points(
            self._origins,
            self._directions,
            echoes,
            self.max_weight * max(self.detector.threshold, 1e-12) if self.weighted else None,
        )

    def reset(self, brace_to_bone: ArrayLike) -> None:
        """Starts a new recording: the tracker again from ``brace_to_bone`` (4x4), and the
        detector's recording levels forgotten."""
        self.tracker.reset(brace_to_bone)
        self.detector.reset_statistics()

    def process(self, frame: ArrayLike, timestamp: float) -> TrackState:
        """One RF frame (n_transducers, n_samples) at ``timestamp`` s: the tracker's state."""
        e = self.detector.detect(frame)
        if len(e) != len(self.brace):
            raise ValueError(f"the frame holds {len(e)} lines for a brace of {len(self.brace)} transducers")
        if self.gate is not None:
            e = self._gated(e)
        pts, w = self._points(e)
        return self.tracker.update(pts, w, timestamp)

    def process_many(self, frames: ArrayLike, timestamps: ArrayLike) -> PipelineResult:
        """A recording (F, n_transducers, n_samples) with (F,) timestamps, in two engine calls."""
        e = self.detector.detect_many(frames)
        if e.depth.shape[1] != len(self.brace):
            raise ValueError(f"the frames hold {e.depth.shape[1]} lines for a brace of {len(self.brace)} transducers")
        if self.gate is None:
            pts, w = self._points(e)
            return PipelineResult(self.tracker.update_many(pts, timestamps, w), e, pts)
        t = np.asarray(timestamps, float)
        if t.shape != (len(e.depth),):
            raise ValueError(f"timestamps must hold one time per frame ({len(e.depth)}), got shape {t.shape}")
        gated, states, points = [], [], []
        for k in range(len(t)):
            g = self._gated(Echoes(e.depth[k], e.confidence[k], e.sharpness[k], e.valid[k]))
            pts, w = self._points(g)
            states.append(self.tracker.update(pts, w, float(t[k])))
            gated.append(g.valid)
            points.append(pts)
        return PipelineResult(
            _stack_states(states, t, self.tracker.uncertainty),
            Echoes(e.depth, e.confidence, e.sharpness, np.array(gated).reshape(e.valid.shape)),
            np.array(points).reshape(len(t), len(self.brace), 3),
        )
