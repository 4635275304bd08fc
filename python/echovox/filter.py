"""Savitzky–Golay smoothing, offline and causal (the work runs in Rust, echovox._core)."""

from __future__ import annotations

import numpy as np

from . import _core
from ._checks import as_float_array, as_int, as_positive
from ._checks import ArrayLike

__all__ = ["savgol", "SavgolStream"]


def savgol(
    x: ArrayLike, window: int, polyorder: int, deriv: int = 0, axis: int = 0, *, delta: float = 1.0
) -> np.ndarray:
    """Savitzky–Golay filter of ``x`` along ``axis``, equal to
    ``scipy.signal.savgol_filter(x, window, polyorder, deriv, delta, axis, mode="interp")``
    (``delta`` is keyword-only here).

    ``window`` is odd and at most the length of ``x`` along ``axis``; ``polyorder < window``;
    ``deriv`` is the derivative order and ``delta`` the sample spacing it refers to.
    Returns float64 of the shape of ``x``.
    """
    arr = as_float_array(x, "x")
    if arr.ndim == 0:
        raise ValueError("x must have at least one dimension")
    window = as_int(window, "window", minimum=1)
    polyorder = as_int(polyorder, "polyorder")
    deriv = as_int(deriv, "deriv")
    if not -arr.ndim <= axis < arr.ndim:
        raise ValueError(f"axis {axis} is out of range for x with {arr.ndim} dimension(s)")
    moved = np.moveaxis(arr, axis, 0)
    shape = moved.shape
    flat = np.ascontiguousarray(moved.reshape(shape[0], -1))
    out = _core.savgol(flat, window, polyorder, deriv, as_positive(delta, "delta"))
    return np.moveaxis(out.reshape(shape), 0, axis)


class SavgolStream:
    """Causal Savitzky–Golay filter for live streams of ``dim``-dimensional samples.

    ``push(sample)`` returns the least-squares polynomial of order ``polyorder`` through the
    last ``window`` samples, evaluated at the newest one (so it lags less than a moving average
    and never uses the future). Until ``window`` samples have arrived the fit uses those there
    are, with the order lowered to ``count - 1`` where needed: the first output is the first
    sample. Call ``reset()`` across a gap so that the fit never spans it. A non-finite sample
    raises ValueError and leaves the state unchanged.
    """

    def __init__(self, window: int, polyorder: int, dim: int = 3):
        self._inner = _core.SavgolStream(
            as_int(window, "window", minimum=1), as_int(polyorder, "polyorder"), as_int(dim, "dim", minimum=1)
        )

    def push(self, sample: ArrayLike) -> np.ndarray:
        """The filtered value of the newest sample (dim,), from the window so far (causal)."""
        try:  # a contiguous float64 vector goes straight to the engine, which checks its size and values
            return self._inner.push(sample)
        except (
            TypeError,
            ValueError,
        ):  # anything else (a list, another dtype or shape, a bad value): converted and checked here
            pass
        s = np.ascontiguousarray(as_float_array(sample, "sample", finite=False).reshape(-1))
        if s.shape != (self._inner.dim,):
            raise ValueError(f"sample must hold {self._inner.dim} values, got shape {np.shape(sample)}")
        return self._inner.push(s)

    def reset(self) -> None:
        """Forgets the samples so far: the next push starts a new stream."""
        self._inner.reset()

    @property
    def window(self) -> int:
        """The window length in samples."""
        return self._inner.window

    @property
    def dim(self) -> int:
        """The number of values per sample."""
        return self._inner.dim

    @property
    def count(self) -> int:
        """How many samples the last output was based on (at most ``window``)."""
        return self._inner.count
