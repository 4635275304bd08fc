"""Calibrations that tracked tools rest on. So far: pivot calibration of a pointer's tip
(:func:`pivot`), sphere fitting (:func:`fit_sphere`) and the registration errors to expect from
a fiducial localisation error (:func:`expected_tre`, :func:`expected_fre`)."""

from .pivot import PivotResult, pivot
from .sphere import SphereFit, fit_sphere
from .tre import expected_fre, expected_tre

__all__ = ["pivot", "PivotResult", "fit_sphere", "SphereFit", "expected_tre", "expected_fre"]
