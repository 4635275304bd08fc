"""A-mode ultrasound: echo detection in RF lines, brace geometry, RF simulation, recordings
and live bone tracking."""

from .bones import BonesPipeline, BonesResult
from .brace import Brace, Transducer
from .detector import METHODS, EchoDetector, Echoes, barker_pulse, gaussian_pulse
from .lab_files import read_lab_detections, read_window_table
from .pipeline import Pipeline, PipelineResult
from .self_calibration import SelfCalibration, self_calibrate
from .recording import Recording, iter_recording, read_recording, write_csv, write_tdms, write_tiff_folder
from .track_recording import read_brace, track_recording
from .simulate import SimulatedFrame, brace_on_bone, simulate_rf
from .windows import BoneWindows, find_windows

__all__ = [
    "Brace",
    "Transducer",
    "EchoDetector",
    "Echoes",
    "METHODS",
    "gaussian_pulse",
    "barker_pulse",
    "simulate_rf",
    "SimulatedFrame",
    "brace_on_bone",
    "Pipeline",
    "PipelineResult",
    "Recording",
    "read_recording",
    "iter_recording",
    "write_tiff_folder",
    "write_tdms",
    "write_csv",
    "track_recording",
    "read_brace",
    "read_window_table",
    "read_lab_detections",
    "BonesPipeline",
    "BonesResult",
    "SelfCalibration",
    "self_calibrate",
    "find_windows",
    "BoneWindows",
]
