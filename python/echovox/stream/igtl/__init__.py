"""OpenIGTLink for 3D Slicer and PLUS: a server and a client that send and receive TRANSFORM,
IMAGE, STRING and STATUS messages (header versions 1 and 2, CRC checked), with bounded
per-device queues, several clients per server and loopback by default. The codec is
echovox's own (:mod:`.codec` says why); pyigtl and the C++ OpenIGTLink library are what the
tests talk to."""

from .client import IgtlClient
from .codec import IgtlFormatError, IgtlMessage
from .server import IgtlServer

__all__ = ["IgtlServer", "IgtlClient", "IgtlMessage", "IgtlFormatError"]
