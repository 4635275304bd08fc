"""``echovox demo``: the main job on built-in data (see the README)."""

from __future__ import annotations

import argparse

from ._common import FAILED, CliError, add_command, finite_float, positive_int, writable_folder


def _count(text: str) -> int:
    value = int(text) if text.strip().lstrip("-").isdigit() else -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a whole number of frames (0 skips the part), got {text!r}")
    return value


def add_parser(sub: "argparse._SubParsersAction") -> None:
    """Adds ``demo`` to the subcommands."""
    p = add_command(
        sub,
        "demo",
        "simulate, reconstruct and track on built-in data, and check the results against the truth",
        "Simulate a tracked freehand sweep over a built-in bone phantom and reconstruct it; simulate a 26-transducer "
        "A-mode brace on a bone swinging in it and track the bone from the RF files; render an ArUco dodecahedron "
        "through a distorting webcam and track it; print each part's error against the simulated truth and write "
        "overview.png.",
        "echovox demo --output-dir echovox-demo",
    )
    p.add_argument("--output-dir", default="echovox-demo", help="where to write everything (default ./echovox-demo)")
    p.add_argument("--frames", type=positive_int, default=120, help="frames in the sweep (default 120)")
    p.add_argument("--spacing", type=finite_float, default=0.4, help="voxel size in mm (default 0.4)")
    p.add_argument("--threads", type=positive_int, help="worker threads (default all cores)")
    p.add_argument(
        "--amode-frames", type=_count, default=300, help="frames of the A-mode tracking part (default 300; 0 skips it)"
    )
    p.add_argument(
        "--tracking-frames",
        type=_count,
        default=90,
        help="camera frames of the optical (ArUco) tracking part (default 90; 0 skips it)",
    )
    p.add_argument("--quiet", action="store_true", help="print nothing")


def run(args: "argparse.Namespace") -> int:
    """Runs the demo's parts and writes the overview picture; returns the exit status."""
    import time

    from ..demo import run_amode_demo, run_demo, run_tracking_demo
    from ..demo.overview import write_overview

    if not args.spacing > 0:
        raise CliError(f"--spacing must be > 0 mm, got {args.spacing}")
    out = writable_folder(args.output_dir, "--output-dir")
    start = time.perf_counter()
    results = {"sweep": run_demo(out, frames=args.frames, spacing=args.spacing, threads=args.threads, quiet=args.quiet)}
    if args.amode_frames > 0:
        results["amode"] = run_amode_demo(out, frames=args.amode_frames, quiet=args.quiet)
    if args.tracking_frames > 0:
        results["tracking"] = run_tracking_demo(out, frames=args.tracking_frames, quiet=args.quiet)
    picture = write_overview(out, results)
    if not args.quiet:
        print(f"wrote {picture}; the demo took {time.perf_counter() - start:.1f} s")
    broken = _self_check(results)
    if broken:
        raise CliError(
            "the demo's self-check failed: " + "; ".join(broken) + " (its outputs are in "
            f"{out}; a coarser --spacing or more --frames gives each part data to measure)",
            FAILED,
        )
    return 0


#: each part's figures that must be finite numbers for the demo to pass
_CHECKED = {
    "sweep": ("surface_median_mm", "surface_p95_mm"),
    "amode": ("error_median_mm", "rotation_median_deg"),
    "tracking": ("position_median_mm",),
}


def _self_check(results: dict) -> list[str]:
    """The parts whose error is NaN or missing, named with the figure at fault."""
    import math

    broken = []
    for part, keys in _CHECKED.items():
        if part not in results:
            continue
        figures = results[part]
        if part == "tracking":  # one row of figures per method
            figures = next((v for v in figures.values() if isinstance(v, dict)), {})
        for k in keys:
            v = figures.get(k)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                what = "missing" if v is None else f"{v}"
                extra = f" over {figures.get('surface_columns', 0)} columns" if part == "sweep" else ""
                broken.append(f"the {part} part's {k} is {what}{extra}")
    return broken
