"""Calibrations that tracked tools rest on. So far: pivot calibration of a pointer's tip
(:func:`pivot`), sphere fitting (:func:`fit_sphere`), the registration errors to expect from
a fiducial localisation error (:func:`expected_tre`, :func:`expected_fre`) and probe calibration
on a cross-wire or other single-point phantom (:func:`crosswire`), hand-eye calibration
(:func:`hand_eye`, :func:`hand_eye_from_poses`; Park-Martin with a joint refinement)."""

from .hand_eye import HandEyeResult, hand_eye, hand_eye_from_poses
from .pivot import PivotResult, pivot
from .probe import ProbeCalibration, crosswire
from .sphere import SphereFit, fit_sphere
from .tre import expected_fre, expected_tre

__all__ = ["pivot", "PivotResult", "fit_sphere", "SphereFit", "expected_tre", "expected_fre", "crosswire", "ProbeCalibration", "hand_eye", "hand_eye_from_poses",
           "HandEyeResult"]
