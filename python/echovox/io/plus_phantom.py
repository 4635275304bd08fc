"""The calibration parts of a PLUS (fCal) configuration: the ``<PhantomDefinition>`` of a
multi-N-wire phantom and the ``<Segmentation>`` settings that find its wires in an image."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import FormatError
from .metaimage import parse_numbers
from .._repr import summarised

__all__ = ["NWirePhantom", "read_phantom", "read_segmentation"]


@summarised
@dataclass(frozen=True)
class NWirePhantom:
    """A multi-N-wire phantom in its own (Phantom) frame, mm. ``front`` and ``back`` (P, 3, 3)
    hold the end points of the three wires of each of the P N-patterns (side, diagonal, side,
    in the order the configuration lists them); ``wire_names`` the 3P names ("1:E2_e2", ...);
    ``landmarks`` {name: (3,)} the registration landmarks; ``name`` the phantom's name."""

    front: np.ndarray
    back: np.ndarray
    wire_names: tuple = ()
    landmarks: dict = field(default_factory=dict)
    name: str = ""

    @property
    def patterns(self) -> int:
        """The number of N-patterns."""
        return len(self.front)


def _vector(path, where: str, raw: str | None, count: int) -> np.ndarray:
    if raw is None:
        raise FormatError(path, where, "required attribute is missing")
    v = np.array(parse_numbers(path, where, raw.replace(",", " "), count, float))
    if not np.all(np.isfinite(v)):
        raise FormatError(path, where, "holds a non-finite number")
    return v


def read_phantom(path, root) -> NWirePhantom | None:
    """The N-wire phantom of a parsed configuration, None when it defines none. FormatError
    for a pattern that is not three straight, coplanar wires."""
    geometry = root.find(".//PhantomDefinition/Geometry")
    if geometry is None:
        return None
    fronts, backs, names = [], [], []
    for i, pattern in enumerate(geometry.findall("Pattern")):
        kind = pattern.get("Type", "NWire")
        where = f"PhantomDefinition/Pattern[{i}]"
        if kind != "NWire":
            raise FormatError(path, f"{where}/@Type", f"only NWire patterns are supported, got {kind!r}")
        wires = pattern.findall("Wire")
        if len(wires) != 3:
            raise FormatError(path, where, f"an N-wire pattern has 3 wires, this one has {len(wires)}")
        f = np.array(
            [_vector(path, f"{where}/Wire[{k}]/@EndPointFront", w.get("EndPointFront"), 3) for k, w in enumerate(wires)]
        )
        b = np.array(
            [_vector(path, f"{where}/Wire[{k}]/@EndPointBack", w.get("EndPointBack"), 3) for k, w in enumerate(wires)]
        )
        if np.any(np.linalg.norm(b - f, axis=1) < 1e-9):
            raise FormatError(path, where, "a wire's two end points coincide")
        normal = np.cross(b[0] - f[0], f[2] - f[0])
        scale = np.linalg.norm(normal)
        if scale < 1e-9 or np.max(np.abs((np.vstack([f, b]) - f[0]) @ (normal / scale))) > 1e-3:
            raise FormatError(path, where, "the pattern's wires do not lie in one plane")
        if np.linalg.norm(np.cross(b[0] - f[0], b[2] - f[2])) > 1e-6 * np.linalg.norm(b[0] - f[0]) * np.linalg.norm(
            b[2] - f[2]
        ):
            raise FormatError(path, where, "the side wires (first and third) of an N-wire must be parallel")
        fronts.append(f)
        backs.append(b)
        names += [w.get("Name") or f"{3 * i + k + 1}" for k, w in enumerate(wires)]
    if not fronts:
        return None
    landmarks = {}
    for k, lm in enumerate(geometry.findall(".//Landmarks/Landmark")):
        landmarks[lm.get("Name") or f"#{k + 1}"] = _vector(path, f"Landmark[{k}]/@Position", lm.get("Position"), 3)
    desc = root.find(".//PhantomDefinition/Description")
    return NWirePhantom(
        np.array(fronts), np.array(backs), tuple(names), landmarks, desc.get("Name", "") if desc is not None else ""
    )


def read_segmentation(path, root) -> dict:
    """The ``<Segmentation>`` element's numeric attributes {name: float or tuple}."""
    el = root.find(".//Segmentation")
    out: dict = {}
    if el is None:
        return out
    for key, raw in el.attrib.items():
        if raw.strip().upper() in ("TRUE", "FALSE"):
            out[key] = raw.strip().upper() == "TRUE"
            continue
        values = parse_numbers(path, f"Segmentation/@{key}", raw.replace(",", " "), None, float)
        out[key] = values[0] if len(values) == 1 else tuple(values)
    return out
