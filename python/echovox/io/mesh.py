"""Triangle meshes (STL ascii and binary, PLY, OBJ), read through trimesh."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np

from .errors import FormatError
from .._repr import summarised
from .._checks import PathLike

__all__ = ["Mesh", "read_mesh"]


@summarised
@dataclass(frozen=True)
class Mesh:
    """Vertices (N, 3) float64 in the file's units (mm for bone models) and triangles (M, 3)
    int64 indices into them, in the file's order and winding."""

    vertices: np.ndarray
    faces: np.ndarray


def read_mesh(path: PathLike) -> Mesh:
    """Reads a triangle mesh from STL (ascii or binary), PLY or OBJ. The triangles are kept as
    the file has them (no merging, reordering or repair; a file's repeated vertices are merged by
    :class:`echovox.SurfaceModel` where it needs to). A file that holds no triangles, or that
    cannot be parsed, raises FormatError naming it."""
    import trimesh

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no such mesh file: {path}")
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext not in ("stl", "ply", "obj"):
        raise FormatError(path, None, f"unknown mesh format {ext!r}: expected .stl, .ply or .obj")
    log = logging.getLogger("trimesh")
    level = log.level
    log.setLevel(logging.CRITICAL)  # trimesh logs tracebacks of what it tries; the FormatError says it once
    try:
        mesh = trimesh.load(path, file_type=ext, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds of errors for malformed files
        raise FormatError(path, None, f"cannot read the {ext.upper()} mesh: {' '.join(str(exc).split())[:200]}") from None
    finally:
        log.setLevel(level)
    vertices = np.ascontiguousarray(np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64))
    faces = np.ascontiguousarray(np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64))
    if faces.ndim != 2 or faces.shape[1:] != (3,) or len(faces) == 0:
        raise FormatError(path, None, "the file holds no triangles")
    if not np.all(np.isfinite(vertices)):
        raise FormatError(path, None, "the file holds non-finite vertex coordinates")
    return Mesh(vertices=vertices, faces=faces)
