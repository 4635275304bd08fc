"""Argument checks shared by the public functions: every message names the argument."""

from __future__ import annotations

import os
from typing import Union

import numpy as np
from numpy.typing import ArrayLike

#: what the public API accepts as a file or folder name
PathLike = Union[str, "os.PathLike[str]"]

__all__ = ["ArrayLike", "PathLike"]


def as_float_array(value, name: str, *, ndim: int | tuple[int, ...] | None = None, finite: bool = True) -> np.ndarray:
    """``value`` as a C-contiguous float64 array, or TypeError / ValueError naming ``name``."""
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise TypeError(f"{name} must be an array of numbers: {exc}") from None
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise TypeError(f"{name} must be an array of numbers, got dtype {arr.dtype}")
    if np.iscomplexobj(arr):
        raise TypeError(f"{name} must be real, got dtype {arr.dtype}")
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else ndim
        if arr.ndim not in allowed:
            raise ValueError(f"{name} must have {' or '.join(map(str, allowed))} dimension(s), got shape {arr.shape}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if finite and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name} holds a non-finite value at index {tuple(int(i) for i in bad)}")
    return arr


def as_poses(value, name: str, *, finite: bool = True) -> tuple[np.ndarray, bool]:
    """``value`` as an (N, 4, 4) float64 stack, and whether it was a single (4, 4) matrix."""
    arr = as_float_array(value, name, ndim=(2, 3), finite=finite)
    if arr.shape[-2:] != (4, 4):
        raise ValueError(f"{name} must have shape (4, 4) or (N, 4, 4), got {arr.shape}")
    single = arr.ndim == 2
    return (arr[None] if single else arr), single


def as_positive(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number, got {value!r}") from None
    if not (v > 0):
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return v


def as_int(value, name: str, *, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def as_weights(value, n: int, name: str = "weights") -> np.ndarray | None:
    """Optional per-point weights: None, or a finite float64 array of shape (n,)."""
    if value is None:
        return None
    w = as_float_array(value, name, ndim=1)
    if w.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {w.shape}")
    return w


def as_chessboard(board) -> tuple[int, int, float]:
    """(inner corners per row, inner corners per column, square size in mm) checked."""
    try:
        cols, rows, square = board
        cols, rows, square = int(cols), int(rows), float(square)
    except (TypeError, ValueError):
        raise ValueError(
            f"board must be (inner corners per row, inner corners per column, square size in mm), got {board!r}"
        ) from None
    if cols < 2 or rows < 2 or not (np.isfinite(square) and square > 0):
        raise ValueError(f"board needs at least 2 x 2 inner corners and a positive square size, got {board!r}")
    return cols, rows, square
