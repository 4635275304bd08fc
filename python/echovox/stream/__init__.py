"""Device I/O: camera and video sources with timestamps, a crash-safe recorder of tracked
frames to PLUS sequences, OpenIGTLink (``IgtlServer``, ``IgtlClient``) and the live freehand
loop (``LivePipeline``)."""

from .camera_source import CameraSource
from .igtl import IgtlClient, IgtlMessage, IgtlServer
from .live import LivePipeline, LiveReport, igtl_frames, paced
from .recorder import Recorder

__all__ = [
    "CameraSource",
    "Recorder",
    "IgtlServer",
    "IgtlClient",
    "IgtlMessage",
    "LivePipeline",
    "LiveReport",
    "igtl_frames",
    "paced",
]
