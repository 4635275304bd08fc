"""Tracking a bone through a whole RF recording: what ``echovox amode-track`` runs."""

from __future__ import annotations

import contextlib
import sys

from typing import Callable

import csv
import time
from collections import Counter
from pathlib import Path

import numpy as np

from .. import io
from ..io.atomic import atomic_path
from .._stages import mark
from .. import transforms as tf
from ..registration.prereg import multistart_icp
from ..registration.bone_tracker import STATUSES, BoneTracker
from .brace import Brace
from .detector import EchoDetector
from .pipeline import Pipeline
from .recording import iter_recording
from .._checks import ArrayLike, PathLike
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # names used in annotations only
    from ..registration.surface import SurfaceModel

__all__ = ["track_recording", "read_brace"]


def read_brace(path: PathLike, geometry: PathLike | Brace | None = None) -> Brace:
    """A brace from a JSON description, a holder table (.csv / .txt) or a LabVIEW INI (with
    ``geometry``: the JSON or table holding the nominal poses)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".json":
        return Brace.from_json(p)
    if suffix == ".ini":
        return Brace.from_ini(p, geometry=geometry)
    return Brace.from_table(p)


def track_recording(recording: PathLike, brace: Brace, model: SurfaceModel, bone_to_brace: ArrayLike, detector: EchoDetector, *, out_csv: PathLike | None = None, out_sequence: PathLike | None = None,
                    search: bool = False, chunk: int = 256, progress: bool = True, tracker_options: dict | None = None, on_chunk: "Callable | None" = None, **read_options) -> dict:
    """Runs the A-mode pipeline over a recording (a TIFF folder, TDMS or CSV file, as
    :func:`echovox.amode.read_recording` reads them) from the initial ``bone_to_brace`` pose
    (4x4). With ``search`` the first frame is registered by :func:`echovox.multistart_icp`
    around that pose first (a rough initial pose: within about 10 mm and 30 degrees).

    Writes ``out_csv`` (per frame: time, index, status, rms, valid echoes, then BoneToBrace row
    by row, then, when the tracker options ask for it (``uncertainty`` or ``max_uncertainty``),
    the pose's uncertainty in mm and whether it exceeds the bound; flushed after every chunk of frames, so that an interrupted run keeps what it
    tracked) and, at the end, ``out_sequence`` (a PLUS sequence of the ``BoneToBrace`` transform,
    invalid where the tracker kept the previous pose; written to a temporary name, then
    renamed). Their folders are made once the recording has given its first frame, so that a
    recording that cannot be read leaves nothing behind. Returns a
    summary: frames, dropped frames, the processing rate, valid echoes per frame, residuals and
    the count of each status. ``rate`` counts the pipeline's time (frames/s), ``wall_rate`` the
    whole run, reading the files and writing the outputs included. ``on_chunk(times, poses,
    statuses)``, when given, is called after each chunk of frames with their times (K,),
    BoneToBrace poses (K, 4, 4) and status names (e.g. to stream them as they come)."""
    from tqdm import tqdm

    opts = dict(kernel="tukey", kernel_scale=2.0) | dict(tracker_options or {})
    init = tf.invert(np.asarray(bone_to_brace, float))
    stream = iter_recording(recording, chunk=chunk, **read_options)
    first = next(stream, None)
    if first is None:
        raise ValueError(f"{recording}: no frames")
    if search:
        e = detector.detect(first[0])
        pts = brace.points(np.where(e.valid, e.depth, np.nan))
        ok = np.isfinite(pts).all(axis=1)
        if ok.sum() < 6:
            raise ValueError(f"the first frame has {ok.sum()} valid echoes: too few to search for the initial pose")
        init = multistart_icp(model, pts[ok], init)[0].transform
    tracker = BoneTracker(model, init, **opts)
    pipe = Pipeline(brace, detector, tracker)
    times, indices, poses, status, rms, valid, uncertainty = [], [], [], [], [], [], []
    for out in (out_csv, out_sequence):
        if out:
            Path(out).parent.mkdir(parents=True, exist_ok=True)
    outputs = contextlib.ExitStack()  # poses.csv under a temporary name, moved into place when complete
    csv_file = open(outputs.enter_context(atomic_path(out_csv)), "w", newline="") if out_csv else None
    writer = csv.writer(csv_file) if csv_file else None
    if writer:
        writer.writerow(["time", "index", "status", "rms", "valid_echoes"] + [f"BoneToBrace_{r}{c}" for r in range(4) for c in range(4)]
                        + (["uncertainty_mm", "uncertain"] if tracker.uncertainty else []))
    elapsed = 0.0
    wall = time.perf_counter()
    bar = tqdm(desc="amode-track", unit="frame", disable=not progress)

    def run(batch):
        nonlocal elapsed
        frames = np.stack([b[0] for b in batch])
        t = np.array([b[1] for b in batch])
        t0 = time.perf_counter()
        res = pipe.process_many(frames, t)
        elapsed += time.perf_counter() - t0
        b2b = res.bone_to_brace
        for k in range(len(batch)):
            times.append(t[k])
            indices.append(batch[k][2])
            poses.append(b2b[k])
            status.append(int(res.states.status[k]))
            rms.append(float(res.states.rms[k]))
            valid.append(int(res.valid_points[k]))
            extra = []
            if tracker.uncertainty:
                uncertainty.append(float(res.states.uncertainty[k]))
                extra = [f"{uncertainty[-1]:.6g}", int(res.states.uncertain[k])]
            if writer:
                writer.writerow([repr(float(t[k])), batch[k][2], STATUSES[status[-1]], f"{rms[-1]:.6g}", valid[-1]] + [repr(float(v)) for v in b2b[k].ravel()]
                                + extra)
        if csv_file:
            csv_file.flush()
        if on_chunk is not None:
            on_chunk(t, b2b, [STATUSES[int(v)] for v in res.states.status])
        bar.update(len(batch))
        mark("progress amode-track")

    try:
        batch = [first]
        for item in stream:
            batch.append(item)
            if len(batch) == chunk:
                run(batch)
                batch = []
        if batch:
            run(batch)
    except BaseException:
        if csv_file:
            csv_file.close()
        outputs.__exit__(*sys.exc_info())
        raise
    finally:
        bar.close()
    if csv_file:
        csv_file.close()
    outputs.close()
    idx = np.array(indices)
    counts = Counter(STATUSES[s] for s in status)
    if out_sequence:
        n = len(poses)
        kept = np.array([STATUSES[s] not in ("tracked", "speed_limited") for s in status])
        seq = io.TrackedSequence(images=np.zeros((n, 0, 0), np.uint8), timestamps=np.array(times), transforms={"BoneToBrace": np.stack(poses)},
                                 transform_valid={"BoneToBrace": ~kept}, frame_numbers=idx.astype(np.int64))
        io.write_sequence(out_sequence, seq)
    wall = time.perf_counter() - wall
    dropped = int(idx[-1] - idx[0] + 1 - len(idx)) if len(idx) else 0
    good = np.array([STATUSES[s] == "tracked" for s in status])
    return dict(frames=len(poses), dropped=dropped, rate=len(poses) / max(elapsed, 1e-12), wall_rate=len(poses) / max(wall, 1e-12), valid_echoes=float(np.median(valid)),
                rms_median=float(np.nanmedian(np.array(rms)[good])) if good.any() else float("nan"), statuses=dict(counts),
                poses=np.stack(poses), times=np.array(times), initial_pose=tf.invert(init),
                **(dict(uncertainty_median=float(np.nanmedian(uncertainty)) if np.isfinite(uncertainty).any() else float("nan"),
                        uncertain=int(sum(np.array(uncertainty) > tracker.max_uncertainty)) if tracker.max_uncertainty else 0)
                   if tracker.uncertainty else {}))
