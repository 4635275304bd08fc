"""Ultrasound image orientation (PLUS ``UltrasoundImageOrientation``).

Two letters say where the image's x (column) and y (row) axes point: M/U = towards the
Marked / Unmarked side of the transducer, F/N = Far from / Near to it. ``MF`` is the canonical
orientation (x lateral towards the marked side, y into depth). A third letter (A/D) concerns
the frame axis of volumes and is kept but does not change 2D frames. ``XX`` (or an empty
value) means "not an ultrasound image" and leaves pixels alone.
"""

from __future__ import annotations

import numpy as np

__all__ = ["to_mf", "from_mf", "check_orientation"]

_LATERAL, _DEPTH = set("MU"), set("FN")


def check_orientation(orientation: str) -> str:
    o = (orientation or "").strip().upper()
    if o in ("", "XX", "XXX"):
        return o
    ok = len(o) in (2, 3) and ({o[0], o[1]} & _LATERAL) and ({o[0], o[1]} & _DEPTH) and (len(o) == 2 or o[2] in "AD")
    if not ok:
        raise ValueError(f"unknown ultrasound image orientation {orientation!r} (expected e.g. MF, UN, FM, MFA)")
    return o


def _steps(orientation: str):
    """(transpose first, flip columns, flip rows) to bring ``orientation`` to MF."""
    o = check_orientation(orientation)
    if o in ("", "XX", "XXX"):
        return False, False, False
    x, y = o[0], o[1]
    transpose = x in _DEPTH
    if transpose:
        x, y = y, x
    return transpose, x == "U", y == "N"


def to_mf(images: np.ndarray, orientation: str) -> np.ndarray:
    """Frames (N, H, W[, C]) stored in ``orientation`` -> the same frames in MF."""
    transpose, flip_x, flip_y = _steps(orientation)
    out = images
    if transpose:
        out = np.swapaxes(out, 1, 2)
    if flip_x:
        out = out[:, :, ::-1]
    if flip_y:
        out = out[:, ::-1]
    return np.ascontiguousarray(out)


def from_mf(images: np.ndarray, orientation: str) -> np.ndarray:
    """Frames in MF -> the same frames stored in ``orientation`` (inverse of :func:`to_mf`)."""
    transpose, flip_x, flip_y = _steps(orientation)
    out = images
    if flip_y:
        out = out[:, ::-1]
    if flip_x:
        out = out[:, :, ::-1]
    if transpose:
        out = np.swapaxes(out, 1, 2)
    return np.ascontiguousarray(out)
