"""A mass's surface from a tracked sweep, as seed 001 builds it: the mass segmented in every
frame, the masks compounded into a volume, its surface extracted."""

from __future__ import annotations

import dataclasses
import inspect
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
    memberships or masks (their mean per voxel for MEAN compounding), ``segmentations`` one
    per frame, ``frames_with_mass`` how many found it and ``frames_left_out`` how many missed
    it between frames that saw it (left out of the compounding)."""

    mesh: Mesh
    frames_with_mass: int
    volume: Volume = field(repr=False)
    segmentations: list = field(repr=False)
    frames_left_out: int = 0


def _unblur(mesh: Mesh, variance: float) -> Mesh:
    """Undoes, to first order, the shrinking of a surface extracted at the half level of a
    volume blurred by a Gaussian of ``variance`` mm^2: a blurred body's half level lies inside
    it by variance times its mean curvature H, so each vertex moves out along its normal by
    that (the cotangent Laplacian gives -2 H n per vertex)."""
    v, f = mesh.vertices.astype(np.float64), mesh.faces
    lap = np.zeros_like(v)
    area = np.zeros(len(v))
    for a, b, c in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        i, j, k = f[:, a], f[:, b], f[:, c]
        u, w = v[i] - v[k], v[j] - v[k]
        cross = np.linalg.norm(np.cross(u, w), axis=1)
        cot = np.einsum("ij,ij->i", u, w) / np.maximum(cross, 1e-12)
        np.add.at(lap, i, cot[:, None] * (v[j] - v[i]))
        np.add.at(lap, j, cot[:, None] * (v[i] - v[j]))
        np.add.at(area, k, cross / 6.0)
    lap /= 2.0 * np.maximum(area, 1e-12)[:, None]
    shift = -0.5 * variance * lap
    # kept to half the blur's width (a sliver triangle's curvature is no curvature)
    size = np.linalg.norm(shift, axis=1)
    limit = 0.5 * np.sqrt(variance)
    shift *= np.minimum(1.0, limit / np.maximum(size, 1e-12))[:, None]
    return dataclasses.replace(mesh, vertices=(v + shift).astype(mesh.vertices.dtype))


def _overlaps(a: np.ndarray, b: np.ndarray) -> bool:
    return bool((a & b).sum() > 0.5 * min(a.sum(), b.sum()))


def _around(mask: np.ndarray, roi: tuple | None) -> tuple[int, int, int, int]:
    """The rectangle around ``mask`` grown by half its size each way, inside ``roi``."""
    rows, cols = np.nonzero(mask)
    h, w = mask.shape
    x0, y0, x1, y1 = (0, 0, w, h) if roi is None else (roi[0], roi[1], roi[0] + roi[2], roi[1] + roi[3])
    mw, mh = cols.max() - cols.min() + 1, rows.max() - rows.min() + 1
    left, top = max(x0, cols.min() - mw // 2), max(y0, rows.min() - mh // 2)
    right, bottom = min(x1, cols.max() + 1 + mw // 2), min(y1, rows.max() + 1 + mh // 2)
    return int(left), int(top), int(right - left), int(bottom - top)


def _track(frames, segs: list, high: float, low: float, roi, polarity: str, options: dict) -> list:
    """Hysteresis along the sweep: frames whose mass stands out by ``high`` are sure of it; a
    frame next to a sure one (recording order) whose blob stands out by ``low`` and overlaps
    the neighbour's mask by half the smaller is taken too, and so on outward. A neighbour
    whose blob is elsewhere is searched again near the sure frame's mask. Faint blobs not so
    reached are dropped (not found)."""
    n = len(segs)
    segs = list(segs)
    sure = np.array([s is not None and s.found and s.contrast >= high for s in segs])
    tried = np.zeros(n, bool)
    todo = list(np.flatnonzero(sure))
    while todo:
        i = todo.pop()
        for j in (i - 1, i + 1):
            if not (0 <= j < n) or sure[j] or segs[j] is None:
                continue
            near = segs[j].found and segs[j].contrast >= low and _overlaps(segs[i].mask, segs[j].mask)
            if not near and not tried[j]:
                tried[j] = True
                again = segment_mass(
                    frames[j], roi=_around(segs[i].mask, roi), polarity=polarity, min_contrast=low, **options
                )
                if again.found and _overlaps(segs[i].mask, again.mask):
                    segs[j], near = again, True
            if near:
                sure[j] = True
                todo.append(j)
    return [
        dataclasses.replace(
            s, found=False, area=0, ellipse=None, mask=np.zeros_like(s.mask), contour=None, membership=None
        )
        if s is not None and s.found and not sure[i]
        else s
        for i, s in enumerate(segs)
    ]


def mass_mesh(
    images: ArrayLike,
    image_to_reference: ArrayLike,
    valid: ArrayLike | None = None,
    roi: tuple | None = None,
    polarity: str = "bright",
    spacing: float = 0.5,
    compounding: str = "mean",
    smooth: int = 10,
    bridge: int = 5,
    blur: float = 1.0,
    hysteresis: float = 0.8,
    progress: "Callable[[int], object] | None" = None,
    **segmentation,
) -> MassMesh:
    """The surface of the mass in the (N, H, W) ``images`` posed by ``image_to_reference`` (N, 4,
    4; ``valid`` frames only): :func:`segment_mass` in each (``roi``, ``polarity`` and the other
    ``segmentation`` options, e.g. ``method`` "otsu" for the plain baseline), each frame's
    membership (the refined method: the echo's share of the way from the tissue's level to the
    mass's, 0 the tissue, 1 the mass) or mask compounded at ``spacing`` mm (``compounding`` "mean": each voxel the
    mean of
    what reached it, whose 0.5 level is unbiased; "max": seed 001's label volume, which grows
    the surface by up to a voxel), blurred by a Gaussian of ``blur`` mm (the memberships'
    noise averaged over neighbouring voxels and frames), then :func:`extract_mesh` at level
    0.5 with ``smooth`` Taubin steps, largest piece only, each vertex moved out by blur^2 times
    the surface's mean curvature (where the blur moved a curved surface's half level in).
    Frames are tracked along the sweep: those whose mass stands out by ``min_contrast`` are
    sure of it; a neighbour (recording order) standing out by ``hysteresis`` times that whose
    mask overlaps the sure frame's is taken too, searched again near the sure frame's mask when
    its blob is elsewhere, and so on outward; fainter blobs not so reached are not found.
    ``progress(done)`` is called per frame segmented. No frame seeing the mass gives
    ValueError.

    What the segmentation assumes: each frame cuts at most one mass, inside ``roi`` and near
    its centre, of the given ``polarity`` (brighter than its surroundings, or darker), whose
    mean echo stands out of the ring around it by ``min_contrast`` of the ring's standard
    deviation at the detection scale; shadows and reflectors further from the tissue than the
    mass are not mass. A frame that breaks this (no component of ``min_area``, too little
    contrast: a frame past the mass, a mass as echoic as the tissue) is reported in
    ``segmentations`` as not found, with its ``contrast`` and ``confidence``. Such a frame
    between frames that see the mass (within ``bridge`` frames on each side, in recording
    order) failed to segment it and is left out of the compounding (``frames_left_out``);
    elsewhere it adds zeros: the compounded volume takes it as seeing no mass there, which
    closes the surface past the mass's ends. Check ``frames_with_mass`` against the sweep and
    the segmentations' contrast before trusting the mesh."""
    from ..volume import VolumeReconstructor

    frames = np.asarray(images)
    if frames.ndim != 3:
        raise ValueError(f"images must be (N, H, W) frames, got shape {frames.shape}")
    m = np.asarray(image_to_reference, dtype=np.float64)
    if m.shape != (len(frames), 4, 4):
        raise ValueError(f"image_to_reference must hold one 4x4 pose per frame ({len(frames)}), got shape {m.shape}")
    if isinstance(blur, bool) or not (
        isinstance(blur, (int, float, np.integer, np.floating)) and np.isfinite(blur) and blur >= 0
    ):
        raise ValueError(f"blur must be a finite number of mm >= 0, got {blur!r}")
    if isinstance(bridge, bool) or not isinstance(bridge, (int, np.integer)) or bridge < 0:
        raise ValueError(f"bridge must be a whole number of frames >= 0, got {bridge!r}")
    ok = np.ones(len(frames), bool) if valid is None else np.asarray(valid, bool)
    if ok.shape != (len(frames),):
        raise ValueError(f"valid must hold one flag per frame ({len(frames)}), got shape {ok.shape}")
    if isinstance(hysteresis, bool) or not (
        isinstance(hysteresis, (int, float, np.integer, np.floating)) and 0 < hysteresis <= 1
    ):
        raise ValueError(f"hysteresis must be a number in (0, 1], got {hysteresis!r}")
    high = segmentation.pop("min_contrast", inspect.signature(segment_mass).parameters["min_contrast"].default)
    low = high * hysteresis if high > 0 else high
    segs: list[MassSegmentation | None] = []
    for i, image in enumerate(frames):
        segs.append(
            segment_mass(image, roi=roi, polarity=polarity, min_contrast=low, **segmentation) if ok[i] else None
        )
        if progress is not None:
            progress(i + 1)
    segs = _track(frames, segs, high, low, roi, polarity, segmentation)
    found = np.array([s is not None and s.found for s in segs])
    if not found.any():
        raise ValueError("no frame sees the mass (check roi, polarity and min_contrast)")
    # a frame that misses the mass between frames that see it (within `bridge` frames on each
    # side) failed to segment it: left out rather than taken as seeing no mass there
    seen = np.flatnonzero(found)
    failed = np.array(
        [
            not found[i]
            and ok[i]
            and bool(seen[(seen < i) & (seen >= i - bridge)].size)
            and bool(seen[(seen > i) & (seen <= i + bridge)].size)
            for i in range(len(frames))
        ],
        bool,
    )
    ok = ok & ~failed
    empty = np.zeros(frames.shape[1:], np.float32)
    # each frame's membership (the refined method) or its mask; frames without the mass add zeros
    masks = np.stack(
        [
            empty
            if s is None or not s.found
            else s.membership
            if s.membership is not None
            else s.mask.astype(np.float32)
            for s in segs
        ]
    )
    rec = VolumeReconstructor(spacing, interpolation="nearest", compounding=compounding)
    rec.fit_grid(m, (frames.shape[2], frames.shape[1]), ok)
    rec.insert_many(masks, m, ok)
    volume = rec.volume()
    if blur > 0:
        from scipy import ndimage

        # the memberships' noise averaged over neighbouring voxels and frames (the 0.5 level of a
        # smoothed step stays in place, a curved one moves in by about blur^2 / radius)
        volume = dataclasses.replace(
            volume, data=ndimage.gaussian_filter(volume.data.astype(np.float32), blur / spacing, mode="constant")
        )
    if not float(volume.data.max()) > 0.5:
        raise ValueError(
            f"the compounded masks never reach a half ({float(volume.data.max()):.2f} at most): the {int(found.sum())} "
            f"of "
            f"{len(frames)} frames that see the mass agree too little on where it is (check roi, polarity and "
            f"min_contrast)"
        )
    mesh = extract_mesh(volume, 0.5, smooth=smooth)
    if blur > 0:
        mesh = _unblur(mesh, blur * blur)
    return MassMesh(mesh, int(found.sum()), volume, segs, int(failed.sum()))
