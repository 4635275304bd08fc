"""Optical tracking with ArUco markers: dictionaries, cameras, marker rigs (the dodecahedron of
the freehand studies, planar rigs and grids, scikit-surgery tag files), marker detection,
ChArUco camera calibration and rig layout calibration from images. Over opencv-python-headless."""

from .calibrate import Calibration, CharucoBoard, calibrate_camera
from .camera import Camera
from .detect import REFINEMENTS, detect_markers, detector_parameters
from .dictionary import DICTIONARY_NAMES, custom_dictionary, dictionary, load_dictionary, save_dictionary
from .metrics import TrajectoryError, compare_trajectories, consecutive_motion, image_corners, success_rate, time_offset
from .render import render_chessboard, render_rig
from .rig import MarkerRig, dodecahedron_faces
from .rig_adjust import RigAdjustment, adjust_rig
from .smooth import PoseSmoother, smooth_translations
from .stereo import StereoCamera, triangulate
from .tracker import AUGMENTS, TRACK_STATUSES, ArucoTracker, PoseEstimate, augment_points, probe_to_camera

__all__ = [
    "Camera",
    "MarkerRig",
    "dodecahedron_faces",
    "adjust_rig",
    "RigAdjustment",
    "detect_markers",
    "detector_parameters",
    "REFINEMENTS",
    "dictionary",
    "DICTIONARY_NAMES",
    "custom_dictionary",
    "load_dictionary",
    "save_dictionary",
    "CharucoBoard",
    "calibrate_camera",
    "Calibration",
    "ArucoTracker",
    "PoseEstimate",
    "TRACK_STATUSES",
    "AUGMENTS",
    "augment_points",
    "render_rig",
    "render_chessboard",
    "smooth_translations",
    "PoseSmoother",
    "StereoCamera",
    "triangulate",
    "probe_to_camera",
    "success_rate",
    "consecutive_motion",
    "time_offset",
    "compare_trajectories",
    "TrajectoryError",
    "image_corners",
]
