"""Several bones followed by one brace: each transducer group (the rig's ``Group``) tracks its
own bone (e.g. the tibia and the fibula), and their relative pose comes out frame by frame."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .. import transforms as tf
from .._checks import ArrayLike
from .._repr import summarised
from ..registration.bone_tracker import BoneTracker, TrackState, TrackStates
from .brace import Brace
from .detector import EchoDetector, Echoes
from .pipeline import check_brace_and_detector, echo_points

__all__ = ["BonesPipeline", "BonesResult"]


@summarised
@dataclass(frozen=True)
class BonesResult:
    """What :meth:`BonesPipeline.process_many` gives: each bone's tracker states (by group) and
    the frames' echoes."""

    states: dict[str, TrackStates]
    echoes: Echoes

    def bone_to_brace(self, group: str) -> np.ndarray:
        """(F, 4, 4) the pose of ``group``'s bone in the brace frame."""
        return tf.invert(self.states[group].transform)

    def relative(self, a: str, b: str) -> np.ndarray:
        """(F, 4, 4) bone ``b``'s frame to bone ``a``'s (``p_a = T @ p_b``): for two models
        in one frame at rest (the VHF tibia and fibula), the identity at rest."""
        return tf.compose(self.states[a].transform, self.bone_to_brace(b))


class BonesPipeline:
    """RF frames to the poses of several bones: ``detector`` finds every transducer's echo,
    and each group of ``brace`` (:attr:`Brace.groups`) named in ``trackers`` sends its echoes,
    placed through its transducers' geometry, to its own :class:`echovox.BoneTracker` (each
    with its own bone model and speed gate). Transducers of groups not named are not used.
    The bones move independently: nothing ties one tracker to another, so a bone that slides
    against its neighbour (the fibula against the tibia) is followed as it moves, which a
    single rigid model of both cannot do. ``weighted`` and ``max_weight`` as for
    :class:`Pipeline`."""

    def __init__(
        self,
        brace: Brace,
        detector: EchoDetector,
        trackers: Mapping[str, BoneTracker],
        weighted: bool = False,
        max_weight: float = 3.0,
    ):
        check_brace_and_detector(brace, detector)
        if not trackers:
            raise ValueError("trackers must name at least one group of the brace")
        groups = np.array(brace.groups)
        self.brace, self.detector = brace, detector
        self._cap = max_weight * max(detector.threshold, 1e-12) if weighted else None
        self._origins, self._directions = brace.origins, brace.directions
        self._groups: dict[str, tuple[np.ndarray, BoneTracker]] = {}
        for name, tracker in trackers.items():
            if not isinstance(tracker, BoneTracker):
                raise TypeError(
                    f"the tracker of group {name!r} must be an echovox.BoneTracker, got {type(tracker).__name__}"
                )
            idx = np.flatnonzero(groups == name)
            if len(idx) == 0:
                raise ValueError(f"the brace has no group {name!r}; its groups: {sorted(set(brace.groups))}")
            if len(idx) < 6:
                raise ValueError(f"group {name!r} has {len(idx)} transducers: a bone's pose needs at least 6 echoes")
            self._groups[name] = (idx, tracker)

    @property
    def groups(self) -> list[str]:
        """The groups tracked, each with its own bone."""
        return list(self._groups)

    def tracker(self, group: str) -> BoneTracker:
        """The tracker of ``group``'s bone."""
        return self._groups[group][1]

    def _points(self, frames, many: bool):
        e = self.detector.detect_many(frames) if many else self.detector.detect(frames)
        if e.depth.shape[-1] != len(self.brace):
            raise ValueError(f"the frame holds {e.depth.shape[-1]} lines for a brace of {len(self.brace)} transducers")
        pts, w = echo_points(self._origins, self._directions, e, self._cap)
        return e, pts, w

    def process(self, frame: ArrayLike, timestamp: float) -> dict[str, TrackState]:
        """One RF frame (n_transducers, n_samples): each group's tracker state."""
        _, pts, w = self._points(frame, False)
        return {name: tracker.update(pts[idx], w[idx], timestamp) for name, (idx, tracker) in self._groups.items()}

    def process_many(self, frames: ArrayLike, timestamps: ArrayLike) -> BonesResult:
        """A recording (F, n_transducers, n_samples) with (F,) timestamps."""
        e, pts, w = self._points(frames, True)
        return BonesResult(
            {
                name: tracker.update_many(pts[:, idx], timestamps, w[:, idx])
                for name, (idx, tracker) in self._groups.items()
            },
            e,
        )
