"""``echovox reconstruct``: a volume from a tracked sequence and a PLUS configuration, with
PLUS's VolumeReconstructor flags."""

from __future__ import annotations

import argparse
import time

from ._common import (
    CliError,
    ProgressBar,
    add_command,
    human_bytes,
    input_file,
    numbers,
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
        "--plus-compatible",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="PLUS's fixed-point arithmetic (--plus-compatible) or double precision (--no-plus-compatible); "
        "default: as the config's Optimization says (FULL = PLUS-compatible), as plus_compatible=None in Python",
    )
    p.add_argument("--arithmetic", help=argparse.SUPPRESS)  # the old spelling: refused with the new one
    p.add_argument(
        "--spacing",
        nargs="+",
        metavar="S|SX,SY,SZ",
        help="override the config's OutputSpacing: one voxel size or x,y,z in mm (a fixed OutputExtent keeps its mm)",
    )
    p.add_argument("--interpolation", choices=("nearest", "linear"), help="override the config's Interpolation")
    p.add_argument("--compounding", choices=("mean", "max", "latest"), help="override the config's CompoundingMode")
    p.add_argument(
        "--clip", nargs="+", metavar="X,Y,W,H", help="override the config's clip rectangle x,y,width,height (pixels)"
    )
    p.add_argument("--no-fill-holes", action="store_true", help="skip the config's hole filling (FillHoles OFF)")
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
    if args.arithmetic is not None:
        new = {"plus": "--plus-compatible", "double": "--no-plus-compatible"}.get(args.arithmetic, "neither flag")
        raise CliError(
            f"--arithmetic is now --plus-compatible / --no-plus-compatible: use {new} (as plus_compatible in Python)"
        )
    overrides = _overrides(args)
    config = input_file(args.config_file, "the configuration")
    source = input_file(args.source_seq_file, "the sequence")
    out = output_file(args.output_volume_file, "--output-volume-file", VOLUME_SUFFIXES)
    acc_out = None
    if args.output_volume_accumulation_file:
        acc_out = output_file(
            args.output_volume_accumulation_file, "--output-volume-accumulation-file", VOLUME_SUFFIXES
        )
    cfg = io.read_plus_config(config)
    _apply(cfg, overrides)
    seq = io.read_sequence(source)
    t_read = time.perf_counter() - t0
    plus = args.plus_compatible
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


def _overrides(args) -> dict:
    """The flags that override the configuration's VolumeReconstruction attributes, checked."""
    out = {}
    if args.spacing is not None:
        words = args.spacing if len(args.spacing) != 1 or "," in args.spacing[0] else [",".join(args.spacing * 3)]
        spacing = numbers(words, 3, "--spacing", "one size or x,y,z in mm")
        if min(spacing) <= 0:
            raise CliError(f"--spacing must be > 0 mm, got {','.join(f'{s:g}' for s in spacing)}")
        out["spacing"] = spacing
    if args.interpolation:
        out["interpolation"] = args.interpolation
    if args.compounding:
        out["compounding"] = args.compounding
    if args.clip is not None:
        x, y, w, h = numbers(args.clip, 4, "--clip", "x,y,width,height in pixels")
        if min(x, y) < 0 or w <= 0 or h <= 0:
            raise CliError(f"--clip needs x, y >= 0 and width, height > 0, got {x:g},{y:g},{w:g},{h:g}")
        out["clip_rectangle"] = (x, y, w, h)
    if args.no_fill_holes:
        out["fill_holes"] = False
    return out


def _apply(cfg, overrides: dict) -> None:
    """Sets the overrides on the configuration; a fixed OutputExtent keeps its millimetres at a new spacing."""
    import numpy as np

    if "spacing" in overrides and cfg.output_extent is not None:
        old = np.repeat(np.asarray(cfg.options["spacing"], float), 2)
        new = np.repeat(np.asarray(overrides["spacing"], float), 2)
        cfg.output_extent = np.round(cfg.output_extent * old / new).astype(int)
    for key in ("spacing", "interpolation", "compounding", "clip_rectangle"):
        if key in overrides:
            cfg.options[key] = overrides[key]
    if overrides.get("fill_holes") is False:
        cfg.hole_filling = []
