"""Optical reference data: Qualisys 6DOF TSV exports and marker TRC files, as pose and marker
trajectories with timestamps (mm, seconds)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from .errors import FormatError
from .text import parse_number, read_text_lines
from .._repr import summarised
from .._checks import ArrayLike, PathLike
from collections.abc import Sequence

__all__ = ["read_qualisys", "read_trc", "PoseTrajectory", "MarkerTrajectories"]


@summarised
@dataclass(frozen=True)
class PoseTrajectory:
    """A rigid body's poses over time: ``times`` (N,) s, ``poses`` (N, 4, 4) BodyToGlobal (mm),
    ``valid`` (N,) False where the tracker lost the body (those poses are NaN); ``residual``
    (N,) the tracker's fit residual (mm) where it reports one, else NaN."""

    name: str
    times: np.ndarray
    poses: np.ndarray
    valid: np.ndarray
    residual: np.ndarray

    def __len__(self) -> int:
        return len(self.times)


def _float(text: str, path, where: str) -> float:
    return parse_number(text, path, where, missing_ok=True)


def read_qualisys(path: PathLike) -> dict[str, PoseTrajectory]:
    """The rigid bodies of a Qualisys (QTM) 6DOF TSV export: ``{body name: PoseTrajectory}``.

    The header's ``KEY<tab>value`` lines give ``FREQUENCY`` and ``BODY_NAMES``; the column
    header (the line starting with ``Frame``) names each body's columns: ``X Y Z`` (mm), ``Roll
    Pitch Yaw``, ``Residual`` and ``Rot[0] .. Rot[8]``, the rotation matrix in column-major order
    (``R[r, c] = Rot[3 c + r]``), which is what the poses are built from. Column names may
    carry the body's name as a prefix. Frames without data (empty, NaN or an all-zero rotation)
    are not valid. Times come from the ``Time`` column, else from ``Frame`` and ``FREQUENCY``."""
    lines = read_text_lines(path)
    header: dict[str, list[str]] = {}
    start = None
    for i, line in enumerate(lines):
        cells = line.rstrip("\r\n").split("\t")
        if cells and cells[0].strip() in ("Frame", "Frame#"):
            start = i
            break
        if cells and cells[0].strip():
            header[cells[0].strip().upper()] = [c.strip() for c in cells[1:]]
    if start is None:
        raise FormatError(path, None, "no column header line (one starting with 'Frame'): is this a 6DOF TSV export?")
    columns = [c.strip() for c in lines[start].split("\t")]
    names = [n for n in header.get("BODY_NAMES", []) if n]
    base = [re.sub(r"^.*\s", "", c) for c in columns]  # a body-name prefix removed
    starts = [k for k, c in enumerate(base) if c == "X"]
    if not starts:
        raise FormatError(path, f"line {start + 1}", "no 'X' column of a body")
    if not names:
        names = [f"body{i + 1}" for i in range(len(starts))]
    if len(names) != len(starts):
        raise FormatError(
            path, f"line {start + 1}", f"BODY_NAMES lists {len(names)} bodies, the columns hold {len(starts)}"
        )
    layout = []
    for b, s in enumerate(starts):
        end = starts[b + 1] if b + 1 < len(starts) else len(base)
        cols = {c: s + k for k, c in enumerate(base[s:end])}
        need = ["X", "Y", "Z"] + [f"Rot[{k}]" for k in range(9)]
        missing = [c for c in need if c not in cols]
        if missing:
            raise FormatError(path, f"line {start + 1}", f"body {names[b]!r} lacks columns {missing}")
        layout.append(cols)
    time_col = base.index("Time") if "Time" in base else None
    freq = (header.get("FREQUENCY") or [""])[0]  # a FREQUENCY line without a value reads as none
    rows = []
    for ln in range(start + 1, len(lines)):
        cells = lines[ln].split("\t")
        if not lines[ln].strip():
            continue
        if len(cells) < len(columns):
            cells += [""] * (len(columns) - len(cells))
        rows.append((ln + 1, cells))
    if not rows:
        raise FormatError(path, None, "no data rows")
    n = len(rows)
    if time_col is not None:
        times = np.array([_float(c[time_col], path, f"line {ln}, Time") for ln, c in rows])
    else:
        try:
            rate = float(freq)
        except ValueError:
            raise FormatError(path, "FREQUENCY", f"no Time column and no usable FREQUENCY ({freq!r})") from None
        frames = np.array([_float(c[0], path, f"line {ln}, Frame") for ln, c in rows])
        times = (frames - frames[0]) / rate
    out = {}
    for name, cols in zip(names, layout):
        poses = np.full((n, 4, 4), np.nan)
        resid = np.full(n, np.nan)
        valid = np.zeros(n, bool)
        for i, (ln, c) in enumerate(rows):
            xyz = [_float(c[cols[k]], path, f"line {ln}, {name} {k}") for k in ("X", "Y", "Z")]
            rot = [_float(c[cols[f"Rot[{k}]"]], path, f"line {ln}, {name} Rot[{k}]") for k in range(9)]
            if "Residual" in cols:
                resid[i] = _float(c[cols["Residual"]], path, f"line {ln}, {name} Residual")
            if not all(math.isfinite(v) for v in xyz + rot) or all(v == 0 for v in rot):
                continue
            r = np.array(rot).reshape(3, 3).T  # column-major
            if abs(np.linalg.det(r) - 1) > 1e-3 or np.abs(r @ r.T - np.eye(3)).max() > 1e-3:
                raise FormatError(path, f"line {ln}, {name}", "Rot[0..8] is not a rotation matrix")
            poses[i, :3, :3], poses[i, :3, 3], poses[i, 3] = r, xyz, [0, 0, 0, 1]
            valid[i] = True
        out[name] = PoseTrajectory(name, times, poses, valid, resid)
    return out


@summarised
@dataclass(frozen=True)
class MarkerTrajectories:
    """Marker positions over time: ``times`` (N,) s, ``names`` (M,), ``positions`` (N, M, 3) mm
    (NaN where a marker is missing)."""

    times: np.ndarray
    names: list[str]
    positions: np.ndarray

    def poses(
        self, names: Sequence[str] | None = None, reference: ArrayLike | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The rigid body the markers ``names`` (default: all) form, as (N, 4, 4) BodyToGlobal
        poses and (N,) validity: each frame's markers registered (Horn's closed form, as :func:`echovox.rigid_register`)
        from ``reference`` ((k, 3) coordinates in the body frame; default: their positions in
        the first frame that has them all, so that the poses are relative to it). A frame with
        fewer than three of the markers is not valid."""
        from .. import _core  # the engine's Horn fit (io depends on nothing above it)

        names = list(self.names) if names is None else list(names)
        missing = [n for n in names if n not in self.names]
        if missing:
            raise ValueError(f"no marker named {missing}")
        idx = [self.names.index(n) for n in names]
        p = self.positions[:, idx]
        ok = np.isfinite(p).all(axis=2)
        if reference is None:
            full = np.flatnonzero(ok.all(axis=1))
            if not len(full):
                raise ValueError("no frame holds all the markers: give reference=")
            ref = p[full[0]]
        else:
            ref = np.asarray(reference, float)
            if ref.shape != (len(idx), 3):
                raise ValueError(f"reference must have shape ({len(idx)}, 3), got {ref.shape}")
        poses = np.full((len(p), 4, 4), np.nan)
        valid = np.zeros(len(p), bool)
        for i in range(len(p)):
            use = ok[i]
            if use.sum() < 3:
                continue
            try:
                src, dst = np.ascontiguousarray(ref[use], float), np.ascontiguousarray(p[i, use], float)
                poses[i] = _core.rigid_register(src, dst, np.ones(len(src)), False)[0]
                valid[i] = True
            except ValueError:  # collinear markers this frame
                pass
        return poses, valid


def read_trc(path: PathLike) -> MarkerTrajectories:
    """A TRC marker file (``PathFileType 4``: a line of ``DataRate ... Units ...`` keys and their
    values, then ``Frame# Time name1 <tab> <tab> name2 ...`` and ``X1 Y1 Z1 X2 ...``), positions
    converted to mm from the file's ``Units`` (mm, cm or m); empty cells are missing markers."""
    lines = read_text_lines(path)
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise FormatError(path, "line 1", "not a TRC file (it must start with PathFileType)")
    keys = lines[1].split("\t")
    values = lines[2].split("\t")
    meta = {k.strip(): v.strip() for k, v in zip(keys, values)}
    scale = {"mm": 1.0, "cm": 10.0, "m": 1000.0}.get(meta.get("Units", "mm").lower())
    if scale is None:
        raise FormatError(path, "line 3, Units", f"unknown units {meta.get('Units')!r}")
    head = lines[3].split("\t")
    if len(head) < 3 or head[0].strip() != "Frame#":
        raise FormatError(path, "line 4", "expected 'Frame#<tab>Time<tab>marker names'")
    names = [h.strip() for h in head[2:] if h.strip()]
    rows = [(i + 1, s.split("\t")) for i, s in enumerate(lines[5:], start=5) if s.strip()]
    n, m = len(rows), len(names)
    times = np.empty(n)
    pos = np.full((n, m, 3), np.nan)
    for r, (ln, cells) in enumerate(rows):
        if len(cells) < 2:
            raise FormatError(path, f"line {ln}", "a data row needs Frame# and Time")
        times[r] = _float(cells[1], path, f"line {ln}, Time")
        vals = cells[2 : 2 + 3 * m]
        vals += [""] * (3 * m - len(vals))
        for k in range(m):
            xyz = [_float(v, path, f"line {ln}, {names[k]}") for v in vals[3 * k : 3 * k + 3]]
            pos[r, k] = np.array(xyz) * scale
    return MarkerTrajectories(times, names, pos)
