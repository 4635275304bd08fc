"""A volume as one self-contained HTML page: the three orthogonal slices and the projection drawn by
the page's own script from the voxels it carries (no network, no files beside it), a slider through
each axis, millimetre axes, orientation letters, a scale bar and a colour bar, as the PNG has them."""

from __future__ import annotations

import base64
import json
import os
from pathlib import Path

import numpy as np

from . import geometry as g
from .slices import _check, window_of

__all__ = ["html_page", "MAX_VOXELS"]

#: Voxels a page carries at most; a larger volume is subsampled by a whole stride along each axis
#: (the page says so).
MAX_VOXELS = 24_000_000

_PAGE = Path(__file__).with_name("page.html")


def _panel_meta(volume, name: str, letters, stride_note: str) -> dict:
    title, cut, h, v, down = g.PANELS[name]
    dims = volume.dimensions
    o = g.axis_origin(volume)
    ext = g.panel_extent(volume, name)
    meta = {
        "name": name,
        "title": title,
        "cut": cut,
        "h": h,
        "v": v,
        "down": down,
        "cols": dims[h],
        "rows": dims[v],
        "extent": [float(x) for x in ext],
        "wmm": float(dims[h] * volume.spacing[h]),
        "hmm": float(dims[v] * volume.spacing[v]),
        "h_origin": float(o[h]),
        "v_origin": float(o[v]),
        "h_step": float(volume.spacing[h]),
        "v_step": float(volume.spacing[v]),
        "cut_origin": float(o[cut]),
        "cut_step": float(volume.spacing[cut]),
        "xlabel": g.axis_label(volume, h),
        "ylabel": g.axis_label(volume, v),
        "letters": None,
    }
    if letters is not None:
        top, bottom = (letters[v][0], letters[v][1]) if down else (letters[v][1], letters[v][0])
        meta["letters"] = {"left": letters[h][0], "right": letters[h][1], "top": top, "bottom": bottom}
    return meta


def html_page(
    volume,
    output: "str | os.PathLike",
    point=None,
    window=None,
    title: str | None = None,
    letters: bool = True,
    max_voxels: int = MAX_VOXELS,
    unit: str = "mm",
) -> dict:
    """Writes ``volume`` as one self-contained HTML page at ``output`` (atomically): slices through
    ``point`` (mm; default the centre) that sliders move, the projection, and the labels of
    :func:`echovox.view.slices`; the voxels mapped to 0..255 over ``window`` (default the values'
    range). ``letters=False`` leaves out the orientation letters and ``unit`` names the axes' unit (a
    stack of frames in pixels, not anatomy).
    Returns the page's metadata (what its script draws from)."""
    from ..io.atomic import write_text

    _check(volume)
    max_voxels = int(max_voxels)
    if max_voxels < 1:
        raise ValueError(f"max_voxels must be at least 1, got {max_voxels}")
    lo, hi = window_of(volume, window)
    data = volume.data if volume.data.ndim == 3 else volume.data.mean(axis=3)
    stride = 1
    while np.prod([-(-n // stride) for n in data.shape]) > max_voxels:
        stride += 1
    note = ""
    if stride > 1:
        from ..io import Volume

        data = data[::stride, ::stride, ::stride]
        volume = Volume(data, volume.origin, volume.spacing * stride, volume.direction)
        note = f"; every {stride}th voxel along each axis (the page carries at most {max_voxels:,} voxels)"
    at = g.voxel_at(volume, point)
    scaled = np.clip((np.nan_to_num(data.astype(np.float64), nan=lo) - lo) / (hi - lo) * 255.0 + 0.5, 0, 255)
    u8 = np.ascontiguousarray(scaled.astype(np.uint8))
    axis_letters = g.axis_letters(volume.direction) if letters else None
    panels = [_panel_meta(volume, n, axis_letters, note) for n in ("axial", "coronal", "sagittal", "mip")]
    for p in panels:
        p["xlabel"], p["ylabel"] = (t.replace("(mm", f"({unit}") for t in (p["xlabel"], p["ylabel"]))
    nx, ny, nz = volume.dimensions
    meta = {
        "dims": [nx, ny, nz],
        "spacing": [float(s) for s in volume.spacing],
        "origin": [float(o) for o in volume.origin],
        "at": list(at),
        "window": [float(lo), float(hi)],
        "unit": unit,
        "panels": panels,
        "panels_by_name": {p["name"]: p for p in panels},
        "about": f"{nx} x {ny} x {nz} voxels of {' x '.join(f'{s:g}' for s in volume.spacing)} {unit}{note}",
    }
    name = title or "echovox volume"
    page = (
        _PAGE.read_text(encoding="utf-8")
        .replace("__TITLE__", _escape(name))
        .replace("__META__", json.dumps(meta).replace("</", "<\\/"))
        .replace("__DATA__", base64.b64encode(u8.tobytes()).decode("ascii"))
    )
    write_text(output, page)
    return meta


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
