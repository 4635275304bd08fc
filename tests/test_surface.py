"""SurfaceModel: exact closest points on a real bone model (the VHF tibia), against a
brute-force projection over every triangle, with the feature and normal of each."""

import time

import numpy as np
import pytest

import echovox as ev
from echovox.io import FormatError


def closest_on_triangles(p, a, b, c):
    """Closest point of p on each triangle (a, b, c are (M, 3)), by Ericson's regions."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        out = a + ab * (vb * denom)[:, None] + ac * (vc * denom)[:, None]
        e_bc = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
        out[e_bc] = (b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[:, None])[e_bc]
        e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        out[e_ac] = (a + ac * (d2 / (d2 - d6))[:, None])[e_ac]
        v_c = (d6 >= 0) & (d5 <= d6)
        out[v_c] = c[v_c]
        e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        out[e_ab] = (a + ab * (d1 / (d1 - d3))[:, None])[e_ab]
        v_b = (d3 >= 0) & (d4 <= d3)
        out[v_b] = b[v_b]
        v_a = (d1 <= 0) & (d2 <= 0)
        out[v_a] = a[v_a]
    return out


@pytest.fixture(scope="module")
def tibia(shared_data):
    return ev.SurfaceModel.from_file(shared_data / "meshes" / "VHF_Left_Bone_Tibia_smooth.stl")


def test_closest_points_equal_brute_force_on_the_tibia(tibia):
    v, f = tibia.vertices, tibia.faces
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    rng = np.random.default_rng(1)
    # near the surface (both sides), and farther away
    base = v[rng.choice(len(v), 150)]
    queries = np.vstack(
        [base + rng.normal(scale=1.5, size=base.shape), base[:50] + rng.normal(scale=25.0, size=(50, 3))]
    )
    got = tibia.closest_points(queries)
    assert got.found.all()
    normals = np.cross(b - a, c - a)
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    seen = set()
    for i, p in enumerate(queries):
        q = closest_on_triangles(p, a, b, c)
        dist = np.linalg.norm(q - p, axis=1)
        best = dist.min()
        assert abs(abs(got.distance[i]) - best) < 1e-9, i
        # the triangle reported is a closest one, and the point is its closest point
        assert abs(dist[got.triangle[i]] - best) < 1e-9
        assert np.linalg.norm(got.points[i] - q[got.triangle[i]]) < 1e-6
        assert np.isclose(np.linalg.norm(got.normal[i]), 1.0)
        if got.feature[i] == ev.registration.surface.FACE:
            assert np.allclose(got.normal[i], normals[got.triangle[i]], atol=1e-12)
        seen.add(int(got.feature[i]))
        # the sign: the query lies on the side of the feature's normal it says
        assert (
            np.sign(np.dot(p - got.points[i], got.normal[i])) == np.sign(got.distance[i])
            or abs(got.distance[i]) < 1e-12
        )
    assert seen == {ev.registration.surface.FACE, ev.registration.surface.EDGE, ev.registration.surface.VERTEX}


def test_points_off_the_surface_along_the_normal_are_outside(tibia):
    # the tibia is closed and wound outward: moving off a face along its normal is outside
    v, f = tibia.vertices, tibia.faces
    rng = np.random.default_rng(2)
    t = rng.choice(len(f), 300)
    centre = v[f[t]].mean(axis=1)
    n = np.cross(v[f[t, 1]] - v[f[t, 0]], v[f[t, 2]] - v[f[t, 0]])
    n /= np.linalg.norm(n, axis=1)[:, None]
    out = tibia.closest_points(centre + 0.05 * n)
    inside = tibia.closest_points(centre - 0.05 * n)
    assert np.all(out.distance > 0) and np.all(inside.distance < 0)
    assert np.allclose(np.abs(out.distance), 0.05, atol=1e-9)


def test_max_distance_and_non_finite_queries(tibia):
    far = tibia.vertices[0] + [500.0, 0, 0]
    got = tibia.closest_points(np.array([far, [np.nan, 0, 0], tibia.vertices[10]]), max_distance=10.0)
    assert got.found.tolist() == [False, False, True]
    assert got.triangle[0] == -1 and got.feature[1] == -1 and np.isnan(got.distance[0])
    one = tibia.closest_points(tibia.vertices[10])
    assert one.found and abs(one.distance) < 1e-9
    with pytest.raises(ValueError, match="max_distance"):
        tibia.closest_points(far, max_distance=-1)
    with pytest.raises(ValueError, match="shape"):
        tibia.closest_points(np.zeros((4, 2)))


def test_same_result_whatever_the_thread_count(tibia):
    # the queries run in parallel; each answer depends only on its point
    rng = np.random.default_rng(3)
    q = tibia.vertices[rng.choice(len(tibia.vertices), 5000)] + rng.normal(scale=3, size=(5000, 3))
    all_at_once = tibia.closest_points(q)
    one_by_one = [tibia.closest_points(p) for p in q[:200]]
    for i, c in enumerate(one_by_one):
        assert c.distance == all_at_once.distance[i] and c.triangle == all_at_once.triangle[i]


def test_degenerate_triangles_and_duplicate_vertices():
    # a tetrahedron with one vertex repeated and a zero-area triangle appended
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 0]], float)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [4, 2, 3], [0, 1, 4]])
    m = ev.SurfaceModel(v, f)
    assert m.degenerate_triangles == 1
    got = m.closest_points([[1.5, -0.2, -0.2]])
    # nearest to the vertex at (1, 0, 0), given twice: its pseudo-normal points away from the solid
    assert got.feature[0] == ev.registration.surface.VERTEX and got.distance[0] > 0
    assert np.dot(got.normal[0], [1, -0.2, -0.2]) > 0.5
    assert m.closest_points([[0.1, 0.1, 0.1]]).distance[0] < 0


@pytest.mark.parametrize(
    "vertices, faces, error, message",
    [
        (np.zeros((3, 3)), [[0, 1, 2]], ValueError, "positive area"),
        (np.eye(3), [[0, 1, 3]], ValueError, "index"),
        (np.eye(3), [[0, 1]], ValueError, "shape"),
        (np.eye(3), [[0.0, 1.0, 2.0]], TypeError, "integers"),
        ([[np.inf, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 1, 2]], ValueError, "non-finite"),
    ],
)
def test_bad_meshes_raise_clear_errors(vertices, faces, error, message):
    with pytest.raises(error, match=message):
        ev.SurfaceModel(vertices, faces)


def test_read_mesh_formats_and_errors(tmp_path, shared_data):
    stl = shared_data / "meshes" / "VHF_Left_Bone_Tibia_smooth.stl"
    mesh = ev.io.read_mesh(stl)
    assert mesh.faces.shape == (59456, 3) and mesh.vertices.shape[1] == 3
    # the same triangles through ascii STL, PLY and OBJ written by trimesh
    import trimesh

    t = trimesh.Trimesh(mesh.vertices[:300], mesh.faces[:100], process=False)
    for ext in ("stl", "ply", "obj"):
        path = tmp_path / f"part.{ext}"
        t.export(path, file_type="stl_ascii" if ext == "stl" else ext)
        back = ev.io.read_mesh(path)
        tri = back.vertices[back.faces]
        assert np.allclose(
            np.sort(tri.reshape(-1, 9), axis=0),
            np.sort(mesh.vertices[mesh.faces[:100]].reshape(-1, 9), axis=0),
            atol=1e-5,
        )
    bad = tmp_path / "bad.stl"
    bad.write_text("solid nonsense\n facet normal 0 0 x\n")
    with pytest.raises(FormatError, match="bad.stl"):
        ev.io.read_mesh(bad)
    with pytest.raises(FormatError, match="unknown mesh format"):
        ev.io.read_mesh(_touch(tmp_path / "mesh.xyz"))
    with pytest.raises(FileNotFoundError):
        ev.io.read_mesh(tmp_path / "missing.stl")


def _touch(path):
    path.write_text("")
    return path


def ray_triangles(o, d, a, b, c):
    """Möller–Trumbore: distance along unit d to each triangle, inf where missed."""
    e1, e2 = b - a, c - a
    pvec = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        tvec = o - a
        u = np.einsum("ij,ij->i", tvec, pvec) * inv
        qvec = np.cross(tvec, e1)
        v = (qvec @ d) * inv
        t = np.einsum("ij,ij->i", e2, qvec) * inv
    ok = (np.abs(det) > 1e-15) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0)
    return np.where(ok, t, np.inf)


def test_raycast_equals_brute_force_on_the_tibia(tibia):
    v, f = tibia.vertices, tibia.faces
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    rng = np.random.default_rng(4)
    centre = v.mean(axis=0)
    # aimed at triangle centres (a ray through a vertex is an edge case for the brute force)
    targets = v[f[rng.choice(len(f), 120)]].mean(axis=1)
    # beams from 40 mm outside towards surface points, and from inside the bone outwards
    dirs = targets - centre
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    origins = targets + 40.0 * dirs
    hits = tibia.raycast(origins, -dirs)
    assert hits.found.all()
    for i in range(len(origins)):
        t = ray_triangles(origins[i], -dirs[i], a, b, c)
        assert abs(hits.distance[i] - t.min()) < 1e-9, i
        assert abs(t[hits.triangle[i]] - t.min()) < 1e-9
    assert np.allclose(hits.points, origins - dirs * hits.distance[:, None])
    assert np.array_equal(hits.front, np.einsum("ij,ij->i", -dirs, hits.normal) < 0)
    # culling back faces: a front hit stays, a back hit is passed through to a later front one
    culled = tibia.raycast(origins, -dirs, cull_back_faces=True)
    assert culled.front[culled.found].all()
    assert np.array_equal(culled.distance[hits.front], hits.distance[hits.front])
    back = ~hits.front
    assert back.any()
    assert np.all(~culled.found[back] | (culled.distance[back] > hits.distance[back]))
    misses = tibia.raycast([[1e4, 0, 0], [0, 0, 0]], [[1.0, 0, 0], [0, 0, 0]])
    assert not misses.found.any() and (misses.triangle == -1).all()
    with pytest.raises(ValueError, match="pair up"):
        tibia.raycast(np.zeros((3, 3)), np.ones((2, 3)))


def test_nearest_vertices_equal_brute_force_on_the_tibia(tibia):
    v = tibia.vertices
    rng = np.random.default_rng(5)
    q = v[rng.choice(len(v), 60)] + rng.normal(scale=2.0, size=(60, 3))
    got = tibia.nearest_vertices(q)
    assert got.found.all()
    d = np.linalg.norm(v[None, :, :] - q[:, None, :], axis=2)
    assert np.allclose(got.distance, d.min(axis=1), atol=1e-12)
    assert np.allclose(v[got.vertex], got.points)
    # the first vertex at that position, whose normal is the pseudo-normal of the position
    first = np.array([np.flatnonzero(np.all(v == p, axis=1))[0] for p in got.points])
    assert np.array_equal(got.vertex, first)
    assert np.allclose(np.linalg.norm(got.normal, axis=1), 1.0)
    exact = tibia.closest_points(got.points + 0.01 * got.normal)
    assert np.all(exact.distance > 0)  # the pseudo-normal points out of the bone
    one = tibia.nearest_vertices(q[0], max_distance=0.0)
    assert not one.found and one.vertex == -1


def test_smooth_normals_interpolate_the_corner_normals(tibia):
    # a corner's normal: the angle-weighted normals of the triangles at that vertex within 30
    # degrees of the triangle's own (a crease beyond that keeps flat faces flat), interpolated
    # barycentrically at the closest point and normalised
    rng = np.random.default_rng(5)
    v, f = tibia.vertices, tibia.faces
    lo, hi = v.min(axis=0), v.max(axis=0)
    q = rng.uniform(lo - 5, hi + 5, size=(300, 3))
    got = tibia.closest_points(q)
    _, position = np.unique(v, axis=0, return_inverse=True)
    position = position.ravel()
    corners = v[f]
    n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    angle = np.stack(
        [
            np.arccos(
                np.clip(
                    np.sum(
                        _unit(corners[:, (k + 1) % 3] - corners[:, k]) * _unit(corners[:, (k + 2) % 3] - corners[:, k]),
                        1,
                    ),
                    -1,
                    1,
                )
            )
            for k in range(3)
        ],
        1,
    )
    at = {}
    for t, tri in enumerate(position[f]):
        for k, p in enumerate(tri):
            at.setdefault(p, []).append((t, angle[t, k]))
    expected = []
    for i, t in enumerate(got.triangle):
        a, b, c = corners[t]
        e0, e1, e2 = b - a, c - a, got.points[i] - a
        gram = np.array([[e0 @ e0, e0 @ e1], [e0 @ e1, e1 @ e1]])
        vw = np.linalg.solve(gram, [e2 @ e0, e2 @ e1])
        bary = np.clip([1 - vw.sum(), vw[0], vw[1]], 0, 1)
        normals = []
        for p in position[f[t]]:
            m = sum(w * n[u] for u, w in at[p] if n[u] @ n[t] >= np.cos(np.radians(30)))
            normals.append(_unit(m[None])[0])
        e = bary @ np.array(normals)
        expected.append(e / np.linalg.norm(e))
    assert np.allclose(got.smooth_normal, expected, atol=1e-9)
    # on a smooth bone mesh they stay close to the face normals
    assert np.all(np.sum(got.smooth_normal * got.normal, axis=1) > np.cos(np.radians(30)))


def _unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def test_smooth_normals_keep_a_box_flat():
    v = np.array(
        [[0, 0, 0], [40, 0, 0], [40, 30, 0], [0, 30, 0], [0, 0, 20], [40, 0, 20], [40, 30, 20], [0, 30, 20]], float
    )
    f = np.array(
        [
            [0, 2, 1],
            [0, 3, 2],
            [4, 5, 6],
            [4, 6, 7],
            [0, 1, 5],
            [0, 5, 4],
            [1, 2, 6],
            [1, 6, 5],
            [2, 3, 7],
            [2, 7, 6],
            [3, 0, 4],
            [3, 4, 7],
        ]
    )
    box = ev.SurfaceModel(v, f)
    got = box.closest_points([[10.0, 10.0, 25.0], [39.0, 1.0, 21.0], [-3.0, 15.0, 10.0]])
    assert np.allclose(got.smooth_normal, [[0, 0, 1], [0, 0, 1], [-1, 0, 0]], atol=1e-12)


def test_point_cloud_models_pair_by_nearest_point(tibia):
    points = tibia.distinct_vertices
    normals = tibia.nearest_vertices(points).normal
    cloud = ev.SurfaceModel.from_points(points, normals * 3.0)  # normals are made unit
    assert not cloud.has_surface and tibia.has_surface
    assert len(cloud.vertices) == len(points) and len(cloud.faces) == 0 and cloud._core.n_vertices == len(points)
    rng = np.random.default_rng(8)
    q = points[rng.choice(len(points), 200, replace=False)] + rng.normal(scale=0.4, size=(200, 3))
    a, b = cloud.nearest_vertices(q), tibia.nearest_vertices(q)
    assert np.array_equal(a.points, b.points) and np.allclose(a.normal, b.normal, atol=1e-12)
    assert np.array_equal(a.distance, b.distance)
    with pytest.raises(ValueError, match="point cloud"):
        cloud.closest_points(q)
    with pytest.raises(ValueError, match="point cloud"):
        cloud.raycast(q, np.tile([0.0, 0.0, 1.0], (200, 1)))
    # ICP by nearest point recovers the pose of some of the cloud's own points
    from echovox import transforms as tf

    truth = tf.from_rotvec([0.1, -0.2, 0.05], [3.0, -2.0, 1.0])
    own = points[rng.choice(len(points), 400, replace=False)]
    local = own @ tf.invert(truth)[:3, :3].T + tf.invert(truth)[:3, 3]
    init = tf.compose(tf.from_rotvec([0.0, 0.0, 0.0], [0.3, 0.2, -0.2]), truth)
    res = ev.icp(cloud, local, init, correspondence="vertex", tolerance=1e-10, max_iterations=100)
    assert np.abs(local @ res.transform[:3, :3].T + res.transform[:3, 3] - own).max() < 1e-6
    with pytest.raises(ValueError, match="point cloud"):
        ev.icp(cloud, local, init)
    with pytest.raises(ValueError, match="point cloud"):
        ev.BoneTracker(cloud, init)


@pytest.mark.parametrize(
    "points, normals, message",
    [
        (np.zeros((0, 3)), np.zeros((0, 3)), "empty"),
        (np.zeros((2, 3)), np.ones((3, 3)), "pair up"),
        (np.zeros((2, 3)), np.array([[0.0, 0, 1], [0, 0, 0]]), "not zero"),
        (np.array([[0.0, 0, np.nan], [1, 0, 0]]), np.ones((2, 3)), "finite"),
        (np.zeros((2, 2)), np.ones((2, 2)), "shape"),
    ],
)
def test_bad_point_clouds_raise_clear_errors(points, normals, message):
    with pytest.raises(ValueError, match=message):
        ev.SurfaceModel.from_points(points, normals)


def test_the_band_gives_the_bits_of_the_bvh_on_the_tibia(tibia, shared_data):
    """The default model answers from its narrow band (the brute-force test above runs through
    it); a model without one descends the BVH: every output the same, bit for bit, near the
    surface, at the band's edge and beyond it, and for a band squeezed by its memory limit."""
    path = shared_data / "meshes" / "VHF_Left_Bone_Tibia_smooth.stl"
    plain = ev.SurfaceModel.from_file(path, band=None)
    # built at each block's first query (so that the memory limit is reached within the call)
    small = ev.SurfaceModel.from_file(path, band=2.0, band_cell=0.6, band_memory=2_000_000, band_build_after=0)
    assert plain.band_stats is None and plain.build_band() is None
    rng = np.random.default_rng(4)
    v, f = tibia.vertices, tibia.faces
    on = v[f[rng.integers(0, len(f), 20000)]].mean(axis=1)
    d = rng.normal(size=on.shape)
    d /= np.linalg.norm(d, axis=1)[:, None]
    queries = on + d * rng.uniform(0, 8, size=(len(on), 1))
    reference = plain.closest_points(queries, 6.0)
    for model in (tibia, small):
        got = model.closest_points(queries, 6.0)
        for name in vars(reference):
            assert np.array_equal(getattr(got, name), getattr(reference, name), equal_nan=True), name
    stats = small.band_stats
    assert stats.reach == 2.0 and stats.cell == 0.6 and stats.build_after == 0
    assert (
        0 < stats.blocks_built <= stats.blocks
        and stats.cells > 0
        and 1 <= stats.mean_candidates <= stats.max_candidates
    )
    assert stats.blocks_over_budget > 0 and stats.bytes <= 2_000_000
    stats = tibia.band_stats
    assert stats.reach == 5.0 and np.isclose(
        stats.cell, np.mean(np.linalg.norm(v[f] - v[np.roll(f, -1, axis=1)], axis=2))
    )
    assert stats.build_after == ev.registration.surface.BAND_BUILD_AFTER
    assert "BandStats(reach=5" in repr(stats)


def test_a_fresh_model_s_first_query_gives_the_bits_of_the_built_band(shared_data):
    """A fresh model answers its first query by the tree (no block has been asked for often
    enough to be built), blocks are then built in the background once asked for
    ``band_build_after`` times, or all at once by build_band: the same bits at every stage."""
    path = shared_data / "meshes" / "VHF_Left_Bone_Tibia_smooth.stl"
    fresh = ev.SurfaceModel.from_file(path)
    eager = ev.SurfaceModel.from_file(path, band_build_after=1)
    rng = np.random.default_rng(9)
    v, f = fresh.vertices, fresh.faces
    on = v[f[rng.integers(0, len(f), 20000)]].mean(axis=1)
    d = rng.normal(size=on.shape)
    queries = on + d / np.linalg.norm(d, axis=1)[:, None] * rng.uniform(0, 6, size=(len(on), 1))
    first = fresh.closest_points(queries)
    assert fresh.band_stats.blocks_built == 0
    eager.closest_points(queries[:300])
    waited = time.monotonic()
    while eager.band_stats.blocks_built == 0:
        assert time.monotonic() - waited < 60, "no block was built in the background"
        time.sleep(0.01)
    stats = fresh.build_band()
    assert stats.blocks_built == stats.blocks and stats.cells > 0
    for model in (fresh, eager):
        warm = model.closest_points(queries)
        for name in vars(first):
            assert np.array_equal(getattr(warm, name), getattr(first, name), equal_nan=True), name


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        (dict(band=-1.0), ValueError, "band must be"),
        (dict(band="far"), TypeError, "band and band_cell"),
        (dict(band_cell=0.0), ValueError, "band_cell must be"),
        (dict(band_cell=float("nan")), ValueError, "band_cell must be"),
        (dict(band_memory=-5), ValueError, "band_memory"),
        (dict(band_build_after=-1), ValueError, "band_build_after"),
        (dict(band_build_after=2.5), ValueError, "band_build_after"),
        (dict(band=1.0, band_cell=1e-4), ValueError, "larger cells"),
    ],
)
def test_bad_band_settings_raise_clear_errors(kwargs, error, message):
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    with pytest.raises(error, match=message):
        ev.SurfaceModel(v, [[0, 1, 2]], **kwargs)
