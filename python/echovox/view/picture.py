"""A rendered view: its pixels, where each panel's image and each label landed, and saving it."""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .._repr import summarised

__all__ = ["ViewImage", "figure", "finish"]


@summarised
@dataclass
class ViewImage:
    """A picture made by :mod:`echovox.view`: ``pixels`` (H, W, 3) uint8; ``panels`` {name: (x0, y0,
    x1, y1)}, the pixel box of each panel's image (y downward, x1 / y1 exclusive); ``extents`` {name:
    (left, right, bottom, top)} in mm; ``labels`` {name: {text: (x, y)}}, each label's centre in
    pixels, and ``label_boxes`` the same labels' pixel boxes (x0, y0, x1, y1); ``window`` the (low,
    high) values the colour map spans; ``at`` the (i, j, k) voxel the slices go through (None for
    sequences and meshes alone)."""

    pixels: np.ndarray
    panels: dict = field(default_factory=dict)
    extents: dict = field(default_factory=dict)
    labels: dict = field(default_factory=dict)
    label_boxes: dict = field(default_factory=dict)
    window: tuple | None = None
    at: tuple | None = None

    def save(self, path: "str | os.PathLike") -> None:
        """Writes the picture as a PNG (atomically: nothing under the name until it is whole)."""
        from ..io.png import write_png

        write_png(path, self.pixels)


def figure(width_in: float, height_in: float, dpi: int = 100):
    """A matplotlib figure drawn off-screen (the Agg canvas, whatever the user's backend)."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise ImportError(
            "echovox's pictures need matplotlib: pip install 'echovox[plots]' (or write --html pages, which do not)"
        ) from None
    fig = Figure(figsize=(width_in, height_in), dpi=dpi, facecolor="black")
    FigureCanvasAgg(fig)
    return fig


def _box(fig, artist) -> tuple[int, int, int, int]:
    h = fig.canvas.get_width_height()[1]
    b = artist.get_window_extent()
    return int(round(b.x0)), int(round(h - b.y1)), int(round(b.x1)), int(round(h - b.y0))


def finish(fig, axes: dict, texts: dict, **meta) -> ViewImage:
    """Draws the figure and reads back its pixels, each panel's image box and each label's centre."""
    fig.canvas.draw()
    pixels = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    panels = {name: _box(fig, ax.images[0] if ax.images else ax) for name, ax in axes.items()}
    labels, boxes = {}, {}
    for name, items in texts.items():
        labels[name], boxes[name] = {}, {}
        for text, artist in items.items():
            x0, y0, x1, y1 = boxes[name][text] = _box(fig, artist)
            labels[name][text] = ((x0 + x1) / 2, (y0 + y1) / 2)
    return ViewImage(pixels, panels, labels=labels, label_boxes=boxes, **meta)
