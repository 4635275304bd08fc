"""A mass phantom for the evaluation package: an ellipsoidal inclusion in speckled tissue,
brighter or darker than its surroundings, with a soft boundary and a bright bottom surface
beneath it, swept by a tracked probe (the geometry of the freehand demo), and the whole
evaluation of seed 001: every frame segmented, the masks compounded (MAXIMUM) into a label
volume, its mesh extracted and aligned to the true surface, the RMSE reported."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import io, transforms
from .sweep import HEIGHT, WIDTH, hand_sweep, image_to_probe
from .._repr import summarised

#: the inclusion: centre (mm, Reference), semi-axes (mm), rotation (axis * angle)
CENTRE = np.array([1.0, 0.0, 24.0])
AXES = np.array([7.0, 5.5, 4.5])
TILT = np.array([0.25, -0.15, 0.4])
#: the bottom surface's depth (mm)
FLOOR = 42.0


@summarised
@dataclass
class MassSweep:
    """The tracked sequence (ProbeToTracker with the tracking noise asked for,
    ReferenceToTracker), the true ImageToReference of each frame and of the recorded poses, and
    the ellipsoid (centre, semi-axes, rotation matrix) in Reference mm, the search rectangle
    ``roi`` (x, y, width, height px) and ``polarity`` that fit the phantom, and its ``name``."""

    sequence: io.TrackedSequence
    true_image_to_reference: np.ndarray
    recorded_image_to_reference: np.ndarray
    centre: np.ndarray
    axes: np.ndarray
    rotation: np.ndarray
    roi: tuple = (20, 40, 160, 140)
    polarity: str = "bright"
    name: str = "echovox"


def inclusion(points: np.ndarray) -> np.ndarray:
    """The ellipsoid's implicit value at Reference points (..., 3): < 1 inside, 1 on it."""
    r = transforms.from_rotvec(TILT)[:3, :3]
    q = (points - CENTRE) @ r / AXES
    return np.sqrt((q * q).sum(axis=-1))


def tracked_sequence(
    images: np.ndarray,
    probe_to_ref: np.ndarray,
    ref_to_tracker: np.ndarray,
    rng: np.random.Generator,
    tracking_noise_mm: float,
    tracking_noise_deg: float,
    phantom: str,
) -> tuple[io.TrackedSequence, np.ndarray]:
    """The sweep's frames as a PLUS sequence (30 frames/s) with ProbeToTracker (normal tracking
    noise per frame added) and ReferenceToTracker, and the recorded ImageToReference poses."""
    frames = len(images)
    noise = transforms.from_rotvec(
        rng.normal(0, np.radians(tracking_noise_deg), (frames, 3)), rng.normal(0, tracking_noise_mm, (frames, 3))
    )
    probe_to_tracker = ref_to_tracker @ probe_to_ref @ noise
    seq = io.TrackedSequence(
        images=images,
        timestamps=10.0 + np.arange(frames) / 30.0,
        transforms={"ProbeToTracker": probe_to_tracker, "ReferenceToTracker": np.tile(ref_to_tracker, (frames, 1, 1))},
        frame_numbers=np.arange(frames, dtype=np.int64),
        orientation="MF",
        image_type="BRIGHTNESS",
        fields={"Phantom": phantom},
    )
    recorded = np.linalg.inv(np.tile(ref_to_tracker, (frames, 1, 1))) @ probe_to_tracker @ image_to_probe()
    return seq, recorded


def simulate_mass_sweep(
    frames: int = 140,
    polarity: str = "bright",
    tracking_noise_mm: float = 0.0,
    tracking_noise_deg: float = 0.0,
    seed: int = 3,
) -> MassSweep:
    """A sweep along y over the inclusion (0.2 mm per pixel, 40 x 60 mm images), with gentle hand
    tremor; the inclusion echoes 2.2x (bright) or 0.4x (dark) the tissue around it, its
    boundary soft over about 0.4 mm; fully developed speckle; a bright floor with shadow under
    it. Tracking noise (normal, per frame) is added to the recorded poses."""
    if polarity not in ("bright", "dark"):
        raise ValueError(f"polarity must be 'bright' or 'dark', got {polarity!r}")
    rng = np.random.default_rng(seed)
    probe_to_ref = hand_sweep(rng, frames, 9.0, wobble=(0.4, 0.1, 0.2), tilt_deg=(1.0, 1.0, 0.5))
    ref_to_tracker = transforms.from_euler("zyx", [0.3, 0.1, -0.05], [200.0, 50.0, -700.0])
    true_i2r = probe_to_ref @ image_to_probe()
    u, v = np.meshgrid(np.arange(WIDTH, dtype=float), np.arange(HEIGHT, dtype=float))
    pix = np.stack([u.ravel(), v.ravel(), np.zeros(u.size), np.ones(u.size)])
    gain = 2.2 if polarity == "bright" else 0.4
    images = np.empty((frames, HEIGHT, WIDTH), np.uint8)
    for i in range(frames):
        p = (true_i2r[i] @ pix)[:3].T
        s = inclusion(p)
        # a soft boundary: the echo level changes over about 0.4 mm across the surface
        inside = 1.0 / (1.0 + np.exp((s - 1.0) * AXES.min() / 0.12))
        level = 60.0 * (1.0 + (gain - 1.0) * inside) * (1.0 - 0.2 * p[:, 2] / 60.0)
        d = p[:, 2] - FLOOR
        echo = 200.0 * np.exp(-0.5 * (d / 0.5) ** 2)
        shadow = np.where(d > 0.7, 0.15, 1.0)
        speckle = rng.gamma(2.0, 0.5, size=len(p))
        images[i] = np.clip((level * shadow + echo) * speckle, 0, 255).reshape(HEIGHT, WIDTH).astype(np.uint8)
    seq, recorded = tracked_sequence(
        images,
        probe_to_ref,
        ref_to_tracker,
        rng,
        tracking_noise_mm,
        tracking_noise_deg,
        f"echovox {polarity} ellipsoidal mass",
    )
    return MassSweep(
        seq,
        true_i2r,
        recorded,
        CENTRE.copy(),
        AXES.copy(),
        transforms.from_rotvec(TILT)[:3, :3],
        polarity=polarity,
        name=f"echovox {polarity}",
    )


def ellipsoid_mesh(centre, axes, rotation, rings: int = 90, around: int = 180) -> tuple[np.ndarray, np.ndarray]:
    """A fine closed mesh of the ellipsoid (vertices mm, faces), outward wound."""
    theta = np.linspace(0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, around, endpoint=False)
    t, f = np.meshgrid(theta, phi, indexing="ij")
    unit = np.stack([np.sin(t) * np.cos(f), np.sin(t) * np.sin(f), np.cos(t)], axis=-1).reshape(-1, 3)
    unit = np.vstack([[0, 0, 1.0], unit, [0, 0, -1.0]])
    faces = []
    ring = lambda i: 1 + i * around + (np.arange(around) % around)  # noqa: E731
    top, bottom = 0, len(unit) - 1
    for j in range(around):
        faces.append([top, ring(0)[j], ring(0)[(j + 1) % around]])
        faces.append([bottom, ring(rings - 2)[(j + 1) % around], ring(rings - 2)[j]])
    for i in range(rings - 2):
        a, b = ring(i), ring(i + 1)
        for j in range(around):
            k = (j + 1) % around
            faces += [[a[j], b[j], b[k]], [a[j], b[k], a[k]]]
    vertices = (unit * axes) @ rotation.T + centre
    return vertices, np.array(faces, dtype=np.int64)


def evaluate_mass_sweep(
    sweep: MassSweep,
    poses: str = "recorded",
    spacing: float = 0.5,
    polarity: str | None = None,
    roi: tuple | None = None,
    smooth: int = 10,
    compounding: str = "mean",
    **segmentation,
) -> dict:
    """Seed 001's evaluation of a mass sweep: :func:`echovox.evaluation.mass_mesh` through the
    ``poses`` ("recorded": the tracked ones, "true": the simulation's) with ``compounding``
    (MEAN by default; seed 001's MAXIMUM grows the surface by up to a voxel), the sweep's
    ``roi`` and ``polarity`` unless given and the other ``segmentation`` options, then the
    surface aligned by ICP to the true ellipsoid and compared with it (RMSE before and after)."""
    from ..evaluation import mass_mesh, mesh_distance, register_meshes

    i2r = sweep.recorded_image_to_reference if poses == "recorded" else sweep.true_image_to_reference
    found = mass_mesh(
        sweep.sequence.images,
        i2r,
        roi=sweep.roi if roi is None else roi,
        polarity=sweep.polarity if polarity is None else polarity,
        spacing=spacing,
        compounding=compounding,
        smooth=smooth,
        **segmentation,
    )
    mesh = found.mesh
    truth = ellipsoid_mesh(sweep.centre, sweep.axes, sweep.rotation)
    before = mesh_distance(mesh, truth)
    aligned = register_meshes(mesh, truth, max_distance=5.0)
    return dict(
        frames_with_mass=found.frames_with_mass,
        rmse_mm=before.rmse,
        rmse_after_icp_mm=aligned.distance.rmse,
        hausdorff_mm=before.hausdorff,
        triangles=len(mesh.faces),
        volume_mm3=float(
            np.abs(
                np.einsum(
                    "ij,ij->i",
                    mesh.vertices[mesh.faces[:, 0]],
                    np.cross(mesh.vertices[mesh.faces[:, 1]], mesh.vertices[mesh.faces[:, 2]]),
                ).sum()
                / 6
            )
        ),
        true_volume_mm3=float(4 / 3 * np.pi * np.prod(sweep.axes)),
    )
