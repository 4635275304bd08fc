"""Registration against bone surface models: the surface model (exact closest points, ray
casting, nearest vertices), paired-point rigid registration, ICP, pre-registration for the
first frame and the real-time bone tracker. The work runs in Rust (echovox._core)."""

from .bone_tracker import STATUSES, BoneTracker, TrackState, TrackStates, anatomical_frame
from .uncertainty import PoseUncertainty, pose_uncertainty
from .icp import KERNELS, IcpResult, icp
from .prereg import LandmarkCandidate, StartCandidate, landmark_preregister, multistart_icp, region_points
from .rigid import RigidRegistration, rigid_register
from .surface import BandStats, ClosestPoints, NearestVertices, RayHits, SurfaceModel

__all__ = [
    "SurfaceModel",
    "BandStats",
    "ClosestPoints",
    "NearestVertices",
    "RayHits",
    "rigid_register",
    "RigidRegistration",
    "icp",
    "IcpResult",
    "KERNELS",
    "landmark_preregister",
    "LandmarkCandidate",
    "multistart_icp",
    "StartCandidate",
    "region_points",
    "BoneTracker",
    "TrackState",
    "TrackStates",
    "STATUSES",
    "anatomical_frame",
    "PoseUncertainty",
    "pose_uncertainty",
]
