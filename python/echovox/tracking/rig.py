"""Marker rigs: named rigid bodies of ArUco markers with their corners in the rig frame (mm),
in OpenCV's corner order (clockwise seen from the front: top-left, top-right, bottom-right,
bottom-left).

``MarkerRig.dodecahedron`` builds the regular dodecahedron of the freehand studies in closed
form. Its frame: origin at the centre, the vertices at (+-1, +-1, +-1), (0, +-1/phi, +-phi),
(+-1/phi, +-phi, 0), (+-phi, 0, +-1/phi) scaled to the edge (phi the golden ratio). Face i's
outward normal is the i-th of ``(0, phi, 1), (0, -phi, 1), (0, phi, -1), (0, -phi, -1), (1, 0,
phi), (-1, 0, phi), (1, 0, -phi), (-1, 0, -phi), (phi, 1, 0), (-phi, 1, 0), (phi, -1, 0),
(-phi, -1, 0)`` (normalised), the face centre at the inradius along it. A face's frame has z along the
normal and y towards the middle of its reference edge: edge 0 is the edge whose middle lies
closest to the global +z axis projected on the face (+x for the faces that contain z), edges
1..4 follow counterclockwise about the normal. The marker is centred on its face, its top
edge parallel to the reference edge.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io.errors import FormatError
from ..io.text import read_text_lines
from .dictionary import dictionary as get_dictionary
from .._repr import summarised
from .._checks import ArrayLike, PathLike
from collections.abc import Iterable
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # names used in annotations only
    import cv2

__all__ = ["MarkerRig", "dodecahedron_faces"]

PHI = (1 + math.sqrt(5)) / 2
FACE_NORMALS = np.array(
    [
        (0, PHI, 1),
        (0, -PHI, 1),
        (0, PHI, -1),
        (0, -PHI, -1),
        (1, 0, PHI),
        (-1, 0, PHI),
        (1, 0, -PHI),
        (-1, 0, -PHI),
        (PHI, 1, 0),
        (-PHI, 1, 0),
        (PHI, -1, 0),
        (-PHI, -1, 0),
    ],
    float,
)
FACE_NORMALS /= np.linalg.norm(FACE_NORMALS, axis=1, keepdims=True)
#: inradius and pentagon apothem per unit edge
INRADIUS = 0.5 * math.sqrt((25 + 11 * math.sqrt(5)) / 10)
APOTHEM = 1 / (2 * math.tan(math.pi / 5))


def _square(size: float) -> np.ndarray:
    """A marker's corners in its own frame (x right, y up, z out), OpenCV order."""
    h = size / 2
    return np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], float)


def _min_edge(size: float, gap: float) -> float:
    """The least edge of a regular pentagon that holds a centred square of side ``size``, one
    side parallel to an edge, ``gap`` inside every edge: the square's reach along each edge's
    normal (at 90 + 72 k degrees, edge 0 on top) plus the gap is at most the apothem."""
    corners = _square(size)[:, :2]
    normals = np.array([[math.cos(math.radians(90 + 72 * k)), math.sin(math.radians(90 + 72 * k))] for k in range(5)])
    return (float(np.max(corners @ normals.T)) + gap) / APOTHEM


def dodecahedron_faces(edge: float, reference_edges: Iterable[tuple[int, int]] | None = None) -> np.ndarray:
    """The 12 face frames of a regular dodecahedron of ``edge`` mm centred at the origin, as
    (12, 4, 4) FaceToRig transforms (see the module's conventions)."""
    ref = [0] * 12 if reference_edges is None else list(reference_edges)
    if len(ref) != 12 or any(not isinstance(r, (int, np.integer)) or not 0 <= r < 5 for r in ref):
        raise ValueError(f"reference_edges must be 12 edge numbers in 0..4, got {reference_edges!r}")
    frames = np.zeros((12, 4, 4))
    for i, n in enumerate(FACE_NORMALS):
        up = np.array([0.0, 0.0, 1.0]) - n[2] * n
        if np.linalg.norm(up) < 1e-9:
            up = np.array([1.0, 0.0, 0.0]) - n[0] * n
        up /= np.linalg.norm(up)
        # the face's edges from its true vertices: edge 0 the one whose middle lies furthest
        # along `up`, then counterclockwise about the normal
        verts = _face_vertices(i) * edge
        centre = n * INRADIUS * edge
        v = verts - centre
        mids = [(v[a] + v[b]) / 2 for a, b in _edges(v, n)]
        best = max(range(5), key=lambda k: float(np.dot(mids[k], up)))
        # counterclockwise about n from the best edge
        order = sorted(
            range(5),
            key=lambda k: (
                (math.atan2(np.dot(mids[k], np.cross(n, mids[best])), np.dot(mids[k], mids[best]))) % (2 * math.pi)
            ),
        )
        y = mids[order[ref[i]]]
        y /= np.linalg.norm(y)
        x = np.cross(y, n)
        frames[i, :3, 0], frames[i, :3, 1], frames[i, :3, 2], frames[i, :3, 3] = x, y, n, centre
        frames[i, 3, 3] = 1.0
    return frames


def _dodecahedron_vertices() -> np.ndarray:
    """The 20 vertices of the regular dodecahedron of edge 1 centred at the origin."""
    b = 1 / PHI
    v = [(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
    v += [(0, y * b, z * PHI) for y in (-1, 1) for z in (-1, 1)]
    v += [(x * b, y * PHI, 0) for x in (-1, 1) for y in (-1, 1)]
    v += [(x * PHI, 0, z * b) for x in (-1, 1) for z in (-1, 1)]
    return np.array(v, float) / (2 / PHI)  # that dodecahedron's edge is 2 / phi


def _face_vertices(i: int) -> np.ndarray:
    v = _dodecahedron_vertices()
    d = v @ FACE_NORMALS[i]
    return v[np.argsort(-d)[:5]]


def _edges(v: np.ndarray, n: np.ndarray) -> list[tuple[int, int]]:
    """The 5 edges of a face (vertices ``v`` about its centre) in angular order."""
    ref = v[0] / np.linalg.norm(v[0])
    ang = [math.atan2(np.dot(np.cross(ref, p), n), np.dot(ref, p)) % (2 * math.pi) for p in v]
    order = list(np.argsort(ang))
    return [(order[k], order[(k + 1) % 5]) for k in range(5)]


@summarised
@dataclass
class MarkerRig:
    """A named rigid body of markers: ``markers`` {id: (4, 3) corners in mm in the rig frame,
    OpenCV order}, decoded with ``dictionary`` (a name such as "DICT_6X6_250", a dictionary file,
    or a cv2.aruco.Dictionary)."""

    name: str
    markers: dict[int, np.ndarray]
    dictionary: object = "DICT_6X6_250"
    _dict: object = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        if not self.markers:
            raise ValueError(f"rig {self.name!r} has no markers")
        clean = {}
        for k, c in self.markers.items():
            if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
                raise ValueError(f"rig {self.name!r}: marker ids must be integers >= 0, got {k!r}")
            a = np.asarray(c, float)
            if a.shape != (4, 3) or not np.all(np.isfinite(a)):
                raise ValueError(f"rig {self.name!r}: marker {k} needs (4, 3) finite corners, got shape {a.shape}")
            clean[int(k)] = a
        self.markers = clean
        self._dict = get_dictionary(self.dictionary)
        n = len(self._dict.bytesList)
        too_big = [k for k in clean if k >= n]
        if too_big:
            raise ValueError(f"rig {self.name!r}: ids {too_big} are not in the dictionary (it has {n} markers)")

    @property
    def ids(self) -> list[int]:
        """The rig's marker ids, sorted."""
        return sorted(self.markers)

    @property
    def aruco_dictionary(self) -> "cv2.aruco.Dictionary":
        """The OpenCV ``aruco.Dictionary`` of the rig's markers."""
        return self._dict

    def object_points(self, ids: Iterable[int] | None = None) -> np.ndarray:
        """(4 k, 3) corners of the markers ``ids`` (default all, sorted) stacked."""
        return np.concatenate([self.markers[i] for i in (self.ids if ids is None else ids)])

    def transformed(self, transform: ArrayLike, name: str | None = None) -> "MarkerRig":
        """The same markers with their corners mapped by ``transform`` (4x4, e.g. RigToProbe):
        tracking that rig gives the probe's pose directly (the "direct" method, PnP on the
        corners expressed in the probe frame)."""
        m = np.asarray(transform, float)
        if m.shape != (4, 4):
            raise ValueError(f"transform must be 4x4, got {m.shape}")
        return MarkerRig(
            name or self.name, {k: c @ m[:3, :3].T + m[:3, 3] for k, c in self.markers.items()}, self.dictionary
        )

    # --- builders --------------------------------------------------------------------------

    @classmethod
    def dodecahedron(
        cls,
        edge: float,
        marker_size: float = 25.0,
        edge_gap: float = 2.5,
        ids: Iterable[int] | None = None,
        dictionary: str | cv2.aruco.Dictionary = "DICT_6X6_250",
        reference_edges: Iterable[tuple[int, int]] | None = None,
        name: str = "dodecahedron",
    ) -> "MarkerRig":
        """The 12 markers (or fewer: None in ``ids`` leaves a face bare, e.g. for the handle) of
        a regular dodecahedron of ``edge`` mm, one centred on each face (see the module's
        conventions), corners exact. A marker that does not fit its face ``edge_gap`` mm inside
        the edges is refused, saying the minimum edge."""
        for nm, v in (("edge", edge), ("marker_size", marker_size)):
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{nm} must be > 0, got {v!r}")
        if not (edge_gap >= 0):
            raise ValueError(f"edge_gap must be >= 0, got {edge_gap!r}")
        need = _min_edge(marker_size, edge_gap)
        if edge < need * (1 - 1e-12):
            raise ValueError(
                f"a {marker_size} mm marker with {edge_gap} mm to the edges needs a dodecahedron edge of at least "
                f"{need:.2f} mm, got {edge}"
            )
        ids = list(range(12)) if ids is None else list(ids)
        if len(ids) != 12:
            raise ValueError(f"ids must name a marker (or None) for each of the 12 faces, got {len(ids)}")
        used = [i for i in ids if i is not None]
        if len(set(used)) != len(used):
            raise ValueError(f"ids must be distinct, got {ids}")
        frames = dodecahedron_faces(edge, reference_edges)
        sq = np.c_[_square(marker_size), np.ones(4)]
        markers = {int(i): (frames[f] @ sq.T).T[:, :3] for f, i in enumerate(ids) if i is not None}
        return cls(name, markers, dictionary)

    @classmethod
    def grid(
        cls,
        columns: int,
        rows: int,
        marker_size: float,
        separation: float,
        first_id: int = 0,
        dictionary: str | cv2.aruco.Dictionary = "DICT_6X6_250",
        name: str = "grid",
    ) -> "MarkerRig":
        """A planar grid of markers laid out as OpenCV's GridBoard: z = 0, x right, y down from
        the first marker's top-left corner, ids row by row from ``first_id``."""
        import cv2

        d = get_dictionary(dictionary)
        ids = np.arange(first_id, first_id + columns * rows, dtype=np.int32)
        board = cv2.aruco.GridBoard((int(columns), int(rows)), float(marker_size), float(separation), d, ids)
        pts = np.asarray(board.getObjPoints(), float).reshape(-1, 4, 3)
        return cls(name, {int(i): p for i, p in zip(board.getIds().ravel(), pts)}, d)

    @classmethod
    def single(
        cls,
        marker_id: int,
        size: float,
        dictionary: str | cv2.aruco.Dictionary = "DICT_6X6_250",
        name: str | None = None,
    ) -> "MarkerRig":
        """One square marker of side ``size`` mm in OpenCV's single-marker frame: centred at the
        origin, x right, y up, z out of the marker (as estimatePoseSingleMarkers and
        SOLVEPNP_IPPE_SQUARE)."""
        if not (size > 0):
            raise ValueError(f"size must be > 0, got {size!r}")
        return cls(name or f"marker{marker_id}", {int(marker_id): _square(float(size))}, dictionary)

    @classmethod
    def planar(
        cls, markers: dict, dictionary: str | cv2.aruco.Dictionary = "DICT_6X6_250", name: str = "planar"
    ) -> "MarkerRig":
        """Square markers in the z = 0 plane: ``markers`` {id: (centre x, centre y, size[, angle in
        degrees])}, corners in OpenCV order with x right and y down (as OpenCV's boards)."""
        out = {}
        for k, spec in markers.items():
            cx, cy, size, *rest = spec
            a = math.radians(rest[0]) if rest else 0.0
            h = size / 2
            local = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
            r = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
            out[k] = np.c_[local @ r.T + [cx, cy], np.zeros(4)]
        return cls(name, out, dictionary)

    @classmethod
    def from_tag_file(
        cls, path: PathLike, dictionary: str | cv2.aruco.Dictionary, name: str | None = None
    ) -> "MarkerRig":
        """scikit-surgeryarucotracker's tag geometry file: one marker per line, ``id  x y z`` of
        its centre then its four corners ``x y z`` (16 numbers; tabs or spaces), in mm."""
        markers = {}
        for ln, line in enumerate(read_text_lines(path), 1):
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            cells = line.split()
            if len(cells) != 16:
                raise FormatError(
                    path, f"line {ln}", f"expected 16 numbers (id, centre, four corners), got {len(cells)}"
                )
            try:
                v = [float(c) for c in cells]
            except ValueError:
                raise FormatError(path, f"line {ln}", "not numbers") from None
            if not all(np.isfinite(v)) or v[0] != int(v[0]) or not 0 <= v[0] < 1 << 20:
                raise FormatError(path, f"line {ln}", "the id must be a whole number and the coordinates finite")
            k = int(v[0])
            if k in markers:
                raise FormatError(path, f"line {ln}", f"marker id {k} appears twice")
            markers[k] = np.array(v[4:]).reshape(4, 3)
        if not markers:
            raise FormatError(path, None, "no markers")
        try:
            return cls(name or Path(path).stem, markers, dictionary)
        except ValueError as exc:
            raise FormatError(path, None, str(exc)) from None

    # --- JSON --------------------------------------------------------------------------

    def to_json(self, path: PathLike) -> None:
        """Writes ``{"name", "dictionary", "markers": {id: [[x, y, z] x 4]}}``; a custom dictionary
        is written beside it (``<stem>.dict.yml``) and referred to by file name."""
        from .dictionary import save_dictionary

        d = self.dictionary
        if not isinstance(d, (str, Path)):
            dict_path = Path(path).with_suffix(".dict.yml")
            save_dictionary(dict_path, d)
            d = dict_path.name
        doc = {"name": self.name, "dictionary": str(d), "markers": {str(k): self.markers[k].tolist() for k in self.ids}}
        Path(path).write_text(json.dumps(doc, indent=1))

    @classmethod
    def from_json(cls, path: PathLike) -> "MarkerRig":
        """A rig written by :meth:`to_json`; a duplicate marker id is an error."""
        p = Path(path)
        pairs = []
        try:
            doc = json.loads(p.read_text(), object_pairs_hook=lambda kv: pairs.append(kv) or dict(kv))
        except (OSError, ValueError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
            raise FormatError(p, None, f"not a rig JSON file: {exc}") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("markers"), dict):
            raise FormatError(p, "markers", "a rig needs an object 'markers' {id: corners}")
        for kv in pairs:
            keys = [k for k, _ in kv]
            if "markers" not in keys and len(keys) != len(set(keys)):
                dup = sorted({k for k in keys if keys.count(k) > 1})
                raise FormatError(p, "markers", f"marker id {dup[0]} appears twice")
        d = doc.get("dictionary", "DICT_6X6_250")
        if isinstance(d, str) and d.endswith((".yml", ".yaml", ".json")) and not Path(d).is_absolute():
            d = p.parent / d
        try:
            markers = {int(k): np.asarray(v, float) for k, v in doc["markers"].items()}
            return cls(str(doc.get("name", p.stem)), markers, d)
        except (TypeError, ValueError) as exc:
            raise FormatError(p, "markers", str(exc)) from None
