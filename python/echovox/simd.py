"""The SIMD level the engine runs: ``ECHOVOX_SIMD=scalar|avx2|avx512`` in the environment caps it
(read at import, never above what the CPU has; another value is warned about and ignored); every level gives the same
results, bit for
bit, only the speed differs."""

from __future__ import annotations

import os
import warnings

from . import _core

__all__ = ["simd_level", "best_simd_level", "LEVELS"]

#: the dispatch levels, least first
LEVELS = ("scalar", "avx2", "avx512")


def simd_level() -> str:
    """The level the hot paths run at: "scalar" (portable loops), "avx2" (AVX2, FMA, SSSE3) or
    "avx512" (AVX-512 F and DQ too)."""
    return _core.simd_level()


def best_simd_level() -> str:
    """The most this CPU supports."""
    return _core.best_simd_level()


def _from_environment() -> None:
    wanted = os.environ.get("ECHOVOX_SIMD")
    if wanted is None or not wanted.strip():
        return
    if wanted.strip().lower() not in LEVELS:
        # a typo in the environment must not stop every program that imports echovox
        warnings.warn(
            f"ECHOVOX_SIMD must be one of {', '.join(LEVELS)}, got {wanted!r}; running {_core.simd_level()}",
            RuntimeWarning,
            stacklevel=2,
        )
        return
    _core.set_simd_level(wanted.strip().lower())


_from_environment()
