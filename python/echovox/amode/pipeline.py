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


def echo_points(origins: np.ndarray, directions: np.ndarray, echoes: Echoes, cap: float | None) -> tuple[np.ndarray, np.ndarray]:
    """The valid echoes as points along their transducers' beams (NaN elsewhere) and their
    weights: 1 (0 where invalid), or with ``cap`` the confidence over ``cap``, at most 1."""
    d = np.where(echoes.valid, echoes.depth, np.nan)
    pts = origins + d[..., None] * directions
    if cap is not None:
        w = np.where(echoes.valid, np.minimum(echoes.confidence, cap) / cap, 0.0)
    else:
        w = echoes.valid.astype(np.float64)
    return pts, w


class Pipeline:
    """Turns A-mode RF frames into bone poses: ``detector`` finds each transducer's echo, the
    ``brace`` turns the valid ones into brace-frame points, and ``tracker`` (a
    :class:`echovox.BoneTracker` started at the bone's BraceToBone pose) registers them to the
    bone model. Transducers without a valid echo are left out of the frame (weight 0). With
    ``weighted=True`` each point is weighted by its echo's confidence (capped at
    ``max_weight`` times the threshold), so that weak echoes count less."""

    def __init__(self, brace: Brace, detector: EchoDetector, tracker: BoneTracker, weighted: bool = False, max_weight: float = 3.0):
        check_brace_and_detector(brace, detector)
        if not isinstance(tracker, BoneTracker):
            raise TypeError(f"tracker must be an echovox.BoneTracker, got {type(tracker).__name__}")
        self.brace, self.detector, self.tracker = brace, detector, tracker
        self.weighted, self.max_weight = bool(weighted), float(max_weight)
        self._origins, self._directions = brace.origins, brace.directions

    def _points(self, echoes: Echoes) -> tuple[np.ndarray, np.ndarray]:
        return echo_points(self._origins, self._directions, echoes, self.max_weight * max(self.detector.threshold, 1e-12) if self.weighted else None)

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
        pts, w = self._points(e)
        return self.tracker.update(pts, w, timestamp)

    def process_many(self, frames: ArrayLike, timestamps: ArrayLike) -> PipelineResult:
        """A recording (F, n_transducers, n_samples) with (F,) timestamps, in two engine calls."""
        e = self.detector.detect_many(frames)
        if e.depth.shape[1] != len(self.brace):
            raise ValueError(f"the frames hold {e.depth.shape[1]} lines for a brace of {len(self.brace)} transducers")
        pts, w = self._points(e)
        return PipelineResult(self.tracker.update_many(pts, timestamps, w), e, pts)
