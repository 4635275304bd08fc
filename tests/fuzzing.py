"""A seeded mutation fuzzer of every echovox file reader: real and written seed files are damaged
(byte flips mostly in the header, extreme numbers in header fields, truncation, duplicated and
deleted slices, inserted bytes) and read; a reader must return or raise FormatError, nothing
else. The test suite runs a short campaign (tests/test_io_fuzz.py); a long one runs as

    python tests/fuzzing.py --inputs 1000000 [--seed 1] [--data ../shared/data] [--readers brace_ini,brace_table]

and prints the inputs tried, the time and every finding (reader, seed file, exception)."""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import echovox as ev
from echovox.io import FormatError

EXTREMES = [
    b"1e308",
    b"-1",
    b"99999999999",
    b"-99999999999",
    b"nan",
    b"inf",
    b"-inf",
    b"0",
    b"1e-308",
    b"9223372036854775808",
    b"18446744073709551617",
    b"-0",
    b"1.5",
    b"0x10",
    b"",
]
_NUMBER = re.compile(rb"-?\d+(\.\d+)?([eE][-+]?\d+)?")


def _readers() -> dict:
    amode = ev.amode
    return {
        "sequence": ev.io.read_sequence,
        "volume": ev.io.read_volume,
        "mesh": ev.io.read_mesh,
        "plus_config": ev.io.read_plus_config,
        "brace_json": amode.Brace.from_json,
        "brace_ini": amode.Brace.from_ini,
        "brace_table": amode.Brace.from_table,
        "camera": ev.tracking.Camera.read,
        "rig": ev.tracking.MarkerRig.from_json,
        "recording_csv": amode.read_recording,
        "recording_tdms": amode.read_recording,
        "recording_tiff": lambda path: amode.read_recording(path.parent),
        "png": ev.io.read_png,
        "tag_file": lambda path: ev.tracking.MarkerRig.from_tag_file(path, "DICT_ARUCO_ORIGINAL"),
        "camera_matrix": lambda path: ev.tracking.Camera.from_matrix_file(path, (640, 480)),
        "qualisys": ev.io.read_qualisys,
        "trc": ev.io.read_trc,
    }


def make_seeds(folder: Path, data: Path | None = None) -> list[tuple[str, str, bytes]]:
    """(reader, file name, bytes) of the seed files: written by echovox into ``folder`` and, when
    the reference data is given, small real PLUS files and configurations."""
    from echovox.demo import sample_sequence

    folder.mkdir(parents=True, exist_ok=True)
    seeds = []

    def add(reader, name, writer=None):
        p = folder / name
        if writer is not None:
            writer(p)
        seeds.append((reader, name, p.read_bytes()))

    seq = sample_sequence(frames=3, width=8, height=6)
    for name, compress in (
        ("s.igs.mha", True),
        ("u.igs.mha", False),
        ("s.igs.nrrd", True),
        ("u.igs.nrrd", False),
        ("s.seq.nrrd", True),
    ):
        add("sequence", name, lambda p, c=compress: ev.io.write_sequence(p, seq, compress=c))
    vol = ev.io.Volume(np.arange(60, dtype=np.uint8).reshape(3, 4, 5), (1.0, 2.0, 3.0), (0.5, 0.5, 1.0))
    for name, compress in (("v.nrrd", True), ("v.mha", False), ("vz.mha", True)):
        add("volume", name, lambda p, c=compress: ev.io.write_volume(p, vol, compress=c))
    import trimesh

    tet = trimesh.Trimesh(
        [[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]], [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], process=False
    )
    for name, kind in (("m.stl", "stl_ascii"), ("mb.stl", "stl"), ("m.ply", "ply"), ("m.obj", "obj")):
        add(
            "mesh",
            name,
            lambda p, k=kind: p.write_bytes(
                tet.export(file_type=k)
                if isinstance(tet.export(file_type=k), bytes)
                else tet.export(file_type=k).encode()
            ),
        )
    cam = ev.tracking.Camera([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]], [0.1, -0.01, 0, 0, 0], (640, 480))
    add("camera", "camera.yml", cam.write)
    add("camera", "camera.json", cam.write)
    add("rig", "rig.json", ev.tracking.MarkerRig.dodecahedron(40.0, 25.0).to_json)
    t = ev.amode.Transducer
    brace = ev.amode.Brace(
        [
            t(1, np.eye(4), group=1, window=(2.0, 30.0)),
            t(2, ev.transforms.from_rotvec([0, 0.3, 0], [5, 0, 0]), window=(3.0, 35.0)),
        ]
    )
    add("brace_json", "brace.json", brace.to_json)
    (folder / "brace.ini").write_text(
        "[Transducer_01]\nLowerBound = 2,5\nUpperBound = 30,0 \nGroup = 1\nRoll = 0\nPitch = 1,5\nPadding = 0\n"
        "Local_Rx = 0\nLocal_Ry = 0\nLocal_Rz = 0\nLocal_tx = 0\nLocal_ty = 0\nLocal_tz = 0\n"
        "[Transducer_02]\nLowerBound = 3\nUpperBound = 35\nGroup = 2\nRoll = 0\nPitch = 0\nPadding = 0\n"
        "Local_Rx = 0\nLocal_Ry = 10\nLocal_Rz = 0\nLocal_tx = 5\nLocal_ty = 0\nLocal_tz = 0\n"
    )
    add("brace_ini", "brace.ini")
    (folder / "holders.csv").write_text(
        "Number;Group;WindowPosition;WindowWidth;Local_Rx;Local_Ry;Local_Rz;Local_tx;Local_ty;Local_tz\n"
        "1;1;2;28;0;0;0;0;0;0\n2;1;3;32;0;10;0;5;0;0\n"
    )
    add("brace_table", "holders.csv")
    # as the Twente lab writes them: quoted names, comma decimals, trailing spaces, bare CR line
    # ends, a BOM, extra columns, a row of empty fields; an INI without poses
    (folder / "twente.ini").write_bytes(
        b'[Transducer_01]\r\nLowerBound = "6,5" \r\nUpperBound = "14,0"  \r\nGroup = "Tibia-Malleolus" \r\n'
        b'Roll = "0,0"\r\nPitch = "2,5" \r\nPadding = "1,5"\r\n\r\n[Transducer_02]\r\nLowerBound = "2"\r\n'
        b'UpperBound = "9,75"\r\nGroup = "Tibia-Shaft"\r\nRoll = "-1,25"\r\nPitch = "0"\r\nPadding = "0"\r\n'
    )
    add("brace_ini", "twente.ini")
    (folder / "twente.csv").write_bytes(
        "\ufeffNumber;Group;GroupName;WindowPosition;WindowWidth;Local_Rx;Local_Ry;Local_Rz;Local_tx;"
        "Local_ty;Local_tz;Setup_Rx\r1;1;Tibia-Malleolus;5,5;10;0;90;0;10;0;0;0\r"
        "2;2;Tibia-Shaft;3,0;8,25;-90;0;0;0;10;0;0\r;;;;;;;;;;;\r".encode("utf-8")
    )
    add("brace_table", "twente.csv")
    ev.amode.write_csv(
        folder / "rf.csv", np.arange(2 * 2 * 16, dtype=np.int16).reshape(2, 2, 16), np.array([0.0, 0.01])
    )
    add("recording_csv", "rf.csv")
    rf = np.arange(2 * 2 * 16, dtype=np.int16).reshape(2, 2, 16) - 20
    ev.amode.write_tdms(folder / "rf.tdms", rf, np.array([0.0, 0.01]))
    add("recording_tdms", "rf.tdms")
    tiffs = ev.amode.write_tiff_folder(folder / "rf_tiff", rf[:1], np.array([1_765_000_000.0]))
    seeds.append(("recording_tiff", f"rf_tiff/{tiffs[0].name}", tiffs[0].read_bytes()))
    ev.io.write_png(folder / "mask.png", (np.arange(48 * 32) % 251).astype(np.uint8).reshape(32, 48))
    add("png", "mask.png")
    (folder / "tag.txt").write_text(
        "0\t0\t0\t0\t-25\t25\t0\t25\t25\t0\t25\t-25\t0\t-25\t-25\t0\n"
        "1\t60\t0\t0\t35\t25\t0\t85\t25\t0\t85\t-25\t0\t35\t-25\t0\n"
    )
    add("tag_file", "tag.txt")
    (folder / "calibration.txt").write_text("500 0 320\n0 500 240\n0 0 1\n0.1 -0.01 0 0 0\n")
    add("camera_matrix", "calibration.txt")
    (folder / "take_6D.tsv").write_text(
        "NO_OF_FRAMES\t2\nNO_OF_BODIES\t1\nFREQUENCY\t100\nBODY_NAMES\tbrace\n"
        "Frame\tTime\tX\tY\tZ\tRoll\tPitch\tYaw\tResidual\t"
        "Rot[0]\tRot[1]\tRot[2]\tRot[3]\tRot[4]\tRot[5]\tRot[6]\tRot[7]\tRot[8]\n"
        "1\t0.00\t1\t2\t3\t0\t0\t0\t0.1\t1\t0\t0\t0\t1\t0\t0\t0\t1\n"
        "2\t0.01\t1\t2\t3\t0\t0\t0\t0.1\t1\t0\t0\t0\t1\t0\t0\t0\t1\n"
    )
    add("qualisys", "take_6D.tsv")
    (folder / "take.trc").write_text(
        "PathFileType\t4\t(X/Y/Z)\ttake.trc\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\n"
        "100\t100\t2\t1\tmm\nFrame#\tTime\tm1\t\t\n\t\tX1\tY1\tZ1\n\n1\t0.00\t1\t2\t3\n2\t0.01\t1\t2\t3\n"
    )
    add("trc", "take.trc")
    if data is not None and (data / "plus").is_dir():
        images = data / "plus" / "TestImages"
        for name in (
            "SyntheticTrackerBuffer20.igs.mha",
            "TransformInterpolationTest.igs.mha",
            "NwirePhantomFreehandCropped.igs.mha",
        ):
            if (images / name).is_file() and (images / name).stat().st_size < (1 << 21):
                seeds.append(("sequence", name, (images / name).read_bytes()))
        config = (
            data
            / "plus"
            / "ConfigFiles"
            / "Testing"
            / "PlusDeviceSet_VolumeReconstructionOnly_SpinePhantom_NN_MEAN.xml"
        )
        if config.is_file():
            seeds.append(("plus_config", config.name, config.read_bytes()))
    return seeds


def _header_end(data: bytes) -> int:
    for marker in (b"ElementDataFile", b"\n\n", b"end_header", b"\x00"):
        i = data.find(marker)
        if i > 0:
            return min(len(data), i + 64)
    return len(data)


def mutate(data: bytes, rng: np.random.Generator) -> bytes:
    """One to four random edits of ``data``."""
    out = bytearray(data)
    for _ in range(int(rng.integers(1, 5))):
        if not out:
            out = bytearray(b"\x00")
        op = rng.random()
        head = max(1, min(len(out), _header_end(bytes(out))))
        if op < 0.35:  # byte flips, mostly in the header
            span = head if rng.random() < 0.85 else len(out)
            out[int(rng.integers(0, span))] = int(rng.integers(0, 256))
        elif op < 0.65:  # a number of the header replaced by an extreme one
            numbers = list(_NUMBER.finditer(bytes(out[:head])))
            if numbers:
                m = numbers[int(rng.integers(0, len(numbers)))]
                out[m.start() : m.end()] = EXTREMES[int(rng.integers(0, len(EXTREMES)))]
        elif op < 0.75:  # truncation
            out = out[: int(rng.integers(0, len(out) + 1))]
        elif op < 0.85:  # a slice duplicated
            a = int(rng.integers(0, len(out)))
            b = min(len(out), a + int(rng.integers(1, 256)))
            out[b:b] = out[a:b]
        elif op < 0.95:  # a slice deleted
            a = int(rng.integers(0, len(out)))
            del out[a : a + int(rng.integers(1, 64))]
        else:  # random bytes inserted
            a = int(rng.integers(0, len(out) + 1))
            out[a:a] = rng.integers(0, 256, int(rng.integers(1, 16)), dtype=np.uint8).tobytes()
    return bytes(out)


def campaign(
    inputs: int,
    seed: int = 1,
    data: Path | None = None,
    seconds: float | None = None,
    folder: Path | None = None,
    report=None,
    only: set[str] | None = None,
) -> dict:
    """Runs ``inputs`` mutated files through their readers (stopping early after ``seconds``;
    ``only`` the seeds of those readers); returns the count tried, the time taken and the
    findings [(reader, seed file, exception text)]."""
    import warnings

    readers = _readers()
    # the cases are written and read again at once: in memory (/dev/shm) where there is one
    shm = Path("/dev/shm")
    work = (
        folder
        if folder is not None
        else Path(tempfile.mkdtemp(prefix="echovox-fuzz-", dir=shm if shm.is_dir() else None))
    )
    seeds = make_seeds(work / "seeds", data)
    if only is not None:
        unknown = only - set(readers)
        if unknown:
            raise ValueError(f"no reader named {sorted(unknown)}; the readers: {sorted(readers)}")
        seeds = [s for s in seeds if s[0] in only]
    rng = np.random.default_rng(seed)
    findings, tried, start = [], 0, time.perf_counter()
    target = work / "case"
    target.mkdir(exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        while tried < inputs and (seconds is None or time.perf_counter() - start < seconds):
            reader, name, original = seeds[int(rng.integers(0, len(seeds)))]
            path = target / name
            if "/" in name:  # a file inside a folder the reader is given (a TIFF recording)
                path.parent.mkdir(exist_ok=True)
            path.write_bytes(mutate(original, rng))
            tried += 1
            if report is not None and tried % 50_000 == 0:
                report(tried, time.perf_counter() - start, len(findings))
            try:
                readers[reader](path)
            except FormatError:
                pass
            except Exception as exc:  # a finding: anything but FormatError
                findings.append((reader, name, f"{type(exc).__name__}: {str(exc)[:200]}"))
    return {"inputs": tried, "seconds": time.perf_counter() - start, "findings": findings, "seeds": len(seeds)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--inputs", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--readers", help="comma-separated reader names (default: all), e.g. brace_ini,brace_table")
    p.add_argument(
        "--data",
        default=os.environ.get("ECHOVOX_DATA", str(Path(__file__).resolve().parents[1].parent / "shared" / "data")),
    )
    args = p.parse_args(argv)
    data = Path(args.data) if Path(args.data).is_dir() else None
    only = set(args.readers.split(",")) if args.readers else None
    r = campaign(
        args.inputs,
        args.seed,
        data,
        only=only,
        report=lambda n, s, f: print(f"  {n} inputs, {s:.0f} s, {f} findings", flush=True),
    )
    print(
        f"{r['inputs']} inputs from {r['seeds']} seed files (reference data: {'yes' if data else 'no'}) in "
        f"{r['seconds']:.0f} s "
        f"({r['inputs'] / r['seconds']:.0f}/s): {len(r['findings'])} findings"
    )
    for f in r["findings"][:50]:
        print("  ", *f)
    return 1 if r["findings"] else 0


if __name__ == "__main__":
    sys.exit(main())
