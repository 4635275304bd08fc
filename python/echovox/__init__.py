"""echovox: a Rust-accelerated point-cloud and volume engine for tracked ultrasound.

Conventions: millimetres, seconds, radians; poses are 4x4 float64 matrices named
``FromToTo`` (``p_to = T @ p_from``); quaternions are scalar-last (x, y, z, w).
``ECHOVOX_SIMD=scalar|avx2|avx512`` caps the SIMD level of the hot paths (see :func:`simd_level`).
"""

from ._startup import quiet_interrupts_while_importing

quiet_interrupts_while_importing()  # before anything heavy: see echovox._startup
from . import interrupt  # noqa: E402  (first: long engine calls can be interrupted from here on)

# the capabilities' packages, as attributes of the package (ev.amode, ev.io, ...)
from . import amode, batch, calibration, data, evaluation, io, registration, stream  # noqa: F401
from . import tracking, transforms, view, volume  # noqa: F401
from ._core import __version__
from .simd import best_simd_level, simd_level
from .filter import SavgolStream, savgol
from .registration import (
    BoneTracker,
    ClosestPoints,
    IcpResult,
    LandmarkCandidate,
    NearestVertices,
    RayHits,
    RigidRegistration,
    StartCandidate,
    SurfaceModel,
    TrackState,
    TrackStates,
    anatomical_frame,
    icp,
    landmark_preregister,
    multistart_icp,
    region_points,
    rigid_register,
)
from .repository import TransformRepository
from .resample import Trajectory, nearest_indices, resample_poses, resample_sequence_transform
from .volume import Fan, HoleFilling, VolumeReconstructor, grid_from_frames, reconstruct

interrupt.hook_engine()

__all__ = [
    "__version__",
    "simd_level",
    "best_simd_level",
    "amode",
    "calibration",
    "io",
    "registration",
    "stream",
    "tracking",
    "volume",
    "transforms",
    "resample_poses",
    "Trajectory",
    "nearest_indices",
    "resample_sequence_transform",
    "savgol",
    "SavgolStream",
    "TransformRepository",
    "VolumeReconstructor",
    "Fan",
    "HoleFilling",
    "grid_from_frames",
    "reconstruct",
    "rigid_register",
    "RigidRegistration",
    "icp",
    "IcpResult",
    "SurfaceModel",
    "ClosestPoints",
    "RayHits",
    "NearestVertices",
    "BoneTracker",
    "TrackState",
    "TrackStates",
    "anatomical_frame",
    "landmark_preregister",
    "LandmarkCandidate",
    "multistart_icp",
    "StartCandidate",
    "region_points",
]
