"""File I/O: tracked sequences (PLUS / IGSIO .mha, .mhd, .nrrd; 3D Slicer .seq.nrrd),
volumes (NRRD, MetaImage) and triangle meshes (STL, PLY, OBJ)."""

from .errors import FormatError
from .sequence import is_volume_file, read_sequence, write_sequence
from .tracked_sequence import TrackedSequence
from .volume import Volume, read_volume, write_volume

__all__ = [
    "FormatError",
    "TrackedSequence",
    "read_sequence",
    "write_sequence",
    "is_volume_file",
    "Volume",
    "read_volume",
    "write_volume",
]

from .plus_config import PlusConfig, read_plus_config  # noqa: E402
from .plus_phantom import NWirePhantom  # noqa: E402
from .png import read_png, write_png  # noqa: E402
from .mesh import Mesh, read_mesh, write_mesh  # noqa: E402
from .depth_image import read_depth_png, write_depth_png  # noqa: E402

__all__ += [
    "PlusConfig",
    "read_plus_config",
    "NWirePhantom",
    "read_png",
    "write_png",
    "Mesh",
    "read_mesh",
    "write_mesh",
    "read_depth_png",
    "write_depth_png",
]
from .qualisys import MarkerTrajectories, PoseTrajectory, read_qualisys, read_trc  # noqa: E402

__all__ += ["read_qualisys", "read_trc", "PoseTrajectory", "MarkerTrajectories"]
from .table import read_poses, read_table  # noqa: E402

__all__ += ["read_table", "read_poses"]
