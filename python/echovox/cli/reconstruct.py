"""``echovox reconstruct``: a volume from a tracked sequence and a PLUS configuration, with
PLUS's VolumeReconstructor flags."""

from __future__ import annotations

import argparse
import time

from ._common import (
    ProgressBar,
    add_command,
    human_bytes,
    input_file,
    output_file,
    parse_bytes,
    positive_int,
)

VOLUME_SUFFIXES = (".nrrd", ".nhdr", ".mha", ".mhd")


def add_parser(sub: "argparse._SubParsersAction") -> None:
    """Adds ``reconstruct`` to the subcommands."""
    p = add_command(
        sub,
        "reconstruct",
        "reconstruct a volume from a tracked sequence and a PLUS configuration",
        "Reconstruct a volume from a tracked sequence exactly as a PLUS configuration's VolumeReconstruction "
        "element says (PLUS's VolumeReconstructor flags), with a progress bar and a summary.",
        "echovox reconstruct --config-file PlusDeviceSet_VolumeReconstructionOnly_SpinePhantom_NN_MEAN.xml "
        "--source-seq-file SpinePhantomFreehand.igs.mha --output-volume-file spine.nrrd",
    )
    p.add_argument("--config-file", required=True, help="PLUS XML configuration with a VolumeReconstruction element")
    p.add_argument("--source-seq-file", required=True, help="tracked sequence (.mha, .mhd, .nrrd, .seq.nrrd)")
    p.add_argument(
        "--output-volume-file", required=True, help="volume to write (.nrrd, .mha, .mhd), in a folder that exists"
    )
    p.add_argument("--output-volume-accumulation-file", help="also write the accumulation buffer here")
    p.add_argument(
        "--image-to-reference-transform", help="transform name to use (default: from the config, ImageToReference)"
    )
    p.add_argument(
        "--arithmetic",
        choices=("config", "plus", "double"),
        default="config",
        help="config: as Optimization says (FULL = PLUS-compatible); plus or double to override",
    )
    p.add_argument("--threads", type=positive_int, help="worker threads (default: the config's, else all cores)")
    p.add_argument(
        "--max-bytes", type=parse_bytes, metavar="SIZE", help="memory budget for the volume, e.g. 8G (default 4G)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: "argparse.Namespace") -> int:
    """Reconstructs and writes the volume; returns the exit status."""
    from .. import io
    from ..volume import reconstruct

    t0 = time.perf_counter()
    config = input_file(args.config_file, "the configuration")
    source = input_file(args.source_seq_file, "the sequence")
    out = output_file(args.output_volume_file, "--output-volume-file", VOLUME_SUFFIXES)
    acc_out = None
    if args.output_volume_accumulation_file:
        acc_out = output_file(
            args.output_volume_accumulation_file, "--output-volume-accumulation-file", VOLUME_SUFFIXES
        )
    cfg = io.read_plus_config(config)
    seq = io.read_sequence(source)
    t_read = time.perf_counter() - t0
    plus = None if args.arithmetic == "config" else args.arithmetic == "plus"
    with ProgressBar("inserting frames", quiet=args.quiet) as bar:
        vol = reconstruct(
            seq,
            cfg,
            image_to_reference=args.image_to_reference_transform,
            plus_compatible=plus,
            threads=args.threads,
            progress=bar,
            sequence_path=source,
            max_bytes=args.max_bytes,
        )
        t_write = time.perf_counter()
        io.write_volume(out, vol, accumulation_path=acc_out, progress=bar)
    end = time.perf_counter()
    i = vol.info
    nx, ny, nz = vol.dimensions
    print(
        f"frames: {i['frames_used']} used, {i['frames_skipped']} skipped of {i['frames_total']} "
        f"({i['frames_invalid_transform']} with an invalid {i['image_to_reference']}, {i['frames_invalid_image']} "
        f"invalid images)"
    )
    holes = f", {i['holes_left']} holes left after hole filling" if i.get("holes_left") is not None else ""
    print(
        f"volume: {nx} x {ny} x {nz} voxels at {' x '.join(f'{s:g}' for s in vol.spacing)} mm "
        f"({human_bytes(vol.data.nbytes)}), origin ({', '.join(f'{o:.4f}' for o in vol.origin)}) mm; "
        f"{i['voxels_filled']} voxels filled ({100 * i['voxels_filled'] / i['voxels']:.1f}%){holes}"
    )
    rest = i["seconds_total"] - i["seconds_insert"]
    print(
        f"arithmetic: {'PLUS-compatible fixed point' if i['plus_compatible'] else 'double precision'}; "
        f"time: read {t_read:.2f} s, insert {i['seconds_insert']:.2f} s, hole filling and the rest {rest:.2f} s, "
        f"write {end - t_write:.2f} s, total {end - t0:.2f} s"
    )
    print(f"wrote {out}" + (f" and {acc_out}" if acc_out else ""))
    return 0
