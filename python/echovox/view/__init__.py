"""Looking at results: a volume as orthogonal slices and a projection (:func:`slices`), a tracked
sequence as a strip of frames and the probe's path (:func:`sequence`), a mesh over the slices it
cuts; PNG pictures (matplotlib, the ``plots`` extra) or one self-contained HTML page with sliders
(:func:`html_page`, no extra needed)."""

from .html import html_page
from .picture import ViewImage
from .sequence import sequence
from .slices import mesh, slices, window_of

__all__ = ["ViewImage", "slices", "sequence", "mesh", "html_page", "window_of"]
