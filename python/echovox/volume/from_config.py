"""reconstruct(sequence, config): a PLUS-style volume reconstruction of a tracked sequence."""

from __future__ import annotations

import os
import time
import warnings
from pathlib import Path

import numpy as np

from .._progress import step

from ..io.errors import FormatError
from ..io.plus_config import PlusConfig, read_plus_config
from ..io.png import read_png
from ..io.tracked_sequence import TrackedSequence
from ..io.volume import Volume
from .reconstructor import VolumeReconstructor
from ..repository import TransformRepository
from .._checks import PathLike
from collections.abc import Callable

__all__ = ["reconstruct"]


def _importance_mask(cfg: PlusConfig, sequence_dir: Path | None) -> np.ndarray:
    name = cfg.importance_mask_file
    candidates = [name] + ([sequence_dir / name.name] if sequence_dir is not None else [])
    for c in candidates:
        if c.is_file():
            mask = read_png(c)
            if mask.ndim == 3:
                mask = mask[..., 0]
            # PLUS flips the mask vertically before use (VTK images start at the bottom row)
            return np.ascontiguousarray(mask[::-1].astype(np.uint8))
    raise FileNotFoundError(
        f"importance mask {name.name} not found (looked in: {', '.join(str(c.parent) for c in candidates)})"
    )


def reconstruct(
    sequence: TrackedSequence,
    config: PathLike | PlusConfig,
    image_to_reference: str | None = None,
    plus_compatible: bool | None = None,
    threads: int | None = None,
    progress: Callable[[int], object] | None = None,
    importance_mask: np.ndarray | None = None,
    sequence_path: PathLike | None = None,
    max_bytes: int | None = None,
) -> Volume:
    """Reconstructs ``sequence`` as the PLUS configuration ``config`` (a path or a
    :class:`~echovox.io.PlusConfig`) says: the CoordinateDefinitions and the sequence's
    transforms go into a TransformRepository, ImageToReference (or ``image_to_reference``) is
    resolved per frame, frames whose chain is invalid (or whose image is INVALID) are skipped,
    the grid is sized from the remaining frames unless the config fixes it, and holes are
    filled if FillHoles is ON.

    ``plus_compatible`` overrides the config's Optimization; ``threads`` its NumberOfThreads
    (the result does not depend on it); ``progress(done, total)`` is called as frames go in.
    Returns the Volume; its ``info`` dict reports frames used and skipped, voxels filled, holes
    left and the time taken.
    """
    cfg = config if isinstance(config, PlusConfig) else read_plus_config(config)
    if not cfg.has_reconstruction:
        raise FormatError(cfg.path, "VolumeReconstruction", "the configuration has no VolumeReconstruction element")
    if not isinstance(sequence, TrackedSequence):
        raise TypeError(f"sequence must be a TrackedSequence, got {type(sequence).__name__}")
    if sequence.tracking_only:
        raise ValueError("the sequence holds no images (tracking only); nothing to reconstruct")
    start = time.perf_counter()
    n = len(sequence)
    repo = TransformRepository()
    for name, m in cfg.transforms.items():
        repo.set(name, m)
    for name, traj in sequence.transforms.items():
        try:
            repo.set(name, traj, sequence.transform_valid[name])
        except ValueError as exc:  # a sequence transform that closes a loop with the config's
            warnings.warn(f"{name} from the sequence is not used: {exc}", stacklevel=2)
    name = image_to_reference or cfg.image_to_reference_name
    try:
        mats, valid = repo.get(name)
    except KeyError as exc:
        raise ValueError(f"cannot resolve {name}: {exc.args[0]}") from None
    if np.ndim(valid) == 0:
        mats, valid = np.broadcast_to(mats, (n, 4, 4)).copy(), np.full(n, bool(valid))
    use = valid & sequence.image_valid
    if cfg.skip_interval > 1:
        every = np.zeros(n, bool)
        every[:: cfg.skip_interval] = True
        use &= every
    opts = dict(cfg.options)
    if plus_compatible is not None:
        opts["plus_compatible"] = bool(plus_compatible)
    if opts.get("compounding") == "importance":
        if importance_mask is None:
            seq_dir = Path(os.fspath(sequence_path)).parent if sequence_path is not None else None
            importance_mask = _importance_mask(cfg, seq_dir)
        opts["importance_mask"] = importance_mask
    rec = VolumeReconstructor(threads=threads if threads is not None else cfg.threads, max_bytes=max_bytes, **opts)
    if cfg.output_origin is not None and cfg.output_extent is not None:
        e = cfg.output_extent
        rec.origin = cfg.output_origin + np.asarray(opts["spacing"]) * e[0::2]
        rec.dimensions = (e[1::2] - e[0::2] + 1).astype(np.int64)
    elif use.any():
        rec.fit_grid(mats, sequence.frame_size, use)
    else:
        raise ValueError(
            f"no frame has a valid {name} (invalid chains: {int(np.sum(~valid))} of {n}); nothing to reconstruct"
        )
    images = sequence.images
    if images.dtype.name not in ("uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64"):
        images = images.astype(np.float32)
    total = int(use.sum())

    def report(done):
        if progress is not None:
            progress(int(use[:done].sum()), total)

    step(progress, "inserting frames", "frame")
    used = rec.insert_many(images, mats, use, progress=report if progress is not None else None)
    inserted_at = time.perf_counter()
    vol = rec.fill_holes(cfg.hole_filling, progress=progress) if cfg.hole_filling else rec.volume()
    end = time.perf_counter()
    vol.info.update(
        frames_total=n,
        frames_used=int(used),
        frames_skipped=int(n - used),
        frames_invalid_transform=int(np.sum(~valid)),
        frames_invalid_image=int(np.sum(valid & ~sequence.image_valid)),
        image_to_reference=name,
        plus_compatible=bool(opts.get("plus_compatible")),
        voxels=int(np.prod(vol.data.shape[:3])),
        voxels_filled=int(np.count_nonzero(vol.accumulation)),
        seconds_insert=inserted_at - start,
        seconds_total=end - start,
        saturated_voxels=rec.saturated_voxels,
    )
    vol.info.setdefault("holes_left", None)
    return vol
