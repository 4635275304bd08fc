"""The geometry of an N-wire: where its diagonal wire meets the (extended) side wires."""

from __future__ import annotations

import numpy as np

from ..io.plus_phantom import NWirePhantom

__all__ = ["intersections"]


def intersections(phantom: NWirePhantom) -> tuple[np.ndarray, np.ndarray]:
    """(P, 3) each pattern's diagonal wire's meeting point with the first and with the third
    side wire (the lines extended), phantom frame."""
    w12, w32 = [], []
    for f, b in zip(phantom.front, phantom.back):
        d = b - f
        for side, out in ((0, w12), (2, w32)):
            # f[1] + s d[1] = f[side] + t d[side], least squares in the pattern's plane
            a = np.column_stack([d[1], -d[side]])
            (s, _), *_ = np.linalg.lstsq(a, f[side] - f[1], rcond=None)
            out.append(f[1] + s * d[1])
    return np.array(w12), np.array(w32)
