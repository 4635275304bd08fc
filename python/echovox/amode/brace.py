"""The geometry of a brace of A-mode transducers: where each transducer sits and where it
looks, read from the descriptions real rigs keep (JSON, the LabVIEW INI, holder tables).

Frames and conventions (mm, degrees in the files):

- A transducer's *local* frame has its origin where the holder meets the skin and +z along
  the beam, into the tissue. ``local_to_brace`` is its nominal (CAD) pose in the brace frame.
- The holder can be tilted: ``pitch`` about the local x axis and ``roll`` about the local y
  axis. The adjusted pose is ``local_to_brace @ R`` with ``R = R_pitch @ R_roll``
  (``R_pitch = Rx(pitch)``, ``R_roll = Ry(roll)``; intrinsic: pitch first about x, then roll
  about the pitched y axis), a rotation about the local origin.
- ``padding``: the transducer face sits this far behind the local origin, against the beam
  (a stand-off or gel pad); an echo at depth d from the face lies at local (0, 0, d - padding).
- ``window``: the depths (from the face, mm) where the bone echo is sought.
- ``group``: the name of the transducer's group (a bone segment such as "Tibia-Malleolus"); a
  number in a file reads as its text ("1").

A rig file that holds no nominal poses (a LabVIEW INI read without ``geometry=``) gives a brace
whose windows, groups and holder angles are known and whose ``local_to_brace`` are None; asking
it for poses or points raises ValueError naming the missing geometry.
"""

from __future__ import annotations

import configparser
import json
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import transforms as tf
from .._checks import as_float_array
from ..io.errors import FormatError
from ..io.text import parse_number as _number
from ..io.text import read_text_lines
from .._repr import summarised
from .._checks import ArrayLike, PathLike
from collections.abc import Iterable

__all__ = ["Brace", "Transducer"]


def _group_name(value: object) -> str:
    """A group as its name: quotes and spaces around it dropped; a whole number as its digits."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    return str(value).strip().strip('"').strip()


def _whole(value: float, path: PathLike, where: str) -> int:
    """A transducer number: a whole number, else FormatError naming the file and ``where``."""
    if not float(value).is_integer():
        raise FormatError(path, where, f"not a whole number: {value}")
    return int(value)


def _ini_error(exc: Exception) -> str:
    """configparser's complaint without the file name it repeats (FormatError names the file)."""
    errors = getattr(exc, "errors", None)
    if errors:
        # configparser keeps each bad line as its repr
        return "; ".join(f"line {n}: {line} is neither a [section] nor key = value" for n, line in errors[:3])
    line, number = getattr(exc, "line", None), getattr(exc, "lineno", None)
    if number is not None:
        return f"line {number}: {str(line).strip()!r} comes before any [section]"
    return type(exc).__name__


@summarised
@dataclass(frozen=True)
class Transducer:
    """One transducer of a brace (see the module's conventions)."""

    id: int
    local_to_brace: np.ndarray | None
    group: str = ""
    pitch: float = 0.0
    roll: float = 0.0
    padding: float = 0.0
    window: tuple[float, float] | None = None

    def __post_init__(self):
        if self.local_to_brace is not None:
            m = as_float_array(self.local_to_brace, f"transducer {self.id}: local_to_brace", ndim=2)
            if m.shape != (4, 4) or not tf.is_rigid(m):
                raise ValueError(f"transducer {self.id}: local_to_brace must be a rigid 4x4 transform")
            object.__setattr__(self, "local_to_brace", m)
        object.__setattr__(self, "group", _group_name(self.group))
        for name in ("pitch", "roll", "padding"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise ValueError(f"transducer {self.id}: {name} must be finite, got {v}")
            object.__setattr__(self, name, v)
        if self.window is not None:
            lo, hi = (float(v) for v in self.window)
            if not (0 <= lo < hi and math.isfinite(hi)):
                raise ValueError(f"transducer {self.id}: window must be depths 0 <= near < far (mm), got {self.window}")
            object.__setattr__(self, "window", (lo, hi))

    @property
    def adjusted(self) -> np.ndarray:
        """The local-to-brace pose with the holder's pitch and roll."""
        if self.local_to_brace is None:
            raise ValueError(
                f"transducer {self.id} has no nominal pose: its rig file holds no geometry "
                "(read an INI with geometry=, a brace or holder table)"
            )
        r = tf.from_euler("XYZ", [self.pitch, self.roll, 0.0], degrees=True)
        return self.local_to_brace @ r


@summarised
@dataclass
class Brace:
    """Transducers on a brace. ``points(depths)`` turns the echo depth of each transducer into a
    point in the brace frame."""

    transducers: list[Transducer]
    name: str = "brace"
    #: transducer centre frequency, Hz
    frequency: float = 7.5e6
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        if not self.transducers:
            raise ValueError("a brace needs at least one transducer")
        ids = [t.id for t in self.transducers]
        if len(set(ids)) != len(ids):
            raise ValueError(f"transducer ids must be distinct, got {ids}")

    def __len__(self) -> int:
        return len(self.transducers)

    @property
    def ids(self) -> np.ndarray:
        """The transducers' ids, in the brace's order."""
        return np.array([t.id for t in self.transducers])

    @property
    def groups(self) -> list[str]:
        """The transducers' group names, in the brace's order."""
        return [t.group for t in self.transducers]

    @property
    def has_poses(self) -> bool:
        """Whether every transducer has its nominal pose (False for an INI read without
        geometry)."""
        return all(t.local_to_brace is not None for t in self.transducers)

    @property
    def adjusted(self) -> np.ndarray:
        """(n, 4, 4) adjusted local-to-brace poses."""
        if not self.has_poses:
            missing = [t.id for t in self.transducers if t.local_to_brace is None]
            raise ValueError(
                f"brace {self.name!r}: transducers {missing} have no nominal pose: the rig file holds no geometry "
                "(read an INI with geometry=, a brace or holder table)"
            )
        if "adjusted" not in self._cache:
            self._cache["adjusted"] = np.stack([t.adjusted for t in self.transducers])
        return self._cache["adjusted"]

    @property
    def directions(self) -> np.ndarray:
        """(n, 3) unit beam directions in the brace frame."""
        return self.adjusted[:, :3, 2].copy()

    @property
    def origins(self) -> np.ndarray:
        """(n, 3) positions of the transducer faces (depth 0) in the brace frame."""
        pad = np.array([t.padding for t in self.transducers])
        a = self.adjusted
        return a[:, :3, 3] - pad[:, None] * a[:, :3, 2]

    @property
    def windows(self) -> np.ndarray | None:
        """(n, 2) depth windows in mm (a transducer without one: [0, inf)), or None if no
        transducer has one."""
        if all(t.window is None for t in self.transducers):
            return None
        return np.array([t.window if t.window is not None else (0.0, np.inf) for t in self.transducers])

    def points(self, depths: ArrayLike) -> np.ndarray:
        """(n, 3) brace-frame points of the echoes at ``depths`` (n,) mm from each face; NaN
        depths give NaN rows."""
        d = as_float_array(depths, "depths", ndim=1, finite=False)
        if d.shape != (len(self),):
            raise ValueError(f"depths must hold one depth per transducer ({len(self)}), got shape {d.shape}")
        if "rays" not in self._cache:
            self._cache["rays"] = (self.origins, self.directions)
        o, u = self._cache["rays"]
        return o + d[:, None] * u

    def subset(self, ids: Iterable[int]) -> "Brace":
        """The brace of the transducers ``ids`` only (in the brace's order); ValueError naming
        unknown ids.
        """
        keep = set(int(i) for i in ids)
        missing = keep - set(int(i) for i in self.ids)
        if missing:
            raise ValueError(f"no transducer with id {sorted(missing)}")
        return Brace([t for t in self.transducers if t.id in keep], self.name, self.frequency)

    # --- files -------------------------------------------------------------------------

    def to_json(self, path: PathLike) -> None:
        """Writes the brace as JSON (read back by :meth:`from_json`)."""
        doc = {
            "name": self.name,
            "frequency": self.frequency,
            "transducers": [
                {
                    "id": t.id,
                    "group": t.group,
                    "local_to_brace": None if t.local_to_brace is None else t.local_to_brace.tolist(),
                    "pitch": t.pitch,
                    "roll": t.roll,
                    "padding": t.padding,
                    **({"window": list(t.window)} if t.window is not None else {}),
                }
                for t in self.transducers
            ],
        }
        Path(path).write_text(json.dumps(doc, indent=1))

    @classmethod
    def from_json(cls, path: PathLike) -> "Brace":
        """A brace written by :meth:`to_json`: ``{"name", "frequency" (Hz), "transducers": [{"id",
        "group" (a name; a number reads as its text), "local_to_brace" (4x4, or null: no pose), "pitch", "roll"
        (degrees), "padding" (mm), "window"
        ([near, far] mm, optional)}]}``."""
        try:
            doc = json.loads(Path(path).read_bytes().decode("utf-8-sig"))
        except json.JSONDecodeError as exc:
            raise FormatError(path, f"line {exc.lineno}", f"not JSON: {exc.msg}") from None
        except UnicodeDecodeError as exc:
            raise FormatError(path, None, f"not UTF-8 text: {exc.reason} at byte {exc.start}") from None
        except OSError as exc:
            raise FormatError(path, None, f"cannot read: {exc.strerror}") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("transducers"), list):
            raise FormatError(path, "transducers", "a brace needs a list 'transducers'")
        out = []
        for i, t in enumerate(doc["transducers"]):
            try:
                pose = None if t["local_to_brace"] is None else np.array(t["local_to_brace"], dtype=float)
                out.append(
                    Transducer(
                        int(t["id"]),
                        pose,
                        _group_name(t.get("group", "")),
                        float(t.get("pitch", 0.0)),
                        float(t.get("roll", 0.0)),
                        float(t.get("padding", 0.0)),
                        tuple(t["window"]) if t.get("window") is not None else None,
                    )
                )
            except (KeyError, TypeError, ValueError) as exc:
                raise FormatError(path, f"transducers[{i}]", f"{type(exc).__name__}: {exc}") from None
        try:
            return cls(out, str(doc.get("name", Path(path).stem)), float(doc.get("frequency", 7.5e6)))
        except ValueError as exc:
            raise FormatError(path, "transducers", str(exc)) from None

    @classmethod
    def from_table(cls, path: PathLike, name: str | None = None) -> "Brace":
        """A ``;``-separated holder table with a header row: ``Number;Group;WindowPosition;
        WindowWidth;Local_Rx;Local_Ry;Local_Rz;Local_tx;Local_ty;Local_tz`` and optionally
        ``GroupName`` (the group's name, taken over ``Group`` when given) and ``Pitch;Roll;Padding``
        (more columns, such as ``Setup_Rx``, are ignored). Rotations in degrees, R = Rz Ry Rx
        (about the fixed x, then y, then z axes); translations and windows in mm (the window is
        centred on WindowPosition, WindowWidth wide: [position - width / 2, position + width / 2],
        its lower bound at least 0; the Twente lab's detections of its mocap trial lie in those
        windows, see tests/test_twente.py); decimals with a point or a comma.

        Read as spreadsheets export tables: LF, CRLF or bare CR line ends, a BOM, spaces around
        fields, rows of empty fields (skipped). A row with some of the needed fields and not
        others is a FormatError naming its line."""
        lines = read_text_lines(path)
        rows = [(i, s) for i, s in enumerate(lines, 1) if s.strip() and not s.lstrip().startswith("#")]
        if not rows:
            raise FormatError(path, None, "empty holder table")
        header = [h.strip() for h in rows[0][1].split(";")]
        need = [
            "Number",
            "Group",
            "WindowPosition",
            "WindowWidth",
            "Local_Rx",
            "Local_Ry",
            "Local_Rz",
            "Local_tx",
            "Local_ty",
            "Local_tz",
        ]
        missing = [h for h in need if h not in header]
        if missing:
            raise FormatError(path, "line 1", f"the header lacks {missing}")
        col = {h: header.index(h) for h in header}
        out = []
        for ln, line in rows[1:]:
            cells = [c.strip() for c in line.split(";")]
            if not any(cells):
                continue  # a spreadsheet's row of empty fields
            last = max(col[h] for h in need)
            if len(cells) <= last:
                raise FormatError(path, f"line {ln}", f"{len(cells)} fields, the header has {len(header)}")
            get = lambda h: _number(cells[col[h]], path, f"line {ln}, {h}")  # noqa: E731
            group = (
                cells[col["GroupName"]]
                if "GroupName" in col and col["GroupName"] < len(cells) and cells[col["GroupName"]]
                else cells[col["Group"]]
            )
            try:
                pose = tf.from_euler(
                    "xyz",
                    [get("Local_Rx"), get("Local_Ry"), get("Local_Rz")],
                    [get("Local_tx"), get("Local_ty"), get("Local_tz")],
                    degrees=True,
                )
                pos, width = get("WindowPosition"), get("WindowWidth")
                extra = {k.lower(): get(k) for k in ("Pitch", "Roll", "Padding") if k in col and col[k] < len(cells)}
                out.append(
                    Transducer(
                        _whole(get("Number"), path, f"line {ln}, Number"),
                        pose,
                        group,
                        window=(max(pos - width / 2, 0.0), pos + width / 2),
                        **extra,
                    )
                )
            except ValueError as exc:
                if isinstance(exc, FormatError):
                    raise
                raise FormatError(path, f"line {ln}", str(exc)) from None
        try:
            return cls(out, name or Path(path).stem)
        except ValueError as exc:
            raise FormatError(path, None, str(exc)) from None

    @classmethod
    def from_ini(cls, path: PathLike, geometry: PathLike | Brace | None = None, name: str | None = None) -> "Brace":
        """The LabVIEW INI of a rig: a section ``[Transducer_NN]`` per transducer with
        ``LowerBound`` and ``UpperBound`` (the depth window, mm), ``Group``, ``Roll``, ``Pitch``
        (degrees) and ``Padding`` (mm), numbers written with a comma or a point.

        ``Group`` is the group's name (``Group = "Tibia-Malleolus"``; quotes and spaces around
        values are dropped, as LabVIEW writes them).

        The INI holds no nominal poses: they come from ``geometry`` (a :class:`Brace`, or the path
        of a JSON brace or a holder table) by transducer number, or from ``Local_Rx .. Local_tz``
        keys in the sections (as in :meth:`from_table`). The INI's windows and angles replace the
        geometry's. Without either, the brace holds what the INI gives (windows, groups, holder
        angles) and no poses (``has_poses`` is False; asking it for points raises)."""
        parser = configparser.ConfigParser(interpolation=None, strict=False)
        parser.optionxform = str
        try:
            parser.read_string("\n".join(read_text_lines(path)), source=str(path))
        except configparser.Error as exc:
            raise FormatError(path, None, f"not an INI file: {_ini_error(exc)}") from None
        sections = [s for s in parser.sections() if re.fullmatch(r"Transducer_?\d+", s, flags=re.IGNORECASE)]
        if not sections:
            raise FormatError(path, None, "no [Transducer_NN] section")
        if geometry is not None and not isinstance(geometry, Brace):
            g = Path(geometry)
            geometry = cls.from_json(g) if g.suffix.lower() == ".json" else cls.from_table(g)
        nominal = {t.id: t for t in geometry.transducers} if geometry is not None else {}
        out = []
        for s in sections:
            number = int(re.search(r"\d+", s).group())
            sec = parser[s]

            def get(key, default=None, sec=sec, s=s):
                return _number(sec[key], path, f"[{s}] {key}") if key in sec else default

            if all(f"Local_{k}" in sec for k in ("Rx", "Ry", "Rz", "tx", "ty", "tz")):
                pose = tf.from_euler(
                    "xyz",
                    [get("Local_Rx"), get("Local_Ry"), get("Local_Rz")],
                    [get("Local_tx"), get("Local_ty"), get("Local_tz")],
                    degrees=True,
                )
            elif number in nominal:
                pose = nominal[number].local_to_brace
            elif geometry is None:
                pose = None  # the INI alone: no geometry
            else:
                raise FormatError(path, f"[{s}]", f"the geometry {geometry.name!r} has no transducer {number}")
            for key in ("LowerBound", "UpperBound"):
                if key not in sec:
                    raise FormatError(path, f"[{s}]", f"missing {key}")
            base = nominal.get(number)
            try:
                group = _group_name(sec["Group"]) if "Group" in sec else (base.group if base else "")
                out.append(
                    Transducer(
                        number,
                        pose,
                        group,
                        float(get("Pitch", 0.0)),
                        float(get("Roll", 0.0)),
                        float(get("Padding", base.padding if base else 0.0)),
                        (get("LowerBound"), get("UpperBound")),
                    )
                )
            except FormatError:
                raise
            except ValueError as exc:
                raise FormatError(path, f"[{s}]", str(exc)) from None
        try:
            return cls(
                out,
                name or (geometry.name if geometry is not None else Path(path).stem),
                geometry.frequency if geometry is not None else 7.5e6,
            )
        except ValueError as exc:
            raise FormatError(path, None, str(exc)) from None

    def with_windows(self, windows: ArrayLike) -> "Brace":
        """A copy with new depth windows ((n, 2) mm)."""
        w = as_float_array(windows, "windows", ndim=2)
        if w.shape != (len(self), 2):
            raise ValueError(f"windows must have shape ({len(self)}, 2), got {w.shape}")
        return Brace([replace(t, window=tuple(r)) for t, r in zip(self.transducers, w)], self.name, self.frequency)
