"""A tracked sequence as a picture: a strip of its frames (evenly spread, each with its index and
time) above the path of the probe (the chosen transform's origin in its reference frame, coloured by
time, the shown frames marked)."""

from __future__ import annotations

import os

import numpy as np

from .picture import ViewImage, figure, finish

__all__ = ["sequence"]


def _transform(seq, name):
    if name is not None:
        if name not in seq.transforms:
            raise ValueError(
                f"no transform named {name!r} in the sequence (it has {', '.join(seq.transforms) or 'none'})"
            )
        return name
    for preferred in ("ProbeToTracker", "ProbeToReference", "ImageToReference"):
        if preferred in seq.transforms:
            return preferred
    return next(iter(seq.transforms), None)


def sequence(
    seq, frames: int = 6, transform: str | None = None, output: "str | os.PathLike | None" = None, dpi: int = 100
) -> ViewImage:
    """Draws a :class:`echovox.io.TrackedSequence`: ``frames`` of its images evenly spread over the
    recording (at most 12), and the path of ``transform``'s origin (default ProbeToTracker, or the
    first transform) through its valid frames. Returns the picture; ``output`` also saves it."""
    from ..io import TrackedSequence

    if not isinstance(seq, TrackedSequence):
        raise TypeError(f"sequence takes an echovox.io.TrackedSequence, got {type(seq).__name__}")
    n = len(seq)
    if n == 0:
        raise ValueError("the sequence has no frames")
    frames = int(frames)
    if not 1 <= frames <= 12:
        raise ValueError(f"frames must be 1 to 12, got {frames}")
    has_images = seq.images.ndim >= 3 and seq.images.shape[1] > 0 and seq.images.shape[2] > 0
    name = _transform(seq, transform)
    picks = np.unique(np.linspace(0, n - 1, min(frames, n)).round().astype(int))
    fig = figure(12.0, 8.0 if has_images and name else 4.5, dpi)
    axes, texts = {}, {}
    top = 0.56 if name else 0.1
    if has_images:
        w = 0.9 / len(picks)
        hi = float(np.max(seq.images)) or 1.0
        for c, k in enumerate(picks):
            ax = fig.add_axes((0.05 + c * w, top, w * 0.94, 0.36 if name else 0.8))
            img = seq.images[k]
            ax.imshow(img if img.ndim == 2 else img[..., :3], cmap="gray", vmin=0, vmax=hi, interpolation="nearest")
            t = seq.timestamps[k]
            label = f"frame {k}" + (f", {t - np.nanmin(seq.timestamps):.2f} s" if np.isfinite(t) else "")
            ax.set_title(label, color="white", fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
            axes[f"frame {k}"] = ax
            texts[f"frame {k}"] = {label: ax.title}
    if name:
        valid = seq.transform_valid.get(name, np.ones(n, bool))
        p = seq.transforms[name][:, :3, 3]
        ax = fig.add_axes((0.08, 0.06, 0.84, 0.42 if has_images else 0.8), projection="3d")
        ax.set_facecolor("black")
        t = np.where(np.isfinite(seq.timestamps), seq.timestamps, np.arange(n))
        if valid.any():
            ax.plot(*p[valid].T, color="#4ea8de", lw=1)
            ax.scatter(*p[valid].T, c=t[valid], cmap="viridis", s=6)
            shown = picks[valid[picks]]
            ax.scatter(*p[shown].T, color="#ff9f1c", s=30, marker="o")
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.label.set_color("white")
            axis.set_tick_params(colors="white", labelsize=7)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
        title = f"{name} origin, {int(valid.sum())} of {n} frames valid"
        ax.set_title(title, color="white", fontsize=10)
        axes["path"] = ax
        texts["path"] = {title: ax.title}
    picture = finish(fig, axes, texts)
    if output is not None:
        picture.save(output)
    return picture
