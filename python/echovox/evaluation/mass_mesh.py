"""A mass's surface from a tracked sweep, as seed 001 builds it: the mass segmented in every
frame, the masks compounded into a volume, its surface extracted."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .._checks import ArrayLike
from .._repr import summarised
from ..io.mesh import Mesh
from ..io.volume import Volume
from .extract_mesh import extract_mesh
from .segment_mass import MassSegmentation, segment_mass

__all__ = ["mass_mesh", "MassMesh"]


@summarised
@dataclass(frozen=True)
class MassMesh:
    """``mesh`` the mass's surface (mm, in the frame of the poses), ``volume`` the compounded
    masks (the fraction of mask pixels per voxel for MEAN compounding), ``segmentations`` one
    per frame, and ``frames_with_mass`` how many found it."""

    mesh: Mesh
    frames_with_mass: int
    volume: Volume = field(repr=False)
    segmentations: list = field(repr=False)


def mass_mesh(images: ArrayLike, image_to_reference: ArrayLike, valid: ArrayLike | None = None, roi: tuple | None = None, polarity: str = "bright",
              spacing: float = 0.5, compounding: str = "mean", smooth: int = 10, progress: "Callable[[int], object] | None" = None,
              **segmentation) -> MassMesh:
    """The surface of the mass in the (N, H, W) ``images`` posed by ``image_to_reference`` (N, 4,
    4; ``valid`` frames only): :func:`segment_mass` in each (``roi``, ``polarity`` and the other
    ``segmentation`` options), the masks compounded at ``spacing`` mm (``compounding`` "mean":
    each voxel the fraction of mask pixels that reached it, whose 0.5 level is unbiased; "max":
    seed 001's label volume, which grows the surface by up to a voxel), then
    :func:`extract_mesh` at level 0.5 with ``smooth`` Taubin steps, largest piece only.
    ``progress(done)`` is called per frame segmented. No frame seeing the mass gives
    ValueError.

    What the segmentation assumes: each frame cuts at most one mass, inside ``roi``, of the
    given ``polarity`` (brighter than its surroundings, or darker), whose mean echo stands out
    of the ring around it by ``min_contrast`` of the ring's standard deviation, and which is
    the largest component near the roi's centre after Otsu's threshold (or ``threshold``). A
    frame that breaks this (no component of ``min_area``, or too little contrast: a frame past
    the mass, a mass as echoic as the tissue, a bright reflector larger than the mass near the
    centre) is reported in ``segmentations`` as not found, with its ``contrast`` and
    ``confidence``, and adds an empty mask: the compounded volume takes it as seeing no mass
    there, so frames through the mass that fail pull its surface in. Check
    ``frames_with_mass`` against the sweep and the segmentations' contrast before trusting
    the mesh."""
    from ..volume import VolumeReconstructor

    frames = np.asarray(images)
    if frames.ndim != 3:
        raise ValueError(f"images must be (N, H, W) frames, got shape {frames.shape}")
    m = np.asarray(image_to_reference, dtype=np.float64)
    if m.shape != (len(frames), 4, 4):
        raise ValueError(f"image_to_reference must hold one 4x4 pose per frame ({len(frames)}), got shape {m.shape}")
    ok = np.ones(len(frames), bool) if valid is None else np.asarray(valid, bool)
    if ok.shape != (len(frames),):
        raise ValueError(f"valid must hold one flag per frame ({len(frames)}), got shape {ok.shape}")
    segs: list[MassSegmentation | None] = []
    for i, image in enumerate(frames):
        segs.append(segment_mass(image, roi=roi, polarity=polarity, **segmentation) if ok[i] else None)
        if progress is not None:
            progress(i + 1)
    found = np.array([s is not None and s.found for s in segs])
    if not found.any():
        raise ValueError("no frame sees the mass (check roi, polarity and min_contrast)")
    masks = np.stack([s.mask if s is not None else np.zeros(frames.shape[1:], bool) for s in segs]).astype(np.uint8)
    rec = VolumeReconstructor(spacing, interpolation="nearest", compounding=compounding)
    rec.fit_grid(m, (frames.shape[2], frames.shape[1]), ok)
    rec.insert_many(masks, m, ok)
    volume = rec.volume()
    return MassMesh(extract_mesh(volume, 0.5, smooth=smooth), int(found.sum()), volume, segs)
