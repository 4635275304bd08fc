"""A realistic RF simulator for A-mode bone tracking: a brace on a bone model, each beam cast to
the bone surface, and the RF line the transducer would record (for tests, the demo and for
trying settings without a rig)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import transforms as tf
from .._checks import as_float_array, as_positive
from ..registration.surface import SurfaceModel
from .brace import Brace, Transducer
from .detector import _pulse_sigma
from .._repr import summarised
from .._checks import ArrayLike

__all__ = ["simulate_rf", "SimulatedFrame", "brace_on_bone", "IMPEDANCE"]

#: acoustic impedances, MRayl
IMPEDANCE = {"skin": 1.99, "fat": 1.38, "muscle": 1.70, "bone": 7.80}
#: soft-tissue attenuation, dB per cm per MHz
ATTENUATION = 0.5


def _reflection(a: str, b: str) -> float:
    za, zb = IMPEDANCE[a], IMPEDANCE[b]
    return (zb - za) / (zb + za)


@summarised
@dataclass(frozen=True)
class SimulatedFrame:
    """One simulated frame and its ground truth, one row per transducer.

    ``frame`` (n, n_samples) int16 RF; ``hit``: the beam meets the bone within the record;
    ``depth``: true distance (mm) from the face to the bone surface along the beam (NaN for a
    miss); ``points``: the hit points in the brace frame; ``incidence``: angle (degrees) between
    the beam and the surface normal; ``amplitude``: the bone echo's peak amplitude before
    noise (in the frame's int16 units); ``noise``: the noise RMS (int16 units)."""

    frame: np.ndarray
    hit: np.ndarray
    depth: np.ndarray
    points: np.ndarray
    incidence: np.ndarray
    amplitude: np.ndarray
    noise: float


def simulate_rf(
    brace: Brace,
    model: SurfaceModel,
    bone_to_brace: ArrayLike,
    *,
    sampling_rate: float = 50e6,
    n_samples: int = 1500,
    speed_of_sound: float = 1590.0,
    snr: float = 20.0,
    bandwidth: float = 0.6,
    skin: float = 1.5,
    fat_fraction: float = 0.3,
    scatterers_per_mm: float = 20.0,
    speckle: float = 0.004,
    specular_width: float = 10.0,
    diffuse: float = 0.15,
    ring_down: float = 2.0,
    drift: float = 0.3,
    full_scale: float = 2.5,
    seed: int | None = None,
) -> SimulatedFrame:
    """Simulates the RF frame of ``brace`` on the bone ``model`` at ``bone_to_brace`` (4x4: the
    model frame to the brace frame).

    Each transducer's beam (from its face, along its axis) is cast to the bone. The line holds:
    the transmit ring-down (amplitude ``ring_down`` relative to the incident pulse, decaying over
    0.3 us); echoes of the skin/fat interface at ``skin`` mm and of the fat/muscle interface
    ``fat_fraction`` of the way to the bone, with their reflection coefficients
    (:data:`IMPEDANCE`); speckle from ``scatterers_per_mm`` sub-resolution scatterers per mm of
    soft tissue (amplitudes of standard deviation ``speckle``); and the bone echo (reflection
    0.64), weakened by the incidence angle theta as ``(1 - diffuse) exp(-(theta /
    specular_width)^2) + diffuse cos theta`` (specular reflection off the beam's axis, plus
    the rough surface's diffuse part), and nothing behind it (the bone's shadow). Every echo is a
    Gaussian-modulated pulse (the transducer's ``brace.frequency``, fractional ``bandwidth``,
    centred on its arrival ``2 z / v``) attenuated by 0.5 dB/cm/MHz both ways, with the
    centre-frequency downshift that attenuation gives a Gaussian spectrum. Added: baseline drift
    (a 0.2 MHz wave of amplitude ``drift`` and an offset), white noise whose RMS is the
    perpendicular bone echo at the frame's median bone depth divided by ``10^(snr / 20)``, and
    int16 quantisation with ``full_scale`` mapped to 32767."""
    fs, v = as_positive(sampling_rate, "sampling_rate"), as_positive(speed_of_sound, "speed_of_sound")
    m = as_float_array(bone_to_brace, "bone_to_brace", ndim=2)
    if m.shape != (4, 4) or not tf.is_rigid(m):
        raise ValueError("bone_to_brace must be a rigid 4x4 transform")
    rng = np.random.default_rng(seed)
    n = len(brace)
    step = v * 1e3 / (2 * fs)
    record = n_samples * step
    to_bone = tf.invert(m)
    o, u = brace.origins, brace.directions
    hits = model.raycast(
        o @ to_bone[:3, :3].T + to_bone[:3, 3], u @ to_bone[:3, :3].T, max_distance=record, cull_back_faces=True
    )
    hit = hits.found.copy()
    depth = np.where(hit, hits.distance, np.nan)
    normal_brace = hits.normal @ m[:3, :3].T
    cos_inc = np.clip(-np.einsum("ij,ij->i", normal_brace, u), -1, 1)
    incidence = np.where(hit, np.degrees(np.arccos(cos_inc)), np.nan)
    points = o + depth[:, None] * u
    f0 = brace.frequency / 1e6
    sigma_t = _pulse_sigma(brace.frequency, bandwidth)
    sigma_f = 1.0 / (2 * np.pi * sigma_t) / 1e6  # MHz
    beta = ATTENUATION / 10 / 8.686  # Np per mm per MHz
    t = np.arange(n_samples) / fs

    def pulse_at(z, amp, line):
        """Adds a Gaussian pulse from depth z (mm) of reflection amplitude amp to line."""
        two_bz = 2 * beta * z
        a = amp * np.exp(-two_bz * f0 + 0.5 * (two_bz * sigma_f) ** 2)
        fc = (f0 - two_bz * sigma_f**2) * 1e6
        tc = 2 * z / (v * 1e3)
        k0, k1 = max(int((tc - 5 * sigma_t) * fs), 0), min(int((tc + 5 * sigma_t) * fs) + 2, n_samples)
        if k0 >= k1:
            return 0.0
        tt = t[k0:k1] - tc
        line[k0:k1] += a * np.exp(-0.5 * (tt / sigma_t) ** 2) * np.cos(2 * np.pi * fc * tt)
        return a

    r_bone = _reflection("muscle", "bone")
    through = (1 - _reflection("skin", "fat") ** 2) * (1 - _reflection("fat", "muscle") ** 2)
    # the noise level: a perpendicular bone echo at the frame's median bone depth
    ref_depth = float(np.nanmedian(depth)) if hit.any() else record / 2
    ref_amp = r_bone * through * np.exp(-2 * beta * ref_depth * f0 + 0.5 * (2 * beta * ref_depth * sigma_f) ** 2)
    noise = ref_amp / 10 ** (snr / 20)
    lines = np.zeros((n, n_samples))
    amplitude = np.zeros(n)
    kernel_t = np.arange(-int(5 * sigma_t * fs), int(5 * sigma_t * fs) + 1) / fs
    kernel = np.exp(-0.5 * (kernel_t / sigma_t) ** 2) * np.cos(2 * np.pi * f0 * 1e6 * kernel_t)
    tau = 0.3e-6
    for i in range(n):
        line = lines[i]
        line += ring_down * np.exp(-t / tau) * np.sin(2 * np.pi * f0 * 1e6 * t)
        end = depth[i] if hit[i] else record
        fat_muscle = skin + fat_fraction * max(end - skin, 0.0)
        if end > skin + 0.5:
            pulse_at(skin, _reflection("skin", "fat"), line)
        if end > fat_muscle + 0.5:
            pulse_at(fat_muscle, _reflection("fat", "muscle") * (1 - _reflection("skin", "fat") ** 2), line)
        # speckle: scatterers in the soft tissue in front of the bone, attenuated with depth
        count = rng.poisson(scatterers_per_mm * end)
        z = rng.uniform(0, end, count)
        amps = rng.normal(scale=speckle, size=count) * np.exp(-2 * beta * z * f0)
        idx = np.minimum((2 * z / (v * 1e3) * fs).astype(int), n_samples - 1)
        impulses = np.bincount(idx, weights=amps, minlength=n_samples)
        line += np.convolve(impulses, kernel, mode="same")
        if hit[i]:
            th = np.radians(incidence[i])
            angular = (1 - diffuse) * np.exp(-((incidence[i] / specular_width) ** 2)) + diffuse * max(np.cos(th), 0.0)
            amplitude[i] = pulse_at(depth[i], r_bone * through * angular, line)
        phase = rng.uniform(0, 2 * np.pi)
        line += drift * np.sin(2 * np.pi * 0.2e6 * t + phase) + drift * rng.uniform(-0.5, 0.5)
    lines += rng.normal(scale=noise, size=lines.shape)
    scale = 32767 / full_scale
    frame = np.clip(np.round(lines * scale), -32768, 32767).astype(np.int16)
    return SimulatedFrame(frame, hit, depth, points, incidence, amplitude * scale, noise * scale)


def brace_on_bone(
    model: SurfaceModel,
    n: int = 26,
    *,
    levels: int = 4,
    span: tuple[float, float] = (0.15, 0.45),
    arc: float = 270.0,
    soft_tissue: tuple[float, float] = (6.0, 20.0),
    tilt: float = 0.0,
    window: float = 6.0,
    frequency: float = 7.5e6,
    seed: int = 0,
) -> tuple[Brace, np.ndarray]:
    """A brace of ``n`` transducers around the bone ``model``, as a rig would place them: on
    ``levels`` rings across the fraction ``span`` of the bone's long axis (from its distal end),
    spread over an ``arc`` (degrees) that leaves the posterior side free, each on the skin
    ``soft_tissue`` mm (uniform) above the bone and aimed along the surface normal, then tilted
    by up to ``tilt`` degrees (holder play). Each transducer's window is its nominal depth
    +- ``window`` mm. Returns the brace and ``bone_to_brace`` at rest (the brace frame is
    centred on the transducers, its z along the bone's long axis)."""
    rng = np.random.default_rng(seed)
    pts = model.distinct_vertices
    centre = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centre, full_matrices=False)
    axis, side, front = vt[0], vt[1], vt[2]
    along = (pts - centre) @ axis
    if np.mean(along**3) < 0:  # the heavier end (the knee, for a tibia) on +axis: distal is -axis
        axis, side = -axis, -side
        along = -along
    lo, hi = along.min(), along.max()
    per = np.full(levels, n // levels)
    per[: n % levels] += 1
    transducers = []
    tid = 1
    for k, count in enumerate(per):
        s = lo + (span[0] + (span[1] - span[0]) * (k + 0.5) / levels) * (hi - lo)
        angles = np.radians(-arc / 2 + arc * (np.arange(count) + 0.5) / count + (k % 2) * arc / count / 2)
        for a in angles:
            radial = np.cos(a) * front + np.sin(a) * side
            c = centre + s * axis
            h = model.raycast(c + 200 * radial, -radial, max_distance=400, cull_back_faces=True)
            if not h.found:
                continue
            nrm = h.normal / np.linalg.norm(h.normal)
            face = h.points + nrm * rng.uniform(*soft_tissue)
            z = -nrm
            x = np.cross(axis, z)
            x /= np.linalg.norm(x)
            y = np.cross(z, x)
            local = np.eye(4)
            local[:3, :3] = np.column_stack([x, y, z])
            local[:3, 3] = face
            d = float(np.linalg.norm(face - h.points))
            pitch, roll = rng.uniform(-tilt, tilt, 2) if tilt > 0 else (0.0, 0.0)
            transducers.append((tid, k + 1, local, pitch, roll, (max(d - window, 0.0), d + window)))
            tid += 1
    faces = np.array([t[2][:3, 3] for t in transducers])
    brace_to_bone = np.eye(4)
    brace_to_bone[:3, :3] = np.column_stack([side, np.cross(axis, side), axis])
    brace_to_bone[:3, 3] = faces.mean(axis=0)
    bone_to_brace = tf.invert(brace_to_bone)
    brace = Brace(
        [Transducer(i, bone_to_brace @ local, g, p, r, 0.0, w) for i, g, local, p, r, w in transducers],
        "simulated",
        frequency,
    )
    return brace, bone_to_brace
