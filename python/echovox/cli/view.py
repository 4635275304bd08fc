"""``echovox view``: a volume, a tracked sequence or a mesh as a picture (PNG) or one page (HTML)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._common import CliError, add_command, input_file, numbers, output_file, positive_int

_MESHES = (".stl", ".ply", ".obj")


def add_parser(sub: "argparse._SubParsersAction") -> None:
    """Adds ``view`` to the subcommands."""
    p = add_command(
        sub,
        "view",
        "look at a volume, a tracked sequence or a mesh (PNG, or one HTML page with sliders)",
        "A volume as axial, coronal and sagittal slices through a point (the centre by default) and a "
        "maximum-intensity projection, with millimetre axes, orientation letters, a scale bar and a colour bar; "
        "a tracked sequence as a strip of frames and the probe's path; a mesh where it cuts the three planes "
        "(alone, or over a volume's slices with --mesh). PNG by default (needs matplotlib: the plots extra); "
        "--html writes one self-contained page with a slider through each axis, which works offline.",
        "echovox view volume.nrrd --html --output volume.html",
    )
    p.add_argument(
        "input", help="a volume (.mha / .mhd / .nrrd), a tracked sequence (.igs.mha ...) or a mesh (.stl ...)"
    )
    p.add_argument(
        "--output", help="the picture (.png) or page (.html); default <input name>.png / .html in the working folder"
    )
    p.add_argument("--html", action="store_true", help="write an HTML page with sliders instead of a PNG")
    p.add_argument(
        "--point",
        nargs="+",
        metavar="X,Y,Z",
        help="the slices' point x,y,z in mm (default the volume's or mesh's centre)",
    )
    p.add_argument(
        "--window",
        nargs="+",
        metavar="LOW,HIGH",
        help="the colour map's low,high voxel values (default the values' range)",
    )
    p.add_argument("--mesh", help="a mesh (.stl / .ply / .obj, mm) to draw over a volume's slices")
    p.add_argument(
        "--frames", type=positive_int, default=6, help="frames in a sequence's strip (default 6, at most 12)"
    )
    p.add_argument("--transform", help="the sequence's transform whose path is drawn (default ProbeToTracker)")


def _kind(path: Path) -> str:
    from .. import io

    name = path.name.lower()
    if name.endswith(_MESHES):
        return "mesh"
    try:
        return "volume" if io.is_volume_file(path) else "sequence"
    except io.FormatError:
        raise
    except (OSError, ValueError) as exc:
        raise CliError(f"{path}: cannot tell a volume from a sequence ({exc})") from None


def run(args: "argparse.Namespace") -> int:
    """Draws the input; returns the exit status."""
    from .. import io, view

    src = input_file(args.input, "the input")
    kind = _kind(src)
    point = numbers(args.point, 3, "--point", "x,y,z in mm") if args.point else None
    window = numbers(args.window, 2, "--window", "low,high") if args.window else None
    if window is not None and not window[1] > window[0]:
        raise CliError(f"--window needs low < high, got {args.window}")
    mesh_path = input_file(args.mesh, "--mesh") if args.mesh else None
    if mesh_path is not None and kind != "volume":
        raise CliError("--mesh is drawn over a volume's slices: the input must be a volume")
    if args.frames > 12:
        raise CliError(f"--frames must be at most 12, got {args.frames}")
    suffix = ".html" if args.html else ".png"
    default = Path(src.name.split(".")[0] + suffix)
    out = output_file(args.output or default, "--output", (suffix,))
    if args.html and kind == "mesh":
        raise CliError("--html draws volumes and sequences; a mesh alone is drawn as a PNG (or give it with --mesh)")
    if kind == "volume":
        vol = io.read_volume(src)
        if args.html:
            view.html_page(vol, out, point=point, window=window, title=src.name)
        else:
            mesh = io.read_mesh(mesh_path) if mesh_path else None
            view.slices(vol, point=point, window=window, mesh=mesh, output=out, title=src.name)
    elif kind == "sequence":
        seq = io.read_sequence(src)
        if args.html:
            if seq.images.ndim < 3 or 0 in seq.images.shape[1:3]:
                raise CliError(f"{src} holds no images to page through")
            frames = io.Volume(
                seq.images if seq.images.ndim == 3 else seq.images[..., :3].mean(axis=3), [0, 0, 0], [1, 1, 1]
            )
            view.html_page(frames, out, window=window, title=f"{src.name}: frames (k)", letters=False, unit="px")
        else:
            view.sequence(seq, frames=args.frames, transform=args.transform, output=out)
    else:
        view.mesh(io.read_mesh(src), point=point, output=out)
    print(f"wrote {out}")
    return 0
