"""Every subcommand over a table of bad inputs: one line on stderr, ``echovox <command>: error:
...``, exit status 2 for bad usage or input and 1 for a failure while running, no traceback;
outputs checked before any work starts."""

import subprocess
import sys

import numpy as np
import pytest

import echovox as ev
from echovox.cli import main
from echovox.demo import sample_bone, sample_sequence


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli-inputs")
    ev.io.write_sequence(d / "seq.igs.mha", sample_sequence(frames=6, width=16, height=12))
    ev.io.write_volume(d / "vol.nrrd", ev.io.Volume(np.zeros((3, 4, 5), np.uint8), (0, 0, 0), (1, 1, 1)))
    ev.tracking.Camera([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]], [0.0] * 5, (640, 480)).write(d / "camera.yml")
    ev.tracking.MarkerRig.single(0, 50.0, "DICT_4X4_50", name="tag").to_json(d / "rig.json")
    import trimesh

    v, f = sample_bone(length=60.0, sections=20, around=16)
    trimesh.Trimesh(v, f, process=False).export(d / "bone.stl")
    model = ev.SurfaceModel.from_file(d / "bone.stl")
    brace, bone_to_brace = ev.amode.brace_on_bone(model, n=8, seed=1)
    brace.to_json(d / "brace.json")
    np.savetxt(d / "init.txt", bone_to_brace)
    (d / "rf").mkdir()
    ev.io.write_depth_png(d / "depth.png", np.full((480, 640), 500.0))
    ev.io.write_depth_png(d / "small_depth.png", np.full((48, 64), 500.0))
    ev.io.write_png(d / "grey.png", np.zeros((4, 4), np.uint8))
    (d / "bad.mha").write_text("NDims = 3\nDimSize = 1e308 2 3\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n")
    (d / "bad.xml").write_text("<PlusConfiguration><VolumeReconstruction ")
    (d / "bad.json").write_text('{"transducers": [1, 2')
    (d / "bad.ini").write_text("[Transducer 1]\nWindow = abc\n")
    (d / "bad.yml").write_text("camera_matrix: [1, 2\n  bad: : :\n")
    (d / "fifteen.txt").write_text(" ".join(["1"] * 15))
    (d / "notes.txt").write_text("not a sequence\n")
    (d / "afile").write_text("a file where a folder should be\n")
    still = sample_sequence(frames=6, width=4, height=3)  # a pointer that only translates: no pivot
    still.transforms = {"StylusToTracker": np.stack([np.eye(4)] * 6)}
    still.transforms["StylusToTracker"][:, 0, 3] = np.arange(6.0)
    still.transform_valid = {"StylusToTracker": np.ones(6, bool)}
    ev.io.write_sequence(d / "still.igs.mha", still)
    (d / "nophantom.xml").write_text("<PlusConfiguration/>")
    wires = "".join(
        f'<Pattern Type="NWire"><Wire EndPointFront="20 0 {z}" EndPointBack="20 40 {z}"/><Wire EndPointFront="40 0 '
        f'{z}" '
        f'EndPointBack="25 40 {z}"/><Wire EndPointFront="45 0 {z}" EndPointBack="45 40 {z}"/></Pattern>'
        for z in (10, 5, 0)
    )
    (d / "phantom.xml").write_text(
        '<PlusConfiguration><CoordinateDefinitions><Transform From="Phantom" To="Reference" '
        'Matrix="1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"/></CoordinateDefinitions><PhantomDefinition><Geometry>'
        f"{wires}</Geometry></PhantomDefinition></PlusConfiguration>"
    )
    np.savetxt(d / "pts6.txt", np.arange(12.0).reshape(6, 2))
    np.savetxt(d / "pts3.txt", np.arange(6.0).reshape(3, 2))
    np.savetxt(d / "poses3.txt", np.tile(np.eye(4).reshape(1, 16), (3, 1)))
    np.savetxt(d / "poses2.txt", np.tile(np.eye(4).reshape(1, 16), (2, 1)))
    np.savetxt(d / "l2r.txt", np.eye(4).reshape(1, 16))
    return d


def _cases(d):
    seq, vol, cam, rig = d / "seq.igs.mha", d / "vol.nrrd", d / "camera.yml", d / "rig.json"
    amode = ["--brace", d / "brace.json", "--mesh", d / "bone.stl", "--init-bone-to-brace", d / "init.txt"]
    return [
        # (arguments, exit status, words the message must hold)
        ([], 2, "required"),
        (["frobnicate"], 2, "invalid choice"),
        (["info", d / "missing.mha"], 2, "does not exist"),
        (["info", d], 2, "is a folder"),
        (["info", d / "notes.txt"], 2, "unknown sequence file type"),
        (["info", d / "bad.mha"], 2, "DimSize"),
        (["info", seq, "--resample", "FooToBar"], 2, "no transform named 'FooToBar'"),
        (["info", vol, "--resample"], 2, "holds a volume"),
        (["info", "--output-dir", d / "afile" / "x"], 2, "is a file"),
        (
            [
                "reconstruct",
                "--config-file",
                d / "missing.xml",
                "--source-seq-file",
                seq,
                "--output-volume-file",
                d / "o.nrrd",
            ],
            2,
            "does not exist",
        ),
        (
            [
                "reconstruct",
                "--config-file",
                d / "bad.xml",
                "--source-seq-file",
                seq,
                "--output-volume-file",
                d / "o.nrrd",
            ],
            2,
            "bad.xml",
        ),
        (
            [
                "reconstruct",
                "--config-file",
                d / "bad.xml",
                "--source-seq-file",
                d / "missing.mha",
                "--output-volume-file",
                d / "o.nrrd",
            ],
            2,
            "does not exist",
        ),
        (
            [
                "reconstruct",
                "--config-file",
                d / "bad.xml",
                "--source-seq-file",
                seq,
                "--output-volume-file",
                d / "o.png",
            ],
            2,
            "unsupported file type",
        ),
        (
            [
                "reconstruct",
                "--config-file",
                d / "bad.xml",
                "--source-seq-file",
                seq,
                "--output-volume-file",
                d / "afile" / "o.nrrd",
            ],
            2,
            "is a file",
        ),
        (
            [
                "reconstruct",
                "--config-file",
                d / "bad.xml",
                "--source-seq-file",
                seq,
                "--output-volume-file",
                d / "o.nrrd",
                "--threads",
                "0",
            ],
            2,
            "at least 1",
        ),
        (
            [
                "reconstruct",
                "--config-file",
                d / "bad.xml",
                "--source-seq-file",
                seq,
                "--output-volume-file",
                d / "o.nrrd",
                "--max-bytes",
                "lots",
            ],
            2,
            "not a size",
        ),
        (["amode-track", d / "rf"] + amode + ["--anatomy-to-bone", d / "init.txt"], 2, "give both"),
        (
            ["amode-track", d / "rf"] + amode + ["--igtl-port", "0", "--igtl-host", "0.0.0.0"],
            2,
            "not a loopback address",
        ),
        (["amode-track", d / "rf"] + amode + ["--igtl-port", "0", "--igtl-wait", "-1"], 2, "--igtl-wait"),
        (["amode-track", d / "missing-rf"] + amode, 2, "does not exist"),
        (
            [
                "amode-track",
                d / "rf",
                "--brace",
                d / "bad.json",
                "--mesh",
                d / "bone.stl",
                "--init-bone-to-brace",
                d / "init.txt",
            ],
            2,
            "bad.json",
        ),
        (
            [
                "amode-track",
                d / "rf",
                "--brace",
                d / "bad.ini",
                "--mesh",
                d / "bone.stl",
                "--init-bone-to-brace",
                d / "init.txt",
            ],
            2,
            "bad.ini",
        ),
        (
            [
                "amode-track",
                d / "rf",
                "--brace",
                d / "brace.json",
                "--mesh",
                d / "missing.stl",
                "--init-bone-to-brace",
                d / "init.txt",
            ],
            2,
            "does not exist",
        ),
        (
            [
                "amode-track",
                d / "rf",
                "--brace",
                d / "brace.json",
                "--mesh",
                d / "notes.txt",
                "--init-bone-to-brace",
                d / "init.txt",
            ],
            2,
            "notes.txt",
        ),
        (
            [
                "amode-track",
                d / "rf",
                "--brace",
                d / "brace.json",
                "--mesh",
                d / "bone.stl",
                "--init-bone-to-brace",
                d / "fifteen.txt",
            ],
            2,
            "16 numbers",
        ),
        (["amode-track", d / "rf"] + amode + ["--threshold", "high"], 2, "not a number"),
        (["amode-track", d / "rf"] + amode + ["--relative", "1.5"], 2, "--relative must be a fraction"),
        (["amode-track", d / "rf"] + amode + ["--history", "0"], 2, "history"),
        (["amode-track", d / "rf"] + amode + ["--dominance", "2"], 2, "--dominance must be a fraction"),
        (["amode-track", d / "rf"] + amode + ["--dominance", "nan"], 2, "dominance"),
        (["amode-track", d / "rf"] + amode + ["--method", "twente", "--dominance", "0"], 2, "--dominance do not apply"),
        (["amode-track", d / "rf"] + amode + ["--method", "twente", "--threshold", "3"], 2, "--threshold do not apply"),
        (["amode-track", d / "rf"] + amode + ["--windows", d / "missing.mat"], 2, "does not exist"),
        (["amode-track", d / "rf"] + amode + ["--windows", d / "notes.txt"], 2, "notes.txt"),
        (["amode-track", d / "rf"] + amode + ["--windows", d / "init.txt"], 2, "for a brace of"),
        (["amode-track", d / "rf"] + amode + ["--max-uncertainty", "0"], 2, "--max-uncertainty must be > 0"),
        (["amode-track", d / "rf"] + amode + ["--auto-windows", "--windows", d / "init.txt"], 2, "not both"),
        (["amode-track", d / "rf"] + amode + ["--auto-windows", "0"], 2, "--auto-windows takes the seconds"),
        (["amode-track", d / "rf"] + amode + ["--auto-windows", "soon"], 2, "not a number"),
        (["amode-track", d / "rf"] + amode + ["--model-gate", "0"], 2, "--model-gate must be > 0"),
        (
            ["amode-track", d / "rf", "--brace", d / "brace.json", "--init-bone-to-brace", d / "init.txt"],
            2,
            "give the bone model",
        ),
        (["amode-track", d / "rf"] + amode + ["--bone", f"1={d / 'bone.stl'}"], 2, "give the bone model"),
        (
            [
                "amode-track",
                d / "rf",
                "--brace",
                d / "brace.json",
                "--init-bone-to-brace",
                d / "init.txt",
                "--bone",
                "tibia",
            ],
            2,
            "GROUP=MESH",
        ),
        (
            [
                "amode-track",
                d / "rf",
                "--brace",
                d / "brace.json",
                "--init-bone-to-brace",
                d / "init.txt",
                "--bone",
                f"knee={d / 'bone.stl'}",
            ],
            2,
            "no group 'knee'",
        ),
        (
            [
                "amode-track",
                d / "rf",
                "--brace",
                d / "brace.json",
                "--init-bone-to-brace",
                d / "init.txt",
                "--bone",
                f"1={d / 'missing.stl'}",
            ],
            2,
            "missing.stl",
        ),
        (
            [
                "amode-track",
                d / "rf",
                "--brace",
                d / "brace.json",
                "--init-bone-to-brace",
                d / "init.txt",
                "--bone",
                f"1={d / 'bone.stl'}",
                "--search",
            ],
            2,
            "does not combine",
        ),
        (["amode-track", d / "rf"] + amode + ["--output-dir", d / "afile" / "out"], 2, "is a file"),
        (["amode-track", d / "rf"] + amode + ["--quiet"], 2, "rf"),
        (["track", "--camera", d / "missing.yml", "--rig", rig, "--video", d / "v.avi"], 2, "does not exist"),
        (["track", "--camera", d / "bad.yml", "--rig", rig, "--video", d / "v.avi"], 2, "bad.yml"),
        (["track", "--camera", cam, "--rig", d / "bad.json", "--video", d / "v.avi"], 2, "bad.json"),
        (["track", "--camera", cam, "--rig", rig, "--video", d / "missing.avi"], 2, "does not exist"),
        (["track", "--camera", cam, "--rig", rig, "--video", d / "notes.txt"], 1, "cannot open"),
        (["track", "--camera", cam, "--rig", rig, "--device", "57"], 1, "cannot open camera 57"),
        (
            ["track", "--camera", cam, "--rig", rig, "--device", "0", "--record", d / "x.avi"],
            2,
            "unsupported file type",
        ),
        (
            ["track", "--camera", cam, "--rig", rig, "--device", "0", "--record", d / "afile" / "x.igs.mha"],
            2,
            "is a file",
        ),
        (["track", "--camera", cam, "--rig", rig, "--device", "zero"], 2, "invalid int value"),
        (["track", "--camera", cam, "--rig", rig, "--rig", rig, "--device", "0"], 2, "different names"),
        (["demo", "--output-dir", d / "afile" / "demo"], 2, "is a file"),
        (["demo", "--frames", "0"], 2, "at least 1"),
        (["demo", "--spacing", "-1", "--output-dir", d / "demo"], 2, "must be > 0"),
        (["demo", "--amode-frames", "many"], 2, "whole number"),
        (["calibrate"], 2, "required"),
        (["calibrate", "pivot", d / "missing.mha"], 2, "does not exist"),
        (["calibrate", "pivot", d], 2, "is a folder"),
        (["calibrate", "pivot", d / "bad.mha"], 2, "DimSize"),
        (["calibrate", "pivot", seq, "--transform", "FooToBar"], 2, "no transform named 'FooToBar'"),
        (["calibrate", "pivot", seq], 2, "say which with --transform"),
        (
            ["calibrate", "pivot", seq, "--transform", "ProbeToTracker", "--report", d / "r.txt"],
            2,
            "unsupported file type",
        ),
        (
            ["calibrate", "pivot", seq, "--transform", "ProbeToTracker", "--report", d / "afile" / "r.json"],
            2,
            "is a file",
        ),
        (["calibrate", "pivot", seq, "--transform", "ProbeToTracker", "--ransac", "-2"], 2, "must be a distance"),
        (["calibrate", "pivot", seq, "--transform", "ProbeToTracker", "--method", "svd"], 2, "invalid choice"),
        (["calibrate", "pivot", d / "still.igs.mha"], 2, "rank deficient"),
        (["calibrate", "probe", seq], 2, "needs --config-file"),
        (["calibrate", "probe", seq, "--config-file", d / "bad.xml"], 2, "not a readable XML"),
        (["calibrate", "probe", seq, "--config-file", d / "nophantom.xml"], 2, "no PhantomDefinition"),
        (
            ["calibrate", "probe", seq, "--config-file", d / "nophantom.xml", "--snippet", d / "s.txt"],
            2,
            "unsupported file type",
        ),
        (["calibrate", "probe", seq, "--method", "crosswire"], 2, "needs --points"),
        (["calibrate", "probe", seq, "--points", d / "fifteen.txt"], 2, "expected 2 or 3 numbers"),
        (["calibrate", "probe", seq, "--points", d / "pts3.txt"], 2, "has 3 lines for 6 frames"),
        (
            ["calibrate", "probe", seq, "--points", d / "pts6.txt", "--transform", "FooToBar"],
            2,
            "no transform named 'FooToBar'",
        ),
        (["calibrate", "probe", seq, "--points", d / "pts6.txt", "--outlier-threshold", "0"], 2, "must be a distance"),
        (["calibrate", "probe", seq, "--method", "mirror"], 2, "invalid choice"),
        (["calibrate", "probe", seq, "--config-file", d / "phantom.xml", "--quiet"], 2, "0 of 6 frames have it"),
        (
            ["calibrate", "hand-eye", "--marker-poses", d / "poses3.txt", "--target-poses", d / "poses3.txt"],
            2,
            "at least two motions that rotate",
        ),
        (
            [
                "calibrate",
                "hand-eye",
                "--marker-poses",
                d / "poses3.txt",
                "--target-poses",
                d / "poses3.txt",
                "--camera-noise",
                "-1,0.3",
            ],
            2,
            "camera_noise must be",
        ),
        (
            [
                "calibrate",
                "hand-eye",
                "--marker-poses",
                d / "poses3.txt",
                "--target-poses",
                d / "poses3.txt",
                "--no-refine",
                "--tracker-noise",
                "0.1,0.3",
            ],
            2,
            "leave them out with --no-refine",
        ),
        (
            [
                "calibrate",
                "hand-eye",
                "--marker-poses",
                d / "poses3.txt",
                "--target-poses",
                d / "poses3.txt",
                "--tracker-noise",
                "0.1",
            ],
            2,
            "--tracker-noise must be degrees,length (2 numbers with commas",
        ),
        (["calibrate", "temporal", seq], 2, "required"),
        (["calibrate", "temporal", seq, seq, "--max-lag", "0"], 2, "must be > 0"),
        (["calibrate", "temporal", seq, seq, "--clip", "0,0,0,5"], 2, "--clip needs"),
        # the older spellings of groups of numbers, choices and flags: refused, showing the one to use
        (
            ["calibrate", "temporal", seq, seq, "--clip", "0", "0", "10", "5"],
            2,
            "one word with commas: --clip 0,0,10,5",
        ),
        (["calibrate", "hand-eye", seq, "--method", "parkmartin"], 2, "choose from park-martin, tsai"),
        (
            [
                "reconstruct",
                "--config-file",
                d / "bad.xml",
                "--source-seq-file",
                seq,
                "--output-volume-file",
                d / "o.nrrd",
                "--arithmetic",
                "plus",
            ],
            2,
            "use --plus-compatible",
        ),
        (
            [
                "reconstruct",
                "--config-file",
                d / "bad.xml",
                "--source-seq-file",
                seq,
                "--output-volume-file",
                d / "o.nrrd",
                "--spacing",
                "0",
            ],
            2,
            "--spacing must be > 0",
        ),
        (
            [
                "reconstruct",
                "--config-file",
                d / "bad.xml",
                "--source-seq-file",
                seq,
                "--output-volume-file",
                d / "o.nrrd",
                "--spacing",
                "1",
                "2",
            ],
            2,
            "one word with commas: --spacing 1,2",
        ),
        (["calibrate", "temporal", seq, seq, "--transform", "FooToBar"], 2, "cannot resolve FooToBar"),
        (["calibrate", "temporal", seq, d / "missing.mha"], 2, "does not exist"),
        (["calibrate", "hand-eye"], 2, "give a PLUS sequence"),
        (["calibrate", "hand-eye", seq], 2, "--marker-transform is needed"),
        (
            ["calibrate", "hand-eye", seq, "--marker-transform", "FooToBar", "--target-transform", "ProbeToTracker"],
            2,
            "no transform named 'FooToBar'",
        ),
        (["calibrate", "hand-eye", seq, "--marker-poses", d / "poses3.txt"], 2, "not both"),
        (
            ["calibrate", "hand-eye", "--marker-poses", d / "fifteen.txt", "--target-poses", d / "poses3.txt"],
            2,
            "expected 16 or 12",
        ),
        (
            ["calibrate", "hand-eye", "--marker-poses", d / "poses2.txt", "--target-poses", d / "poses3.txt"],
            2,
            "must pair up",
        ),
        (
            ["calibrate", "hand-eye", "--marker-poses", d / "poses2.txt", "--target-poses", d / "poses2.txt"],
            2,
            "at least 3 poses",
        ),
        (
            [
                "calibrate",
                "hand-eye",
                "--marker-poses",
                d / "poses3.txt",
                "--target-poses",
                d / "poses3.txt",
                "--method",
                "shah",
            ],
            2,
            "invalid choice",
        ),
        (["calibrate", "extrinsics", "--left-camera", cam], 2, "required"),
        (
            [
                "calibrate",
                "extrinsics",
                "--left-camera",
                cam,
                "--right-camera",
                cam,
                "--left-to-right",
                d / "l2r.txt",
                "--left",
                d / "notes.txt",
                "--right",
                d / "notes.txt",
                "--board",
                "9x6",
                "--board-poses",
                d / "l2r.txt",
            ],
            2,
            "one word with commas: --board 9,6",
        ),
        (
            [
                "calibrate",
                "extrinsics",
                "--left-camera",
                cam,
                "--right-camera",
                cam,
                "--left-to-right",
                d / "fifteen.txt",
                "--left",
                d / "notes.txt",
                "--right",
                d / "notes.txt",
                "--board",
                "9,6,25",
                "--board-poses",
                d / "l2r.txt",
            ],
            2,
            "expected 16 or 12",
        ),
        (
            [
                "calibrate",
                "extrinsics",
                "--left-camera",
                cam,
                "--right-camera",
                cam,
                "--left-to-right",
                d / "l2r.txt",
                "--left",
                d / "notes.txt",
                "--right",
                d / "notes.txt",
                "--board",
                "9,6,25",
                "--board-poses",
                d / "l2r.txt",
            ],
            2,
            "not an image OpenCV can read",
        ),
        (
            [
                "calibrate",
                "extrinsics",
                "--left-camera",
                cam,
                "--right-camera",
                cam,
                "--left-to-right",
                d / "l2r.txt",
                "--left",
                d / "notes.txt",
                d / "notes.txt",
                "--right",
                d / "notes.txt",
                "--board",
                "9,6,25",
                "--board-poses",
                d / "l2r.txt",
            ],
            2,
            "must pair up",
        ),
        (
            [
                "calibrate",
                "extrinsics",
                "--left-camera",
                cam,
                "--right-camera",
                cam,
                "--left-to-right",
                d / "l2r.txt",
                "--left",
                d / "notes.txt",
                "--right",
                d / "notes.txt",
                "--board",
                "9,6,25",
                "--board-poses",
                d / "poses3.txt",
            ],
            2,
            "holds 3 poses for 1 viewpoints",
        ),
        (["evaluate"], 2, "required"),
        (["evaluate", "mesh", d / "missing.stl", d / "bone.stl"], 2, "does not exist"),
        (["evaluate", "mesh", d / "notes.txt", d / "bone.stl"], 2, "unknown mesh format"),
        (["evaluate", "mesh", d / "bone.stl", d / "bone.stl", "--report", d / "r.txt"], 2, "unsupported file type"),
        (["evaluate", "mesh", d / "bone.stl", d / "bone.stl", "--init", d / "init.txt"], 2, "add --register"),
        (
            ["evaluate", "mesh", d / "bone.stl", d / "bone.stl", "--register", "--init", d / "fifteen.txt"],
            2,
            "16 numbers",
        ),
        (
            ["evaluate", "mesh", d / "bone.stl", d / "bone.stl", "--register", "--max-distance", "0"],
            2,
            "--max-distance",
        ),
        (["evaluate", "depth", d / "depth.png", "--model", d / "bone.stl", "--pose", d / "init.txt"], 2, "required"),
        (
            [
                "evaluate",
                "depth",
                d / "missing.png",
                "--camera",
                cam,
                "--model",
                d / "bone.stl",
                "--pose",
                d / "init.txt",
            ],
            2,
            "does not exist",
        ),
        (
            [
                "evaluate",
                "depth",
                d / "notes.txt",
                "--camera",
                cam,
                "--model",
                d / "bone.stl",
                "--pose",
                d / "init.txt",
            ],
            2,
            "not a PNG",
        ),
        (
            ["evaluate", "depth", d / "grey.png", "--camera", cam, "--model", d / "bone.stl", "--pose", d / "init.txt"],
            2,
            "16-bit",
        ),
        (
            [
                "evaluate",
                "depth",
                d / "depth.png",
                "--camera",
                cam,
                "--model",
                d / "bone.stl",
                "--pose",
                d / "init.txt",
                "--model",
                d / "bone.stl",
            ],
            2,
            "one --pose per --model",
        ),
        (
            [
                "evaluate",
                "depth",
                d / "small_depth.png",
                "--camera",
                cam,
                "--model",
                d / "bone.stl",
                "--pose",
                d / "init.txt",
            ],
            2,
            "640 x 480",
        ),
        (
            [
                "evaluate",
                "depth",
                d / "depth.png",
                "--camera",
                cam,
                "--model",
                d / "bone.stl",
                "--pose",
                d / "init.txt",
                "--depth-scale",
                "0",
            ],
            2,
            "--depth-scale",
        ),
        (
            [
                "evaluate",
                "depth",
                d / "depth.png",
                "--camera",
                d / "bad.yml",
                "--model",
                d / "bone.stl",
                "--pose",
                d / "init.txt",
            ],
            2,
            "bad.yml",
        ),
        (["evaluate", "mass", seq, "--output-mesh", d / "m.stl"], 2, "required"),
        (["evaluate", "mass", seq, "--image-to-probe", d / "init.txt", "--mesh", d / "m.stl"], 2, "--output-mesh"),
        (
            ["evaluate", "mass", d / "missing.mha", "--image-to-probe", d / "init.txt", "--output-mesh", d / "m.stl"],
            2,
            "does not exist",
        ),
        (
            ["evaluate", "mass", seq, "--image-to-probe", d / "init.txt", "--output-mesh", d / "m.vtk"],
            2,
            "unsupported file type",
        ),
        (
            ["evaluate", "mass", seq, "--image-to-probe", d / "fifteen.txt", "--output-mesh", d / "m.stl"],
            2,
            "16 numbers",
        ),
        (
            [
                "evaluate",
                "mass",
                seq,
                "--image-to-probe",
                d / "init.txt",
                "--output-mesh",
                d / "m.stl",
                "--roi",
                "1,2,3",
            ],
            2,
            "--roi",
        ),
        (
            [
                "evaluate",
                "mass",
                seq,
                "--image-to-probe",
                d / "init.txt",
                "--output-mesh",
                d / "m.stl",
                "--roi",
                "0,0,400,400",
            ],
            2,
            "roi must be",
        ),
        (
            [
                "evaluate",
                "mass",
                seq,
                "--image-to-probe",
                d / "init.txt",
                "--output-mesh",
                d / "m.stl",
                "--polarity",
                "grey",
            ],
            2,
            "invalid choice",
        ),
        (
            [
                "evaluate",
                "mass",
                seq,
                "--image-to-probe",
                d / "init.txt",
                "--output-mesh",
                d / "m.stl",
                "--method",
                "watershed",
            ],
            2,
            "invalid choice",
        ),
        (
            [
                "evaluate",
                "mass",
                seq,
                "--image-to-probe",
                d / "init.txt",
                "--output-mesh",
                d / "m.stl",
                "--compression",
                "loud",
            ],
            2,
            "dynamic range",
        ),
        (
            [
                "evaluate",
                "mass",
                seq,
                "--image-to-probe",
                d / "init.txt",
                "--output-mesh",
                d / "m.stl",
                "--compression",
                "0",
            ],
            2,
            "(0, 200]",
        ),
        (
            [
                "evaluate",
                "mass",
                seq,
                "--image-to-probe",
                d / "init.txt",
                "--output-mesh",
                d / "m.stl",
                "--spacing",
                "0",
            ],
            2,
            "--spacing",
        ),
        (
            [
                "evaluate",
                "mass",
                seq,
                "--image-to-probe",
                d / "init.txt",
                "--output-mesh",
                d / "m.stl",
                "--reference",
                "Nowhere",
            ],
            2,
            "Nowhere",
        ),
        (["replay", d / "missing.mha"], 2, "does not exist"),
        (["replay", seq, "--rate", "0"], 2, "--rate must be > 0"),
        (["replay", seq, "--image-to", "Nowhere"], 2, "cannot resolve ImageToNowhere"),
        (["replay", seq, "--host", "0.0.0.0", "--port", "0"], 2, "not a loopback address; add --allow-remote"),
        (["replay", seq, "--port", "70000"], 2, "port must be"),
        (["replay", seq, "--port", "0", "--wait", "0.2"], 1, "no client connected"),
        (["replay", seq, "--config-file", d / "missing.xml", "--port", "0"], 2, "does not exist"),
        (["replay", seq, "--config-file", d / "bad.xml", "--port", "0"], 2, "not a readable XML file"),
        (["receive", "--record", d / "o.png"], 2, ".mha"),
        (["receive", "--record", d / "rec.igs.mha", "--port", "1", "--connect-timeout", "0.3"], 1, "cannot connect"),
        (["receive", "--record", d / "rec.igs.mha", "--idle", "0"], 2, "--idle must be > 0"),
        (["batch", "frobnicate", "--inputs", seq, "--output-dir", d / "b"], 2, "invalid choice"),
        (
            [
                "batch",
                "reconstruct",
                "--inputs",
                d / "nothing*.mha",
                "--output-dir",
                d / "b",
                "--config-file",
                d / "bad.xml",
            ],
            2,
            "bad.xml",
        ),
        (["batch", "calibrate", "--inputs", str(d / "nothing*.mha"), "--output-dir", d / "b"], 2, "no input matches"),
        (
            ["batch", "reconstruct", "--inputs", seq, "--output-dir", d / "b"],
            2,
            "batch reconstruct needs --config-file",
        ),
        (
            ["batch", "amode-track", "--inputs", seq, "--output-dir", d / "b", "--brace", d / "brace.json"],
            2,
            "needs --mesh, --init-bone-to-brace",
        ),
        (["batch", "calibrate", "--inputs", seq, "--output-dir", d / "afile" / "x"], 2, "is a file"),
        (
            [
                "live",
                "--camera",
                d / "missing.yml",
                "--rig",
                rig,
                "--image-to-probe",
                d / "init.txt",
                "--video",
                d / "v.avi",
                "--us-port",
                "1",
                "--spacing",
                "1",
                "--volume-origin",
                "0,0,0",
                "--volume-size",
                "10,10,10",
            ],
            2,
            "does not exist",
        ),
        (
            [
                "live",
                "--camera",
                cam,
                "--rig",
                rig,
                "--image-to-probe",
                d / "init.txt",
                "--video",
                d / "v.avi",
                "--us-port",
                "1",
                "--spacing",
                "0",
                "--volume-origin",
                "0,0,0",
                "--volume-size",
                "10,10,10",
            ],
            2,
            "must be positive",
        ),
        (
            [
                "live",
                "--camera",
                cam,
                "--rig",
                rig,
                "--image-to-probe",
                d / "init.txt",
                "--video",
                d / "missing.avi",
                "--us-port",
                "1",
                "--spacing",
                "1",
                "--volume-origin",
                "0,0,0",
                "--volume-size",
                "10,10,10",
                "--port",
                "-1",
            ],
            2,
            "does not exist",
        ),
        (["live", "--camera", cam, "--rig", rig, "--image-to-probe", d / "init.txt", "--device", "0"], 2, "required"),
        (
            [
                "live",
                "--camera",
                cam,
                "--rig",
                rig,
                "--image-to-probe",
                d / "init.txt",
                "--video",
                d / "v.avi",
                "--us-port",
                "1",
                "--spacing",
                "1",
                "--volume-origin",
                "0,0,0",
                "--volume-size",
                "10,10,10",
                "--host",
                "0.0.0.0",
                "--port",
                "0",
            ],
            2,
            "--host 0.0.0.0 is not a loopback address; add --allow-remote",
        ),
    ]


def _run(argv, capsys):
    try:
        status = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's usage errors
        status = exc.code
    captured = capsys.readouterr()
    return status, captured.err


def test_every_bad_input_ends_in_one_line_and_a_status(files, capsys, monkeypatch):
    monkeypatch.chdir(files)  # where default output folders (./amode-track) would be made
    failures = []
    for argv, status, words in _cases(files):
        got, err = _run(argv, capsys)
        if (files / "amode-track").exists():
            failures.append((argv, status, got, "made ./amode-track"))
            (files / "amode-track").rmdir()
        lines = [ln for ln in err.splitlines() if ln.strip()]
        command = (
            str(argv[0])
            if argv
            and str(argv[0])
            in (
                "info",
                "reconstruct",
                "amode-track",
                "track",
                "demo",
                "calibrate",
                "evaluate",
                "replay",
                "receive",
                "batch",
                "live",
            )
            else None
        )
        if (
            command == "calibrate"
            and len(argv) > 1
            and str(argv[1]) in ("pivot", "probe", "hand-eye", "extrinsics", "temporal")
        ):
            command = f"calibrate {argv[1]}"
        if command == "evaluate" and len(argv) > 1 and str(argv[1]) in ("mesh", "depth", "mass"):
            command = f"evaluate {argv[1]}"
        prefix = f"echovox {command}: error: " if command else "echovox: error: "
        ok = (
            got == status
            and len(lines) == 1
            and lines[0].startswith(prefix)
            and words in lines[0]
            and "Traceback" not in err
        )
        if not ok:
            failures.append((argv, status, got, err))
    assert not failures, "\n".join(f"{a}: expected {s}, got {g}: {e!r}" for a, s, g, e in failures)
    # nothing was made by the commands that failed
    assert not (files / "o.nrrd").exists() and not (files / "demo").exists() and not (files / "amode-track").exists()


def test_a_real_process_prints_no_traceback_and_no_opencv_log(files):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "echovox",
            "track",
            "--camera",
            str(files / "camera.yml"),
            "--rig",
            str(files / "rig.json"),
            "--device",
            "57",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 1 and r.stderr.strip().splitlines() == ["echovox track: error: cannot open camera 57"], (
        r.stderr
    )
    r = subprocess.run(
        [sys.executable, "-m", "echovox", "info", str(files / "bad.mha")], capture_output=True, text=True
    )
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_version_help_and_module_entry():
    r = subprocess.run([sys.executable, "-m", "echovox", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == f"echovox {ev.__version__}"
    for command in ("info", "reconstruct", "demo", "amode-track", "track"):
        r = subprocess.run([sys.executable, "-m", "echovox", command, "--help"], capture_output=True, text=True)
        assert r.returncode == 0 and "example:" in r.stdout and f"echovox {command}" in r.stdout, command


def test_info_summarises_a_volume_as_a_volume(files, capsys):
    assert main(["info", str(files / "vol.nrrd")]) == 0
    out = capsys.readouterr().out
    assert "volume of 5 x 4 x 3 voxels, uint8" in out and "spacing 1 x 1 x 1 mm" in out and "(z, y, x)" in out
    assert "timestamp" not in out


def test_reconstruct_refuses_a_missing_output_folder_then_writes_into_an_existing_one(
    plus_images, shared_data, tmp_path, capsys
):
    plus_configs = shared_data / "plus" / "ConfigFiles" / "Testing"
    out = tmp_path / "new" / "folder" / "v.nrrd"
    args = [
        "reconstruct",
        "--config-file",
        str(plus_configs / "PlusDeviceSet_VolumeReconstructionOnly_SpinePhantom_NN_MEAN.xml"),
        "--source-seq-file",
        str(plus_images / "SpinePhantomFreehand.igs.mha"),
        "--output-volume-file",
        str(out),
        "--quiet",
    ]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"the folder {out.parent} does not exist (make it first)" in err and not (tmp_path / "new").exists()
    out.parent.mkdir(parents=True)
    assert main(args) == 0
    text = capsys.readouterr().out
    assert out.is_file() and "MiB" in text or "KiB" in text
    read, insert, rest, write, total = (
        float(text.split(k)[1].split()[0]) for k in ("read ", "insert ", "the rest ", "write ", "total ")
    )
    assert total >= read + insert + rest + write - 0.02
    assert sorted(p.name for p in out.parent.iterdir()) == ["v.nrrd"]  # no temporary file left beside it
