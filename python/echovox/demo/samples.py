"""A small synthetic tracked sweep that echovox builds itself (for the demo and the docs):
a probe moving over a phantom of two wires and a sphere, at 30 frames/s, tracked by a 120 Hz
tracker whose ReferenceToTracker pose is static."""

from __future__ import annotations

import numpy as np

from .. import transforms
from ..io.tracked_sequence import TrackedSequence


def sample_sequence(frames: int = 60, width: int = 128, height: int = 96, seed: int = 0) -> TrackedSequence:
    """Frames of speckle with bright echoes where the image plane cuts the phantom, the
    ProbeToTracker and ReferenceToTracker transforms per frame, and an ImageToProbe
    calibration (0.2 mm/px) as a global field."""
    rng = np.random.default_rng(seed)
    t = 10.0 + np.arange(frames) / 30.0
    sweep = np.linspace(-15.0, 15.0, frames)  # mm along the elevational axis
    tilt = np.deg2rad(5.0) * np.sin(np.linspace(0, np.pi, frames))
    probe = transforms.from_euler(
        "xyz",
        np.column_stack([tilt, np.zeros(frames), np.zeros(frames)]),
        np.column_stack([np.zeros(frames), np.zeros(frames), sweep]) + [100.0, 50.0, -20.0],
    )
    reference = np.tile(transforms.from_euler("zyx", [0.3, 0.0, 0.0], [200.0, 0.0, 0.0]), (frames, 1, 1))
    scale = 0.2
    xs = (np.arange(width) - width / 2) * scale
    ys = np.arange(height) * scale
    gx, gy = np.meshgrid(xs, ys)
    images = np.empty((frames, height, width), np.uint8)
    for i in range(frames):
        z = sweep[i]
        img = rng.gamma(2.0, 12.0, size=(height, width))
        for wx, wy in ((-5.0, 6.0), (5.0, 12.0)):  # two wires along z
            img += 180.0 * np.exp(-((gx - wx) ** 2 + (gy - wy) ** 2) / 0.3)
        r2 = 36.0 - z * z  # sphere of radius 6 mm centred at depth 10 mm
        if r2 > 0:
            ring = np.abs(np.hypot(gx, gy - 10.0) - np.sqrt(r2))
            img += 120.0 * np.exp(-(ring**2) / 0.2)
        images[i] = np.clip(img, 0, 255).astype(np.uint8)
    valid = np.ones(frames, bool)
    valid[frames // 3] = False  # one frame where the probe marker was occluded
    return TrackedSequence(
        images=images,
        timestamps=t,
        transforms={"ProbeToTracker": probe, "ReferenceToTracker": reference},
        transform_valid={"ProbeToTracker": valid, "ReferenceToTracker": np.ones(frames, bool)},
        unfiltered_timestamps=t + rng.normal(0, 1e-3, frames),
        frame_numbers=np.arange(frames, dtype=np.int64) + 1000,
        orientation="MF",
        image_type="BRIGHTNESS",
        fields={"ElementSpacing": "1 1 1", "ImageToProbeTransform": transforms_text(scale)},
    )


def transforms_text(scale: float) -> str:
    m = np.diag([scale, scale, scale, 1.0])
    m[:3, 3] = [-12.8, 0.0, 0.0]
    return " ".join(repr(float(v)) for v in m.ravel())


def sample_bone(length: float = 300.0, sections: int = 150, around: int = 96):
    """A tibia-like bone surface that echovox builds itself (for the A-mode demo and tests):
    a shaft ``length`` mm long along +z whose cross-section is rounded-triangular (as a tibia's,
    so that rotation about the long axis is constrained), about 12 mm in radius at the
    distal end (z = 0), flaring to a wider plateau proximally, slightly bowed; closed by flat
    caps, wound with outward normals. Returns (vertices (N, 3), faces (M, 3))."""
    s = np.linspace(0.0, 1.0, sections)
    th = np.linspace(0.0, 2 * np.pi, around, endpoint=False)
    flare = 1.0 + 0.9 * np.clip((s - 0.7) / 0.3, 0, 1) ** 2 + 0.35 * np.clip((0.15 - s) / 0.15, 0, 1) ** 2
    radius = 12.0 * flare[:, None] * (1.0 + 0.16 * np.cos(3 * th) + 0.08 * np.cos(th))[None, :]
    bow = 6.0 * np.sin(np.pi * s)
    x = radius * np.cos(th)[None, :] + bow[:, None]
    y = radius * np.sin(th)[None, :]
    z = np.repeat(length * s[:, None], around, axis=1)
    v = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    faces = []
    for i in range(sections - 1):
        for j in range(around):
            a, b = i * around + j, i * around + (j + 1) % around
            c, d = a + around, b + around
            faces += [(a, b, d), (a, d, c)]
    bottom, top = len(v), len(v) + 1
    v = np.vstack([v, [bow[0], 0.0, 0.0], [bow[-1], 0.0, length]])
    last = (sections - 1) * around
    for j in range(around):
        faces.append((bottom, (j + 1) % around, j))
        faces.append((top, last + j, last + (j + 1) % around))
    return v, np.array(faces, dtype=np.int64)
