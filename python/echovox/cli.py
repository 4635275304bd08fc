"""The echovox command line."""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _info(args) -> int:
    from . import io, resample
    from .repository import TransformRepository

    if args.path is None:
        from .sample import sample_sequence

        folder = Path(args.output_dir or tempfile.mkdtemp(prefix="echovox-"))
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / "sample.igs.mha"
        io.write_sequence(path, sample_sequence())
        print(f"wrote the built-in sample sequence to {path}")
    else:
        path = Path(args.path)
    start = time.perf_counter()
    try:
        seq = io.read_sequence(path)
    except (io.FormatError, FileNotFoundError, ValueError) as exc:
        print(f"echovox: {exc}", file=sys.stderr)
        return 2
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
            print(f"  {name}: path length {steps.sum():.1f} mm, mean speed {steps.sum() / (t[-1] - t[0]):.1f} mm/s")
    if args.resample and seq.transforms:
        name = args.resample if args.resample is not True else next(iter(seq.transforms))
        keep = np.isfinite(ts)
        query = np.linspace(ts[keep][0], ts[keep][-1], 5 * keep.sum())
        poses, valid = resample.resample_sequence_transform(seq, name, query)
        print(f"  {name} resampled at 5x the frame rate: {valid.sum()}/{len(valid)} valid")
    repo = TransformRepository()
    repo.set_from_sequence(seq)
    if "ImageToProbeTransform" in seq.fields:
        repo.set("ImageToProbe", np.array(seq.fields["ImageToProbeTransform"].split(), float).reshape(4, 4))
    if repo.has("ImageToReference"):
        _, valid = repo.get("ImageToReference")
        print(f"  ImageToReference resolvable for {int(np.sum(valid))}/{len(seq)} frames")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="echovox", description="Tracked-ultrasound engine: files, poses, volumes.")
    sub = parser.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="summarise a tracked sequence file (default: a built-in sample written by echovox)")
    info.add_argument("path", nargs="?", help=".mha / .mhd / .nrrd / .seq.nrrd sequence; omitted: the built-in sample")
    info.add_argument("--output-dir", help="where to write the built-in sample (default: a new temporary folder)")
    info.add_argument("--resample", nargs="?", const=True, metavar="TRANSFORM",
                      help="also resample a transform (default: the first) at 5x the frame rate")
    args = parser.parse_args(argv)
    if args.command == "info":
        return _info(args)
    return 1


if __name__ == "__main__":
    sys.exit(main())
