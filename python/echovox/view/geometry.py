"""What the viewers draw, without drawing it: the voxel under a point, the orientation letters of a
volume's axes, the planes of the three slices, and a mesh's cut by a slice plane."""

from __future__ import annotations

import numpy as np

__all__ = [
    "AXES",
    "PANELS",
    "voxel_at",
    "axis_letters",
    "panel_axes",
    "panel_extent",
    "slice_of",
    "mesh_cut",
    "nice_length",
    "world_aligned",
    "axis_origin",
    "axis_label",
]

#: The volume's array axes by name: data is (z, y, x) = (k, j, i).
AXES = ("i", "j", "k")

#: Each panel: (title, the axis it cuts across, its horizontal axis, its vertical axis, rows downward).
#: Axial: i across, j down (the radiological layout of an LPS volume: R on the left, A at the top);
#: coronal and sagittal: k up (S at the top).
PANELS = {
    "axial": ("axial (k)", 2, 0, 1, True),
    "coronal": ("coronal (j)", 1, 0, 2, False),
    "sagittal": ("sagittal (i)", 0, 1, 2, False),
    "mip": ("maximum intensity projection (along k)", 2, 0, 1, True),
}

# world (LPS) axis letters for the positive and negative direction
_LETTERS = (("L", "R"), ("P", "A"), ("S", "I"))


def voxel_at(volume, point=None) -> tuple[int, int, int]:
    """The (i, j, k) voxel nearest ``point`` (mm, world), clipped into the grid; the centre voxel when
    None. A point that is not 3 finite numbers is a ValueError."""
    nx, ny, nz = volume.dimensions
    if point is None:
        return nx // 2, ny // 2, nz // 2
    p = np.asarray(point, dtype=float).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"the point must be 3 finite numbers (mm), got {point!r}")
    ijk = np.linalg.solve(volume.index_to_world, np.r_[p, 1.0])[:3]
    return tuple(int(np.clip(round(float(v)), 0, n - 1)) for v, n in zip(ijk, (nx, ny, nz)))


def axis_letters(direction: np.ndarray) -> list[tuple[str, str]]:
    """For each voxel axis (i, j, k): the orientation letters (towards lower index, towards higher
    index) of the world direction it mostly runs along, in LPS (L/R, P/A, S/I)."""
    out = []
    for a in range(3):
        d = np.asarray(direction, float)[:, a]
        w = int(np.argmax(np.abs(d)))
        pos, neg = _LETTERS[w]
        out.append((neg, pos) if d[w] > 0 else (pos, neg))
    return out


def panel_axes(name: str) -> tuple[int, int, int]:
    """(cut axis, horizontal axis, vertical axis) of a panel, as voxel axes 0..2 (i, j, k)."""
    _, cut, h, v, _ = PANELS[name]
    return cut, h, v


def world_aligned(volume) -> bool:
    """Whether the volume's axes are the world's x, y, z (its direction the identity)."""
    return bool(np.allclose(volume.direction, np.eye(3)))


def axis_origin(volume) -> np.ndarray:
    """Where each axis's millimetres start: the world coordinates of the first voxel when the axes
    are the world's, else 0 (millimetres along each axis from the first voxel)."""
    return volume.origin.copy() if world_aligned(volume) else np.zeros(3)


def axis_label(volume, a: int) -> str:
    """The axis's label: "x (mm)" for a world-aligned volume, else "i (mm from the first voxel)"."""
    return f"{'xyz'[a]} (mm)" if world_aligned(volume) else f"{AXES[a]} (mm from the first voxel)"


def panel_extent(volume, name: str) -> tuple[float, float, float, float]:
    """The panel's (left, right, bottom, top) in mm along its horizontal and vertical axes: voxel
    edges at origin + (index -/+ 0.5) x spacing, rows downward for the axial panels."""
    _, h, v = panel_axes(name)
    dims = volume.dimensions
    o, s = axis_origin(volume), volume.spacing
    left, right = o[h] - 0.5 * s[h], o[h] + (dims[h] - 0.5) * s[h]
    low, high = o[v] - 0.5 * s[v], o[v] + (dims[v] - 0.5) * s[v]
    return (left, right, high, low) if PANELS[name][4] else (left, right, low, high)


def slice_of(volume, name: str, at: tuple[int, int, int]) -> np.ndarray:
    """The panel's image as (rows, columns) in drawing order (first row at the top when rows run
    downward, at the bottom otherwise: matplotlib's origin follows)."""
    d = volume.data if volume.data.ndim == 3 else volume.data.mean(axis=3)
    i, j, k = at
    if name == "axial":
        return d[k]  # (j, i)
    if name == "mip":
        return d.max(axis=0)
    if name == "coronal":
        return d[:, j, :]  # (k, i)
    if name == "sagittal":
        return d[:, :, i]  # (k, j)
    raise ValueError(f"no panel named {name!r}")


def mesh_cut(volume, vertices: np.ndarray, faces: np.ndarray, name: str, at) -> np.ndarray:
    """The segments (S, 2, 2) where the mesh crosses the panel's plane, in the panel's mm
    coordinates (horizontal, vertical). Empty for the projection panel."""
    if name == "mip":
        return np.empty((0, 2, 2))
    cut, h, v = panel_axes(name)
    inv = np.linalg.inv(volume.index_to_world)
    idx = vertices @ inv[:3, :3].T + inv[:3, 3]  # continuous voxel indices
    c = float(at[cut])
    tri = idx[faces]  # (M, 3, 3)
    d = tri[:, :, cut] - c
    segs = []
    for a, b in ((0, 1), (1, 2), (2, 0)):
        da, db = d[:, a], d[:, b]
        cross = (da * db < 0) | ((da == 0) & (db != 0))
        t = np.where(cross, da / np.where(da - db == 0, 1, da - db), np.nan)
        p = tri[:, a] + t[:, None] * (tri[:, b] - tri[:, a])
        segs.append(p)
    pts = np.stack(segs, axis=1)  # (M, 3 edges, 3)
    ok = np.isfinite(pts[:, :, 0])
    two = ok.sum(axis=1) == 2
    pairs = np.array([row[m] for row, m in zip(pts[two], ok[two])]).reshape(-1, 2, 3)
    if not len(pairs):
        return np.empty((0, 2, 2))
    o, s = axis_origin(volume), volume.spacing
    return np.stack([o[h] + pairs[:, :, h] * s[h], o[v] + pairs[:, :, v] * s[v]], axis=-1)


def nice_length(span_mm: float) -> float:
    """A scale bar's length: 1, 2 or 5 x 10^n mm, at most a quarter of ``span_mm``."""
    target = max(span_mm / 4, 1e-6)
    e = 10 ** np.floor(np.log10(target))
    for m in (5, 2, 1):
        if m * e <= target:
            return float(m * e)
    return float(e)
