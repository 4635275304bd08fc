"""Device I/O: camera and video sources with timestamps, and a crash-safe recorder of tracked
frames to PLUS sequences."""

from .camera_source import CameraSource
from .recorder import Recorder

__all__ = ["CameraSource", "Recorder"]
