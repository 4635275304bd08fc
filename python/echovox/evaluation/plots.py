"""Figures of the evaluation reports (matplotlib, an optional extra: ``pip install
echovox[plots]``)."""

from __future__ import annotations

import os

import numpy as np

from .._checks import ArrayLike, PathLike

__all__ = ["plot_distances", "plot_depth_error"]


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ImportError("plots need matplotlib: pip install echovox[plots]") from None
    return plt


def plot_distances(
    path: PathLike, distances_ab: ArrayLike, distances_ba: ArrayLike, title: str = "surface distances"
) -> None:
    """Writes a histogram of two meshes' per-vertex distances (mm) both ways, with their RMSEs,
    to an image file (.png, .pdf or .svg)."""
    plt = _pyplot()
    ab, ba = (np.asarray(d, float).ravel() for d in (distances_ab, distances_ba))
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=120)
    top = max(float(np.percentile(np.concatenate([ab, ba]), 99.5)), 1e-6)
    bins = np.linspace(0, top, 60)
    for d, label in ((ab, "a to b"), (ba, "b to a")):
        ax.hist(d, bins=bins, histtype="step", label=f"{label}: RMSE {np.sqrt(np.mean(d * d)):.3f} mm")
    ax.set_xlabel("distance (mm)")
    ax.set_ylabel("vertices")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    from ..io.atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(os.fspath(tmp))
    plt.close(fig)


def plot_depth_error(
    path: PathLike, signed: ArrayLike, title: str = "measured - rendered depth", limit: float | None = None
) -> None:
    """Writes the signed depth error image (mm; NaN where either map has no depth) with a
    diverging colour scale (+-``limit``, by default its 98th percentile of |error|)."""
    plt = _pyplot()
    e = np.asarray(signed, float)
    if e.ndim != 2:
        raise ValueError(f"signed must be an (H, W) error image, got shape {e.shape}")
    finite = np.abs(e[np.isfinite(e)])
    lim = float(limit) if limit is not None else (float(np.percentile(finite, 98)) if finite.size else 1.0)
    fig, ax = plt.subplots(figsize=(6.4, 4.8 * e.shape[0] / max(e.shape[1], 1) + 0.6), dpi=120)
    im = ax.imshow(e, cmap="coolwarm", vmin=-lim, vmax=lim)
    fig.colorbar(im, ax=ax, label="mm")
    ax.set_title(title)
    ax.set_axis_off()
    fig.tight_layout()
    from ..io.atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(os.fspath(tmp))
    plt.close(fig)
