"""Triangle meshes (STL ascii and binary, PLY, OBJ), read through trimesh."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np

from .errors import FormatError
from .atomic import atomic_path, write_bytes
from .._repr import summarised
from .._checks import ArrayLike, PathLike

__all__ = ["Mesh", "read_mesh", "write_mesh"]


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
        raise FormatError(
            path, None, f"cannot read the {ext.upper()} mesh: {' '.join(str(exc).split())[:200]}"
        ) from None
    finally:
        log.setLevel(level)
    vertices = np.ascontiguousarray(np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64))
    faces = np.ascontiguousarray(np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64))
    if faces.ndim != 2 or faces.shape[1:] != (3,) or len(faces) == 0:
        raise FormatError(path, None, "the file holds no triangles")
    if not np.all(np.isfinite(vertices)):
        raise FormatError(path, None, "the file holds non-finite vertex coordinates")
    return Mesh(vertices=vertices, faces=faces)


def write_mesh(path: PathLike, mesh: "Mesh | tuple[ArrayLike, ArrayLike]") -> None:
    """Writes a triangle mesh (a :class:`Mesh` or (vertices, faces)) as binary STL (float32
    coordinates, the format's own; facet normals from the winding), binary little-endian PLY
    (float64 coordinates) or OBJ
    (17 significant digits: float64 exactly), by the path's extension; triangles and winding as
    given."""
    import trimesh

    from .._checks import as_float_array

    v, f = (mesh.vertices, mesh.faces) if isinstance(mesh, Mesh) else mesh
    vertices = as_float_array(v, "vertices", ndim=2)
    faces = np.asarray(f)
    if (
        vertices.shape[1:] != (3,)
        or faces.ndim != 2
        or faces.shape[1:] != (3,)
        or not np.issubdtype(faces.dtype, np.integer)
    ):
        raise ValueError(
            f"a mesh is vertices (N, 3) and integer faces (M, 3), got {vertices.shape} and {faces.dtype} {faces.shape}"
        )
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ValueError(f"faces must index the {len(vertices)} vertices, got indices {faces.min()}..{faces.max()}")
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext not in ("stl", "ply", "obj"):
        raise ValueError(f"unknown mesh format {ext!r}: write .stl, .ply or .obj")
    if ext == "ply":
        header = (
            f"ply\nformat binary_little_endian 1.0\ncomment echovox\nelement vertex {len(vertices)}\nproperty double "
            f"x\nproperty double y\n"
            f"property double z\nelement face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
        )
        rows = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<i4", 3)])
        rows["n"], rows["i"] = 3, faces
        write_bytes(path, header.encode("ascii") + vertices.astype("<f8").tobytes() + rows.tobytes())
        return
    if ext == "obj":
        with atomic_path(path) as tmp, open(tmp, "w") as out:
            out.write("# echovox\n")
            np.savetxt(out, vertices, fmt="v %.17g %.17g %.17g")
            np.savetxt(out, faces + 1, fmt="f %d %d %d")
        return
    data = trimesh.Trimesh(vertices, faces.astype(np.int64), process=False).export(file_type="stl")
    write_bytes(path, data)
