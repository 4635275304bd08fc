"""``echovox info``: summarise a tracked sequence or a volume file."""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from ._common import CliError, add_command, input_file, writable_folder


def add_parser(sub: "argparse._SubParsersAction") -> None:
    """Adds ``info`` to the subcommands."""
    p = add_command(
        sub,
        "info",
        "summarise a tracked sequence or a volume file (default: a built-in sample)",
        "Summarise a tracked sequence (frames, time span and rate, transforms and their validity, path lengths, "
        "which chains resolve) or a 3D volume (dimensions, spacing, origin, value range). Without a file, write "
        "and summarise a small built-in sample sequence.",
        "echovox info SpinePhantomFreehand.igs.mha --resample ProbeToTracker",
    )
    p.add_argument(
        "path", nargs="?", help=".mha / .mhd / .nrrd / .seq.nrrd sequence or volume; omitted: the built-in sample"
    )
    p.add_argument("--output-dir", help="where to write the built-in sample (default: a new temporary folder)")
    p.add_argument(
        "--resample",
        nargs="?",
        const=True,
        metavar="TRANSFORM",
        help="also resample a transform (default: the first) at 5x the frame rate",
    )


def _volume_summary(path: Path) -> None:
    from .. import io

    start = time.perf_counter()
    vol = io.read_volume(path)
    elapsed = time.perf_counter() - start
    nx, ny, nz = vol.dimensions
    data = vol.data
    comps = data.shape[3] if data.ndim == 4 else 1
    finite = data[np.isfinite(data)] if data.dtype.kind == "f" else data
    lo, hi = (finite.min(), finite.max()) if finite.size else (np.nan, np.nan)
    nonzero = int(np.count_nonzero(data if comps == 1 else data.any(axis=3)))
    print(f"{path} (read in {elapsed * 1000:.1f} ms)")
    print(f"volume of {nx} x {ny} x {nz} voxels" + (f" x {comps} components" if comps > 1 else "") + f", {data.dtype}")
    print(
        f"  spacing {' x '.join(f'{s:g}' for s in vol.spacing)} mm, origin "
        f"({', '.join(f'{o:.4g}' for o in vol.origin)}) mm, "
        f"extent {' x '.join(f'{(n - 1) * s:.1f}' for n, s in zip(vol.dimensions, vol.spacing))} mm"
    )
    if not np.allclose(vol.direction, np.eye(3)):
        print("  direction " + "; ".join(" ".join(f"{v:.4g}" for v in row) for row in vol.direction))
    print(
        f"  values {lo:g} to {hi:g}; {nonzero} of {nx * ny * nz} voxels non-zero "
        f"({100 * nonzero / max(nx * ny * nz, 1):.1f}%)"
    )
    print("  array axes: Volume.data is (z, y, x" + (", c)" if comps > 1 else ")"))


def run(args: "argparse.Namespace") -> int:
    """Summarises the file (or the built-in sample); returns the exit status."""
    from .. import io

    if args.path is None:
        from ..demo.samples import sample_sequence

        if args.output_dir:
            folder = writable_folder(args.output_dir, "--output-dir")
            path = folder / "sample.igs.mha"
            io.write_sequence(path, sample_sequence())
            return _sequence_summary(path, args, f"wrote the built-in sample sequence to {path}")
        with tempfile.TemporaryDirectory(prefix="echovox-") as folder:  # removed when done
            path = Path(folder) / "sample.igs.mha"
            io.write_sequence(path, sample_sequence())
            return _sequence_summary(
                path, args, "the built-in sample sequence (give --output-dir to keep its file)", "the built-in sample"
            )
    else:
        path = input_file(args.path, "the file")
        if io.is_volume_file(path):
            if args.resample:
                raise CliError(f"{path} holds a volume, not a tracked sequence: --resample needs a sequence")
            _volume_summary(path)
            return 0
    return _sequence_summary(path, args)


def _sequence_summary(
    path: Path, args: "argparse.Namespace", banner: str | None = None, label: str | None = None
) -> int:
    """Prints the summary of the sequence at ``path`` (after ``banner``), naming it ``label``
    in errors (default: its path); returns the exit status."""
    from .. import io, resample
    from ..repository import TransformRepository

    start = time.perf_counter()
    seq = io.read_sequence(path)
    where = label or path
    if args.resample:  # checked before anything is printed
        if not seq.transforms:
            raise CliError(f"{where} holds no transforms to resample")
        name = args.resample if args.resample is not True else next(iter(seq.transforms))
        if name not in seq.transforms:
            raise CliError(f"no transform named {name!r} in {where} (it has {', '.join(seq.transforms)})")
        if np.isfinite(seq.timestamps).sum() < 2:
            raise CliError(f"{where} has fewer than two timestamped frames: nothing to resample")
    if banner:
        print(banner)
    elapsed = time.perf_counter() - start
    print(f"{path} (read in {elapsed * 1000:.1f} ms)")
    print(seq.summary())
    ts = seq.timestamps
    finite = np.isfinite(ts)
    for name, traj in seq.transforms.items():
        keep = seq.transform_valid[name] & finite
        if keep.sum() >= 2:
            t = ts[keep]
            steps = np.linalg.norm(np.diff(traj[keep, :3, 3], axis=0), axis=1)
            span = t[-1] - t[0]
            speed = f", mean speed {steps.sum() / span:.1f} mm/s" if span > 0 else ""
            print(f"  {name}: path length {steps.sum():.1f} mm{speed}")
    if args.resample:
        keep = np.isfinite(ts)
        query = np.linspace(ts[keep][0], ts[keep][-1], 5 * keep.sum())
        poses, valid = resample.resample_sequence_transform(seq, name, query)
        print(f"  {name} resampled at 5x the frame rate: {valid.sum()}/{len(valid)} valid")
    repo = TransformRepository()
    repo.set_from_sequence(seq)
    if "ImageToProbeTransform" in seq.fields:
        try:
            repo.set("ImageToProbe", np.array(seq.fields["ImageToProbeTransform"].split(), float).reshape(4, 4))
        except ValueError:
            raise CliError(f"{path}: the ImageToProbeTransform field is not 16 numbers") from None
    if repo.has("ImageToReference"):
        _, valid = repo.get("ImageToReference")
        print(f"  ImageToReference resolvable for {int(np.sum(valid))}/{len(seq)} frames")
    return 0
