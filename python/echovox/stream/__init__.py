"""Device I/O: camera and video sources with timestamps, a crash-safe recorder of tracked
frames to PLUS sequences, and OpenIGTLink (``IgtlServer``, ``IgtlClient``)."""

from .camera_source import CameraSource
from .igtl import IgtlClient, IgtlMessage, IgtlServer
from .recorder import Recorder

__all__ = ["CameraSource", "Recorder", "IgtlServer", "IgtlClient", "IgtlMessage"]
