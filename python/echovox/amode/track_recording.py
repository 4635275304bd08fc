"""Tracking a bone through a whole RF recording: what ``echovox amode-track`` runs."""

from __future__ import annotations

import contextlib
import itertools
import sys

from typing import Callable, Mapping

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
from .bones import BonesPipeline
from .pipeline import Pipeline
from .recording import iter_recording
from .._checks import ArrayLike, PathLike
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # names used in annotations only
    from ..registration.surface import SurfaceModel

__all__ = ["track_recording", "read_brace"]


def batches(items, size: int):
    """Lists of ``size`` consecutive items (the last one shorter)."""
    batch = []
    for item in items:
        batch.append(item)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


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


def track_recording(
    recording: PathLike,
    brace: Brace,
    model: "SurfaceModel | Mapping[str, SurfaceModel]",
    bone_to_brace: ArrayLike,
    detector: EchoDetector,
    *,
    out_csv: PathLike | None = None,
    out_sequence: PathLike | None = None,
    search: bool = False,
    chunk: int = 256,
    progress: bool = True,
    tracker_options: dict | None = None,
    on_chunk: "Callable | None" = None,
    gate: float | None = None,
    **read_options,
) -> dict:
    """Runs the A-mode pipeline over a recording (a TIFF folder, TDMS or CSV file, as
    :func:`echovox.amode.read_recording` reads them) from the initial ``bone_to_brace`` pose
    (4x4). With ``search`` the first frame is registered by :func:`echovox.multistart_icp`
    around that pose first (a rough initial pose: within about 10 mm and 30 degrees).

    Writes ``out_csv`` (per frame: time, index, status, rms, valid echoes, then BoneToBrace row
    by row, then, when the tracker options ask for it (``uncertainty`` or ``max_uncertainty``),
    the pose's uncertainty in mm and whether it exceeds the bound; flushed after every chunk of frames, so that an
    interrupted run keeps what it
    tracked) and, at the end, ``out_sequence`` (a PLUS sequence of the ``BoneToBrace`` transform,
    invalid where the tracker kept the previous pose; written to a temporary name, then
    renamed). Their folders are made once the recording has given its first frame, so that a
    recording that cannot be read leaves nothing behind. Returns a
    summary: frames, dropped frames, the processing rate, valid echoes per frame, residuals and
    the count of each status. ``rate`` counts the pipeline's time (frames/s), ``wall_rate`` the
    whole run, reading the files and writing the outputs included. ``on_chunk(times, poses,
    statuses)``, when given, is called after each chunk of frames with their times (K,),
    BoneToBrace poses (K, 4, 4) and status names (e.g. to stream them as they come). ``gate``
    (mm): an echo counts only within that distance of where its beam meets the bone model at the
    last accepted pose (:class:`Pipeline`'s model gate; one model only).

    With ``model`` a mapping of brace groups to bone models, each group tracks its own bone
    (:class:`BonesPipeline`; all from ``bone_to_brace``, e.g. the tibia and fibula meshes in one
    frame): ``out_csv`` becomes one file per group (``poses_<group>.csv``), the sequence holds a
    ``<group>ToBrace`` transform each, and the summary a ``bones`` entry per group (no search,
    no streaming)."""
    from tqdm import tqdm

    opts = dict(kernel="tukey", kernel_scale=2.0) | dict(tracker_options or {})
    init = tf.invert(np.asarray(bone_to_brace, float))
    bones = dict(model) if isinstance(model, Mapping) else None
    if bones is not None and gate is not None:
        raise ValueError("the model gate works with one model (Pipeline's gate); track several bones without it")
    if bones is not None and (search or on_chunk is not None):
        raise ValueError(
            "tracking several bones (a model per group) does not search for the initial pose or stream poses; give one "
            "model"
        )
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
    if bones is None:
        names = ["Bone"]
        pipe = Pipeline(brace, detector, BoneTracker(model, init, **opts), gate=gate)
        trackers = {"Bone": pipe.tracker}
    else:
        names = list(bones)
        trackers = {g: BoneTracker(m, init, **opts) for g, m in bones.items()}
        pipe = BonesPipeline(brace, detector, trackers)
    times, indices = [], []
    poses, status, rms, valid, uncertainty = ({g: [] for g in names} for _ in range(5))
    for out in (out_csv, out_sequence):
        if out:
            Path(out).parent.mkdir(parents=True, exist_ok=True)
    outputs = contextlib.ExitStack()  # poses.csv under a temporary name, moved into place when complete
    csv_paths = (
        {
            g: (
                Path(out_csv)
                if bones is None
                else Path(out_csv).with_name(f"{Path(out_csv).stem}_{g}{Path(out_csv).suffix}")
            )
            for g in names
        }
        if out_csv
        else {}
    )
    csv_files = {g: open(outputs.enter_context(atomic_path(p)), "w", newline="") for g, p in csv_paths.items()}
    writers = {g: csv.writer(f) for g, f in csv_files.items()}
    for g, writer in writers.items():
        writer.writerow(
            ["time", "index", "status", "rms", "valid_echoes"]
            + [f"{g}ToBrace_{r}{c}" for r in range(4) for c in range(4)]
            + (["uncertainty_mm", "uncertain"] if trackers[g].uncertainty else [])
        )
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
        per = (
            {"Bone": (res.states, res.bone_to_brace, res.valid_points)}
            if bones is None
            else {g: (res.states[g], res.bone_to_brace(g), _valid(res, brace, g)) for g in names}
        )
        for k in range(len(batch)):
            times.append(t[k])
            indices.append(batch[k][2])
        for g, (states, b2b, nvalid) in per.items():
            for k in range(len(batch)):
                poses[g].append(b2b[k])
                status[g].append(int(states.status[k]))
                rms[g].append(float(states.rms[k]))
                valid[g].append(int(nvalid[k]))
                extra = []
                if trackers[g].uncertainty:
                    uncertainty[g].append(float(states.uncertainty[k]))
                    extra = [f"{uncertainty[g][-1]:.6g}", int(states.uncertain[k])]
                if g in writers:
                    writers[g].writerow(
                        [repr(float(t[k])), batch[k][2], STATUSES[status[g][-1]], f"{rms[g][-1]:.6g}", valid[g][-1]]
                        + [repr(float(v)) for v in b2b[k].ravel()]
                        + extra
                    )
        for f in csv_files.values():
            f.flush()
        if on_chunk is not None:
            on_chunk(t, per["Bone"][1], [STATUSES[int(v)] for v in per["Bone"][0].status])
        bar.update(len(batch))
        mark("progress amode-track")

    try:
        for batch in batches(itertools.chain([first], stream), chunk):
            run(batch)
    except BaseException:
        for f in csv_files.values():
            f.close()
        outputs.__exit__(*sys.exc_info())
        raise
    finally:
        bar.close()
    for f in csv_files.values():
        f.close()
    outputs.close()
    idx = np.array(indices)
    if out_sequence:
        n = len(times)
        kept = {g: np.array([STATUSES[s] not in ("tracked", "speed_limited") for s in status[g]]) for g in names}
        seq = io.TrackedSequence(
            images=np.zeros((n, 0, 0), np.uint8),
            timestamps=np.array(times),
            transforms={f"{g}ToBrace": np.stack(poses[g]) for g in names},
            transform_valid={f"{g}ToBrace": ~kept[g] for g in names},
            frame_numbers=idx.astype(np.int64),
        )
        io.write_sequence(out_sequence, seq)
    wall = time.perf_counter() - wall
    dropped = int(idx[-1] - idx[0] + 1 - len(idx)) if len(idx) else 0

    def summary(g):
        good = np.array([STATUSES[s] == "tracked" for s in status[g]])
        u = np.array(uncertainty[g])
        return dict(
            valid_echoes=float(np.median(valid[g])),
            statuses=dict(Counter(STATUSES[s] for s in status[g])),
            rms_median=float(np.nanmedian(np.array(rms[g])[good])) if good.any() else float("nan"),
            poses=np.stack(poses[g]),
            **(
                dict(
                    uncertainty_median=float(np.nanmedian(u)) if np.isfinite(u).any() else float("nan"),
                    uncertain=int(np.sum(u > trackers[g].max_uncertainty)) if trackers[g].max_uncertainty else 0,
                )
                if trackers[g].uncertainty
                else {}
            ),
        )

    out = dict(
        frames=len(times),
        dropped=dropped,
        rate=len(times) / max(elapsed, 1e-12),
        wall_rate=len(times) / max(wall, 1e-12),
        times=np.array(times),
        initial_pose=tf.invert(init),
    )
    if bones is None:
        return out | summary("Bone")
    return out | dict(bones={g: summary(g) for g in names}, csv={g: str(p) for g, p in csv_paths.items()})


def _valid(res, brace: Brace, group: str) -> np.ndarray:
    """The valid echoes per frame of ``group``'s transducers."""
    return res.echoes.valid[:, np.array(brace.groups) == group].sum(1)
