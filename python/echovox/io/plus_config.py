"""PLUS device-set configurations: the ``<VolumeReconstruction>`` element and the
``<CoordinateDefinitions>`` transforms, read into echovox's reconstruction settings, and an fCal
configuration's phantom definition and segmentation settings."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import FormatError
from .metaimage import parse_numbers
from .plus_phantom import NWirePhantom, read_phantom, read_segmentation
from .._repr import summarised
from .._checks import PathLike

__all__ = ["PlusConfig", "read_plus_config"]


@summarised
@dataclass
class PlusConfig:
    """What a PLUS configuration says about reconstruction. ``options`` holds the keyword
    arguments of :class:`echovox.VolumeReconstructor` (spacing, interpolation, compounding,
    clip_rectangle, fan, plus_compatible, ...); ``hole_filling`` the hole-filling methods in
    order, each a dict of :class:`echovox.HoleFilling`'s fields (empty when FillHoles is OFF); ``transforms`` the
    CoordinateDefinitions by name
    ("ImageToProbe": 4x4); ``attributes`` every attribute of the element as written;
    ``has_reconstruction`` whether the file has a VolumeReconstruction element at all (an fCal
    calibration configuration may not). ``phantom`` the fCal ``PhantomDefinition``
    (:class:`NWirePhantom`, None without one) and ``segmentation`` its ``<Segmentation>``
    settings as written ({attribute: number, tuple or bool})."""

    path: Path
    options: dict = field(default_factory=dict)
    hole_filling: list = field(default_factory=list)
    transforms: dict = field(default_factory=dict)
    image_frame: str = "Image"
    reference_frame: str = "Reference"
    output_origin: np.ndarray | None = None
    output_extent: np.ndarray | None = None
    importance_mask_file: Path | None = None
    skip_interval: int = 1
    threads: int | None = None
    attributes: dict = field(default_factory=dict)
    has_reconstruction: bool = True
    phantom: NWirePhantom | None = None
    segmentation: dict = field(default_factory=dict)

    @property
    def image_to_reference_name(self) -> str:
        """The transform reconstruction uses, e.g. "ImageToReference"."""
        return f"{self.image_frame}To{self.reference_frame}"


def _numbers(path, element: str, key: str, raw: str, count: int | None, kind=float):
    """The numbers of an attribute, separated by spaces or commas (whole numbers of at most
    2^62 when ``kind`` is int); FormatError naming the element and attribute otherwise."""
    return parse_numbers(path, f"{element}/@{key}", raw.replace(",", " "), count, kind)


def _enum(path, key: str, raw: str, choices: dict):
    v = raw.strip().upper()
    if v not in choices:
        raise FormatError(path, f"VolumeReconstruction/@{key}", f"expected one of {', '.join(choices)}, got {raw!r}")
    return choices[v]


def read_plus_config(path: PathLike) -> PlusConfig:
    """Reads a PLUS XML configuration. Deprecated attributes are accepted: FanAngles (for
    FanAnglesDeg), FanOrigin (FanOriginPixel), FanDepth (FanRadiusStopPixel), Compounding ON/OFF
    and Calculation WEIGHTED_AVERAGE / MAXIMUM (for CompoundingMode). Optimization FULL (PLUS's
    default) selects the PLUS-compatible fixed-point arithmetic, NONE and PARTIAL the
    double-precision path. A file without a VolumeReconstruction element reads with
    ``has_reconstruction`` False (reconstructing from it is refused). Raises FormatError naming
    the file and the attribute."""
    path = Path(os.fspath(path))
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise FormatError(path, None, f"not a readable XML file: {exc}") from None
    cfg = PlusConfig(path=path)

    for t in (t for cd in root.iter("CoordinateDefinitions") for t in cd.findall("Transform")):
        src, dst, raw = t.get("From"), t.get("To"), t.get("Matrix")
        if not src or not dst or raw is None:
            raise FormatError(path, "CoordinateDefinitions/Transform", "needs From, To and Matrix attributes")
        m = np.array(_numbers(path, "Transform", "Matrix", raw, 16)).reshape(4, 4)
        if not np.all(np.isfinite(m)):
            raise FormatError(path, f"Transform {src}To{dst}", "matrix holds a non-finite number")
        cfg.transforms[f"{src}To{dst}"] = m
    cfg.phantom = read_phantom(path, root)
    cfg.segmentation = read_segmentation(path, root)

    vr = root.find(".//VolumeReconstruction")
    if vr is None:
        cfg.has_reconstruction = False
        return cfg
    a = dict(vr.attrib)
    cfg.attributes = a
    el = "VolumeReconstruction"
    if "OutputSpacing" not in a:
        raise FormatError(path, f"{el}/@OutputSpacing", "required attribute is missing")
    opts: dict = {"spacing": _numbers(path, el, "OutputSpacing", a["OutputSpacing"], 3)}
    if any(s <= 0 for s in opts["spacing"]):
        raise FormatError(path, f"{el}/@OutputSpacing", "spacing must be > 0")
    cfg.image_frame = a.get("ImageCoordinateFrame", "Image")
    cfg.reference_frame = a.get("ReferenceCoordinateFrame", "Reference")
    if "OutputOrigin" in a:
        cfg.output_origin = np.array(_numbers(path, el, "OutputOrigin", a["OutputOrigin"], 3))
    if "OutputExtent" in a:
        cfg.output_extent = np.array(_numbers(path, el, "OutputExtent", a["OutputExtent"], 6, int))

    if "ClipRectangleOrigin" in a or "ClipRectangleSize" in a:
        co = _numbers(path, el, "ClipRectangleOrigin", a.get("ClipRectangleOrigin", "0 0"), 2)
        cs = _numbers(path, el, "ClipRectangleSize", a.get("ClipRectangleSize", "0 0"), 2)
        if cs[0] > 0 and cs[1] > 0:  # PLUS ignores a rectangle of zero size
            opts["clip_rectangle"] = (co[0], co[1], cs[0], cs[1])

    angles = a.get("FanAnglesDeg", a.get("FanAngles"))
    if angles is not None:
        ang = _numbers(path, el, "FanAnglesDeg", angles, 2)
        if ang[0] != 0 or ang[1] != 0:
            origin = _numbers(path, el, "FanOriginPixel", a.get("FanOriginPixel", a.get("FanOrigin", "0 0")), 2)
            start = _numbers(path, el, "FanRadiusStartPixel", a.get("FanRadiusStartPixel", "0"), 1)[0]
            stop = _numbers(path, el, "FanRadiusStopPixel", a.get("FanRadiusStopPixel", a.get("FanDepth", "500")), 1)[0]
            opts["fan"] = {
                "origin": tuple(origin),
                "angles_deg": tuple(ang),
                "radius_start": start,
                "radius_stop": stop,
            }

    if "PixelRejectionThreshold" in a:
        opts["pixel_rejection_threshold"] = _numbers(
            path, el, "PixelRejectionThreshold", a["PixelRejectionThreshold"], 1
        )[0]
    if "SkipInterval" in a:
        cfg.skip_interval = max(1, _numbers(path, el, "SkipInterval", a["SkipInterval"], 1, int)[0])

    opts["interpolation"] = _enum(
        path,
        "Interpolation",
        a.get("Interpolation", "NEAREST_NEIGHBOR"),
        {"NEAREST_NEIGHBOR": "nearest", "LINEAR": "linear"},
    )
    opts["plus_compatible"] = _enum(
        path,
        "Optimization",
        a.get("Optimization", "FULL"),
        {"FULL": True, "PARTIAL": False, "NONE": False, "GPU": False},
    )
    if "CompoundingMode" in a:
        opts["compounding"] = _enum(
            path,
            "CompoundingMode",
            a["CompoundingMode"],
            {"MEAN": "mean", "MAXIMUM": "max", "LATEST": "latest", "IMPORTANCE_MASK": "importance"},
        )
    elif (
        "Calculation" in a and _enum(path, "Calculation", a["Calculation"], {"WEIGHTED_AVERAGE": 0, "MAXIMUM": 1}) == 1
    ):
        opts["compounding"] = "max"
    elif "Compounding" in a and not _enum(path, "Compounding", a["Compounding"], {"ON": True, "OFF": False}):
        opts["compounding"] = "latest"
    else:
        opts["compounding"] = "mean"
    if "NumberOfThreads" in a:
        n = _numbers(path, el, "NumberOfThreads", a["NumberOfThreads"], 1, int)[0]
        cfg.threads = n if n > 0 else None
    if opts["compounding"] == "importance":
        name = a.get("ImportanceMaskFilename")
        if not name:
            raise FormatError(path, f"{el}/@ImportanceMaskFilename", "IMPORTANCE_MASK compounding needs a mask file")
        cfg.importance_mask_file = path.parent / name

    if _enum(path, "FillHoles", a.get("FillHoles", "OFF"), {"ON": True, "OFF": False}):
        hf = vr.find("HoleFilling")
        if hf is None:
            raise FormatError(path, f"{el}/HoleFilling", "FillHoles is ON but there is no HoleFilling element")
        for i, e in enumerate(hf.findall("HoleFillingElement")):
            where = f"HoleFillingElement[{i}]"
            kind = (e.get("Type") or "").strip().upper()

            def need(key, kind_=float):
                if e.get(key) is None:
                    raise FormatError(path, f"{where}/@{key}", "required attribute is missing")
                return _numbers(path, where, key, e.get(key), 1, kind_)[0]

            if kind == "STICK":
                cfg.hole_filling.append(
                    {
                        "kind": "stick",
                        "stick_length_limit": need("StickLengthLimit", int),
                        "sticks": need("NumberOfSticksToUse", int),
                    }
                )
            elif kind in ("GAUSSIAN", "GAUSSIAN_ACCUMULATION"):
                cfg.hole_filling.append(
                    {
                        "kind": kind.lower(),
                        "size": need("Size", int),
                        "stdev": need("Stdev"),
                        "min_ratio": need("MinimumKnownVoxelsRatio"),
                    }
                )
            elif kind in ("DISTANCE_WEIGHT_INVERSE", "NEAREST_NEIGHBOR"):
                cfg.hole_filling.append(
                    {"kind": kind.lower(), "size": need("Size", int), "min_ratio": need("MinimumKnownVoxelsRatio")}
                )
            elif not kind:
                raise FormatError(
                    path,
                    f"{where}/@Type",
                    "required attribute is missing (STICK, GAUSSIAN, GAUSSIAN_ACCUMULATION, "
                    "DISTANCE_WEIGHT_INVERSE or NEAREST_NEIGHBOR)",
                )
            else:
                raise FormatError(
                    path,
                    f"{where}/@Type",
                    f"unknown hole filling type {e.get('Type')!r} (STICK, GAUSSIAN, "
                    "GAUSSIAN_ACCUMULATION, DISTANCE_WEIGHT_INVERSE or NEAREST_NEIGHBOR)",
                )
        if not cfg.hole_filling:
            raise FormatError(path, f"{el}/HoleFilling", "FillHoles is ON but no HoleFillingElement is given")
    cfg.options = opts
    return cfg
