"""Evaluation: depth maps of posed models against float64 ray casts (and Open3D's when it is
installed), RGB-D back-projection round trips, the VBSE, and mesh distances against brute force
and trimesh."""

import numpy as np
import pytest

import echovox as ev
from echovox import evaluation as evl
from echovox import transforms as tf
from echovox.demo.samples import sample_bone
from echovox.tracking import Camera

PINHOLE = Camera(np.array([[180.0, 0.3, 79.6], [0.0, 182.0, 61.2], [0.0, 0.0, 1.0]]), np.zeros(5), (160, 120))
DISTORTED = Camera(PINHOLE.matrix, np.array([-0.28, 0.09, 0.001, -0.0015, -0.01]), (160, 120))


def bone_in_view(model, distance=200.0, tilt=(1.3, 0.2, 0.1)):
    """ModelToCamera putting the model's centre `distance` mm ahead, tilted."""
    c = model.vertices.mean(axis=0)
    return tf.compose(
        tf.from_rotvec(np.zeros(3), [0.0, 0.0, distance]),
        tf.from_rotvec(np.array(tilt)),
        tf.from_rotvec(np.zeros(3), -c),
    )


def ray_cast_depth(model, camera, model_to_camera):
    """The reference: each pixel's ray cast in float64 in the model's frame, as z-depth."""
    w, h = camera.size
    rays = camera.rays().reshape(-1, 2)
    d = np.column_stack([rays, np.ones(len(rays))])
    inv = tf.invert(model_to_camera)
    hits = model.raycast(np.broadcast_to(inv[:3, 3], d.shape), d @ inv[:3, :3].T)
    depth = np.where(hits.found, hits.distance / np.linalg.norm(d, axis=1), np.nan)
    return depth.reshape(h, w), np.where(hits.found, hits.triangle, -1).reshape(h, w)


def near_silhouette(hit):
    """Pixels next to one whose hit differs (a ray grazing the outline)."""
    edge = np.zeros_like(hit)
    for axis in (0, 1):
        for s in (1, -1):
            edge |= hit != np.roll(hit, s, axis=axis)
    return edge


@pytest.mark.parametrize("camera", [PINHOLE, DISTORTED], ids=["pinhole", "distorted"])
def test_depth_maps_equal_float64_ray_casts(camera):
    model = ev.SurfaceModel(*sample_bone(length=120.0, sections=40, around=32))
    pose = bone_in_view(model)
    depth = model.render_depth(camera, pose)
    assert depth.dtype == np.float32 and depth.shape == (120, 160)
    r = evl.render_surface(camera, [(model, pose)], normals=True)
    want, triangles = ray_cast_depth(model, camera, pose)
    both = r.hit & np.isfinite(want)
    assert both.sum() > 2000, "the bone fills a good part of the image"
    assert np.max(np.abs(r.depth[both] - want[both])) < 1e-9
    # the same hit mask, but for rays that graze the outline
    differ = r.hit != np.isfinite(want)
    assert differ.sum() <= 3 and np.all(near_silhouette(r.hit)[differ])
    # the triangle hit: the same one, or one as deep (an edge shared by two triangles)
    same = r.triangle[both] == triangles[both]
    assert same.mean() > 0.99
    np.testing.assert_array_equal(depth, r.depth.astype(np.float32))
    # normals are unit, in the camera frame, facing the camera
    n = r.normal[r.hit]
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0) and np.mean(n[:, 2] < 0) > 0.99
    # nothing within a depth short of the bone
    assert np.isnan(model.render_depth(camera, pose, max_depth=150.0)).all()


def test_the_nearest_of_several_targets_wins():
    model = ev.SurfaceModel(*sample_bone(length=120.0, sections=40, around=32))
    far, near = bone_in_view(model, 300.0), bone_in_view(model, 200.0, tilt=(1.3, -0.2, 0.6))
    r = evl.render_surface(PINHOLE, [(model, far), (model, near)])
    a, b = model.render_depth(PINHOLE, far).astype(np.float64), model.render_depth(PINHOLE, near).astype(np.float64)
    expect = np.fmin(a, b)
    np.testing.assert_allclose(r.depth.astype(np.float32), expect, rtol=0, atol=0)
    assert set(np.unique(r.target)) == {-1, 0, 1}
    assert np.all(r.target[np.isfinite(b) & ~(a < b)] == 1)
    np.testing.assert_array_equal(evl.render_depth(PINHOLE, [(model, far), (model, near)]), r.depth.astype(np.float32))


def test_the_tibia_renders_as_open3d_casts_it(shared_data):
    """Open3D's RaycastingScene with rays through OpenCV's pixel centres: within its float32
    precision (0.01 mm) where both hit, the same hit mask but for grazing rays."""
    o3d = pytest.importorskip("open3d")
    model = ev.SurfaceModel.from_file(shared_data / "meshes" / "VHF_Left_Bone_Tibia_smooth.stl", band=None)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(model.vertices.astype(np.float32)), o3d.core.Tensor(model.faces.astype(np.uint32))
    )
    for w, h, f in ((640, 480, 600.0), (1280, 720, 900.0)):
        camera = Camera(
            np.array([[f, 0, (w - 1) / 2 + 3.3], [0, f, (h - 1) / 2 - 2.1], [0, 0, 1]]), np.zeros(5), (w, h)
        )
        pose = bone_in_view(model, 400.0, tilt=(1.2, 0.3, 0.2))
        depth = model.render_depth(camera, pose).astype(np.float64)
        inv = tf.invert(pose)
        d = np.column_stack([camera.rays().reshape(-1, 2), np.ones(w * h)]) @ inv[:3, :3].T
        rays = np.column_stack([np.broadcast_to(inv[:3, 3], d.shape), d]).astype(np.float32)
        t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().reshape(h, w).astype(np.float64)
        theirs = np.where(np.isfinite(t), t, np.nan)
        both = np.isfinite(depth) & np.isfinite(theirs)
        assert both.sum() > 0.03 * w * h
        assert np.max(np.abs(depth[both] - theirs[both])) < 0.01
        differ = np.isfinite(depth) != np.isfinite(theirs)
        assert differ.sum() <= 0.002 * both.sum() and np.all(near_silhouette(np.isfinite(depth))[differ])


@pytest.mark.parametrize("camera", [PINHOLE, DISTORTED], ids=["pinhole", "distorted"])
def test_depth_to_points_and_back(camera):
    model = ev.SurfaceModel(*sample_bone(length=120.0, sections=40, around=32))
    depth = model.render_depth(camera, bone_in_view(model))
    cloud = evl.depth_to_points(depth, camera)
    assert len(cloud.points) == np.isfinite(depth).sum() and cloud.colours is None
    np.testing.assert_array_equal(evl.points_to_depth(cloud.points, camera), depth)
    # the points lie on the posed surface
    inv = tf.invert(bone_in_view(model))
    on = model.closest_points(cloud.points @ inv[:3, :3].T + inv[:3, 3])
    assert np.max(np.abs(on.distance)) < 1e-4
    # a mask and colours
    mask = np.zeros(depth.shape, bool)
    mask[40:80, 50:110] = True
    image = np.arange(depth.size * 3, dtype=np.uint32).reshape(*depth.shape, 3)
    part = evl.depth_to_points(depth, camera, mask=mask, colour=image)
    u, v = part.pixels.T
    assert np.all(mask[v, u]) and len(u) == (mask & np.isfinite(depth)).sum()
    np.testing.assert_array_equal(part.colours, image[v, u])


def test_vbse_is_the_median_of_the_known_error():
    model = ev.SurfaceModel(*sample_bone(length=120.0, sections=40, around=32))
    rendered = model.render_depth(PINHOLE, bone_in_view(model)).astype(np.float64)
    rng = np.random.default_rng(4)
    # sensor-like: noise growing with depth, outliers (flying pixels), quantisation to 0.1 mm,
    # holes written as 0, and background where the model has no surface
    error = rng.normal(scale=0.002 * rendered) + np.where(
        rng.random(rendered.shape) < 0.02, rng.normal(scale=15.0, size=rendered.shape), 0.0
    )
    measured = np.round((rendered + error) * 10) / 10
    holes = rng.random(rendered.shape) < 0.1
    measured[holes] = 0.0
    measured[~np.isfinite(rendered)] = np.where(rng.random((~np.isfinite(rendered)).sum()) < 0.5, 900.0, 0.0)
    s = evl.surface_error(measured, rendered)
    both = np.isfinite(rendered) & ~holes
    known = measured[both] - rendered[both]
    assert s.vbse == pytest.approx(np.median(np.abs(known)), abs=1e-12)
    assert (
        s.valid_both == both.sum()
        and s.valid_rendered == np.isfinite(rendered).sum()
        and s.valid_measured == (measured > 0).sum()
    )
    assert 0.2 < s.vbse < 0.4 and s.percentiles[50.0] == pytest.approx(s.vbse)
    assert s.bias == pytest.approx(np.median(known))
    np.testing.assert_array_equal(np.isfinite(s.signed), both)
    masked = evl.surface_error(measured, rendered, mask=np.isfinite(rendered) & (np.arange(160) < 80))
    assert masked.valid_both < s.valid_both
    empty = evl.surface_error(np.zeros((4, 4)), np.ones((4, 4)))
    assert np.isnan(empty.vbse) and empty.valid_both == 0


def closest_on_triangles(p, a, b, c):
    """Brute force: the distance from p (3,) to each triangle (Ericson's regions, vectorised)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp, cp = p - b, p - c
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v, w = vb * denom, vc * denom
        q = a + ab * v[:, None] + ac * w[:, None]
        e_ab = a + ab * (d1 / (d1 - d3))[:, None]
        e_ac = a + ac * (d2 / (d2 - d6))[:, None]
        e_bc = b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[:, None]
    regions = [
        (d1 <= 0) & (d2 <= 0),
        (d3 >= 0) & (d4 <= d3),
        (d6 >= 0) & (d5 <= d6),
        (vc <= 0) & (d1 >= 0) & (d3 <= 0),
        (vb <= 0) & (d2 >= 0) & (d6 <= 0),
        (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
    ]
    q = np.select([r[:, None] for r in regions], [a, b, c, e_ab, e_ac, e_bc], q)
    return np.linalg.norm(p - q, axis=1)


def test_mesh_distances_equal_brute_force():
    va, fa = sample_bone(length=40.0, sections=12, around=10)
    vb, fb = sample_bone(length=44.0, sections=9, around=14)
    vb = vb @ tf.from_rotvec([0.05, 0.02, 0.0])[:3, :3].T + [0.7, -0.4, 1.5]
    d = evl.mesh_distance((va, fa), ev.io.Mesh(vb, fb))
    for pts, (v, f), got in ((va, (vb, fb), d.distances_ab), (vb, (va, fa), d.distances_ba)):
        want = np.array([closest_on_triangles(p, v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]).min() for p in pts])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    both = np.concatenate([d.distances_ab, d.distances_ba])
    assert (
        d.hausdorff == both.max()
        and d.rmse == pytest.approx(np.sqrt(np.mean(both**2)))
        and d.mean == pytest.approx(both.mean())
    )
    assert d.hausdorff_ab == d.distances_ab.max() and d.percentiles[50.0] == pytest.approx(np.median(both))
    assert evl.mesh_distance((va, fa), (va, fa)).hausdorff == 0.0


def test_mesh_distances_are_the_same_bits_from_arrays_models_and_bands():
    # arrays get a distance-only model; SurfaceModels answer from their tree or built band
    va, fa = sample_bone(length=40.0, sections=12, around=10)
    vb, fb = sample_bone(length=44.0, sections=9, around=14)
    vb = vb @ tf.from_rotvec([0.05, 0.02, 0.0])[:3, :3].T + [0.7, -0.4, 1.5]
    fb = fb[np.random.default_rng(2).random(len(fb)) > 0.1]  # holes
    arrays = evl.mesh_distance((va, fa), (vb, fb))
    models = evl.mesh_distance(ev.SurfaceModel(va, fa, band=None), ev.SurfaceModel(vb, fb, band=None))
    banded = [ev.SurfaceModel(v, f, band=20.0) for v, f in ((va, fa), (vb, fb))]
    for m in banded:
        m.build_band()
    bands = evl.mesh_distance(*banded)
    for other in (models, bands):
        assert np.array_equal(arrays.distances_ab, other.distances_ab) and np.array_equal(
            arrays.distances_ba, other.distances_ba
        )
    with pytest.raises(ValueError, match="faces must index"):
        evl.mesh_distance((va, fa), (vb, fb + len(vb)))


def test_mesh_distances_equal_trimesh_on_the_tibia(shared_data):
    trimesh = pytest.importorskip("trimesh")
    pytest.importorskip("rtree")
    mesh = ev.io.read_mesh(shared_data / "meshes" / "VHF_Left_Bone_Tibia_smooth.stl")
    rng = np.random.default_rng(3)
    moved = mesh.vertices @ tf.from_rotvec([0.01, -0.02, 0.015])[:3, :3].T + [0.5, -1.0, 0.8]
    idx = rng.choice(len(moved), 3000, replace=False)
    d = evl.mesh_distance((moved, mesh.faces), mesh)
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    _, theirs, _ = trimesh.proximity.closest_point(tm, moved[idx])
    np.testing.assert_allclose(d.distances_ab[idx], theirs, rtol=0, atol=1e-6)


def test_register_meshes_recovers_a_known_motion():
    v, f = sample_bone(length=120.0, sections=40, around=32)
    truth = tf.compose(tf.from_rotvec(np.zeros(3), [0.8, -0.5, 0.6]), tf.from_rotvec([0.02, -0.015, 0.01]))
    moving = v @ tf.invert(truth)[:3, :3].T + tf.invert(truth)[:3, 3]
    r = evl.register_meshes((moving, f), (v, f))
    np.testing.assert_allclose(r.transform, truth, atol=1e-5)
    assert r.distance.rmse < 1e-5 and r.icp.stop == "converged"


def test_bad_evaluation_inputs_raise_clear_errors():
    model = ev.SurfaceModel(*sample_bone(length=60.0, sections=20, around=16))
    with pytest.raises(TypeError, match="camera must be an echovox.tracking.Camera"):
        model.render_depth("camera", np.eye(4))
    with pytest.raises(ValueError, match="model_to_camera"):
        model.render_depth(PINHOLE, np.eye(3))
    with pytest.raises(ValueError, match="not a rigid transform"):
        model.render_depth(PINHOLE, np.diag([2.0, 1, 1, 1]))
    with pytest.raises(ValueError, match="max_depth"):
        model.render_depth(PINHOLE, np.eye(4), max_depth=-1)
    with pytest.raises(ValueError, match="at least one"):
        evl.render_surface(PINHOLE, [])
    with pytest.raises(TypeError, match="SurfaceModel"):
        evl.render_surface(PINHOLE, [("bone", np.eye(4))])
    with pytest.raises(ValueError, match="point cloud"):
        ev.SurfaceModel.from_points(np.eye(3), np.eye(3)).render_depth(PINHOLE, np.eye(4))
    with pytest.raises(ValueError, match="160 x 120"):
        evl.depth_to_points(np.zeros((10, 10)), PINHOLE)
    with pytest.raises(ValueError, match="mask"):
        evl.depth_to_points(np.zeros((120, 160)), PINHOLE, mask=np.zeros((120, 160)))
    with pytest.raises(ValueError, match="one shape"):
        evl.surface_error(np.zeros((4, 4)), np.zeros((4, 5)))
    with pytest.raises(ValueError, match="percentiles"):
        evl.surface_error(np.zeros((4, 4)), np.zeros((4, 4)), percentiles=[120])
    with pytest.raises(TypeError, match="vertices, faces"):
        evl.mesh_distance(3, model)
    with pytest.raises(ValueError, match="point cloud"):
        evl.mesh_distance(ev.SurfaceModel.from_points(np.eye(3), np.eye(3)), model)


def test_target_errors_per_target_and_axis():
    rng = np.random.default_rng(8)
    reference = rng.uniform(-50, 50, size=(12, 3))
    offset = rng.normal(scale=[0.5, 0.2, 1.0], size=(12, 3)) + [0.3, 0.0, -0.2]
    measured = reference + offset
    measured[4] = np.nan  # a pin not found
    t = evl.target_errors(measured, reference)
    keep = np.arange(12) != 4
    d = np.linalg.norm(offset[keep], axis=1)
    assert t.count == 11 and np.isnan(t.distances[4])
    assert (
        t.mean == pytest.approx(d.mean())
        and t.rms == pytest.approx(np.sqrt(np.mean(d**2)))
        and t.max == pytest.approx(d.max())
    )
    np.testing.assert_allclose(t.axis_mean, offset[keep].mean(axis=0))
    np.testing.assert_allclose(t.axis_std, offset[keep].std(axis=0, ddof=1))
    with pytest.raises(ValueError, match="pair up"):
        evl.target_errors(measured[:3], reference)
    assert np.isnan(evl.target_errors(np.full((2, 3), np.nan), reference[:2]).mean)


def test_the_command_line_evaluates_depth_images_and_meshes(tmp_path, capsys):
    import json

    import trimesh

    from echovox.cli import main

    v, f = sample_bone(length=120.0, sections=40, around=32)
    trimesh.Trimesh(v, f, process=False).export(tmp_path / "bone.stl")
    model = ev.SurfaceModel.from_file(tmp_path / "bone.stl")
    camera = Camera(np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]]), np.zeros(5), (640, 480))
    camera.write(tmp_path / "camera.yml")
    pose = bone_in_view(model, 400.0)
    np.savetxt(tmp_path / "pose.txt", pose)
    rendered = model.render_depth(camera, pose).astype(np.float64)
    measured = rendered + np.random.default_rng(1).normal(scale=1.0, size=rendered.shape)
    ev.io.write_depth_png(tmp_path / "depth.png", measured)
    assert (
        main(
            [
                "evaluate",
                "depth",
                str(tmp_path / "depth.png"),
                "--camera",
                str(tmp_path / "camera.yml"),
                "--model",
                str(tmp_path / "bone.stl"),
                "--pose",
                str(tmp_path / "pose.txt"),
                "--report",
                str(tmp_path / "vbse.json"),
                "--error-image",
                str(tmp_path / "err.npy"),
                "--plot",
                str(tmp_path / "err.png"),
            ]
        )
        == 0
    )
    assert (tmp_path / "err.png").stat().st_size > 1000
    report = json.loads((tmp_path / "vbse.json").read_text())
    want = evl.surface_error(ev.io.read_depth_png(tmp_path / "depth.png"), model.render_depth(camera, pose))
    assert report["vbse_mm"] == pytest.approx(want.vbse) and report["valid_both"] == want.valid_both > 5000
    assert 0.5 < report["vbse_mm"] < 1.0 and np.load(tmp_path / "err.npy").shape == (480, 640)
    # a mesh moved 1 mm / 1 degree: its distance before, and after ICP onto the original
    truth = tf.compose(tf.from_rotvec(np.zeros(3), [1.0, 0.0, 0.0]), tf.from_rotvec(np.radians([1.0, 0.0, 0.0])))
    trimesh.Trimesh(v @ truth[:3, :3].T + truth[:3, 3], f, process=False).export(tmp_path / "moved.stl")
    assert (
        main(
            [
                "evaluate",
                "mesh",
                str(tmp_path / "moved.stl"),
                str(tmp_path / "bone.stl"),
                "--report",
                str(tmp_path / "before.json"),
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "evaluate",
                "mesh",
                str(tmp_path / "moved.stl"),
                str(tmp_path / "bone.stl"),
                "--register",
                "--report",
                str(tmp_path / "after.json"),
                "--distances",
                str(tmp_path / "d.npz"),
                "--plot",
                str(tmp_path / "d.svg"),
            ]
        )
        == 0
    )
    assert (tmp_path / "d.svg").read_text().startswith("<?xml")
    before, after = (json.loads((tmp_path / n).read_text()) for n in ("before.json", "after.json"))
    assert before["distances_mm"]["rmse"] > 0.3 and after["distances_mm"]["rmse"] < 1e-3
    np.testing.assert_allclose(np.array(after["registration"]["moving_to_reference"]), tf.invert(truth), atol=1e-4)
    assert len(np.load(tmp_path / "d.npz")["distances_ab"]) == len(
        trimesh.load(tmp_path / "moved.stl", process=False).vertices
    )
    assert "VBSE" in capsys.readouterr().out


def ellipsoid_volume(label: bool):
    n, h, r = 80, 0.5, np.array([14.0, 11.0, 8.0])
    z, y, x = np.meshgrid(*(np.arange(n) * h - (n - 1) * h / 2,) * 3, indexing="ij")
    g = (x / r[0]) ** 2 + (y / r[1]) ** 2 + (z / r[2]) ** 2
    rotation = tf.from_rotvec([0.3, -0.2, 0.5])[:3, :3]
    data = (g <= 1).astype(np.uint8) if label else 1 - g
    return ev.io.Volume(data, origin=[10.0, 20.0, 30.0], spacing=[h, h, h], direction=rotation), r, (n - 1) * h / 2


def off_ellipsoid(vertices, volume, r, centre):
    """First-order distances (mm) of points in the volume's frame to the true ellipsoid."""
    p = (vertices - volume.origin) @ volume.direction - centre
    return ((p / r) ** 2).sum(axis=1) - 1, np.linalg.norm(2 * p / r**2, axis=1)


@pytest.mark.parametrize("label", [False, True], ids=["field", "label volume"])
def test_extracted_meshes_are_closed_and_on_the_surface(label):
    volume, r, centre = ellipsoid_volume(label)
    mesh = evl.extract_mesh(volume, 0.5 if label else 0.0, smooth=10 if label else 0)
    g, grad = off_ellipsoid(mesh.vertices, volume, r, centre)
    d = g / grad
    # within a fraction of the 0.5 mm voxels (the label volume's steps smoothed)
    assert np.sqrt(np.mean(d**2)) < (0.15 if label else 0.01)
    # closed and outward: each directed edge once, its reverse once; positive enclosed volume
    e = np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]], mesh.faces[:, [2, 0]]])
    directed = {tuple(x) for x in e}
    assert len(directed) == len(e) and all((b, a) in directed for a, b in directed)
    v = mesh.vertices[mesh.faces]
    enclosed = np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6
    assert enclosed == pytest.approx(4 / 3 * np.pi * r.prod(), rel=0.03)
    # a second, smaller piece is dropped unless asked for
    data = volume.data.copy()
    data[:4, :4, :4] = 1
    two = ev.io.Volume(data, volume.origin, volume.spacing, volume.direction)
    level = 0.5 if label else 0.0
    assert len(evl.extract_mesh(two, level).faces) == len(evl.extract_mesh(volume, level).faces)
    assert len(evl.extract_mesh(two, level, largest=False).faces) > len(evl.extract_mesh(volume, level).faces)


def test_bad_volumes_for_meshes_raise_clear_errors():
    volume, _, _ = ellipsoid_volume(True)
    with pytest.raises(ValueError, match="never cross"):
        evl.extract_mesh(volume, 2.0)
    with pytest.raises(TypeError, match="Volume"):
        evl.extract_mesh(volume.data, 0.5)
    with pytest.raises(ValueError, match="smooth"):
        evl.extract_mesh(volume, 0.5, smooth=-1)
    with pytest.raises(ValueError, match="non-finite"):
        evl.extract_mesh(ev.io.Volume(np.full((3, 3, 3), np.nan), (0, 0, 0), (1, 1, 1)), 0.5)


@pytest.mark.parametrize("polarity", ["bright", "dark"])
def test_a_mass_phantom_is_segmented_reconstructed_and_meshed_within_half_a_millimetre(polarity):
    from echovox.demo.mass import evaluate_mass_sweep, inclusion, simulate_mass_sweep
    from echovox.demo.sweep import HEIGHT, WIDTH

    ideal = simulate_mass_sweep(polarity=polarity)
    # frame by frame: the mass found where the frame cuts it (IoU against the truth), not elsewhere
    u, v = np.meshgrid(np.arange(WIDTH, dtype=float), np.arange(HEIGHT, dtype=float))
    pix = np.stack([u.ravel(), v.ravel(), np.zeros(u.size), np.ones(u.size)])
    for i in (5, 60, 75, 135):
        truth = (inclusion((ideal.true_image_to_reference[i] @ pix)[:3].T) < 1).reshape(HEIGHT, WIDTH)
        seg = evl.segment_mass(ideal.sequence.images[i], roi=(20, 40, 160, 140), polarity=polarity)
        if truth.sum() > 1000:
            assert seg.found and (seg.mask & truth).sum() / (seg.mask | truth).sum() > 0.8 and seg.confidence > 0.5
        elif truth.sum() == 0:
            assert not seg.found and not seg.mask.any()
    rows = {}
    for name, mm, deg in (("ideal", 0.0, 0.0), ("poor", 0.5, 0.3)):
        sweep = (
            ideal
            if name == "ideal"
            else simulate_mass_sweep(polarity=polarity, tracking_noise_mm=mm, tracking_noise_deg=deg)
        )
        rows[name] = evaluate_mass_sweep(sweep, "recorded", polarity=polarity)
    assert rows["ideal"]["rmse_after_icp_mm"] < 0.5 and rows["ideal"]["rmse_mm"] <= 0.4
    assert rows["ideal"]["rmse_after_icp_mm"] < rows["poor"]["rmse_after_icp_mm"]
    assert abs(rows["ideal"]["volume_mm3"] / rows["ideal"]["true_volume_mm3"] - 1) < 0.05


@pytest.fixture(scope="module")
def phantom_rows():
    """Each new phantom swept with exact poses and with 1.5 mm / 1.5 degree pose noise, its
    surface by echovox's segmentation and by the plain baseline on the same frames."""
    from echovox.demo.mass import evaluate_mass_sweep
    from echovox.demo.phantoms import PHANTOMS, simulate_phantom_sweep

    rows = {}
    for name in PHANTOMS:
        for noise in (0.0, 1.5):
            sweep = simulate_phantom_sweep(name, tracking_noise_mm=noise, tracking_noise_deg=noise)
            for method in ("refined", "otsu"):
                if noise and method == "otsu":
                    continue
                try:
                    rows[name, noise, method] = evaluate_mass_sweep(sweep, "recorded", method=method)
                except ValueError as e:
                    # the plain baseline can find too little to mesh; echovox's must not
                    assert method == "otsu" and "never reach a half" in str(e), (name, noise, method, e)
                    rows[name, noise, method] = {"rmse_mm": float("inf")}
    return rows


@pytest.mark.parametrize("name", ["speckle-volume", "faint-attenuating", "hypoechoic-shadowed", "bright-at-edge"])
def test_a_phantom_of_another_make_is_what_it_says(name):
    from echovox.demo.phantoms import PHANTOMS, simulate_phantom_sweep
    from echovox.demo.sweep import HEIGHT, WIDTH

    spec = PHANTOMS[name]
    sweep = simulate_phantom_sweep(name, frames=12)
    again = simulate_phantom_sweep(name, frames=12)
    np.testing.assert_array_equal(sweep.sequence.images, again.sequence.images)
    assert sweep.sequence.images.shape == (12, HEIGHT, WIDTH) and sweep.polarity == spec.polarity
    x, y, w, h = sweep.roi
    assert 0 <= x and 0 <= y and x + w <= WIDTH and y + h <= HEIGHT
    # the mass echoes as the phantom says (the frame through its middle, grey levels inside
    # against the tissue just around it, above any reflector)
    u, v = np.meshgrid(np.arange(WIDTH, dtype=float), np.arange(HEIGHT, dtype=float))
    pix = np.stack([u.ravel(), v.ravel(), np.zeros(u.size), np.ones(u.size)])
    p = (sweep.true_image_to_reference[6] @ pix)[:3].T
    q = (p - sweep.centre) @ sweep.rotation / sweep.axes
    s = np.sqrt((q * q).sum(axis=1)).reshape(HEIGHT, WIDTH)
    image = sweep.sequence.images[6].astype(float)
    inside, around = image[s < 0.8].mean(), image[(s > 1.2) & (s < 1.6)].mean()
    assert (inside > around) == (spec.contrast > 1)
    if spec.roi is None:
        # a mass touching the search rectangle's edges: the frames' cuts through it reach them
        cuts = np.zeros((HEIGHT, WIDTH), bool)
        for m in sweep.true_image_to_reference:
            q = ((m @ pix)[:3].T - sweep.centre) @ sweep.rotation / sweep.axes
            cuts |= ((q * q).sum(axis=1) < 1).reshape(HEIGHT, WIDTH)
        rows, cols = np.nonzero(cuts)
        assert (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1) == (x, y, x + w, y + h)


def test_echovox_segmentation_on_phantoms_of_other_makes(phantom_rows):
    from echovox.demo.phantoms import PHANTOMS

    for name in PHANTOMS:
        exact, noisy, plain = (
            phantom_rows[name, 0.0, "refined"],
            phantom_rows[name, 1.5, "refined"],
            phantom_rows[name, 0.0, "otsu"],
        )
        # the surface's error grows with the pose noise, and echovox's is below the plain baseline's
        # issue 32: at most 0.4 mm at exact poses at 0.5 mm voxels on every phantom
        assert exact["rmse_mm"] <= 0.4, (name, exact)
        assert exact["rmse_mm"] < noisy["rmse_mm"], name
        # never behind the plain baseline on the same frames, far ahead where it breaks
        assert exact["rmse_mm"] <= plain["rmse_mm"] + 0.02, (name, exact, plain)
        if name != "speckle-volume":
            assert exact["rmse_mm"] < 0.7 * plain["rmse_mm"], (name, exact, plain)


def test_the_grey_levels_compression_is_judged_from_the_speckle():
    rng = np.random.default_rng(4)
    envelope = np.abs(rng.normal(size=(200, 200)) + 1j * rng.normal(size=(200, 200))) / np.sqrt(2)
    tissue = np.ones((200, 200), bool)
    linear = np.clip(40 * envelope, 0, 255).astype(np.uint8)
    assert evl.compression_of(linear, tissue) == ("amplitude", 0.0)
    for db in (45.0, 60.0, 80.0):
        grey = np.clip(255 * (20 * np.log10(envelope) + 0.6 * db) / db, 0, 255).astype(np.uint8)
        kind, found = evl.compression_of(grey, tissue)
        assert kind == "log" and abs(found - db) < 0.08 * db, (db, found)


def test_the_blur_of_the_compounded_volume_is_undone_on_the_surface():
    from scipy import ndimage

    from echovox.evaluation.mass_mesh import _unblur

    n, spacing, radius, blur = 48, 0.5, 6.0, 1.0
    ax = (np.arange(n) - n / 2 + 0.5) * spacing
    z, y, x = np.meshgrid(ax, ax, ax, indexing="ij")
    r = np.sqrt(x * x + y * y + z * z)
    # a ball's indicator, its boundary sampled finely, then blurred as mass_mesh blurs
    inside = np.clip(0.5 - (r - radius) / spacing, 0, 1).astype(np.float32)
    volume = ev.io.Volume(
        ndimage.gaussian_filter(inside, blur / spacing, mode="constant"), np.full(3, ax[0]), np.full(3, spacing)
    )
    mesh = evl.extract_mesh(volume, 0.5, smooth=10)
    before = np.linalg.norm(mesh.vertices, axis=1).mean()
    after = np.linalg.norm(_unblur(mesh, blur * blur).vertices, axis=1).mean()
    # the blurred ball's half level lies inside by about blur^2 / radius; moved back out
    assert radius - before > 0.6 * blur * blur / radius
    assert abs(after - radius) < 0.3 * abs(before - radius)


def test_bad_frames_for_segmentation_raise_clear_errors():
    image = np.zeros((60, 80), np.uint8)
    assert not evl.segment_mass(image).found
    with pytest.raises(ValueError, match="polarity"):
        evl.segment_mass(image, polarity="grey")
    with pytest.raises(ValueError, match="roi"):
        evl.segment_mass(image, roi=(70, 0, 20, 10))
    with pytest.raises(TypeError, match="roi"):
        evl.segment_mass(image, roi="centre")
    with pytest.raises(TypeError, match="greyscale"):
        evl.segment_mass(np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="min_area"):
        evl.segment_mass(image, min_area=0)
    with pytest.raises(ValueError, match="method"):
        evl.segment_mass(image, method="watershed")
    with pytest.raises(ValueError, match="compression"):
        evl.segment_mass(image, compression="loud")
    with pytest.raises(ValueError, match="blur"):
        evl.mass_mesh(np.zeros((2, 60, 80), np.uint8), np.tile(np.eye(4), (2, 1, 1)), blur=-1)
    with pytest.raises(ValueError, match="hysteresis"):
        evl.mass_mesh(np.zeros((2, 60, 80), np.uint8), np.tile(np.eye(4), (2, 1, 1)), hysteresis=0)
    with pytest.raises(ValueError, match="bridge"):
        evl.mass_mesh(np.zeros((2, 60, 80), np.uint8), np.tile(np.eye(4), (2, 1, 1)), bridge=-1)


def test_the_trajectory_table_of_a_tracked_probe(tmp_path):
    import csv
    import json

    rng = np.random.default_rng(5)
    t = np.arange(200) / 30.0
    truth = tf.from_rotvec(
        np.column_stack([0.3 * np.sin(t), 0.2 * np.cos(t), 0.1 * t]),
        np.column_stack([40 * np.sin(t), 30 * np.cos(0.7 * t), 5 * t]),
    )
    tracked = truth @ tf.from_rotvec(np.zeros((200, 3)), rng.normal(scale=0.3, size=(200, 3)) + [0.5, 0.0, 0.0])
    corners = ev.tracking.image_corners(40.0, 60.0)
    err = ev.tracking.compare_trajectories(t, tracked, t, truth, points=corners, time_offset_s=0.0, register=False)
    text = evl.trajectory_table(err)
    assert "near left" in text and "far right" in text and "200 frames compared" in text
    evl.write_trajectory_table(tmp_path / "t.csv", err)
    rows = list(csv.DictReader(open(tmp_path / "t.csv")))
    assert [r["point"] for r in rows] == list(evl.CORNER_NAMES)
    np.testing.assert_allclose([float(r["norm_mean_mm"]) for r in rows], err.norm_mean, atol=1e-6)
    np.testing.assert_allclose([[float(r[f"{a}_mean_mm"]) for a in "xyz"] for r in rows], err.mean, atol=1e-6)
    evl.write_trajectory_table(tmp_path / "t.json", err, names=["a", "b", "c", "d"])
    assert json.loads((tmp_path / "t.json").read_text())["rows"][2]["point"] == "c"
    with pytest.raises(ValueError, match="name the 4 points"):
        evl.trajectory_table(err, names=["a"])
    with pytest.raises(ValueError, match="csv or .json"):
        evl.write_trajectory_table(tmp_path / "t.txt", err)


def test_the_command_line_meshes_a_mass_from_a_tracked_sweep(tmp_path):
    import json

    from echovox.cli import main
    from echovox.demo.mass import ellipsoid_mesh, simulate_mass_sweep
    from echovox.demo.sweep import image_to_probe

    sweep = simulate_mass_sweep(frames=100, tracking_noise_mm=0.15, tracking_noise_deg=0.1)
    ev.io.write_sequence(tmp_path / "mass.igs.mha", sweep.sequence)
    np.savetxt(tmp_path / "itp.txt", image_to_probe())
    ev.io.write_mesh(tmp_path / "truth.ply", ellipsoid_mesh(sweep.centre, sweep.axes, sweep.rotation))
    (tmp_path / "out").mkdir()
    assert (
        main(
            [
                "evaluate",
                "mass",
                str(tmp_path / "mass.igs.mha"),
                "--image-to-probe",
                str(tmp_path / "itp.txt"),
                "--roi",
                "20,40,160,140",
                "--output-mesh",
                str(tmp_path / "out" / "mass.stl"),
                "--reference-mesh",
                str(tmp_path / "truth.ply"),
                "--report",
                str(tmp_path / "m.json"),
                "--quiet",
            ]
        )
        == 0
    )
    report = json.loads((tmp_path / "m.json").read_text())
    assert report["rmse_after_icp_mm"] < 0.5 and 40 < report["frames_with_mass"] < 100
    assert report["method"] == "refined" and report["compression"] == "auto" and report["frames_left_out"] >= 0
    assert len(ev.io.read_mesh(tmp_path / "out" / "mass.stl").faces) == report["triangles"]


def render_pins(camera, points, radius=2.0, supersample=8, noise=3.0, seed=0):
    """Bright discs of ``radius`` mm at camera-frame ``points`` on a grey background, drawn
    supersampled (the disc centred on the projected centre), blurred a little, with noise."""
    import cv2

    w, h = camera.size
    s = supersample
    big = np.full((h * s, w * s), 60, np.uint8)
    px = camera.distort_points((points[:, :2] / points[:, 2:]) @ camera.matrix[:2, :2].T + camera.matrix[:2, 2])
    for (u, v), z in zip(px, points[:, 2]):
        r = camera.matrix[0, 0] * radius / z
        cv2.circle(
            big,
            (int(round((u + 0.5) * s - 0.5) * 16), int(round((v + 0.5) * s - 0.5) * 16)),
            int(round(r * s * 16)),
            220,
            -1,
            cv2.LINE_AA,
            4,
        )
    img = cv2.resize(big.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
    img = cv2.GaussianBlur(img, (0, 0), 0.7) + np.random.default_rng(seed).normal(scale=noise, size=img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def test_pins_triangulated_in_a_stereo_pair_give_the_target_errors():
    left = Camera([[900.0, 0, 639.5], [0, 900, 359.5], [0, 0, 1]], [-0.1, 0.05, 0, 0, 0], (1280, 720))
    stereo = ev.tracking.StereoCamera(left, left, tf.from_rotvec([0, -0.1, 0], [-80.0, 0, 0]))
    rng = np.random.default_rng(11)
    pins = np.column_stack([rng.uniform(-120, 120, 9), rng.uniform(-80, 80, 9), rng.uniform(550, 700, 9)])
    in_right = pins @ stereo.left_to_right[:3, :3].T + stereo.left_to_right[:3, 3]
    a, b = render_pins(left, pins, seed=1), render_pins(left, in_right, seed=2)
    found = evl.detect_pins(a)
    assert len(found) == 9
    t = evl.triangulate_pins(stereo, a, b)
    assert len(t.points) == 9 and t.unmatched_left == t.unmatched_right == 0 and np.all(t.epipolar < 0.5)
    # each triangulated pin against the nearest true one
    nearest = pins[np.argmin(np.linalg.norm(t.points[:, None] - pins[None], axis=2), axis=1)]
    err = evl.target_errors(t.points, nearest)
    assert err.count == 9 and err.max < 1.0 and err.mean < 0.5
    with pytest.raises(TypeError, match="StereoCamera"):
        evl.triangulate_pins(left, a, b)
    with pytest.raises(ValueError, match="polarity"):
        evl.detect_pins(a, polarity="red")


def test_seed_003s_protocol_takes_the_first_frames_of_each_recording():
    rng = np.random.default_rng(9)
    rendered = np.full((6, 20, 30), 500.0)
    scales = {"cam0": 1.0, "cam1": 2.0, "cam2": 4.0}
    recordings = {k: (rendered + rng.normal(scale=s, size=rendered.shape), rendered) for k, s in scales.items()}
    r = evl.recording_errors(recordings, first=4)
    assert all(len(v) == 4 for v in r.frames.values())
    for k in scales:
        assert r.vbse[k] == pytest.approx(
            np.median([evl.surface_error(recordings[k][0][i], rendered[i]).vbse for i in range(4)])
        )
    assert r.vbse["cam0"] < r.vbse["cam1"] < r.vbse["cam2"] and r.median == pytest.approx(r.vbse["cam1"])
    assert len(evl.recording_errors(recordings).frames["cam0"]) == 6
    with pytest.raises(ValueError, match="pairs 6 measured frames with 2"):
        evl.recording_errors({"x": (rendered, rendered[:2])})
    with pytest.raises(ValueError, match="first"):
        evl.recording_errors(recordings, first=0)
