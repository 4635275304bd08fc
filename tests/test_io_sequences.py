import zlib
from pathlib import Path

import numpy as np
import pytest

import echovox as ev
from echovox.io import FormatError, TrackedSequence, read_sequence, write_sequence
from echovox.io.orientation import from_mf, to_mf
from echovox.demo.samples import sample_sequence

SEQUENCE_FILES = [
    "ColorNrrdSample.igs.nrrd",
    "NrrdSample.igs.nrrd",
    "NwirePhantomFreehand.igs.mha",
    "NwirePhantomFreehand.igs.nrrd",
    "NwirePhantomFreehandCropped.igs.mha",
    "Prostate10_tracker.igs.mha",
    "Prostate10_video.igs.mhd",
    "SpinePhantomFreehand.igs.mha",
    "SyntheticTrackerBuffer20.igs.mha",
    "SyntheticVideoBuffer20.igs.mha",
    "TimestampFilteringTest.igs.mha",
    "TransformInterpolationTest.igs.mha",
    "WaterTankBottomTranslationTrackerBuffer-trimmed.igs.mha",
    "WaterTankBottomTranslationTrackerBuffer.igs.mha",
    "WaterTankBottomTranslationVideoBuffer.igs.mha",
    "fCal_Test_Calibration_3NWires.igs.mha",
    "vtkVolumeReconstructorTestLNMAXIvolumeRef.mha",
    "vtkVolumeReconstructorTestLNMEANvolumeRef.mha",
    "vtkVolumeReconstructorTestNNLATEvolumeRef.mha",
    "vtkVolumeReconstructorTestNNMEANvolumeRef.mha",
]


def assert_same(a: TrackedSequence, b: TrackedSequence, header_fields=True):
    assert a.images.dtype == b.images.dtype
    np.testing.assert_array_equal(a.images, b.images)
    np.testing.assert_array_equal(a.timestamps, b.timestamps)
    assert list(a.transforms) == list(b.transforms)
    for name in a.transforms:
        np.testing.assert_array_equal(a.transforms[name], b.transforms[name])
        np.testing.assert_array_equal(a.transform_valid[name], b.transform_valid[name])
    np.testing.assert_array_equal(a.image_valid, b.image_valid)
    for attr in ("unfiltered_timestamps", "frame_numbers"):
        x, y = getattr(a, attr), getattr(b, attr)
        assert (x is None) == (y is None)
        if x is not None:
            np.testing.assert_array_equal(x, y)
    assert a.frame_fields == b.frame_fields
    if header_fields:  # the NWire .mha lacks the image type its .nrrd twin carries
        assert a.image_type == b.image_type


def test_every_plus_file_reads_and_round_trips(plus_images, tmp_path):
    for name in SEQUENCE_FILES:
        seq = read_sequence(plus_images / name)
        assert len(seq) >= 1
        for suffix in (".mha", ".mhd", ".nrrd", ".seq.nrrd"):
            for compress in (True, False):
                out = tmp_path / f"rt{suffix}"
                write_sequence(out, seq, compress=compress)
                back = read_sequence(out)
                assert_same(seq, back)
                # every global field comes back (a writer may add format defaults)
                assert {k: back.fields.get(k) for k in seq.fields} == seq.fields, (name, suffix)


def test_mha_and_nrrd_of_the_nwire_recording_are_identical(plus_images):
    a = read_sequence(plus_images / "NwirePhantomFreehand.igs.mha")
    b = read_sequence(plus_images / "NwirePhantomFreehand.igs.nrrd")
    assert a.images.shape == (97, 616, 820)
    assert_same(a, b, header_fields=False)
    assert list(a.transforms) == ["ProbeToTracker", "ReferenceToTracker", "StylusToTracker"]
    assert not a.transform_valid["StylusToTracker"][0]
    assert a.timestamps[0] == 345.627957
    np.testing.assert_array_equal(a.transforms["ProbeToTracker"][0, 0], [0.956683, -0.263308, 0.124204, -190.886])


def test_details_of_real_files(plus_images):
    video = read_sequence(plus_images / "Prostate10_video.igs.mhd")
    # the header skips frame index 2 but the detached data holds 10 frames
    assert video.images.shape == (10, 480, 640)
    assert np.isnan(video.timestamps[2]) and not video.transform_valid["ToolToTracker"][2]
    assert video.frame_numbers.tolist() == [1, 2, -1, 3, 4, 5, 6, 7, 8, 9]
    np.testing.assert_array_equal(video.spacing, [0.3, 0.3])
    tracker = read_sequence(plus_images / "WaterTankBottomTranslationTrackerBuffer-trimmed.igs.mha")
    assert tracker.tracking_only and len(tracker) == 801 and not tracker.image_valid.any()
    assert tracker.unfiltered_timestamps[0] == 7415.68
    interp = read_sequence(plus_images / "TransformInterpolationTest.igs.mha")
    assert interp.frame_fields["Stylus"][0] == "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"
    assert interp.transform_valid["ReferenceToTracker"].all()  # no status field means OK
    color = read_sequence(plus_images / "ColorNrrdSample.igs.nrrd")
    assert color.images.shape == (1, 648, 1152, 3) and color.components == 3
    small = read_sequence(plus_images / "NrrdSample.igs.nrrd")
    assert small.images.dtype == np.int16 and small.images.shape == (1, 256, 256)
    cropped = read_sequence(plus_images / "NwirePhantomFreehandCropped.igs.mha")
    np.testing.assert_array_equal(cropped.transforms["ImageToCroppedImage"][0, :2, 3], [-335, -285])
    # the same pixels in both NWire files: one zlib stream over all frames
    full = read_sequence(plus_images / "NwirePhantomFreehand.igs.mha")
    assert full.images.sum() > 0


@pytest.mark.parametrize("orientation", ["MF", "MN", "UF", "UN", "FM", "NM", "FU", "NU", "MFA", "UND"])
def test_orientation_round_trip_and_meaning(orientation, tmp_path):
    img = np.arange(2 * 3 * 4, dtype=np.uint8).reshape(2, 3, 4)  # MF: 3 rows (depth), 4 columns
    stored = from_mf(img, orientation)
    np.testing.assert_array_equal(to_mf(stored, orientation), img)
    seq = TrackedSequence(images=img, timestamps=[0.0, 1.0], orientation=orientation)
    write_sequence(tmp_path / "o.mha", seq)
    raw = read_sequence(tmp_path / "o.mha")
    np.testing.assert_array_equal(raw.images, img)
    assert raw.orientation == orientation


def test_orientation_semantics():
    img = np.array([[[1, 2], [3, 4]]], np.uint8)  # MF: row = depth, column = lateral
    np.testing.assert_array_equal(from_mf(img, "UF")[0], [[2, 1], [4, 3]])  # lateral flipped
    np.testing.assert_array_equal(from_mf(img, "MN")[0], [[3, 4], [1, 2]])  # depth flipped
    np.testing.assert_array_equal(from_mf(img, "FM")[0], [[1, 3], [2, 4]])  # transposed
    with pytest.raises(ValueError, match="orientation"):
        from_mf(img, "QQ")


def test_writes_requested_orientation(tmp_path):
    seq = sample_sequence(frames=3)
    write_sequence(tmp_path / "un.mha", seq, orientation="UN", compress=False)
    header = (tmp_path / "un.mha").read_bytes()
    assert b"UltrasoundImageOrientation = UN" in header
    back = read_sequence(tmp_path / "un.mha")
    np.testing.assert_array_equal(back.images, seq.images)


def test_float_text_round_trip_is_lossless(tmp_path):
    rng = np.random.default_rng(0)
    poses = ev.transforms.from_rotvec(rng.normal(size=(5, 3)), rng.normal(size=(5, 3)) * 1e3)
    seq = TrackedSequence(
        images=np.zeros((5, 2, 2), np.float32), timestamps=rng.uniform(0, 1e6, 5), transforms={"ProbeToTracker": poses}
    )
    for suffix in (".mha", ".nrrd"):
        write_sequence(tmp_path / f"f{suffix}", seq)
        back = read_sequence(tmp_path / f"f{suffix}")
        np.testing.assert_array_equal(back.transforms["ProbeToTracker"], poses)
        np.testing.assert_array_equal(back.timestamps, seq.timestamps)


@pytest.mark.parametrize("dtype", [np.uint8, np.int8, np.uint16, np.int16, np.uint32, np.int32, np.float32, np.float64])
def test_pixel_types(dtype, tmp_path):
    img = (np.arange(3 * 4 * 5) - 7).astype(dtype).reshape(3, 4, 5)
    seq = TrackedSequence(images=img, timestamps=[0.0, 0.1, 0.2])
    for suffix in (".mha", ".mhd", ".nrrd"):
        write_sequence(tmp_path / f"p{suffix}", seq)
        back = read_sequence(tmp_path / f"p{suffix}")
        assert back.images.dtype == img.dtype
        np.testing.assert_array_equal(back.images, img)


def _slicer_file(path: Path, list_first: bool, frames: np.ndarray, times):
    n, h, w = frames.shape
    if list_first:
        sizes, kinds, dirs, axis = f"{n} {w} {h} 1", "list domain domain domain", "none (0.5,0,0) (0,0.5,0) (0,0,1)", 0
        data = frames  # list axis slowest in memory order? no: first axis is fastest
        data = np.ascontiguousarray(np.moveaxis(frames, 0, -1))  # (h, w, n): n fastest
    else:
        sizes, kinds, dirs, axis = f"{w} {h} 1 {n}", "domain domain domain list", "(0.5,0,0) (0,0.5,0) (0,0,1) none", 3
        data = frames
    header = (
        "NRRD0004\n# written by hand in the layout of 3D Slicer's Sequences module\n"
        "type: unsigned char\ndimension: 4\nspace: left-posterior-superior\n"
        f"sizes: {sizes}\nspace directions: {dirs}\nkinds: {kinds}\nendian: little\nencoding: gzip\n"
        "space origin: (0,0,0)\n"
        f"axis {axis} index type:=numeric\naxis {axis} index values:={' '.join(map(str, times))}\n"
        f"axis {axis} quantity:=time\naxis {axis} unit:=s\nDataNodeClassName:=vtkMRMLScalarVolumeNode\n\n"
    )
    c = zlib.compressobj(6, zlib.DEFLATED, 31)
    path.write_bytes(header.encode() + c.compress(data.tobytes()) + c.flush())


@pytest.mark.parametrize("list_first", [False, True])
def test_slicer_volume_sequences(list_first, tmp_path):
    frames = np.random.default_rng(1).integers(0, 255, (4, 3, 5), dtype=np.uint8)
    times = [0.0, 0.25, 0.5, 0.75]
    _slicer_file(tmp_path / "s.seq.nrrd", list_first, frames, times)
    seq = read_sequence(tmp_path / "s.seq.nrrd")
    np.testing.assert_array_equal(seq.images, frames)
    np.testing.assert_array_equal(seq.timestamps, times)
    np.testing.assert_array_equal(seq.spacing, [0.5, 0.5])
    assert seq.fields["DataNodeClassName"] == "vtkMRMLScalarVolumeNode"
    write_sequence(tmp_path / "w.seq.nrrd", seq)
    text = (tmp_path / "w.seq.nrrd").read_bytes().split(b"\n\n")[0].decode()
    assert "axis 3 index values:=0 0.25 0.5 0.75" in text and "kinds: domain domain domain list" in text
    assert_same(seq, read_sequence(tmp_path / "w.seq.nrrd"))


# --- bad input -----------------------------------------------------------------------------
def _mha(tmp_path, header: str, data: bytes = b"", name="bad.mha") -> Path:
    p = tmp_path / name
    p.write_bytes(header.encode() + data)
    return p


BASE = "ObjectType = Image\nNDims = 3\nDimSize = 4 3 2\nElementType = MET_UCHAR\n"


@pytest.mark.parametrize(
    "header,data,field,message",
    [
        (BASE + "ElementDataFile = LOCAL\n", bytes(10), "ElementDataFile", "holds only 10"),
        (
            BASE.replace("MET_UCHAR", "MET_QUAD") + "ElementDataFile = LOCAL\n",
            bytes(24),
            "ElementType",
            "unknown element type",
        ),
        (
            BASE + "CompressedData = True\nCompressedDataSize = 5000\nElementDataFile = LOCAL\n",
            zlib.compress(bytes(24)),
            "CompressedDataSize",
            "holds only",
        ),
        (
            BASE.replace("4 3 2", "4000 3000 2000") + "CompressedData = True\nElementDataFile = LOCAL\n",
            zlib.compress(bytes(24)),
            "ElementDataFile",
            "more than",
        ),
        (
            BASE + "CompressedData = True\nElementDataFile = LOCAL\n",
            b"not zlib at all" * 4,
            "ElementDataFile",
            "corrupt",
        ),
        (
            BASE + "CompressedData = True\nElementDataFile = LOCAL\n",
            zlib.compress(bytes(20)),
            "ElementDataFile",
            "holds only 20",
        ),
        (
            BASE + "Seq_Frame0000_ProbeToTrackerTransform = 1 0 0\nElementDataFile = LOCAL\n",
            bytes(24),
            "Seq_Frame0000_ProbeToTrackerTransform",
            "16 numbers",
        ),
        (
            BASE + "Seq_Frame0000_Timestamp = soon\nElementDataFile = LOCAL\n",
            bytes(24),
            "Seq_Frame0000_Timestamp",
            "numbers",
        ),
        (BASE + "Seq_Frame0005_Timestamp = 1\nElementDataFile = LOCAL\n", bytes(24), "Seq_Frame0005", "beyond"),
        (BASE, b"", "ElementDataFile", "ends without"),
        ("ObjectType = Image\nthis line is wrong\n", b"", "line 2", "Key = Value"),
        (BASE.replace("4 3 2", "4 3") + "ElementDataFile = LOCAL\n", bytes(24), "DimSize", "expected 3 numbers"),
        (BASE + "ElementDataFile = ../outside.raw\n", b"", "ElementDataFile", "outside"),
        (BASE + "ElementDataFile = missing.raw\n", b"", "ElementDataFile", "does not exist"),
        (
            BASE + "UltrasoundImageOrientation = QZ\nElementDataFile = LOCAL\n",
            bytes(24),
            "UltrasoundImageOrientation",
            "orientation",
        ),
    ],
)
def test_bad_files_raise_format_error_naming_file_and_field(tmp_path, header, data, field, message):
    (tmp_path / "sub").mkdir()
    p = _mha(tmp_path / "sub", header, data)
    (tmp_path / "outside.raw").write_bytes(bytes(24))
    with pytest.raises(FormatError, match=message) as info:
        read_sequence(p)
    assert info.value.field.startswith(field)
    assert str(p) in str(info.value)


def test_truncated_real_file(plus_images, tmp_path):
    data = (plus_images / "SpinePhantomFreehand.igs.mha").read_bytes()
    p = tmp_path / "truncated.mha"
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError, match="CompressedDataSize"):
        read_sequence(p)
    nrrd = (plus_images / "NwirePhantomFreehand.igs.nrrd").read_bytes()
    q = tmp_path / "truncated.nrrd"
    q.write_bytes(nrrd[: len(nrrd) - 1000])
    with pytest.raises(FormatError, match="stream holds only|corrupt"):
        read_sequence(q)


def test_bad_nrrd_headers(tmp_path):
    p = tmp_path / "b.nrrd"
    p.write_bytes(b"NRRD0004\ntype: quaternion\ndimension: 3\nsizes: 2 2 1\nencoding: raw\n\n" + bytes(4))
    with pytest.raises(FormatError, match="type"):
        read_sequence(p)
    p.write_bytes(b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 1\nencoding: hex\n\n" + bytes(4))
    with pytest.raises(FormatError, match="encoding"):
        read_sequence(p)
    p.write_bytes(
        b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 5\nkinds: domain domain list\nencoding: raw\n\n" + bytes(4)
    )
    with pytest.raises(FormatError, match="holds only 4"):
        read_sequence(p)
    p.write_bytes(b"PNG not nrrd\n")
    with pytest.raises(FormatError, match="not a NRRD"):
        read_sequence(p)


def test_unknown_extension_and_missing_file(tmp_path):
    with pytest.raises(ValueError, match="unknown sequence file type"):
        read_sequence(tmp_path / "x.png")
    with pytest.raises(FileNotFoundError):
        read_sequence(tmp_path / "x.mha")


def test_sequence_validation_errors():
    with pytest.raises(ValueError, match="timestamps"):
        TrackedSequence(images=np.zeros((2, 2, 2), np.uint8), timestamps=[0.0])
    with pytest.raises(ValueError, match="ProbeToTracker"):
        TrackedSequence(
            images=np.zeros((2, 2, 2), np.uint8), timestamps=[0.0, 1.0], transforms={"ProbeToTracker": np.eye(4)}
        )
    with pytest.raises(ValueError, match="suffix"):
        TrackedSequence(
            images=np.zeros((1, 2, 2), np.uint8),
            timestamps=[0.0],
            transforms={"ProbeToTrackerTransform": np.eye(4)[None]},
        )
