"""The jobs a batch runs, one recording each: what each writes (its outputs' names) and the work
itself, which writes those outputs into a scratch folder the runner then moves into place. Each
returns the figures its row of the summary shows."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["Task", "TASKS", "stem"]


def stem(path: Path) -> str:
    """A recording's name without its suffixes (``sweep.igs.mha`` -> ``sweep``)."""
    name = Path(path).name
    return name.split(".")[0] if not Path(path).is_dir() else name


@dataclass(frozen=True)
class Task:
    """``outputs(stem)``: the file or folder names it writes; ``work(input, scratch, options)``
    writes them into ``scratch`` and returns its figures (``frames`` among them);
    ``check(options)`` refuses bad options before anything runs (ValueError)."""

    name: str
    outputs: Callable[[str], list[str]]
    work: Callable[[Path, Path, dict], dict]
    check: Callable[[dict], None]


def _need(options: dict, *names: str) -> None:
    """Refuses options that lack ``names`` or whose files (every one named) do not exist."""
    missing = [n for n in names if options.get(n) is None]
    if missing:
        raise ValueError(f"the task needs {', '.join(missing)}")
    for n in names:
        for f in options[n] if isinstance(options[n], (list, tuple)) else [options[n]]:
            if not Path(f).is_file():
                raise FileNotFoundError(f"{n}: {f} does not exist")


# -- reconstruct ---------------------------------------------------------------------------------
def _reconstruct(path: Path, scratch: Path, options: dict) -> dict:
    from .. import io, reconstruct

    seq = io.read_sequence(path)
    vol = reconstruct(
        seq, options["config"], image_to_reference=options.get("image_to_reference"), threads=options.get("threads")
    )
    io.write_volume(scratch / f"{stem(path)}.nrrd", vol)
    info = vol.info
    filled = (
        float(np.count_nonzero(vol.accumulation) / max(vol.accumulation.size, 1))
        if vol.accumulation is not None
        else float("nan")
    )
    return {
        "frames": int(info.get("frames_used", len(seq))),
        "skipped_frames": int(len(seq) - info.get("frames_used", len(seq))),
        "volume": "x".join(str(n) for n in vol.dimensions),
        "filled": round(filled, 4),
    }


def _check_reconstruct(options: dict) -> None:
    _need(options, "config")
    from ..io import read_plus_config

    read_plus_config(options["config"])


# -- amode-track ---------------------------------------------------------------------------------
def _amode_track(path: Path, scratch: Path, options: dict) -> dict:
    from .. import amode
    from ..registration import SurfaceModel

    brace = amode.read_brace(options["brace"], geometry=options.get("geometry"))
    model = SurfaceModel.from_file(options["mesh"])
    init = np.loadtxt(options["init"]).reshape(4, 4)
    det = amode.EchoDetector(
        options.get("sampling_rate", 50e6),
        options.get("speed_of_sound", 1590.0),
        windows=brace.windows,
        offset=options.get("offset", 0.0),
    )
    out = scratch / stem(path)
    r = amode.track_recording(
        path,
        brace,
        model,
        init,
        det,
        out_csv=out / "poses.csv",
        out_sequence=out / "BoneToBrace.igs.mha",
        search=bool(options.get("search", False)),
        progress=False,
    )
    return {
        "frames": r["frames"],
        "tracked": int(r["statuses"].get("tracked", 0)),
        "rms_median_mm": round(r["rms_median"], 5),
        "valid_echoes": r["valid_echoes"],
    }


def _check_amode(options: dict) -> None:
    _need(options, "brace", "mesh", "init")


# -- track ---------------------------------------------------------------------------------------
def _track(path: Path, scratch: Path, options: dict) -> dict:
    from ..stream import CameraSource
    from ..tracking import ArucoTracker, Camera, MarkerRig

    cam = Camera.read(options["camera"])
    rigs = [MarkerRig.from_json(r) for r in options["rigs"]]
    tracker = ArucoTracker(cam, rigs, refine=options.get("refine", "edges"))
    rows, frames, tracked = [], 0, {r.name: 0 for r in rigs}
    with CameraSource(str(path)) as source:
        for image, t in source:
            poses = tracker.track(image, t)
            for name, p in poses.items():
                tracked[name] += bool(p.tracked)
                m = p.rig_to_camera if p.tracked else np.full((4, 4), np.nan)
                rows.append(
                    [repr(float(t)), frames, name, p.status, f"{p.rms:.6g}"] + [repr(float(v)) for v in m.ravel()]
                )
            frames += 1
    import csv

    with open(scratch / f"{stem(path)}.poses.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            ["time", "frame", "rig", "status", "rms_px"] + [f"RigToCamera_{r}{c}" for r in range(4) for c in range(4)]
        )
        w.writerows(rows)
    return {"frames": frames} | {f"tracked_{n}": k for n, k in tracked.items()}


def _check_track(options: dict) -> None:
    _need(options, "camera", "rigs")


# -- calibrate (pivot) ---------------------------------------------------------------------------
def _calibrate(path: Path, scratch: Path, options: dict) -> dict:
    from .. import io
    from ..calibration import pivot

    seq = io.read_sequence(path)
    name = options.get("transform") or next(iter(seq.transforms), None)
    if name not in seq.transforms:
        raise ValueError(f"{path}: no transform {name!r} (it has {', '.join(seq.transforms) or 'none'})")
    valid = seq.transform_valid[name]
    r = pivot(
        seq.transforms[name][valid], method=options.get("method", "algebraic"), ransac_threshold=options.get("ransac")
    )
    if r.verdict is not None and r.verdict.failed:  # no tip from a recording that cannot give one
        raise ValueError(
            f"{path}: the pivot calibration failed: "
            + "; ".join(r.verdict.reasons)
            + (f"; {r.verdict.advice}" if r.verdict.advice else "")
        )
    doc = {
        "input": str(path),
        "transform": name,
        "frames": int(valid.sum()),
        "tip_mm": np.asarray(r.tip).tolist(),
        "pivot_mm": np.asarray(r.pivot).tolist(),
        "rms_mm": float(r.rms),
        "verdict": r.verdict.status if r.verdict is not None else None,
    }
    (scratch / f"{stem(path)}.pivot.json").write_text(json.dumps(doc, indent=2) + "\n")
    return {
        "frames": doc["frames"],
        "rms_mm": round(doc["rms_mm"], 5),
        "tip_mm": [round(v, 4) for v in doc["tip_mm"]],
        "verdict": doc["verdict"],
    }


def _check_calibrate(options: dict) -> None:
    if options.get("method", "algebraic") not in ("algebraic", "sphere"):
        raise ValueError(f"method must be algebraic or sphere, got {options.get('method')!r}")


TASKS = {
    "reconstruct": Task("reconstruct", lambda s: [f"{s}.nrrd"], _reconstruct, _check_reconstruct),
    "amode-track": Task("amode-track", lambda s: [s], _amode_track, _check_amode),
    "track": Task("track", lambda s: [f"{s}.poses.csv"], _track, _check_track),
    "calibrate": Task("calibrate", lambda s: [f"{s}.pivot.json"], _calibrate, _check_calibrate),
}
