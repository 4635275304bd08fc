"""Mesh files written and read back; 16-bit depth PNGs as RGB-D sensors and OpenCV write them."""

import cv2
import numpy as np
import pytest

import echovox as ev
from echovox.demo.samples import sample_bone
from echovox.io import FormatError


@pytest.mark.parametrize("ext", ["ply", "obj", "stl"])
def test_meshes_round_trip(tmp_path, ext):
    v, f = sample_bone(length=40.0, sections=8, around=10)
    path = tmp_path / f"bone.{ext}"
    ev.io.write_mesh(path, ev.io.Mesh(v, f))
    back = ev.io.read_mesh(path)
    if ext == "stl":
        # STL keeps each triangle's corners, in float32
        np.testing.assert_allclose(back.vertices[back.faces], v[f], rtol=0, atol=1e-4)
        np.testing.assert_array_equal(back.vertices[back.faces], v[f].astype(np.float32))
    else:
        np.testing.assert_array_equal(back.vertices, v)
        np.testing.assert_array_equal(back.faces, f)


def test_bad_meshes_are_not_written(tmp_path):
    v, f = sample_bone(length=40.0, sections=8, around=10)
    with pytest.raises(ValueError, match="unknown mesh format"):
        ev.io.write_mesh(tmp_path / "bone.vtk", (v, f))
    with pytest.raises(ValueError, match="index the"):
        ev.io.write_mesh(tmp_path / "bone.ply", (v, f + len(v)))
    with pytest.raises(ValueError, match="integer faces"):
        ev.io.write_mesh(tmp_path / "bone.ply", (v, f.astype(float)))


def test_depth_pngs_round_trip_and_match_opencv(tmp_path):
    rng = np.random.default_rng(2)
    depth = rng.uniform(300, 1200, size=(48, 64)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.1] = np.nan
    path = tmp_path / "depth.png"
    ev.io.write_depth_png(path, depth, depth_scale=0.25)
    units = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert units.dtype == np.uint16
    np.testing.assert_array_equal(
        units, np.where(np.isnan(depth), 0, np.rint(np.nan_to_num(depth) / 0.25)).astype(np.uint16)
    )
    back = ev.io.read_depth_png(path, depth_scale=0.25)
    np.testing.assert_array_equal(np.isnan(back), np.isnan(depth))
    assert np.nanmax(np.abs(back - depth)) <= 0.125
    # what OpenCV writes (a RealSense frame saved with cv2.imwrite), read back in mm
    cv2.imwrite(str(tmp_path / "cv.png"), units)
    np.testing.assert_array_equal(ev.io.read_depth_png(tmp_path / "cv.png", 0.25), back)


def test_bad_depth_pngs_raise_clear_errors(tmp_path):
    ev.io.write_png(tmp_path / "grey.png", np.zeros((4, 4), np.uint8))
    with pytest.raises(FormatError, match="16-bit"):
        ev.io.read_depth_png(tmp_path / "grey.png")
    with pytest.raises(ValueError, match="depth_scale"):
        ev.io.read_depth_png(tmp_path / "grey.png", depth_scale=0)
    with pytest.raises(ValueError, match="65,535"):
        ev.io.write_depth_png(tmp_path / "far.png", np.full((2, 2), 70000.0))
