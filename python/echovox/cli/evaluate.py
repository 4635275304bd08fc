"""``echovox evaluate``: accuracy figures of a registration or a reconstruction. ``mesh``: the
distances between two surfaces (optionally after aligning one onto the other by ICP). ``depth``:
the visible-surface error (VBSE) of a measured depth image against the depth map of a posed
model."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..io.atomic import atomic_path

from ._common import (
    CliError,
    Parser,
    add_command,
    finite_float,
    input_file,
    matrix_text,
    numbers,
    output_file,
    read_pose,
    write_json,
)


def add_parser(sub: "argparse._SubParsersAction") -> None:
    """Adds ``evaluate`` and its procedures to the subcommands."""
    p = add_command(
        sub,
        "evaluate",
        "accuracy of registrations and reconstructions (mesh distances, depth-map VBSE, a mass's surface)",
        "Evaluate a result. mesh: the symmetric surface distances between two meshes (every vertex of each to "
        "the exact closest point of the other), optionally after ICP of the first onto the second. depth: the "
        "visible-surface error of a measured 16-bit depth image against the depth map rendered from a model "
        "posed in the camera. mass: a mass's surface from a tracked sweep (segmented in each frame, compounded, "
        "meshed), compared with a reference mesh.",
        "echovox evaluate mesh reconstructed.stl ct.stl --register --report mesh.json",
    )
    procedures = p.add_subparsers(dest="procedure", required=True, metavar="PROCEDURE", parser_class=Parser)
    m = procedures.add_parser(
        "mesh",
        help="surface distances between two meshes",
        description="Distances from every vertex of each mesh to the other surface (exact closest points): "
        "mean, RMSE, Hausdorff and percentiles, both ways and together.",
        epilog="example: echovox evaluate mesh mass.stl ct_mass.stl --register --report mass.json",
    )
    m.add_argument("moving", help="the mesh evaluated (STL, PLY or OBJ), e.g. a reconstructed surface")
    m.add_argument("reference", help="the reference mesh (STL, PLY or OBJ), e.g. from CT")
    m.add_argument(
        "--register", action="store_true", help="align the first onto the reference by ICP first (from --init)"
    )
    m.add_argument("--init", help="4x4 MovingToReference start for --register (text or .npy; default identity)")
    m.add_argument(
        "--max-distance", type=finite_float, default=10.0, help="ICP's pairing distance for --register, mm (default 10)"
    )
    m.add_argument("--report", help="write a JSON report")
    m.add_argument("--distances", help="write each vertex's distance (.npz: distances_ab, distances_ba)")
    m.add_argument(
        "--plot",
        help="write a histogram of the distances (.png, .pdf, .svg; needs matplotlib: pip install echovox[plots])",
    )
    d = procedures.add_parser(
        "depth",
        help="VBSE of a measured depth image against a posed model",
        description="Renders the model posed by --pose (ModelToCamera) through the camera and compares the "
        "measured depth image with it over the pixels valid in both: the median absolute "
        "difference (VBSE), mean, RMSE, bias and percentiles.",
        epilog="example: echovox evaluate depth frame0001_depth.png --camera camera.yml --model L3.stl "
        "--pose L3_to_camera.txt --depth-scale 1 --report vbse.json",
    )
    d.add_argument("depth", help="16-bit depth PNG as the sensor wrote it (0: no depth)")
    d.add_argument("--camera", required=True, help="the depth camera's calibration (OpenCV YAML/JSON/XML)")
    d.add_argument(
        "--model", required=True, action="append", help="a model mesh (STL, PLY or OBJ); repeat with --pose for several"
    )
    d.add_argument(
        "--pose", required=True, action="append", help="its 4x4 ModelToCamera in mm (text or .npy), one per --model"
    )
    d.add_argument(
        "--depth-scale", type=finite_float, default=1.0, help="mm per depth unit (default 1: RealSense D400)"
    )
    d.add_argument("--max-depth", type=finite_float, help="leave out surfaces farther than this, mm")
    d.add_argument("--report", help="write a JSON report")
    d.add_argument("--error-image", help="write the signed error (measured - rendered, mm) as .npy")
    d.add_argument(
        "--plot",
        help="write the signed error as a figure (.png, .pdf, .svg; needs matplotlib: pip install echovox[plots])",
    )
    s = procedures.add_parser(
        "mass",
        help="a mass's surface from a tracked sweep (segment, compound, mesh)",
        description="Segments the mass in every frame of a tracked PLUS sequence, compounds the masks into a "
        "volume through ImageToReference (the sequence's transforms and --image-to-probe), extracts "
        "its surface and writes it; with --reference-mesh, aligns it by ICP to that mesh and reports "
        "the distances (seed 001's RMSE).",
        epilog="example: echovox evaluate mass sweep.igs.mha --image-to-probe ImageToProbe.txt --roi 20,40,160,140 "
        "--output-mesh mass.stl --reference-mesh ct_mass.stl --report mass.json",
    )
    s.add_argument(
        "sequence", help="tracked PLUS sequence (.igs.mha / .igs.nrrd) with ProbeToTracker and ReferenceToTracker"
    )
    s.add_argument("--image-to-probe", required=True, help="the probe calibration's 4x4 ImageToProbe (text or .npy)")
    s.add_argument("--reference", default="Reference", help="the frame the mesh is built in (default Reference)")
    s.add_argument(
        "--roi",
        nargs="+",
        metavar="X,Y,W,H",
        help="search rectangle x,y,width,height in pixels (default the whole frame)",
    )
    s.add_argument(
        "--polarity", choices=("bright", "dark"), default="bright", help="the mass echoes more (bright) or less (dark)"
    )
    s.add_argument("--spacing", type=finite_float, default=0.5, help="voxel size, mm (default 0.5)")
    s.add_argument(
        "--compounding",
        choices=("mean", "max"),
        default="mean",
        help="mean (default: the fraction of mask pixels per voxel, an unbiased surface) or max (seed 001's label "
        "volume)",
    )
    s.add_argument("--smooth", type=int, default=10, help="Taubin smoothing steps (default 10)")
    s.add_argument(
        "--method",
        choices=("refined", "otsu"),
        default="refined",
        help="refined: echovox's segmentation (default); otsu: the plain baseline (Otsu in the roi, the component "
        "nearest its centre)",
    )
    s.add_argument(
        "--compression",
        type=_compression,
        default="auto",
        help="how the grey levels relate to the echo: auto (judged from the speckle, default), none, amplitude (the "
        "envelope "
        "shown linearly) or the log compression's dynamic range in dB",
    )
    s.add_argument(
        "--min-contrast",
        type=finite_float,
        default=1.5,
        help="frames whose blob has less contrast do not see the mass (default 1.5)",
    )
    s.add_argument("--output-mesh", help="write the mass's surface here (.stl, .ply or .obj; required)")
    s.add_argument("--mesh", help=argparse.SUPPRESS)  # the output's old name: refused with the new one
    s.add_argument("--reference-mesh", help="a mesh of the true mass (e.g. from CT) to align to and compare with")
    s.add_argument("--report", help="write a JSON report")
    s.add_argument("--quiet", action="store_true", help="no progress bar")


def _compression(text: str) -> "str | float":
    if text in ("auto", "none", "amplitude"):
        return text
    try:
        db = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected auto, none, amplitude or a dynamic range in dB, got {text!r}"
        ) from None
    if not 0 < db <= 200:
        raise argparse.ArgumentTypeError(f"a dynamic range must be in (0, 200] dB, got {text}")
    return db


def _mesh(args: "argparse.Namespace") -> int:
    from .. import io
    from ..evaluation import mesh_distance, register_meshes

    moving = io.read_mesh(input_file(args.moving, "the mesh"))
    reference = io.read_mesh(input_file(args.reference, "the reference mesh"))
    report = output_file(args.report, "--report", (".json",)) if args.report else None
    distances = output_file(args.distances, "--distances", (".npz",)) if args.distances else None
    plot = _plot_path(args.plot)
    if args.init and not args.register:
        raise CliError("--init is the start of --register; add --register")
    if not args.max_distance > 0:
        raise CliError(f"--max-distance must be > 0 mm, got {args.max_distance}")
    doc = {"moving": str(args.moving), "reference": str(args.reference)}
    if args.register:
        init = read_pose(args.init) if args.init else np.eye(4)
        r = register_meshes(moving, reference, init=init, max_distance=args.max_distance)
        result, transform = r.distance, r.transform
        doc["registration"] = {
            "moving_to_reference": transform.tolist(),
            "iterations": r.icp.iterations,
            "stop": r.icp.stop,
            "rms_surface_mm": r.icp.rms_surface,
        }
        print(f"MovingToReference after ICP ({r.icp.iterations} iterations, {r.icp.stop}):\n{matrix_text(transform)}")
    else:
        result = mesh_distance(moving, reference)
    fields = ("mean", "rmse", "hausdorff", "mean_ab", "mean_ba", "rmse_ab", "rmse_ba", "hausdorff_ab", "hausdorff_ba")
    doc["distances_mm"] = {k: getattr(result, k) for k in fields} | {
        "percentiles": {str(p): v for p, v in result.percentiles.items()}
    }
    print(
        f"surface distance: mean {result.mean:.4f} mm, RMSE {result.rmse:.4f} mm, Hausdorff {result.hausdorff:.4f} mm "
        f"({len(result.distances_ab)} + {len(result.distances_ba)} vertices)"
    )
    if distances:
        with atomic_path(distances) as tmp:
            np.savez(tmp, distances_ab=result.distances_ab, distances_ba=result.distances_ba)
        print(f"wrote {distances}")
    if plot:
        from ..evaluation import plot_distances

        plot_distances(
            plot,
            result.distances_ab,
            result.distances_ba,
            title=f"{Path(args.moving).name} and {Path(args.reference).name}",
        )
        print(f"wrote {plot}")
    if report:
        write_json(report, doc)
    return 0


def _plot_path(text: str | None):
    """The figure's path, checked before any work (and matplotlib with it)."""
    if text is None:
        return None
    path = output_file(text, "--plot", (".png", ".pdf", ".svg"))
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise CliError("--plot needs matplotlib: pip install echovox[plots]") from None
    return path


def _depth(args: "argparse.Namespace") -> int:
    from .. import io
    from ..evaluation import render_depth, surface_error
    from ..registration import SurfaceModel
    from ..tracking import Camera

    if len(args.model) != len(args.pose):
        raise CliError(f"give one --pose per --model (got {len(args.model)} models and {len(args.pose)} poses)")
    if not args.depth_scale > 0:
        raise CliError(f"--depth-scale must be > 0 mm per unit, got {args.depth_scale}")
    if args.max_depth is not None and not args.max_depth > 0:
        raise CliError(f"--max-depth must be > 0 mm, got {args.max_depth}")
    measured = io.read_depth_png(input_file(args.depth, "the depth image"), args.depth_scale)
    camera = Camera.read(input_file(args.camera, "the camera file"), size=(measured.shape[1], measured.shape[0]))
    if camera.size != (measured.shape[1], measured.shape[0]):
        raise CliError(
            f"the depth image is {measured.shape[1]} x {measured.shape[0]} px but the camera's images are "
            f"{camera.size[0]} x {camera.size[1]}"
        )
    report = output_file(args.report, "--report", (".json",)) if args.report else None
    error_image = output_file(args.error_image, "--error-image", (".npy",)) if args.error_image else None
    plot = _plot_path(args.plot)
    targets = [
        (SurfaceModel.from_file(input_file(m, "the model"), band=None), read_pose(p))
        for m, p in zip(args.model, args.pose)
    ]
    rendered = render_depth(camera, targets, max_depth=args.max_depth)
    e = surface_error(measured, rendered)
    print(
        f"VBSE {e.vbse:.3f} mm over {e.valid_both} pixels valid in both ({e.valid_measured} measured, "
        f"{e.valid_rendered} rendered); "
        f"mean {e.mean:.3f} mm, RMSE {e.rmse:.3f} mm, bias {e.bias:+.3f} mm"
    )
    if error_image:
        with atomic_path(error_image) as tmp:
            np.save(tmp, e.signed)
        print(f"wrote {error_image}")
    if plot:
        from ..evaluation import plot_depth_error

        plot_depth_error(plot, e.signed, title=f"{Path(args.depth).name}: VBSE {e.vbse:.2f} mm")
        print(f"wrote {plot}")
    if report:
        write_json(
            report,
            {
                "depth": str(args.depth),
                "camera": str(args.camera),
                "models": [str(m) for m in args.model],
                "depth_scale_mm": args.depth_scale,
                "vbse_mm": e.vbse,
                "mean_mm": e.mean,
                "rmse_mm": e.rmse,
                "bias_mm": e.bias,
                "percentiles_mm": {str(p): v for p, v in e.percentiles.items()},
                "valid_measured": e.valid_measured,
                "valid_rendered": e.valid_rendered,
                "valid_both": e.valid_both,
            },
        )
    return 0


def _roi(words):
    if words is None:
        return None
    x, y, w, h = numbers(words, 4, "--roi", "x,y,width,height in pixels", int)
    return x, y, w, h


def _mass(args: "argparse.Namespace") -> int:
    from .. import io
    from ..evaluation import mass_mesh, mesh_distance, register_meshes
    from ..repository import TransformRepository
    from ._common import ProgressBar

    path = input_file(args.sequence, "the sequence")
    if args.mesh is not None:
        raise CliError(
            f"the mass's surface is an output: write it with --output-mesh {args.mesh} (--mesh names inputs)"
        )
    if args.output_mesh is None:
        raise CliError("--output-mesh is required: the file the mass's surface is written to (.stl, .ply or .obj)")
    mesh_path = output_file(args.output_mesh, "--output-mesh", (".stl", ".ply", ".obj"))
    report = output_file(args.report, "--report", (".json",)) if args.report else None
    roi = _roi(args.roi)
    if not args.spacing > 0:
        raise CliError(f"--spacing must be > 0 mm, got {args.spacing}")
    if args.smooth < 0:
        raise CliError(f"--smooth must be >= 0 steps, got {args.smooth}")
    reference_path = input_file(args.reference_mesh, "--reference-mesh") if args.reference_mesh else None
    image_to_probe = read_pose(args.image_to_probe)
    reference = io.read_mesh(reference_path) if reference_path else None
    seq = io.read_sequence(path)
    repo = TransformRepository()
    repo.set_from_sequence(seq)
    repo.set("ImageToProbe", image_to_probe)
    i2r, valid = repo.get(f"ImageTo{args.reference}")
    with ProgressBar("segment", quiet=args.quiet) as bar:
        found = mass_mesh(
            seq.images,
            i2r,
            valid,
            roi=roi,
            polarity=args.polarity,
            spacing=args.spacing,
            compounding=args.compounding,
            smooth=args.smooth,
            min_contrast=args.min_contrast,
            method=args.method,
            compression=args.compression,
            progress=lambda i: bar(i, len(seq.images)),
        )
    io.write_mesh(mesh_path, found.mesh)
    missed = (
        f" ({found.frames_left_out} missing it between frames that saw it left out)" if found.frames_left_out else ""
    )
    print(
        f"the mass in {found.frames_with_mass} of {len(seq.images)} frames{missed}; its surface: "
        f"{len(found.mesh.faces)} triangles; wrote {mesh_path}"
    )
    doc = {
        "sequence": str(path),
        "frames": len(seq.images),
        "frames_with_mass": found.frames_with_mass,
        "frames_left_out": found.frames_left_out,
        "method": args.method,
        "compression": args.compression,
        "mesh": str(mesh_path),
        "triangles": len(found.mesh.faces),
        "spacing_mm": args.spacing,
        "compounding": args.compounding,
    }
    if reference is not None:
        before = mesh_distance(found.mesh, reference)
        aligned = register_meshes(found.mesh, reference, max_distance=max(5.0, 2 * before.hausdorff))
        doc |= {
            "rmse_mm": before.rmse,
            "rmse_after_icp_mm": aligned.distance.rmse,
            "hausdorff_after_icp_mm": aligned.distance.hausdorff,
            "mass_to_reference_after_icp": aligned.transform.tolist(),
        }
        print(
            f"against {args.reference_mesh}: RMSE {before.rmse:.3f} mm, after ICP {aligned.distance.rmse:.3f} mm "
            f"(Hausdorff {aligned.distance.hausdorff:.3f} mm)"
        )
    if report:
        write_json(report, doc)
    return 0


def run(args: "argparse.Namespace") -> int:
    """Runs the procedure asked for; returns the exit status."""
    return {"mesh": _mesh, "depth": _depth, "mass": _mass}[args.procedure](args)
