"""`echovox demo`: a freehand sweep over a built-in bone phantom, simulated, written as a PLUS
sequence, reconstructed, written as a volume and slice images, and checked against the
phantom's known bone surface."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import io, transforms
from ..volume import HoleFilling, VolumeReconstructor
from ..repository import TransformRepository
from .._checks import PathLike
from collections.abc import Callable
from .._repr import summarised

PIXEL = 0.2  # mm per pixel of the simulated probe
WIDTH, HEIGHT = 200, 300  # 40 mm wide, 60 mm deep


def bone_depth(x, y):
    """Depth (mm, Reference z) of the phantom's bone surface under (x, y): a smooth ridge."""
    return 32.0 + 5.0 * np.sin(x / 14.0) + 3.0 * np.cos(y / 19.0) - 0.004 * x * x


def image_to_probe() -> np.ndarray:
    """Image pixels -> Probe mm: x lateral (centred), image y = depth along probe +z."""
    m = np.array([[PIXEL, 0, 0, -PIXEL * WIDTH / 2], [0, 0, -PIXEL, 0], [0, PIXEL, 0, 0], [0, 0, 0, 1.0]])
    # columns: image x -> probe x, image y -> probe z (depth), image z -> probe -y
    m[:3, 1], m[:3, 2] = [0, 0, PIXEL], [0, -PIXEL, 0]
    return m


def _smooth_noise(rng, n, scale, smooth):
    k = np.exp(-0.5 * (np.arange(-3 * smooth, 3 * smooth + 1) / smooth) ** 2)
    x = np.convolve(rng.normal(size=n + len(k)), k / np.linalg.norm(k), mode="same")[len(k) // 2 : len(k) // 2 + n]
    return scale * x


@summarised
@dataclass
class Sweep:
    sequence: io.TrackedSequence
    true_image_to_reference: np.ndarray


def hand_sweep(
    rng, frames: int, span: float, wobble: tuple = (1.0, 0.4, 0.5), tilt_deg: tuple = (2.5, 2.0, 1.5)
) -> np.ndarray:
    """ProbeToReference (frames, 4, 4) of a hand-held sweep along y over -span..span mm with
    smooth tremor: lateral, along-track and pressure wobble (mm: x, y, z) and tilt (degrees
    about x, y, z)."""
    y = np.linspace(-span, span, frames) + _smooth_noise(rng, frames, wobble[1], 6)
    x = _smooth_noise(rng, frames, wobble[0], 10)
    z = _smooth_noise(rng, frames, wobble[2], 8)
    tilt = np.column_stack([_smooth_noise(rng, frames, np.radians(d), 12) for d in tilt_deg])
    return transforms.from_rotvec(tilt, np.column_stack([x, y, z]))


def simulate_sweep(
    frames: int = 120,
    seed: int = 7,
    tracking_noise_mm: float = 0.15,
    tracking_noise_deg: float = 0.1,
    progress: Callable[[int], object] | None = None,
) -> Sweep:
    """A hand-held sweep along y at ~15 mm/s, 30 frames/s, with smooth hand tremor (tilt up to a
    few degrees, lateral and pressure wobble of about a millimetre) and tracking noise on the
    recorded ProbeToTracker poses. Images: speckled soft tissue, a bright bone surface with
    an acoustic shadow beneath it."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / 30.0
    probe_to_ref = hand_sweep(rng, frames, 28.0)
    ref_to_tracker = transforms.from_euler("zyx", [0.4, -0.1, 0.05], [350.0, -120.0, -900.0])
    itp = image_to_probe()
    true_i2r = probe_to_ref @ itp
    u, v = np.meshgrid(np.arange(WIDTH, dtype=float), np.arange(HEIGHT, dtype=float))
    pix = np.stack([u.ravel(), v.ravel(), np.zeros(u.size), np.ones(u.size)])
    images = np.empty((frames, HEIGHT, WIDTH), np.uint8)
    for i in range(frames):
        p = (true_i2r[i] @ pix)[:3]
        d = p[2] - bone_depth(p[0], p[1])
        texture = 0.75 + 0.25 * np.sin(p[0] / 3.1) * np.sin(p[1] / 4.3 + p[2] / 2.7)
        tissue = texture * (1.0 - 0.25 * p[2] / 60.0)  # mild attenuation with depth
        echo = 230.0 * np.exp(-0.5 * (d / 0.45) ** 2)
        shadow = np.where(d > 0.6, 0.12, 1.0)
        speckle = rng.gamma(2.0, 0.5, size=d.shape)
        val = (70.0 * tissue * shadow + echo) * speckle
        images[i] = np.clip(val, 0, 255).reshape(HEIGHT, WIDTH).astype(np.uint8)
        if progress is not None:
            progress(i + 1)
    noise = transforms.from_rotvec(
        rng.normal(0, np.radians(tracking_noise_deg), (frames, 3)), rng.normal(0, tracking_noise_mm, (frames, 3))
    )
    probe_to_tracker = ref_to_tracker @ probe_to_ref @ noise
    seq = io.TrackedSequence(
        images=images,
        timestamps=100.0 + t,
        transforms={"ProbeToTracker": probe_to_tracker, "ReferenceToTracker": np.tile(ref_to_tracker, (frames, 1, 1))},
        frame_numbers=np.arange(frames, dtype=np.int64),
        orientation="MF",
        image_type="BRIGHTNESS",
        fields={"ElementSpacing": "1 1 1", "Phantom": "echovox bone ridge, speckled tissue"},
    )
    return Sweep(seq, true_i2r)


def surface_error(vol: io.Volume) -> np.ndarray:
    """Per volume column (x, y) with a clear echo: |depth of the brightest voxel - true bone
    depth| in mm."""
    data = vol.data  # uint8: no float copy of a large volume
    nz, ny, nx = data.shape
    z = vol.origin[2] + vol.spacing[2] * np.arange(nz)
    ys = vol.origin[1] + vol.spacing[1] * np.arange(ny)
    xs = vol.origin[0] + vol.spacing[0] * np.arange(nx)
    peak = data.argmax(axis=0)
    strength = data.max(axis=0)
    gx, gy = np.meshgrid(xs, ys)
    truth = bone_depth(gx, gy)
    inside = (truth > z[0] + 2) & (truth < z[-1] - 2) & (strength > 120)
    return np.abs(z[peak] - truth)[inside]


def _slice_png(path, img):
    img = np.asarray(img, dtype=np.float32)
    hi = np.percentile(img, 99.5) or 1.0
    io.write_png(path, np.clip(img / hi * 255.0, 0, 255).astype(np.uint8))


def run_demo(
    out_dir: PathLike, frames: int = 120, spacing: float = 0.4, threads: int | None = None, quiet: bool = False
) -> dict:
    """The freehand part of ``echovox demo``: simulates a tracked sweep over the bone phantom,
    writes it as a PLUS sequence, reconstructs it from the file, writes the volume and slices to
    ``out_dir`` and returns the figures (surface error against the phantom, insertion speed).
    """
    from tqdm import tqdm

    from .._progress import ProgressBar

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = (lambda *a: None) if quiet else print
    with tqdm(total=frames, desc="simulate sweep", unit="frame", disable=quiet, leave=False) as bar:
        sweep = simulate_sweep(frames, progress=lambda i: bar.update(i - bar.n))
    seq_path = out / "sweep.igs.mha"
    io.write_sequence(seq_path, sweep.sequence)
    seq = io.read_sequence(seq_path)  # reconstruct what was written, as a user would
    say(f"wrote {seq_path}: {len(seq)} frames of {WIDTH} x {HEIGHT} px ({PIXEL} mm/px), tracked")

    repo = TransformRepository()
    repo.set_from_sequence(seq)
    repo.set("ImageToProbe", image_to_probe())
    i2r, valid = repo.get("ImageToReference")
    rec = VolumeReconstructor(spacing, interpolation="nearest", compounding="mean", threads=threads)
    rec.fit_grid(i2r, seq.frame_size, valid)
    t0 = time.perf_counter()
    with tqdm(total=len(seq), desc="reconstruct", unit="frame", disable=quiet, leave=False) as bar:
        used = rec.insert_many(seq.images, i2r, valid, progress=lambda d: bar.update(d - bar.n))
    t1 = time.perf_counter()
    with ProgressBar("filling holes", quiet=quiet) as bar:
        vol = rec.fill_holes([HoleFilling("stick", stick_length_limit=9, sticks=1)], progress=bar)
        t2 = time.perf_counter()
        vol_path = out / "volume.nrrd"
        io.write_volume(vol_path, vol, accumulation_path=out / "volume_accumulation.nrrd", progress=bar)
    nz, ny, nx = vol.data.shape
    _slice_png(out / "slice_axial.png", vol.data[:, ny // 2, :])
    _slice_png(out / "slice_sagittal.png", vol.data[:, :, nx // 2])
    _slice_png(out / "slice_coronal.png", vol.data[int(np.argmax(vol.data.mean(axis=(1, 2)))), :, :])
    from ..view import html_page

    html_page(vol, out / "volume.html", title="echovox demo: the reconstructed bone phantom")
    err = surface_error(vol)
    px = used * WIDTH * HEIGHT
    result = dict(
        frames=used,
        volume=f"{nx} x {ny} x {nz} voxels at {spacing} mm",
        filled=float(np.count_nonzero(vol.accumulation) / vol.accumulation.size),
        insert_ms_per_frame=1e3 * (t1 - t0) / max(used, 1),
        mpx_per_s=px / max(t1 - t0, 1e-9) / 1e6,
        hole_filling_s=t2 - t1,
        surface_median_mm=float(np.median(err)) if err.size else float("nan"),
        surface_p95_mm=float(np.percentile(err, 95)) if err.size else float("nan"),
        surface_columns=int(err.size),
        output=str(out),
    )
    say(
        f"reconstructed {result['volume']} from {used} frames: {result['insert_ms_per_frame']:.2f} ms/frame "
        f"({result['mpx_per_s']:.0f} Mpx/s), hole filling {result['hole_filling_s'] * 1e3:.0f} ms, "
        f"{100 * result['filled']:.1f}% of voxels hit"
    )
    say(
        f"bone surface vs phantom over {err.size} columns: median {result['surface_median_mm']:.2f} mm, "
        f"95th percentile {result['surface_p95_mm']:.2f} mm (voxel {spacing} mm, tracking noise 0.15 mm / 0.1 deg)"
    )
    say(
        f"wrote {vol_path} (+ accumulation), slice_axial/sagittal/coronal.png and volume.html (open it in a browser: "
        f"a slider through each axis) in {out}"
    )
    return result
