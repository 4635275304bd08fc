"""The evaluation table of a tracked trajectory against a reference (seed 000's layout): for
each point evaluated (the image corners), the mean and standard deviation of the error along
x, y and z and of its length, over the frames compared; printed as text and written as CSV or
JSON."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .._checks import PathLike
from ..tracking.metrics import TrajectoryError
from ..io.atomic import write_text

__all__ = ["trajectory_table", "write_trajectory_table", "CORNER_NAMES"]

#: the names of :func:`echovox.tracking.image_corners`' points, in its order
CORNER_NAMES = ("near left", "near right", "far right", "far left")


def _rows(error: TrajectoryError, names) -> list[dict]:
    if not isinstance(error, TrajectoryError):
        raise TypeError(
            f"error must be an echovox.tracking.TrajectoryError (from compare_trajectories), got {type(error).__name__}"
        )
    n = len(error.points)
    if names is None:
        names = CORNER_NAMES if n == 4 else tuple(f"point {i + 1}" for i in range(n))
    names = [str(x) for x in names]
    if len(names) != n:
        raise ValueError(f"names must name the {n} points evaluated, got {len(names)}")
    rows = []
    for i, name in enumerate(names):
        row = {"point": name}
        for k, axis in enumerate("xyz"):
            row[f"{axis}_mean_mm"], row[f"{axis}_std_mm"] = float(error.mean[i, k]), float(error.std[i, k])
        row["norm_mean_mm"], row["norm_std_mm"] = float(error.norm_mean[i]), float(error.norm_std[i])
        rows.append(row)
    return rows


def trajectory_table(error: TrajectoryError, names: "list[str] | None" = None) -> str:
    """The table as text: one row per point (``names``; the image corners' by default when four
    points were evaluated), mean ± std of the x, y, z errors and of the error's length (mm),
    then the frames compared, the time offset and the mean over the points."""
    rows = _rows(error, names)
    width = max(12, *(len(r["point"]) for r in rows))
    head = f"{'point':<{width}}" + "".join(f"{c:>18}" for c in ("x (mm)", "y (mm)", "z (mm)", "|error| (mm)"))
    lines = [head, "-" * len(head)]
    for r in rows:
        cells = [f"{r[f'{a}_mean_mm']:+.3f} ± {r[f'{a}_std_mm']:.3f}" for a in "xyz"] + [
            f"{r['norm_mean_mm']:.3f} ± {r['norm_std_mm']:.3f}"
        ]
        lines.append(f"{r['point']:<{width}}" + "".join(f"{c:>18}" for c in cells))
    lines.append("-" * len(head))
    lines.append(
        f"{'mean':<{width}}"
        + "".join(f"{np.mean([r[f'{a}_mean_mm'] for r in rows]):>+18.3f}" for a in "xyz")
        + f"{np.mean([r['norm_mean_mm'] for r in rows]):>18.3f}"
    )
    lines.append(f"{error.frames} frames compared, time offset {error.time_offset * 1e3:+.1f} ms")
    return "\n".join(lines)


def write_trajectory_table(path: PathLike, error: TrajectoryError, names: "list[str] | None" = None) -> None:
    """Writes the table as CSV (one row per point, the columns of :func:`trajectory_table`) or
    JSON (the rows, the frames compared, the time offset and the registration), by the path's
    extension."""
    rows = _rows(error, names)
    p = Path(os.fspath(path))
    ext = p.suffix.lower()
    if ext not in (".csv", ".json"):
        raise ValueError(f"write the table as .csv or .json, got {p.name}")
    if ext == ".csv":
        keys = list(rows[0])
        text = (
            ",".join(keys)
            + "\n"
            + "".join(",".join(str(r[k]) if k == "point" else f"{r[k]:.6f}" for k in keys) + "\n" for r in rows)
        )
        write_text(p, text)
    else:
        write_text(
            p,
            json.dumps(
                {
                    "rows": rows,
                    "frames": error.frames,
                    "time_offset_s": error.time_offset,
                    "registration": np.asarray(error.registration).tolist(),
                },
                indent=1,
            ),
        )
