"""``echovox batch``: many recordings through one task on Dask."""

from __future__ import annotations

import argparse
import json
import re

from ..io.atomic import write_text
from ._common import FAILED, CliError, add_command, finite_float, input_file, writable_folder


def add_parser(sub: "argparse._SubParsersAction") -> None:
    """Adds ``batch`` to the subcommands."""
    p = add_command(
        sub,
        "batch",
        "run many recordings through reconstruct, amode-track, track or calibrate on Dask",
        "Run each input recording as one Dask task (a LocalCluster of worker processes by default, an existing "
        "cluster with --scheduler), with a progress bar over recordings and a summary table. Resumable: an input "
        "whose outputs are complete is skipped; outputs are written atomically; a failing recording is reported "
        "with its reason while the others finish (exit status 1 if any failed). The summary is also written as "
        "batch-<task>.json in the output folder.",
        "echovox batch reconstruct --inputs 'sweeps/*.igs.mha' --output-dir volumes "
        "--config-file recon.xml --workers 2",
    )
    p.add_argument("task", choices=("reconstruct", "amode-track", "track", "calibrate"))
    p.add_argument(
        "--procedure-args",
        nargs=argparse.REMAINDER,
        default=[],
        metavar="ARGS",
        help="calibrate --procedure probe | hand-eye | temporal | extrinsics: the rest of the line is that command's "
        "own arguments, as `echovox calibrate PROCEDURE RECORDING ARGS` takes them (each recording goes where the "
        "command takes its sequence; temporal: the tracker and video streams in one sequence); give it last",
    )
    p.add_argument("--inputs", nargs="+", required=True, help="recordings, or a quoted glob pattern")
    p.add_argument("--output-dir", required=True, help="where the outputs go (made if needed)")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler (default: a LocalCluster)")
    p.add_argument(
        "--workers", type=int, help="LocalCluster worker processes (default: one per core; 0: one after the other here)"
    )
    p.add_argument("--config-file", help="reconstruct: the PLUS configuration (VolumeReconstruction)")
    p.add_argument("--image-to-reference-transform", help="reconstruct: the chain to use (default the config's)")
    p.add_argument("--brace", help="amode-track: brace geometry")
    p.add_argument("--geometry", help="amode-track: nominal geometry for an .ini brace")
    p.add_argument("--mesh", help="amode-track: bone model")
    p.add_argument("--init-bone-to-brace", help="amode-track: initial BoneToBrace (4x4 text)")
    p.add_argument("--offset", type=finite_float, default=0.0, help="amode-track: mm added to every depth")
    p.add_argument("--camera", help="track: camera calibration")
    p.add_argument("--rig", action="append", help="track: marker rig JSON (repeat for several)")
    p.add_argument(
        "--procedure",
        dest="calibration",  # not "procedure": that names a command's subcommand in its messages
        choices=("pivot", "probe", "hand-eye", "temporal", "extrinsics"),
        default="pivot",
        help="calibrate: which calibration (default pivot); for extrinsics each input is a session's folder holding "
        "left*.png / right*.png pairs and board_poses.txt",
    )
    p.add_argument("--transform", help="calibrate: the pivoting tool's transform (default the first)")
    p.add_argument("--method", choices=("algebraic", "sphere"), default="algebraic", help="calibrate: pivot method")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


#: the batch tasks' option names and the flags that give them
_FLAGS = {
    "config": "--config-file",
    "image_to_reference": "--image-to-reference-transform",
    "brace": "--brace",
    "geometry": "--geometry",
    "mesh": "--mesh",
    "init": "--init-bone-to-brace",
    "offset": "--offset",
    "camera": "--camera",
    "rigs": "--rig",
    "transform": "--transform",
    "method": "--method",
}


def run(args: "argparse.Namespace") -> int:
    """Runs the batch; returns 0 when every recording succeeded, 1 otherwise."""
    from ..batch import run as run_batch
    from ..batch.tasks import TASKS

    options = {
        "reconstruct": lambda: {
            "config": args.config_file and str(input_file(args.config_file, "the config file")),
            "image_to_reference": args.image_to_reference_transform,
        },
        "amode-track": lambda: {
            "brace": args.brace,
            "geometry": args.geometry,
            "mesh": args.mesh,
            "init": args.init_bone_to_brace,
            "offset": args.offset,
        },
        "track": lambda: {"camera": args.camera, "rigs": args.rig},
        "calibrate": lambda: {"transform": args.transform, "method": args.method},
    }[args.task]()
    task = args.task
    if args.task == "calibrate" and args.calibration != "pivot":
        from .batch_procedures import CALIBRATIONS

        task, options = CALIBRATIONS[args.calibration], {"args": list(args.procedure_args)}
    elif args.procedure_args:
        raise CliError(
            f"batch {args.task} takes no --procedure-args"
            + (
                " (they are for calibrate --procedure probe | hand-eye | temporal | extrinsics)"
                if args.task == "calibrate"
                else ""
            )
        )
    try:  # the task's options, named by their flags, before anything is made
        (TASKS[task] if isinstance(task, str) else task).check(options)
    except (ValueError, FileNotFoundError) as exc:
        message = str(exc)
        for key, flag in _FLAGS.items():
            message = re.sub(rf"(?<![-\w]){key}\b", flag, message)
        raise CliError(message.replace("the task needs", f"batch {args.task} needs")) from None
    out = writable_folder(args.output_dir, "--output-dir")
    inputs = args.inputs[0] if len(args.inputs) == 1 and any(c in args.inputs[0] for c in "*?[") else args.inputs
    if args.workers is not None and args.workers < 0:
        raise CliError(f"--workers must be >= 0, got {args.workers}")
    result = run_batch(
        task, inputs, out, options, scheduler=args.scheduler, workers=args.workers, progress=not args.quiet
    )
    print(result.table())
    counts = {s: sum(r["status"] == s for r in result.rows) for s in ("done", "skipped", "failed")}
    where = f"{result.workers} Dask workers" if result.workers else "this process"
    print(
        f"batch {args.task}: {len(result.rows)} recordings in {result.seconds:.1f} s on {where}: "
        + ", ".join(f"{n} {s}" for s, n in counts.items() if n)
    )
    write_text(
        out / f"batch-{result.task}.json",
        json.dumps(
            {"task": result.task, "seconds": result.seconds, "workers": result.workers, "rows": result.rows},
            indent=2,
            default=str,
        )
        + "\n",
    )
    return FAILED if result.failed else 0
