"""Options of volume reconstruction: the fan geometry of a sector probe and the hole-filling
methods (PLUS's FanAngles... attributes and HoleFillingElement)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Fan", "HoleFilling", "HOLE_FILLING_KINDS", "INTERPOLATIONS", "COMPOUNDINGS", "option_name"]

#: interpolation: echovox's short name -> PLUS's name (both accepted, in any letter case)
INTERPOLATIONS = {"nearest": "NEAREST_NEIGHBOR", "linear": "LINEAR"}
#: compounding: short name -> PLUS's CompoundingMode (both accepted, in any letter case)
COMPOUNDINGS = {"mean": "MEAN", "max": "MAXIMUM", "latest": "LATEST", "importance": "IMPORTANCE_MASK"}
#: hole filling kinds: short name -> PLUS's HoleFillingElement Type (both accepted, in any letter case)
HOLE_FILLING_KINDS = {
    "gaussian": "GAUSSIAN",
    "gaussian_accumulation": "GAUSSIAN_ACCUMULATION",
    "distance_weight_inverse": "DISTANCE_WEIGHT_INVERSE",
    "nearest_neighbor": "NEAREST_NEIGHBOR",
    "stick": "STICK",
}


def option_name(value, names: dict, what: str) -> str:
    """The short name of an option given by its short name or PLUS's spelling, in any letter
    case ("max", "MAXIMUM"); ValueError naming ``what`` and both spellings otherwise."""
    if isinstance(value, str):
        key = value.strip().lower()
        if key in names:
            return key
        for short, plus in names.items():
            if key == plus.lower():
                return short
    choices = ", ".join(f"{k!r} ({v})" for k, v in names.items())
    raise ValueError(f"{what} must be one of {choices}, got {value!r}")


@dataclass(frozen=True)
class Fan:
    """Fan geometry of a curvilinear or sector probe, in image pixels: ``origin`` (x, y) (may lie
    outside the image), ``angles_deg`` (left, right) measured from the image's depth (y) axis,
    positive towards +x, and the start / stop radius (in pixel-spacing units)."""

    origin: tuple[float, float]
    angles_deg: tuple[float, float]
    radius_start: float = 0.0
    radius_stop: float = 500.0

    def as_tuple(self) -> list[float]:
        """The fan in the engine's order: origin x, y, angles (deg), start and stop radius."""
        return [
            float(self.origin[0]),
            float(self.origin[1]),
            float(self.angles_deg[0]),
            float(self.angles_deg[1]),
            float(self.radius_start),
            float(self.radius_stop),
        ]


@dataclass(frozen=True)
class HoleFilling:
    """One hole-filling method, tried in list order for each hole (PLUS's HoleFillingElement).

    kind (echovox's name or PLUS's Type, in any letter case: "stick" or "STICK"):
    "gaussian", "gaussian_accumulation", "distance_weight_inverse", "nearest_neighbor"
    (``size`` odd, ``stdev`` for the Gaussians, ``min_ratio`` = PLUS's
    MinimumKnownVoxelsRatio) or "stick" (``stick_length_limit`` 2..255, ``sticks`` = PLUS's
    StickLengthLimit and NumberOfSticksToUse)."""

    kind: str
    size: int = 3
    stdev: float = 1.0
    min_ratio: float = 0.5
    stick_length_limit: int = 9
    sticks: int = 1

    def __post_init__(self):
        object.__setattr__(self, "kind", option_name(self.kind, HOLE_FILLING_KINDS, "hole filling kind"))

    def as_tuple(self) -> tuple:
        """The method in the engine's order: (kind, three parameters)."""
        if self.kind == "stick":
            return ("stick", float(self.stick_length_limit), float(self.sticks), 0.0)
        return (self.kind, float(self.size), float(self.stdev), float(self.min_ratio))
