"""A third A-mode RF simulator, built differently from both echovox.amode.simulate_rf and
benches/rf_tissue.py (none of their code): each line is a stack of layers (gel, skin, fat,
muscle, then bone or more muscle) with their own sound speeds and impedances; echoes are the
interfaces' reflection coefficients times what is transmitted to them, with frequency-dependent
attenuation (linear in frequency, per layer: the pulse's Gaussian spectrum is shifted down and
damped in closed form, so deeper echoes are lower in frequency and longer); the transducer face
rings down and the gel-skin gap reverberates between skin and face; the bone's echo returns a
second time after bouncing off the face (a ghost at twice the bone's time); speckle from
scatterers in the soft tissue; electronic noise shaped by the transducer's own band plus a
little white noise; 14-bit samples. A lost contact is an air gap at the face: the ring-down and
its reverberation only.

The frame's geometry moves: the muscle is compressed and relaxed at 1 Hz (the bone's depth
changes by up to ``motion`` mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FS = 50e6
#: sound speed the depths are quoted at (the detector's), m/s
SPEED = 1540.0
SAMPLES = 1500
#: layers: sound speed (m/s), impedance (MRayl), attenuation (dB / cm / MHz), scatter strength
LAYERS = {
    "gel": (1500.0, 1.50, 0.05, 0.0),
    "skin": (1600.0, 1.70, 1.50, 0.010),
    "fat": (1450.0, 1.38, 0.60, 0.006),
    "muscle": (1580.0, 1.70, 1.00, 0.012),
    "bone": (3500.0, 7.80, 10.0, 0.0),
    "air": (343.0, 0.0004, 0.0, 0.0),
}


@dataclass
class Line:
    """One transducer's anatomy: layer thicknesses (mm) from the face, and whether bone ends it."""

    gel: float
    skin: float
    fat: float
    muscle: float
    bone: bool = True


def _echo(x: np.ndarray, t0: float, amp: float, fc: float, sigma_f: float, beta: float) -> None:
    """Adds to ``x`` a Gaussian-spectrum echo arriving at t0 (s) after a round trip with
    attenuation exp(-beta f) (beta in s: Np per Hz): the spectrum's centre moves down to
    fc - beta sigma_f^2 and its amplitude by exp(-beta fc + (beta sigma_f)^2 / 2); a Gaussian's
    bandwidth, and so its length, stays. Only the samples within 5 standard deviations are
    touched."""
    f1 = fc - beta * sigma_f**2
    a = amp * np.exp(-beta * fc + 0.5 * (beta * sigma_f) ** 2)
    if f1 <= 0.2 * fc or a == 0:
        return
    sigma_t = 1.0 / (2 * np.pi * sigma_f)
    lo, hi = max(int((t0 - 5 * sigma_t) * FS), 0), min(int((t0 + 5 * sigma_t) * FS) + 2, len(x))
    if lo >= hi:
        return
    u = np.arange(lo, hi) / FS - t0
    x[lo:hi] += a * np.exp(-0.5 * (u / sigma_t) ** 2) * np.cos(2 * np.pi * f1 * u)


def _echoes(x: np.ndarray, t0: np.ndarray, amp: np.ndarray, fc: float, sigma_f: float, beta: np.ndarray) -> None:
    """:func:`_echo` for many echoes at once (the speckle of a layer)."""
    f1 = fc - beta * sigma_f**2
    a = amp * np.exp(-beta * fc + 0.5 * (beta * sigma_f) ** 2)
    keep = f1 > 0.2 * fc
    t0, a, f1 = t0[keep], a[keep], f1[keep]
    sigma_t = 1.0 / (2 * np.pi * sigma_f)
    width = int(10 * sigma_t * FS) + 2
    idx = (t0[:, None] - 5 * sigma_t) * FS
    idx = idx.astype(np.int64) + np.arange(width)[None, :]
    u = idx / FS - t0[:, None]
    v = a[:, None] * np.exp(-0.5 * (u / sigma_t) ** 2) * np.cos(2 * np.pi * f1[:, None] * u)
    inside = (idx >= 0) & (idx < len(x))
    np.add.at(x, idx[inside], v[inside])


def _band_noise(rng: np.random.Generator, n: int, fc: float, sigma_f: float) -> np.ndarray:
    """White noise filtered by the transducer's Gaussian band (unit RMS)."""
    spec = np.fft.rfft(rng.normal(size=n))
    f = np.fft.rfftfreq(n, 1 / FS)
    x = np.fft.irfft(spec * np.exp(-0.5 * ((f - fc) / sigma_f) ** 2), n)
    return x / x.std()


def line_rf(
    line: Line,
    rng: np.random.Generator,
    *,
    contact: bool = True,
    fc: float = 7.5e6,
    bandwidth: float = 0.6,
    bone_level: float = 6000.0,
    noise: float = 8.0,
) -> tuple[np.ndarray, float]:
    """(SAMPLES,) int16 RF of one line and the bone interface's depth at SPEED (mm; NaN without bone
    or contact)."""
    t = np.arange(SAMPLES) / FS
    sigma_f = bandwidth * fc / (2 * np.sqrt(2 * np.log(2)))  # -6 dB fractional bandwidth
    x = np.zeros(SAMPLES)
    # the face's ring-down: a strong decaying oscillation over the first ~1 mm, stronger without a load
    ring = (3.0 if contact else 5.0) * bone_level
    x += ring * np.exp(-t / 0.35e-6) * np.cos(2 * np.pi * fc * t + rng.uniform(0, 2 * np.pi))
    if not contact:  # air at the face: the ring-down reverberating in the face's matching layer, nothing else
        for k in range(1, 6):
            _echo(x, k * 0.9e-6, 0.35**k * ring * 0.3, fc, sigma_f, 0.0)
        x += noise * _band_noise(rng, SAMPLES, fc, sigma_f) + 0.3 * noise * rng.normal(size=SAMPLES)
        return np.clip(np.round(x), -8192, 8191).astype(np.int16), np.nan
    names = ["gel", "skin", "fat", "muscle"] + (["bone"] if line.bone else ["muscle"])
    thick = [line.gel, line.skin, line.fat, line.muscle, 1e9]
    z_face = 30.0  # a piezo face, much harder than tissue
    r_face = (z_face - LAYERS["gel"][1]) / (z_face + LAYERS["gel"][1])
    time, beta, transmitted = 0.0, 0.0, 1.0
    bone_t = np.nan
    t_end = SAMPLES / FS
    for k in range(len(names)):
        c, z, alpha, scatter = LAYERS[names[k]]
        np_per_hz_per_m = alpha / 8.686 / 1e-2 / 1e6  # dB/cm/MHz -> Np per metre per Hz
        h = thick[k] * 1e-3
        # speckle within the layer: scatterers, each attenuated to its depth
        if scatter > 0:
            span = min(h, (t_end - time) * c / 2)
            count = int(span * 1e3 * 25)
            s = rng.uniform(0, span, count)
            _echoes(
                x,
                time + 2 * s / c,
                transmitted * bone_level * scatter * rng.normal(size=count),
                fc,
                sigma_f,
                beta + np_per_hz_per_m * 2 * s,
            )
        time += 2 * h / c
        beta += np_per_hz_per_m * 2 * h
        if k + 1 >= len(names) or time > t_end:
            break
        z2 = LAYERS[names[k + 1]][1]
        r = (z2 - z) / (z2 + z)
        _echo(x, time, transmitted * r * bone_level / 0.65, fc, sigma_f, beta)
        if names[k + 1] == "bone":
            bone_t = time
            # the ghost: the bone's echo bounced off the face and the bone once more
            _echo(x, 2 * time, transmitted * r * r * r_face * bone_level / 0.65, fc, sigma_f, 2 * beta)
            break  # the shadow: nothing is transmitted into bone that returns
        if names[k] == "gel":  # the gel gap reverberates between skin and face
            for m in range(2, 5):
                _echo(x, m * time, (r * r_face) ** (m - 1) * r * bone_level / 0.65, fc, sigma_f, m * beta)
        transmitted *= 1 - r * r
    x += noise * _band_noise(rng, SAMPLES, fc, sigma_f) + 0.3 * noise * rng.normal(size=SAMPLES)
    depth = bone_t * SPEED / 2 * 1e3 if np.isfinite(bone_t) else np.nan
    return np.clip(np.round(x), -8192, 8191).astype(np.int16), depth


def recording(
    frames: int = 200,
    bone_lines: int = 20,
    never: int = 4,
    lost: int = 4,
    loss_frame: int = 100,
    rate: float = 50.0,
    motion: float = 1.0,
    seed: int = 0,
    noise: float = 8.0,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """(frames, lines, SAMPLES) int16 RF and (frames, lines) true bone depths (mm at SPEED, NaN: no
    bone echo). Lines: ``bone_lines`` on bone all along, ``never`` over muscle with no bone in the
    record, ``lost`` on bone until ``loss_frame`` and then without contact. Returns also the
    groups' line indices."""
    rng = np.random.default_rng(seed)
    n = bone_lines + never + lost
    anat = []
    for i in range(n):
        anat.append(
            Line(
                gel=rng.uniform(0.3, 0.8),
                skin=rng.uniform(1.0, 1.8),
                fat=rng.uniform(0.5, 3.0),
                muscle=rng.uniform(2.0, 9.0) if i < bone_lines or i >= bone_lines + never else 40.0,
                bone=not (bone_lines <= i < bone_lines + never),
            )
        )
    phase = rng.uniform(0, 2 * np.pi, n)
    rf = np.zeros((frames, n, SAMPLES), np.int16)
    truth = np.full((frames, n), np.nan)
    for f in range(frames):
        for i, a in enumerate(anat):
            squeeze = 0.5 * motion * (1 + np.sin(2 * np.pi * f / rate + phase[i]))  # mm of muscle
            line = Line(a.gel, a.skin, a.fat, max(a.muscle - squeeze, 0.5), a.bone)
            contact = not (i >= bone_lines + never and f >= loss_frame)
            rf[f, i], truth[f, i] = line_rf(line, rng, contact=contact, noise=noise)
    groups = dict(
        bone=list(range(bone_lines)),
        never=list(range(bone_lines, bone_lines + never)),
        lost=list(range(bone_lines + never, n)),
    )
    return rf, truth, groups


def on_bone(model, brace, bone_to_brace: np.ndarray, lost=(), loss_frame: int = 0, seed: int = 0, noise: float = 8.0):
    """Layered RF of a brace's beams on a bone model, frame by frame: each beam's bone depth is
    where it meets the model (a ray cast), under layers of gel, skin and fat of its own and the
    muscle that makes up the rest; a beam that misses the bone sees 40 mm of muscle; the beams
    ``lost`` lose contact from ``loss_frame`` on. ``bone_to_brace``: (F, 4, 4). Returns (F, n,
    SAMPLES) int16 RF and (F, n) true depths (NaN: no bone echo)."""
    from echovox import transforms as tf

    rng = np.random.default_rng(seed)
    n = len(brace)
    layers = [(rng.uniform(0.3, 0.6), rng.uniform(1.0, 1.5), rng.uniform(0.5, 2.0)) for _ in range(n)]
    record = SAMPLES * SPEED * 1e3 / (2 * FS)
    rf = np.zeros((len(bone_to_brace), n, SAMPLES), np.int16)
    truth = np.full((len(bone_to_brace), n), np.nan)
    for f, m in enumerate(bone_to_brace):
        to_bone = tf.invert(m)
        o = brace.origins @ to_bone[:3, :3].T + to_bone[:3, 3]
        hits = model.raycast(o, brace.directions @ to_bone[:3, :3].T, max_distance=record, cull_back_faces=True)
        for i in range(n):
            gel, skin, fat = layers[i]
            above = sum(h * SPEED / LAYERS[k][0] for h, k in ((gel, "gel"), (skin, "skin"), (fat, "fat")))
            if hits.found[i] and hits.distance[i] > above + 0.5:
                muscle = (hits.distance[i] - above) * LAYERS["muscle"][0] / SPEED
                line = Line(gel, skin, fat, muscle)
            else:
                line = Line(gel, skin, fat, 40.0, bone=False)
            contact = not (i in lost and f >= loss_frame)
            rf[f, i], truth[f, i] = line_rf(line, rng, contact=contact, noise=noise)
    return rf, truth
