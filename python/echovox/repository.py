"""TransformRepository: named coordinate-frame transforms (PLUS ``FromToTo`` names), chained
and inverted on request, with validity propagated along the chain."""

from __future__ import annotations

import re
from collections import deque

import numpy as np

from ._checks import as_poses
from ._checks import ArrayLike
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # names used in annotations only
    from .io.tracked_sequence import TrackedSequence

__all__ = ["TransformRepository", "split_transform_name"]

_NAME = re.compile(r"^([A-Z][A-Za-z0-9]*?)To([A-Z][A-Za-z0-9]*?)(?:Transform)?$")


def split_transform_name(name: str) -> tuple[str, str]:
    """``"ProbeToTracker"`` (or ``"ProbeToTrackerTransform"``) -> ``("Probe", "Tracker")``."""
    m = _NAME.match(name) if isinstance(name, str) else None
    if not m:
        raise ValueError(
            f"transform name must look like 'FromToTo' with capitalised frame names "
            f"(e.g. 'ProbeToTracker'), got {name!r}"
        )
    return m.group(1), m.group(2)


def _inverse(stack: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.inv(stack)
    except np.linalg.LinAlgError:
        raise ValueError("a transform in the chain is singular and cannot be inverted") from None


class TransformRepository:
    """Transforms between named frames.

    ``set("ProbeToTracker", T, valid)`` stores a transform (a (4, 4) matrix or an (N, 4, 4)
    trajectory, with a bool or an (N,) validity); ``get("ImageToReference")`` finds the chain of
    stored transforms (each used forwards or inverted) that connects the two frames and returns
    ``(matrix_or_trajectory, valid)``, where ``valid`` is false wherever any link is invalid.
    A transform that would close a loop (its frames are already connected through others) is
    refused, so every answer is unambiguous. All trajectories must share one length; single
    matrices broadcast against them.

    A link used backwards is inverted exactly as stored (the general matrix inverse, as PLUS's
    repository does), not as the rigid transform it approximates: tracking files store
    rotations to about six digits, and the rigid shortcut R^T would differ from the true
    inverse at that level, enough to move reconstructed pixels between voxels.
    """

    def __init__(self):
        self._edges: dict[tuple[str, str], tuple[np.ndarray, np.ndarray, bool]] = {}

    # -- storing ---------------------------------------------------------------------------
    def set(self, name: str, transform: ArrayLike, valid: ArrayLike = True) -> None:
        """Stores ``transform`` (4x4, or (N, 4, 4) per frame) under its PLUS name, e.g.
        "ProbeToTracker", with its validity (a bool or (N,)); its inverse is known too.
        """
        src, dst = split_transform_name(name)
        if src == dst:
            raise ValueError(f"{name}: a transform from a frame to itself is not stored")
        stack, single = as_poses(transform, name, finite=False)
        v = np.asarray(valid, dtype=bool)
        if v.ndim == 0:
            v = np.full(len(stack), bool(v))
        elif v.shape != (len(stack),):
            raise ValueError(f"valid for {name} must be a bool or have shape ({len(stack)},), got {v.shape}")
        # non-finite matrices can only be stored as invalid
        finite = np.all(np.isfinite(stack), axis=(1, 2))
        if np.any(v & ~finite):
            raise ValueError(f"{name}[{int(np.flatnonzero(v & ~finite)[0])}] is not finite but marked valid")
        stack = np.where(finite[:, None, None], stack, np.eye(4))
        pair = {(src, dst), (dst, src)}
        others = {len(s) for k, (s, _, one) in self._edges.items() if not one and k not in pair}
        if not single and others and len(stack) not in others:
            raise ValueError(f"{name} has {len(stack)} poses, the repository's trajectories have {others.pop()}")
        if (src, dst) in self._edges:
            key = (src, dst)
        elif (dst, src) in self._edges:
            key, stack = (dst, src), _inverse(stack)  # one edge per pair, kept in its first direction
        else:
            path = self._path(src, dst)
            if path is not None:
                raise ValueError(
                    f"{name} would close a loop: {src} and {dst} are already connected through "
                    f"{' -> '.join(path)}; remove a transform first"
                )
            key = (src, dst)
        self._edges[key] = (stack, v, single)

    def remove(self, name: str) -> None:
        """Forgets the transform ``name`` (stored either way round)."""
        src, dst = split_transform_name(name)
        for key in ((src, dst), (dst, src)):
            if key in self._edges:
                del self._edges[key]
                return
        raise KeyError(f"{name} is not stored")

    def set_from_sequence(self, sequence: TrackedSequence) -> None:
        """Stores every transform of a TrackedSequence with its per-frame validity."""
        for name, traj in sequence.transforms.items():
            self.set(name, traj, sequence.transform_valid.get(name, True))

    # -- querying --------------------------------------------------------------------------
    @property
    def frames(self) -> list[str]:
        """The names of the coordinate frames the stored transforms connect, sorted."""
        return sorted({f for key in self._edges for f in key})

    @property
    def names(self) -> list[str]:
        """The stored transforms, as named when stored (or the reverse name)."""
        return [f"{a}To{b}" for a, b in self._edges]

    def _neighbours(self, frame):
        for a, b in self._edges:
            if a == frame:
                yield b
            elif b == frame:
                yield a

    def _path(self, src: str, dst: str) -> list[str] | None:
        previous = {src: None}
        queue = deque([src])
        while queue:
            f = queue.popleft()
            if f == dst:
                path = [f]
                while previous[path[-1]] is not None:
                    path.append(previous[path[-1]])
                return path[::-1]
            for g in self._neighbours(f):
                if g not in previous:
                    previous[g] = f
                    queue.append(g)
        return None

    def has(self, name: str) -> bool:
        """Whether ``name`` (e.g. "ImageToReference") can be resolved through the stored transforms."""
        src, dst = split_transform_name(name)
        return src == dst or self._path(src, dst) is not None

    def get(self, name: str):
        """``(transform, valid)`` for ``"FromToTo"``: a (4, 4) matrix and a bool when every link
        is a single matrix, else an (N, 4, 4) trajectory and an (N,) bool array."""
        src, dst = split_transform_name(name)
        if src == dst:
            return np.eye(4), True
        path = self._path(src, dst)
        if path is None:
            known = ", ".join(self.names) or "none"
            raise KeyError(f"{name}: no chain of stored transforms connects {src} to {dst} (stored: {known})")
        result, valid, single = np.eye(4)[None], np.ones(1, bool), True
        for a, b in zip(path, path[1:]):
            if (a, b) in self._edges:
                m, v, s = self._edges[(a, b)]
            else:
                m, v, s = self._edges[(b, a)]
                m = _inverse(m)
            # result maps src -> a; m maps a -> b; so b <- m @ result
            result = np.matmul(m, result)
            valid = valid & v
            single = single and s
        return (result[0], bool(valid[0])) if single else (result, valid)

    def __contains__(self, name: str) -> bool:
        return self.has(name)

    def __repr__(self) -> str:
        return f"TransformRepository({', '.join(self.names)})"
