"""Checks the evaluation package's functions share."""

from __future__ import annotations


def percentile_list(percentiles) -> tuple[float, ...]:
    """``percentiles`` as a tuple of floats in [0, 100], or TypeError / ValueError."""
    try:
        ps = tuple(float(p) for p in percentiles)
    except (TypeError, ValueError):
        raise TypeError(f"percentiles must be numbers in [0, 100], got {percentiles!r}") from None
    if not all(0 <= p <= 100 for p in ps):
        raise ValueError(f"percentiles must be in [0, 100], got {percentiles!r}")
    return ps
