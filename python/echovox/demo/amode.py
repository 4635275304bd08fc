"""The A-mode part of ``echovox demo``: a simulated 26-transducer brace on echovox's sample bone,
a swinging bone recorded as a TIFF folder (as a rig stores it), tracked from the files as a user
would, and checked against the simulated truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import amode, io
from .. import transforms as tf
from ..registration.surface import SurfaceModel
from .samples import sample_bone
from .._checks import PathLike


def swing(rest: np.ndarray, frames: int, rate: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
    """Times and BoneToBrace poses of a bone swinging in the brace: 3 and 2 degrees about two
    axes at 0.5 and 0.35 Hz, 2 and 1.5 mm of slide, at ``rate`` frames/s."""
    t = np.arange(frames) / rate
    moves = [
        tf.from_rotvec(
            [np.radians(3) * np.sin(np.pi * s), np.radians(2) * np.sin(0.7 * np.pi * s), 0.0],
            [2 * np.sin(0.5 * np.pi * s), 1.5 * np.sin(np.pi * s), 0.5],
        )
        for s in t
    ]
    return t, np.stack([tf.compose(m, rest) for m in moves])


def run_amode_demo(out_dir: PathLike, frames: int = 300, snr: float = 20.0, quiet: bool = False) -> dict:
    """Simulates the brace and the swinging bone, writes the rig's files (bone.stl, brace.json,
    rf/, init_BoneToBrace.txt, truth_BoneToBrace.igs.mha) to ``out_dir``/amode, tracks the bone
    from them as ``echovox amode-track`` does (the command is printed and reproduces the result)
    and returns the errors against the truth, per frame and summarised."""
    import trimesh
    from tqdm import tqdm

    say = (lambda *a: None) if quiet else print
    out = Path(out_dir) / "amode"
    out.mkdir(parents=True, exist_ok=True)
    v, f = sample_bone()
    trimesh.Trimesh(v, f, process=False).export(out / "bone.stl")
    model = SurfaceModel.from_file(out / "bone.stl")
    brace, rest = amode.brace_on_bone(model, n=26, tilt=3.0, window=4.0, seed=2)
    brace.to_json(out / "brace.json")
    t, truth = swing(rest, frames)
    sims = []
    for i, p in enumerate(tqdm(truth, desc="simulate RF", unit="frame", disable=quiet, leave=False)):
        sims.append(amode.simulate_rf(brace, model, p, snr=snr, seed=i))
    amode.write_tiff_folder(out / "rf", np.stack([s.frame for s in sims]), 1_765_000_000.0 + t)
    np.savetxt(out / "init_BoneToBrace.txt", truth[0])
    io.write_sequence(
        out / "truth_BoneToBrace.igs.mha",
        io.TrackedSequence(images=np.zeros((frames, 0, 0), np.uint8), timestamps=t, transforms={"BoneToBrace": truth}),
    )
    say(
        f"wrote {out}: bone.stl, brace.json ({len(brace)} transducers), rf/ ({frames} frames of {len(brace)} x 1500 "
        f"int16 at "
        f"{snr:.0f} dB SNR), init_BoneToBrace.txt, truth_BoneToBrace.igs.mha"
    )
    # the onset's offset, calibrated on frames of known depth (a rig uses a water-tank target)
    det = amode.EchoDetector(50e6, windows=brace.windows)
    cal = [amode.simulate_rf(brace, model, rest, snr=snr, seed=10_000 + i) for i in range(4)]
    offset = det.calibrate_offset(np.stack([c.frame for c in cal]), np.stack([c.depth for c in cal]))
    summary = amode.track_recording(
        out / "rf",
        amode.Brace.from_json(out / "brace.json"),
        model,
        np.loadtxt(out / "init_BoneToBrace.txt"),
        det,
        out_csv=out / "poses.csv",
        out_sequence=out / "BoneToBrace.igs.mha",
        progress=not quiet,
    )
    est = summary["poses"]
    mm, deg = [], []
    for e, p, s in zip(est, truth, sims):
        h = s.points[s.hit]
        a, b = tf.invert(e), tf.invert(p)
        mm.append(np.mean(np.linalg.norm((h @ a[:3, :3].T + a[:3, 3]) - (h @ b[:3, :3].T + b[:3, 3]), axis=1)))
        deg.append(np.degrees(np.arccos(np.clip((np.trace(e[:3, :3] @ p[:3, :3].T) - 1) / 2, -1, 1))))
    command = (
        f"echovox amode-track {out / 'rf'} --brace {out / 'brace.json'} --mesh {out / 'bone.stl'} "
        f"--init-bone-to-brace {out / 'init_BoneToBrace.txt'} --offset {offset:.6f} --output-dir {out / 'again'}"
    )
    result = dict(
        frames=summary["frames"],
        rate=summary["rate"],
        valid_echoes=summary["valid_echoes"],
        offset_mm=offset,
        error_mm=np.array(mm),
        rotation_deg=np.array(deg),
        command=command,
        error_median_mm=float(np.median(mm)),
        error_max_mm=float(np.max(mm)),
        rotation_median_deg=float(np.median(deg)),
        rotation_max_deg=float(np.max(deg)),
        statuses=summary["statuses"],
    )
    say(
        f"A-mode: tracked {result['frames']} frames at {result['rate']:,.0f} frames/s (the rig delivers 100), median "
        f"{result['valid_echoes']:.0f} valid echoes of {len(brace)}; onset offset {offset:.3f} mm"
    )
    say(
        f"bone pose vs simulated truth: median {result['error_median_mm']:.2f} mm (max {result['error_max_mm']:.2f}), "
        f"{result['rotation_median_deg']:.2f} deg (max {result['rotation_max_deg']:.2f}); statuses {result['statuses']}"
    )
    say(f"wrote {out / 'poses.csv'} and {out / 'BoneToBrace.igs.mha'}; the same from the command line:\n  {command}")
    return result
