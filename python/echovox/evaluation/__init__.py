"""Evaluation of registrations and reconstructions: depth maps of posed models and RGB-D point
clouds, the visible-surface error of a measured depth map (VBSE), target registration errors (push-pins found and
triangulated in stereo pairs), trajectory tables,
masses segmented in ultrasound frames, meshes of reconstructed volumes, and mesh-to-mesh distances and registration.
Ray casting and distance queries run in Rust (echovox._core)."""

from .depth import SurfaceRender, depth_to_points, DepthCloud, points_to_depth, render_depth, render_surface
from .extract_mesh import extract_mesh
from .segment_mass import METHODS, POLARITIES, MassSegmentation, compression_of, segment_mass
from .mass_mesh import MassMesh, mass_mesh
from .mesh_distance import MeshDistance, MeshRegistration, mesh_distance, register_meshes
from .surface_error import RecordingErrors, SurfaceError, recording_errors, surface_error
from .target_errors import TargetErrors, target_errors
from .plots import plot_depth_error, plot_distances
from .pins import PinTriangulation, detect_pins, triangulate_pins
from .trajectory_table import CORNER_NAMES, trajectory_table, write_trajectory_table

__all__ = [
    "render_surface",
    "SurfaceRender",
    "render_depth",
    "depth_to_points",
    "DepthCloud",
    "points_to_depth",
    "surface_error",
    "SurfaceError",
    "recording_errors",
    "RecordingErrors",
    "mesh_distance",
    "MeshDistance",
    "register_meshes",
    "MeshRegistration",
    "target_errors",
    "TargetErrors",
    "detect_pins",
    "triangulate_pins",
    "PinTriangulation",
    "extract_mesh",
    "segment_mass",
    "MassSegmentation",
    "POLARITIES",
    "METHODS",
    "compression_of",
    "mass_mesh",
    "MassMesh",
    "trajectory_table",
    "write_trajectory_table",
    "CORNER_NAMES",
    "plot_distances",
    "plot_depth_error",
]
