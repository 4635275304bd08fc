"""An RF simulator independent of echovox.amode.simulate_rf (none of its code), for judging echo
validity: per line, soft-tissue interfaces (skin-fat, fat-muscle, fascia: weak specular echoes),
speckle from random scatterers, tissue attenuation, the bone's strong specular echo followed by
its acoustic shadow, and white noise at a given SNR relative to the bone echo; lines whose bone
is absent or lies beyond the record carry tissue all along.

    python benches/rf_tissue.py      # the validity rates of EchoDetector's settings on it and on simulate_rf
"""

from __future__ import annotations

import sys

import numpy as np

FS = 50e6
SPEED = 1590.0
SAMPLES = 1500
STEP_MM = SPEED * 1e3 / (2 * FS)  # mm of depth per sample


def pulse(centre_mm: float, n: np.ndarray, frequency: float = 5e6, bandwidth: float = 0.6) -> np.ndarray:
    """A Gaussian-modulated sine (fractional bandwidth at -6 dB) centred at ``centre_mm``."""
    t = (n - centre_mm / STEP_MM) / FS
    sigma = np.sqrt(2 * np.log(2)) / (np.pi * bandwidth * frequency)  # envelope sigma (s) for the -6 dB bandwidth
    return np.exp(-0.5 * (t / sigma) ** 2) * np.cos(2 * np.pi * frequency * t)


def lines(bone_mm: np.ndarray, snr_db: float = 20.0, seed: int = 0) -> np.ndarray:
    """(len(bone_mm), SAMPLES) int16 RF, one line per bone depth (NaN: no bone in the line)."""
    rng = np.random.default_rng(seed)
    n = np.arange(SAMPLES)
    depth = n * STEP_MM
    out = np.zeros((len(bone_mm), SAMPLES))
    bone_amp = 3000.0
    record = SAMPLES * STEP_MM
    for i, d in enumerate(bone_mm):
        end = d if np.isfinite(d) else record + 5.0
        x = np.zeros(SAMPLES)
        # soft-tissue interfaces: skin-fat near the face, fat-muscle, fascia; 12-26 dB below bone
        interfaces = [rng.uniform(1.5, 3.5), rng.uniform(4.0, 10.0), rng.uniform(8.0, 20.0), rng.uniform(12.0, 23.0)]
        for z in interfaces:
            if z < end - 1.0:
                x += bone_amp * 10 ** (-rng.uniform(12, 26) / 20) * rng.choice([-1, 1]) * pulse(z, n)
        # speckle: scatterers 20 per mm, 30-36 dB below bone, in tissue only (shadowed behind bone)
        zs = rng.uniform(0.5, record, int(20 * record))
        amp = bone_amp * 10 ** (-rng.uniform(30, 36) / 20) * rng.normal(size=len(zs))
        amp[zs > end] *= 0.05  # the acoustic shadow behind bone
        for z, a in zip(zs, amp):
            lo, hi = int(max(0, (z - 1.0) / STEP_MM)), int(min(SAMPLES, (z + 1.0) / STEP_MM))
            x[lo:hi] += a * pulse(z, n[lo:hi])
        if np.isfinite(d) and d < record:
            x += bone_amp * pulse(d, n)
            # a weak reverberation of the bone echo at twice its depth, when it fits
            if 2 * d < record:
                x += 0.08 * bone_amp * pulse(2 * d, n)
        x *= 10 ** (-2.5 * depth / 10 / 20)  # 0.5 dB/cm/MHz at 5 MHz, two ways, as amplitude over depth (cm)
        noise = bone_amp * 10 ** (-2.5 * (d if np.isfinite(d) else 15.0) / 10 / 20) * 10 ** (-snr_db / 20)
        out[i] = x + rng.normal(0, noise, SAMPLES)
    return np.clip(np.round(out), -32768, 32767).astype(np.int16)


def frames(count: int = 40, per_frame: int = 26, absent: float = 0.3, seed: int = 0):
    """``count`` frames of ``per_frame`` lines; a fraction ``absent`` of the lines see no bone
    (half absent, half beyond the record). Returns [(RF, true depth (NaN: none))]."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        d = rng.uniform(6.0, 20.0, per_frame)
        miss = rng.random(per_frame) < absent
        beyond = miss & (rng.random(per_frame) < 0.5)
        d[miss] = np.nan
        d[beyond] = rng.uniform(25.0, 40.0, beyond.sum())
        truth = np.where(d < SAMPLES * STEP_MM, d, np.nan)
        out.append((lines(d, seed=seed * 1000 + k), truth))
    return out


def rates(detector, data) -> dict:
    """Fractions: lines without bone reported valid, true echoes valid (and within 1 mm)."""
    false_valid, no_bone, true_valid, bone = 0, 0, 0, 0
    for rf, truth in data:
        e = detector.detect(rf)
        has = np.isfinite(truth)
        no_bone += int((~has).sum())
        false_valid += int((e.valid & ~has).sum())
        bone += int(has.sum())
        true_valid += int((e.valid & has & (np.abs(e.depth - truth) < 1.0)).sum())
    return {
        "absent_valid": false_valid / max(no_bone, 1),
        "bone_valid": true_valid / max(bone, 1),
        "absent": no_bone,
        "bone": bone,
    }


def simulate_rf_kept(relative: float, frames: int = 120) -> float:
    """The fraction of simulate_rf's valid bone echoes (the demo's brace of 26 beams on the sample
    bone, swinging, 20 dB; valid without the recording's levels) that stay valid with them."""
    import echovox as ev
    from echovox.demo.amode import swing
    from echovox.demo.samples import sample_bone

    model = ev.SurfaceModel(*sample_bone())
    brace, rest = ev.amode.brace_on_bone(model, n=26, tilt=3.0, window=4.0, seed=2)
    _, poses = swing(rest, frames)
    rf = np.stack([ev.amode.simulate_rf(brace, model, p, seed=i).frame for i, p in enumerate(poses)])
    plain = ev.amode.EchoDetector(50e6, windows=brace.windows, relative=0.0).detect_many(rf).valid
    kept = ev.amode.EchoDetector(50e6, windows=brace.windows, relative=relative).detect_many(rf).valid
    return float((kept & plain).sum() / max(plain.sum(), 1))


def main() -> int:
    import echovox as ev

    data = frames()
    print("| relative | method | no-bone lines invalid | bone echoes valid | simulate_rf echoes kept |")
    print("|---|---|---|---|---|")
    for relative in (0.0, 0.3, 0.5, 0.6):
        kept = simulate_rf_kept(relative)
        for method in ("onset", "peak"):
            r = rates(ev.amode.EchoDetector(FS, SPEED, method=method, relative=relative), data)
            print(f"| {relative:.1f} | {method} | {1 - r['absent_valid']:.1%} | {r['bone_valid']:.1%} | {kept:.1%} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
