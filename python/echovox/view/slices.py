"""A volume as a picture: three orthogonal slices through a point and a maximum-intensity projection,
with millimetre axes, orientation letters, a scale bar and a colour bar; a mesh drawn where it cuts
each slice."""

from __future__ import annotations

import os

import numpy as np

from . import geometry as g
from .picture import ViewImage, figure, finish

__all__ = ["slices", "mesh", "window_of"]

_MESH_COLOUR = "#ff9f1c"


def window_of(volume, window=None) -> tuple[float, float]:
    """The (low, high) values the colour map spans: ``window`` when given, else the finite values'
    range (0..1 for a constant volume's value v: v..v+1)."""
    if window is not None:
        lo, hi = (float(v) for v in window)
        if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
            raise ValueError(f"the window must be two finite numbers, low < high, got {window!r}")
        return lo, hi
    d = np.asarray(volume.data)
    finite = d[np.isfinite(d)] if d.dtype.kind == "f" else d
    if not finite.size:
        return 0.0, 1.0
    lo, hi = float(finite.min()), float(finite.max())
    return (lo, hi) if hi > lo else (lo, lo + 1.0)


def _check(volume):
    from ..io import Volume

    if not isinstance(volume, Volume):
        raise TypeError(f"slices takes an echovox.io.Volume, got {type(volume).__name__}")
    if min(volume.dimensions) < 1:
        raise ValueError(f"the volume is empty ({' x '.join(map(str, volume.dimensions))} voxels)")


def _mesh_arrays(mesh):
    if mesh is None:
        return None
    v = np.asarray(getattr(mesh, "vertices", None), dtype=float)
    f = np.asarray(getattr(mesh, "faces", None))
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or not len(f):
        raise ValueError("the mesh must have vertices (N, 3) and triangles (M, 3)")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError("the mesh's triangles index vertices it does not have")
    return v, f.astype(np.int64)


def slices(
    volume,
    point=None,
    window=None,
    cmap: str = "gray",
    mesh=None,
    output: "str | os.PathLike | None" = None,
    title: str | None = None,
    dpi: int = 100,
    projection: bool = True,
    colorbar: bool = True,
) -> ViewImage:
    """Draws ``volume`` (an :class:`echovox.io.Volume`) as axial, coronal and sagittal slices through
    ``point`` (mm in the world; default the centre voxel) and its maximum-intensity projection along
    k, each with millimetre axes, the orientation letters of its edges (the volume's direction read as
    LPS, MetaImage's and NRRD's convention), a scale bar and dashed lines where the other slices cut
    it; a colour bar spans ``window`` (low, high; default the values' range) in ``cmap``. ``mesh``
    (anything with ``vertices`` and ``faces``, mm in the same world) is drawn where it crosses each
    slice. ``projection=False`` leaves out the projection, ``colorbar=False`` the colour bar. Returns the
    picture (its pixels, panel boxes and label positions); ``output`` also saves it as a PNG."""
    _check(volume)
    at = g.voxel_at(volume, point)
    lo, hi = window_of(volume, window)
    cut = _mesh_arrays(mesh)
    dpi = int(dpi)
    if not 30 <= dpi <= 600:
        raise ValueError(f"dpi must be 30 to 600, got {dpi}")
    fig = figure(11.0, 10.0, dpi)
    letters = g.axis_letters(volume.direction)
    boxes = {"axial": (0.05, 0.53, 0.40, 0.40), "coronal": (0.52, 0.53, 0.40, 0.40),
             "sagittal": (0.05, 0.05, 0.40, 0.40), "mip": (0.52, 0.05, 0.40, 0.40)}  # fmt: skip
    if not projection:
        del boxes["mip"]
    axes, texts = {}, {}
    image = None
    for name, box in boxes.items():
        ax = fig.add_axes(box)
        ax.set_facecolor("black")
        title_text, cut_axis, h, v, down = g.PANELS[name]
        extent = g.panel_extent(volume, name)
        pic = g.slice_of(volume, name, at)
        image = ax.imshow(
            pic,
            cmap=cmap,
            vmin=lo,
            vmax=hi,
            extent=extent,
            origin="upper" if down else "lower",
            interpolation="nearest",
            aspect="equal",
        )
        where = ""
        if name != "mip":
            mm = g.axis_origin(volume)[cut_axis] + at[cut_axis] * volume.spacing[cut_axis]
            where = f" {g.AXES[cut_axis]} = {at[cut_axis]} ({mm:.1f} mm)"
        ax.set_title(title_text + where, color="white", fontsize=10)
        ax.set_xlabel(g.axis_label(volume, h), color="white", fontsize=9)
        ax.set_ylabel(g.axis_label(volume, v), color="white", fontsize=9)
        ax.tick_params(colors="white", labelsize=8)
        for spine in ax.spines.values():  # no frame over the image's edge voxels: the ticks mark it
            spine.set_visible(False)
        if name != "mip":  # where the other two slices cut this one
            o, s = g.axis_origin(volume), volume.spacing
            ax.axvline(o[h] + at[h] * s[h], color="#4ea8de", lw=0.8, ls="--", alpha=0.8)
            ax.axhline(o[v] + at[v] * s[v], color="#4ea8de", lw=0.8, ls="--", alpha=0.8)
        if cut is not None:
            from matplotlib.collections import LineCollection

            segs = g.mesh_cut(volume, cut[0], cut[1], name, at)
            if len(segs):
                ax.add_collection(LineCollection(segs, colors=_MESH_COLOUR, linewidths=1.2))
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
        texts[name] = _letters(ax, letters[h], letters[v], down)
        texts[name].update(_scale_bar(ax, extent))
        axes[name] = ax
    if colorbar:
        cax = fig.add_axes((0.93, 0.05, 0.013, 0.88))
        bar = fig.colorbar(image, cax=cax)
        bar.ax.tick_params(colors="white", labelsize=8)
        bar.set_label("voxel value", color="white", fontsize=9)
    if title:
        fig.suptitle(title, color="white", fontsize=11)
    picture = finish(fig, axes, texts, window=(lo, hi), at=at)
    picture.extents = {name: g.panel_extent(volume, name) for name in axes}
    if output is not None:
        picture.save(output)
    return picture


def _letters(ax, horizontal, vertical, down) -> dict:
    """The orientation letters at the middle of each edge, inside the image: a dict text -> artist
    (keys prefixed with the edge: "left:R")."""
    style = dict(transform=ax.transAxes, color="#ffd166", fontsize=12, fontweight="bold", ha="center", va="center")
    top, bottom = (vertical[0], vertical[1]) if down else (vertical[1], vertical[0])
    return {
        f"left:{horizontal[0]}": ax.text(0.04, 0.5, horizontal[0], **style),
        f"right:{horizontal[1]}": ax.text(0.96, 0.5, horizontal[1], **style),
        f"top:{top}": ax.text(0.5, 0.95, top, **style),
        f"bottom:{bottom}": ax.text(0.5, 0.05, bottom, **style),
    }


def _scale_bar(ax, extent) -> dict:
    width = abs(extent[1] - extent[0])
    length = g.nice_length(width)
    x0 = min(extent[0], extent[1]) + 0.06 * width
    span_v = extent[3] - extent[2]
    y = extent[2] + 0.16 * span_v
    (line,) = ax.plot([x0, x0 + length], [y, y], color="white", lw=2.5, solid_capstyle="butt")
    label = f"{length:g} mm"
    text = ax.text(x0 + length / 2, extent[2] + 0.22 * span_v, label, color="white", fontsize=8, ha="center")
    return {f"scale:{label}": text, "scale bar": line}


def mesh(
    mesh, point=None, spacing: float = 0.5, output: "str | os.PathLike | None" = None, dpi: int = 100
) -> ViewImage:
    """Draws a mesh alone: where it crosses the axial, coronal and sagittal planes through ``point``
    (mm; default the middle of its bounds), on an empty grid of ``spacing`` mm around it."""
    from ..io import Volume

    v, _ = _mesh_arrays(mesh)
    spacing = float(spacing)
    if not (np.isfinite(spacing) and spacing > 0):
        raise ValueError(f"spacing must be a number > 0 (mm), got {spacing}")
    lo, hi = v.min(axis=0) - 2 * spacing, v.max(axis=0) + 2 * spacing
    dims = np.ceil((hi - lo) / spacing).astype(int) + 1
    if np.prod(dims) > 200_000_000:
        raise ValueError(
            f"a {spacing:g} mm grid around the mesh would hold {int(np.prod(dims)):,} voxels: give a coarser spacing"
        )
    empty = Volume(np.zeros(dims[::-1], np.uint8), lo, [spacing] * 3)
    return slices(empty, point=point, mesh=mesh, output=output, dpi=dpi, projection=False, colorbar=False)
