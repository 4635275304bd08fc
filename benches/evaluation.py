"""The evaluation package's engines beside their peers on the VHF tibia (59,456 triangles),
side by side in one process.

Depth maps through a pinhole camera, echovox's rasteriser against Open3D's RaycastingScene
(Embree), at
640 x 480 and 1280 x 720, on one thread and on all threads (each setting in a process of its
own: RAYON_NUM_THREADS for echovox, `nthreads` for Open3D):

- echovox: `SurfaceModel.render_depth(camera, model_to_camera)` as a user calls it (float32
  out), and its per-pixel float64 ray casts (`SurfaceModel.raycast`) for reference;
- Open3D: `create_rays_pinhole` + `cast_rays` (its own rays, half a pixel off OpenCV's
  centres), and `cast_rays` of rays through OpenCV's pixel centres made beforehand (the
  accuracy comparison uses these);
- the largest depth difference where both hit, and the pixels only one of them hits.

Mesh-to-mesh distances of the tibia and a copy moved 0.5 mm / 1 degree about its centre, every
distinct vertex of each to the other surface: `echovox.evaluation.mesh_distance` as a user
calls it on two meshes (its distance-only models built inside the call), with SurfaceModels
kept and with their bands built, against trimesh's
`proximity.closest_point` both ways on the same points (its meshes and trees built inside the
timing too), and the largest difference of their distances.

Mass surfaces (issue 32): every mass phantom at three levels of pose noise, echovox's
segmentation beside the plain baseline (Otsu in the roi, the component nearest its centre).

    python benches/evaluation.py [--rounds 7] [--phantoms]   (--phantoms: the phantom table only)
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def one_setting(threads: int, rounds: int) -> dict:
    import echovox as ev
    from echovox import transforms as tf
    from echovox.tracking import Camera

    import open3d as o3d

    path = (
        Path(os.environ.get("ECHOVOX_DATA", HERE.parent.parent / "shared" / "data"))
        / "meshes"
        / "VHF_Left_Bone_Tibia_smooth.stl"
    )
    model = ev.SurfaceModel.from_file(path, band=None)
    scene = o3d.t.geometry.RaycastingScene(nthreads=threads if threads > 0 else 0)
    scene.add_triangles(
        o3d.core.Tensor(model.vertices.astype(np.float32)), o3d.core.Tensor(model.faces.astype(np.uint32))
    )
    c = model.vertices.mean(axis=0)
    pose = tf.compose(
        tf.from_rotvec(np.zeros(3), [0.0, 0.0, 400.0]),
        tf.from_rotvec(np.array([1.2, 0.3, 0.2])),
        tf.from_rotvec(np.zeros(3), -c),
    )
    out = {}
    for w, h, f in ((640, 480, 600.0), (1280, 720, 900.0)):
        k = np.array([[f, 0, (w - 1) / 2 + 3.3], [0, f, (h - 1) / 2 - 2.1], [0, 0, 1]])
        camera = Camera(k, np.zeros(5), (w, h))
        inv = tf.invert(pose)
        d = np.column_stack([camera.rays().reshape(-1, 2), np.ones(w * h)]) @ inv[:3, :3].T
        origins = np.ascontiguousarray(np.broadcast_to(inv[:3, 3], d.shape))
        rays = o3d.core.Tensor(np.column_stack([origins, d]).astype(np.float32))
        intrinsic, extrinsic = o3d.core.Tensor(k), o3d.core.Tensor(pose)
        tools = {
            "echovox render_depth": lambda: model.render_depth(camera, pose),
            "Open3D create_rays_pinhole + cast_rays": lambda: scene.cast_rays(
                scene.create_rays_pinhole(intrinsic, extrinsic, w, h)
            )["t_hit"].numpy(),
            "Open3D cast_rays (rays made beforehand)": lambda: scene.cast_rays(rays)["t_hit"].numpy(),
            "echovox raycast (float64, per pixel)": lambda: model.raycast(origins, d),
        }
        times = {name: [] for name in tools}
        for r in range(rounds):
            # the tools in turns, each a few calls at a time
            for name, run in list(tools.items())[::-1] if r % 2 else tools.items():
                run()
                t0 = time.perf_counter()
                run()
                times[name].append(time.perf_counter() - t0)
        ours = model.render_depth(camera, pose).astype(np.float64)
        theirs = scene.cast_rays(rays)["t_hit"].numpy().reshape(h, w).astype(np.float64)
        theirs[~np.isfinite(theirs)] = np.nan
        both = np.isfinite(ours) & np.isfinite(theirs)
        out[f"{w}x{h}"] = dict(
            times={k: statistics.median(v) for k, v in times.items()},
            max_diff=float(np.max(np.abs(ours[both] - theirs[both]))),
            both=int(both.sum()),
            only_ours=int((np.isfinite(ours) & ~np.isfinite(theirs)).sum()),
            only_theirs=int((~np.isfinite(ours) & np.isfinite(theirs)).sum()),
        )
    return out


def mesh_distances(rounds: int) -> dict:
    import trimesh

    import echovox as ev
    from echovox import transforms as tf

    path = (
        Path(os.environ.get("ECHOVOX_DATA", HERE.parent.parent / "shared" / "data"))
        / "meshes"
        / "VHF_Left_Bone_Tibia_smooth.stl"
    )
    mesh = ev.io.read_mesh(path)
    c = mesh.vertices.mean(axis=0)
    move = tf.compose(
        tf.from_rotvec(np.zeros(3), c + [0.3, -0.2, 0.35]),
        tf.from_rotvec(np.radians([0.6, -0.5, 0.6])),
        tf.from_rotvec(np.zeros(3), -c),
    )
    moved = mesh.vertices @ move[:3, :3].T + move[:3, 3]

    def theirs(a=None, b=None):
        if a is None:
            a, b = trimesh.Trimesh(moved, mesh.faces), trimesh.Trimesh(mesh.vertices, mesh.faces)
        return trimesh.proximity.closest_point(b, a.vertices)[1], trimesh.proximity.closest_point(a, b.vertices)[1]

    # surfaces kept from call to call (a CT mesh against a series of reconstructions): echovox's
    # SurfaceModels (default settings; the band is not built, so the BVH answers), trimesh's
    # meshes with their triangle trees built by a first call
    kept_a, kept_b = ev.SurfaceModel(moved, mesh.faces), ev.SurfaceModel(mesh.vertices, mesh.faces)
    banded_a, banded_b = ev.SurfaceModel(moved, mesh.faces), ev.SurfaceModel(mesh.vertices, mesh.faces)
    band_build = time.perf_counter()
    banded_a.build_band(), banded_b.build_band()
    band_build = (time.perf_counter() - band_build) / 2
    kept = (trimesh.Trimesh(moved, mesh.faces), trimesh.Trimesh(mesh.vertices, mesh.faces))
    theirs(*kept)
    tools = {
        "echovox mesh_distance": lambda: ev.evaluation.mesh_distance((moved, mesh.faces), mesh),
        "trimesh closest_point, both ways": theirs,
        "echovox mesh_distance, models kept": lambda: ev.evaluation.mesh_distance(kept_a, kept_b),
        "echovox mesh_distance, models kept with their bands built": lambda: ev.evaluation.mesh_distance(
            banded_a, banded_b
        ),
        "trimesh closest_point, meshes and trees kept": lambda: theirs(*kept),
    }
    times = {k: [] for k in tools}
    for r in range(rounds):
        for name, run in list(tools.items())[::-1] if r % 2 else tools.items():
            t0 = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - t0)
    ours = tools["echovox mesh_distance"]()
    # the same distances: a's distinct vertices (a sample) by both
    a_distinct, b_distinct = np.unique(moved, axis=0), np.unique(mesh.vertices, axis=0)
    sample = a_distinct[:: max(1, len(a_distinct) // 2000)]
    mine = np.abs(ev.SurfaceModel(mesh.vertices, mesh.faces, band=None).closest_points(sample).distance)
    other = trimesh.proximity.closest_point(trimesh.Trimesh(mesh.vertices, mesh.faces), sample)[1]
    return dict(
        times={k: statistics.median(v) for k, v in times.items()},
        points=len(a_distinct) + len(b_distinct),
        rmse=ours.rmse,
        band_build=band_build,
        max_diff=float(np.max(np.abs(mine - other))),
    )


def isosurfaces(rounds: int) -> dict | None:
    """extract_mesh against scikit-image's marching cubes (Lewiner) on a 160^3 ellipsoid field at
    0.5 mm (semi-axes 30, 22, 17 mm): time (the tools in turns), triangles, and the RMS
    distance of the vertices from the true ellipsoid (radially). None without scikit-image."""
    try:
        from skimage import measure
    except ImportError:
        return None
    import echovox as ev

    n, spacing, axes = 160, 0.5, np.array([30.0, 22.0, 17.0])
    ax = (np.arange(n) - n / 2) * spacing
    z, y, x = np.meshgrid(ax, ax, ax, indexing="ij")
    field = (1.0 - np.sqrt((x / axes[0]) ** 2 + (y / axes[1]) ** 2 + (z / axes[2]) ** 2)).astype(np.float32)
    volume = ev.io.Volume(data=field, origin=np.full(3, ax[0]), spacing=np.full(3, spacing))

    def rms(v):
        r = np.sqrt(((v / axes) ** 2).sum(axis=1))
        return float(np.sqrt(np.mean(((r - 1) * np.linalg.norm(v, axis=1) / r) ** 2)))

    tools = {
        "echovox extract_mesh": lambda: ev.evaluation.extract_mesh(volume, 0.0, largest=False),
        "scikit-image marching_cubes": lambda: measure.marching_cubes(field, 0.0, spacing=(spacing,) * 3),
    }
    times = {k: [] for k in tools}
    for _ in range(rounds):
        for k, f in tools.items():
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
    ours = tools["echovox extract_mesh"]()
    verts, faces, _, _ = tools["scikit-image marching_cubes"]()
    theirs = verts[:, ::-1] + ax[0]
    return {
        "times": {k: statistics.median(v) for k, v in times.items()},
        "triangles": {"echovox": len(ours.faces), "scikit-image": len(faces)},
        "rms": {"echovox": rms(ours.vertices), "scikit-image": rms(theirs)},
    }


def mass_table() -> list[dict]:
    """Seed 001's table: the mass phantom's surface RMSE against the true ellipsoid per tracking
    source (three quality levels), bright and dark masses, MEAN and MAXIMUM compounding."""
    from echovox.demo.mass import evaluate_mass_sweep, simulate_mass_sweep

    rows = []
    for polarity in ("bright", "dark"):
        for source, mm, deg in (
            ("ideal (the simulation's poses)", 0.0, 0.0),
            ("optical (0.15 mm, 0.1 deg per frame)", 0.15, 0.1),
            ("poor (0.5 mm, 0.3 deg per frame)", 0.5, 0.3),
        ):
            sweep = simulate_mass_sweep(polarity=polarity, tracking_noise_mm=mm, tracking_noise_deg=deg)
            for compounding in ("mean", "max"):
                r = evaluate_mass_sweep(sweep, "recorded", polarity=polarity, compounding=compounding)
                rows.append(dict(polarity=polarity, source=source, compounding=compounding, **r))
    return rows


#: issue 32's pose-noise levels (per frame, normal): mm, degrees
POSE_NOISE = ((0.0, 0.0), (0.5, 0.5), (1.5, 1.5))


def phantom_table(names: "list[str] | None" = None, methods: tuple = ("refined", "otsu")) -> list[dict]:
    """Every mass phantom (echovox's bright and dark, and ``echovox.demo.phantoms.PHANTOMS``) at
    each of POSE_NOISE, segmented by each of ``methods`` on the same frames: the surface's RMSE
    against the true ellipsoid before and after ICP, the frames that saw the mass."""
    from echovox.demo.mass import evaluate_mass_sweep, simulate_mass_sweep
    from echovox.demo.phantoms import PHANTOMS, simulate_phantom_sweep

    rows = []
    for name in names or ["echovox bright", "echovox dark", *PHANTOMS]:
        for mm, deg in POSE_NOISE:
            if name.startswith("echovox "):
                sweep = simulate_mass_sweep(polarity=name.split()[1], tracking_noise_mm=mm, tracking_noise_deg=deg)
            else:
                sweep = simulate_phantom_sweep(name, tracking_noise_mm=mm, tracking_noise_deg=deg)
            for method in methods:
                try:
                    r = evaluate_mass_sweep(sweep, "recorded", method=method)
                except ValueError as e:  # no frame saw the mass
                    r = dict(frames_with_mass=0, rmse_mm=float("nan"), rmse_after_icp_mm=float("nan"), error=str(e))
                rows.append(
                    dict(
                        phantom=name, noise_mm=mm, noise_deg=deg, method=method, frames=len(sweep.sequence.images), **r
                    )
                )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--threads", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--isosurface", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--phantoms", action="store_true", help="print the mass phantoms' table only")
    args = ap.parse_args()
    if args.phantoms:
        for r in phantom_table():
            print(
                f"| {r['phantom']} | {r['noise_mm']:g} mm / {r['noise_deg']:g} deg | {r['method']} | "
                f"{r['frames_with_mass']} of {r['frames']} | "
                f"{r['rmse_mm']:.3f} | {r['rmse_after_icp_mm']:.3f} |",
                flush=True,
            )
        return
    if args.isosurface:
        print(json.dumps(isosurfaces(args.rounds)))
        return
    if args.threads is not None:
        print(json.dumps(one_setting(args.threads, args.rounds)))
        return
    sys.path.insert(0, str(HERE))
    from compare import cpu_features

    print(
        f"CPU: {cpu_features()}; ECHOVOX_SIMD={os.environ.get('ECHOVOX_SIMD', 'best')} (the rasteriser has no SIMD "
        f"path of its own)"
    )
    for threads in (1, 0):
        env = dict(os.environ)
        if threads:
            env["RAYON_NUM_THREADS"] = str(threads)
        else:
            env.pop("RAYON_NUM_THREADS", None)
        run = subprocess.run(
            [sys.executable, __file__, "--threads", str(threads), "--rounds", str(args.rounds)],
            env=env,
            check=True,
            capture_output=True,
            text=True,
        )
        result = json.loads(run.stdout.strip().splitlines()[-1])
        label = "one thread" if threads else f"all threads ({os.cpu_count()})"
        for size, r in result.items():
            t = r["times"]
            base = t["echovox render_depth"]
            print(
                f"{size}, {label}: "
                + ", ".join(f"{k} {v * 1e3:.2f} ms ({v / base:.2f}x)" for k, v in t.items())
                + f"; max |echovox - Open3D| {r['max_diff']:.4f} mm over {r['both']} pixels both hit, only echovox "
                f"{r['only_ours']}, only Open3D {r['only_theirs']}"
            )
    m = mesh_distances(max(3, args.rounds // 2))
    t = m["times"]
    kept = t["trimesh closest_point, meshes and trees kept"]
    print(
        f"mesh distances, {m['points']} distinct vertices both ways (RMSE {m['rmse']:.3f} mm), all threads: "
        + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in t.items())
        + f"; trimesh / echovox {t['trimesh closest_point, both ways'] / t['echovox mesh_distance']:.1f}x built in the "
        f"call, "
        f"{t['trimesh closest_point, meshes and trees kept'] / t['echovox mesh_distance, models kept']:.1f}x kept, "
        f"{kept / t['echovox mesh_distance, models kept with their bands built']:.1f}x kept with bands "
        f"(each band built once in {m['band_build']:.1f} s); "
        f"largest distance difference on a sample {m['max_diff']:.1e} mm"
    )
    for threads in (1, 0):
        env = dict(os.environ)
        if threads:
            env["RAYON_NUM_THREADS"] = "1"
        else:
            env.pop("RAYON_NUM_THREADS", None)
        run = subprocess.run(
            [sys.executable, __file__, "--isosurface", "--rounds", str(args.rounds)],
            env=env,
            check=True,
            capture_output=True,
            text=True,
        )
        iso = json.loads(run.stdout.strip().splitlines()[-1])
        if iso is None:
            print("isosurfaces: scikit-image is not installed")
            break
        t = iso["times"]
        print(
            f"isosurface of a 160^3 ellipsoid field, {'one thread' if threads else 'all threads'} (scikit-image: one): "
            + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in t.items())
            + f" ({t['scikit-image marching_cubes'] / t['echovox extract_mesh']:.2f}x); triangles {iso['triangles']}; "
            f"RMS from the ellipsoid " + ", ".join(f"{k} {v:.4f} mm" for k, v in iso["rms"].items())
        )
    print(
        "mass phantoms (0.5 mm voxels, MEAN compounding), RMSE against the true ellipsoid before / after ICP, by pose "
        "noise, "
        "echovox's segmentation (refined) beside the plain baseline (otsu):"
    )
    for r in phantom_table():
        print(
            f"| {r['phantom']} | {r['noise_mm']:g} mm / {r['noise_deg']:g} deg | {r['method']} | "
            f"{r['frames_with_mass']} of {r['frames']} | "
            f"{r['rmse_mm']:.3f} | {r['rmse_after_icp_mm']:.3f} |"
        )
    print("mass phantom (0.5 mm voxels), RMSE against the true ellipsoid, before / after ICP:")
    for r in mass_table():
        print(
            f"| {r['polarity']} | {r['source']} | {r['compounding']} | {r['frames_with_mass']} | {r['rmse_mm']:.3f} | "
            f"{r['rmse_after_icp_mm']:.3f} | "
            f"{r['hausdorff_mm']:.2f} | {r['volume_mm3'] / r['true_volume_mm3']:.3f} |"
        )


if __name__ == "__main__":
    main()
