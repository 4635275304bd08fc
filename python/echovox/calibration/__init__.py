"""Calibrations that tracked tools rest on: pivot calibration of a pointer's tip
(:func:`pivot`), sphere fitting (:func:`fit_sphere`), the registration errors to expect from a
fiducial localisation error (:func:`expected_tre`, :func:`expected_fre`), probe calibration on
a multi-N-wire phantom as PLUS fCal does it (:func:`nwire`, :func:`nwire_validate`, the wire
finding in :func:`segment_wires`) and on a cross-wire or a single point target
(:func:`crosswire`, :func:`single_point`), hand-eye calibration (:func:`hand_eye`,
:func:`hand_eye_from_poses`, :func:`hand_eye_from_corners`: closed forms, then maximum
likelihood from the poses or from the target's corners), tracker-to-camera co-calibration with a tracked
chessboard (:func:`chessboard_extrinsics`) and temporal calibration of a tracker against the video
(:func:`temporal`, PLUS's water-tank method, with :func:`find_line`)."""

from .extrinsics import ExtrinsicsResult, chessboard_corners, chessboard_extrinsics
from .hand_eye import HandEyeResult, hand_eye, hand_eye_from_poses
from .hand_eye_corners import hand_eye_from_corners, target_points
from .nwire import NWireCalibration, NWireValidation, nwire, nwire_validate
from .pivot import PivotResult, pivot
from .probe import ProbeCalibration, crosswire, single_point
from .sphere import SphereFit, fit_sphere
from .temporal import TemporalCalibration, find_line, temporal
from .tre import expected_fre, expected_tre
from .wire_segmentation import WireSegmentation, segment_wires

__all__ = [
    "pivot",
    "PivotResult",
    "fit_sphere",
    "SphereFit",
    "expected_tre",
    "expected_fre",
    "crosswire",
    "single_point",
    "ProbeCalibration",
    "hand_eye",
    "hand_eye_from_poses",
    "hand_eye_from_corners",
    "target_points",
    "HandEyeResult",
    "nwire",
    "nwire_validate",
    "NWireCalibration",
    "NWireValidation",
    "segment_wires",
    "WireSegmentation",
    "temporal",
    "TemporalCalibration",
    "find_line",
    "chessboard_extrinsics",
    "chessboard_corners",
    "ExtrinsicsResult",
]
