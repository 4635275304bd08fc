import nrrd
import numpy as np
import pytest

from echovox.io import FormatError, Volume, read_volume, write_volume


def test_reads_plus_reference_volume_geometry(plus_images):
    vol = read_volume(plus_images / "vtkVolumeReconstructorTestNNMEANvolumeRef.mha")
    assert vol.dimensions == (147, 106, 105)
    assert vol.data.shape == (105, 106, 147) and vol.data.dtype == np.uint8
    np.testing.assert_array_equal(vol.origin, [-74.5217, 165.573, 29.072])
    np.testing.assert_array_equal(vol.spacing, [0.5, 0.5, 0.5])
    np.testing.assert_array_equal(vol.direction, np.eye(3))
    assert vol.data.max() > 0


@pytest.mark.parametrize("suffix", [".nrrd", ".mha", ".mhd"])
@pytest.mark.parametrize("compress", [True, False])
def test_round_trip_with_accumulation(tmp_path, suffix, compress):
    rng = np.random.default_rng(2)
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    vol = Volume(
        rng.integers(0, 255, (4, 5, 6), dtype=np.uint8),
        [1.5, -2.25, 30.0],
        [0.5, 0.25, 1.0],
        rot,
        accumulation=rng.integers(0, 65535, (4, 5, 6), dtype=np.uint16),
    )
    write_volume(tmp_path / f"v{suffix}", vol, accumulation_path=tmp_path / f"a{suffix}", compress=compress)
    back = read_volume(tmp_path / f"v{suffix}", accumulation_path=tmp_path / f"a{suffix}")
    np.testing.assert_array_equal(back.data, vol.data)
    np.testing.assert_array_equal(back.accumulation, vol.accumulation)
    np.testing.assert_allclose(back.origin, vol.origin)
    np.testing.assert_allclose(back.spacing, vol.spacing)
    np.testing.assert_allclose(back.direction, vol.direction, atol=1e-15)
    np.testing.assert_allclose(back.index_to_world, vol.index_to_world, atol=1e-15)


def test_nrrd_geometry_as_slicer_reads_it(tmp_path):
    """pynrrd (the reader 3D Slicer's scripts use) sees LPS space, the axis vectors and origin."""
    vol = Volume(np.zeros((2, 3, 4), np.float32), [10.0, 20.0, 30.0], [0.5, 0.6, 0.7])
    write_volume(tmp_path / "v.nrrd", vol)
    data, header = nrrd.read(str(tmp_path / "v.nrrd"))
    assert data.shape == (4, 3, 2)  # Fortran order: x, y, z
    assert header["space"] == "left-posterior-superior"
    np.testing.assert_allclose(header["space directions"], np.diag([0.5, 0.6, 0.7]))
    np.testing.assert_allclose(header["space origin"], [10, 20, 30])


def test_vector_volume(tmp_path):
    vol = Volume(np.arange(2 * 3 * 4 * 3, dtype=np.uint8).reshape(2, 3, 4, 3), [0, 0, 0], [1, 1, 1])
    for suffix in (".nrrd", ".mha"):
        write_volume(tmp_path / f"c{suffix}", vol)
        np.testing.assert_array_equal(read_volume(tmp_path / f"c{suffix}").data, vol.data)


def test_bad_volumes(tmp_path):
    with pytest.raises(ValueError, match="spacing"):
        Volume(np.zeros((2, 2, 2)), [0, 0, 0], [1, 0, 1])
    with pytest.raises(ValueError, match="accumulation"):
        Volume(np.zeros((2, 2, 2)), [0, 0, 0], [1, 1, 1], accumulation=np.zeros((2, 2)))
    p = tmp_path / "bad.mha"
    p.write_bytes(
        b"ObjectType = Image\nNDims = 3\nDimSize = 10 10 10\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n"
        + bytes(100)
    )
    with pytest.raises(FormatError, match="holds only 100"):
        read_volume(p)
    q = tmp_path / "bad.nrrd"
    q.write_bytes(b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 10 10 10\nencoding: gzip\n\nnot gzip")
    with pytest.raises(FormatError, match="bad.nrrd"):
        read_volume(q)
    with pytest.raises(ValueError, match="no accumulation"):
        write_volume(
            tmp_path / "x.nrrd",
            Volume(np.zeros((2, 2, 2)), [0, 0, 0], [1, 1, 1]),
            accumulation_path=tmp_path / "a.nrrd",
        )
