"""``echovox calibrate extrinsics``: TrackerToCamera of a stereo (RGB-D) camera from a tracked
chessboard seen by both of its cameras."""

from __future__ import annotations

import argparse

import numpy as np

from ._common import CliError, fail_on_verdict, input_file, matrix_text, output_file, print_verdict, write_json, numbers


def _board(words) -> tuple[int, int, float]:
    cols, rows, square = numbers(words, 3, "--board", "columns,rows,square (inner corners per row, per column; mm)")
    if cols != int(cols) or rows != int(rows) or cols < 2 or rows < 2 or not square > 0:
        raise CliError(f"--board needs whole numbers of inner corners (2 or more) and a square > 0 mm, got {words}")
    return int(cols), int(rows), float(square)


def add(procedures) -> None:
    p = procedures.add_parser(
        "extrinsics",
        help="TrackerToCamera from a tracked chessboard seen in stereo",
        description="Co-calibration of a stereo or RGB-D camera with a tracker: the chessboard's inner "
        "corners found in both images (numbered from the board's black corner), "
        "triangulated, and registered (Horn) to the same corners placed by the board's "
        "tracked pose. Several viewpoints: give --left, --right and --board-poses lines in "
        "the same order.",
        epilog="example: echovox calibrate extrinsics --left-camera left.yml --right-camera right.yml "
        "--left-to-right stereo.txt --left l0.png l1.png --right r0.png r1.png --board 9,6,25 "
        "--board-poses board.txt --drop-rows 3 --report extrinsics.json",
    )
    p.add_argument("--left-camera", required=True, help="the left camera's calibration (OpenCV .yml / .json)")
    p.add_argument("--right-camera", required=True, help="the right camera's calibration")
    p.add_argument("--left-to-right", required=True, help="text file with the 4x4 LeftToRight transform (mm)")
    p.add_argument("--left", nargs="+", required=True, help="left images (PNG, JPEG), one per viewpoint")
    p.add_argument("--right", nargs="+", required=True, help="right images, in the same order")
    p.add_argument(
        "--board",
        nargs="+",
        required=True,
        metavar="COLS,ROWS,MM",
        help="inner corners per row and column, and the square's size in mm, e.g. 9,6,25",
    )
    p.add_argument("--board-poses", required=True, help="text file of BoardToTracker poses, one a line per viewpoint")
    p.add_argument("--drop-rows", type=int, default=0, help="leave out this many corner rows farthest from the camera")
    p.add_argument(
        "--weights", choices=("uniform", "depth"), default="uniform", help="weight corners equally or by 1/z^4"
    )
    p.add_argument("--report", help="write a JSON report (inputs, TrackerToCamera, per-corner residuals)")


def _image(path: str):
    import cv2

    p = input_file(path, "image")
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise CliError(f"image {p}: not an image OpenCV can read")
    return img


def run(args: "argparse.Namespace") -> int:
    from .. import io
    from ..calibration import chessboard_extrinsics
    from ..tracking import Camera, StereoCamera

    args.board = _board(args.board)
    report = output_file(args.report, "--report", (".json",)) if args.report else None
    if len(args.left) != len(args.right):
        raise CliError(f"{len(args.left)} left and {len(args.right)} right images: they must pair up")
    left_cam = Camera.read(input_file(args.left_camera, "--left-camera"))
    right_cam = Camera.read(input_file(args.right_camera, "--right-camera"))
    l2r = io.read_poses(input_file(args.left_to_right, "--left-to-right"))
    if len(l2r) != 1:
        raise CliError(f"--left-to-right {args.left_to_right} holds {len(l2r)} poses; one is needed")
    poses = io.read_poses(input_file(args.board_poses, "--board-poses"))
    if len(poses) != len(args.left):
        raise CliError(f"--board-poses holds {len(poses)} poses for {len(args.left)} viewpoints")
    stereo = StereoCamera(left_cam, right_cam, l2r[0])
    lefts, rights = [_image(p) for p in args.left], [_image(p) for p in args.right]
    r = chessboard_extrinsics(stereo, lefts, rights, args.board, poses, drop_rows=args.drop_rows, weights=args.weights)
    print(
        f"{len(lefts)} viewpoint(s), {len(r.residuals)} corners used"
        + (f" ({args.drop_rows} far rows left out each)" if args.drop_rows else "")
    )
    if r.verdict.failed and report is not None:
        write_json(report, {"procedure": "extrinsics", "verdict": r.verdict.as_dict()})
    fail_on_verdict(r.verdict, "the extrinsic calibration")
    print("TrackerToCamera (mm):")
    print(matrix_text(r.tracker_to_camera))
    print(f"corner residuals: RMS {r.rms:.3f} mm, median {np.median(r.residuals):.3f}, max {r.residuals.max():.3f}")
    print_verdict(r.verdict)
    if report is not None:
        write_json(
            report,
            {
                "procedure": "extrinsics",
                "inputs": {
                    "left": args.left,
                    "right": args.right,
                    "board": list(args.board),
                    "drop_rows": args.drop_rows,
                    "weights": args.weights,
                },
                "result": {"tracker_to_camera": r.tracker_to_camera.tolist(), "rms_mm": r.rms},
                "rows_used": r.rows_used,
                "numbering_reversed": r.reversed,
                "residuals_mm": [{"view": int(v), "mm": float(e)} for v, e in zip(r.views, r.residuals)],
                "verdict": r.verdict.as_dict(),
            },
        )
    return 0
