import numpy as np
import pytest

import echovox as ev
from echovox import transforms as tf
from echovox.io import FormatError

BASELINES = [
    ("SpinePhantom_NN_MEAN", "NNMEAN"),
    ("SonixRP_TRUS_D70mm_NN_LATE", "NNLATE"),
    ("SpinePhantom_LN_MAXI", "LNMAXI"),
    ("SonixRP_TRUS_D70mm_LN_MEAN", "LNMEAN"),
]


@pytest.fixture(scope="module")
def spine(plus_images):
    return ev.io.read_sequence(plus_images / "SpinePhantomFreehand.igs.mha")


def config_path(plus_images, name):
    return plus_images.parent / "ConfigFiles" / "Testing" / f"PlusDeviceSet_VolumeReconstructionOnly_{name}.xml"


@pytest.mark.parametrize("config,baseline", BASELINES)
def test_plus_baselines_are_reproduced_bit_for_bit(plus_images, spine, config, baseline):
    """PLUS's own test volumes (NumberOfThreads=1), with STICK hole filling where configured;
    PLUS's tests allow a per-voxel difference of 2: echovox gives 0."""
    ref = ev.io.read_volume(plus_images / f"vtkVolumeReconstructorTest{baseline}volumeRef.mha")
    for threads in (1, 2):
        vol = ev.reconstruct(spine, config_path(plus_images, config), threads=threads)
        assert vol.dimensions == ref.dimensions
        np.testing.assert_allclose(vol.origin, ref.origin, atol=6e-4)  # the file prints 6 digits
        np.testing.assert_array_equal(vol.spacing, ref.spacing)
        assert vol.data.dtype == np.uint8
        assert np.abs(vol.data.astype(int) - ref.data.astype(int)).max() == 0
        assert vol.info["frames_used"] == 21 and vol.info["frames_skipped"] == 0


def _spine_transforms(spine, plus_images):
    cfg = ev.io.read_plus_config(config_path(plus_images, "SpinePhantom_NN_MEAN"))
    repo = ev.TransformRepository()
    repo.set_from_sequence(spine)
    repo.set("ImageToProbe", cfg.transforms["ImageToProbe"])
    return repo.get("ImageToReference")


def test_clean_mode_agrees_with_plus_but_for_fixed_point(plus_images, spine):
    mats, valid = _spine_transforms(spine, plus_images)
    out = {}
    for plus in (True, False):
        r = ev.VolumeReconstructor(0.5, compounding="max", plus_compatible=plus)
        r.fit_grid(mats, spine.frame_size, valid) if plus else None
        if not plus:
            r.origin, r.dimensions = out[True].origin, np.array(out[True].dimensions)
        r.insert_many(spine.images, mats, valid)
        out[plus] = r.volume()
    a, b = out[True], out[False]
    fa, fb = a.accumulation > 0, b.accumulation > 0
    assert (fa == fb).mean() > 0.99
    both = fa & fb
    assert (a.data[both] == b.data[both]).mean() > 0.9


def _sphere_sweep(n=60, radius=10.0):
    """Frames (0.1 mm/px, 160 x 160) sweeping through a sphere shell phantom centred at the
    origin, tilted as a hand would: pixel value 200 within 0.4 mm of the shell, 20 elsewhere."""
    rng = np.random.default_rng(3)
    ys = np.linspace(-9.0, 9.0, n)
    rot = rng.normal(0, 0.05, (n, 3))
    poses = tf.from_rotvec(rot, np.column_stack([np.full(n, -8.0), ys, np.full(n, -8.0)]))
    scale = np.diag([0.1, 0.1, 0.1, 1.0])
    plane = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]])  # image y -> depth z
    image_to_ref = poses @ plane @ scale
    u, v = np.meshgrid(np.arange(160.0), np.arange(160.0))
    pix = np.stack([u.ravel(), v.ravel(), np.zeros(u.size), np.ones(u.size)])
    images = np.empty((n, 160, 160), np.uint8)
    for i in range(n):
        p = (image_to_ref[i] @ pix)[:3]
        shell = np.abs(np.linalg.norm(p, axis=0) - radius) < 0.4
        images[i] = np.where(shell, 200, 20).reshape(160, 160)
    return images, image_to_ref


@pytest.mark.parametrize("interpolation", ["nearest", "linear"])
def test_clean_mode_puts_a_sphere_where_it_is(interpolation):
    images, mats = _sphere_sweep()
    r = ev.VolumeReconstructor(0.5, interpolation=interpolation)
    assert r.insert_many(images, mats) == len(images)
    vol = r.volume()
    idx = np.argwhere(vol.data > 110)  # voxels that are mostly shell
    assert len(idx) > 500
    centres = vol.origin + idx[:, ::-1] * vol.spacing
    dist = np.abs(np.linalg.norm(centres, axis=1) - 10.0)
    # within the shell's half-thickness plus half a voxel diagonal (nearest neighbour) or a
    # whole one (trilinear splatting reaches the voxels around a pixel)
    reach = 0.5 * np.sqrt(3) * 0.5 if interpolation == "nearest" else np.sqrt(3) * 0.5
    assert dist.max() < 0.4 + reach + 1e-9
    assert np.median(dist) < 0.25


def test_thread_count_and_live_insertion_give_the_same_bits(plus_images, spine):
    mats, valid = _spine_transforms(spine, plus_images)
    stick = [ev.HoleFilling("stick", stick_length_limit=9, sticks=1)]
    for plus in (False, True):
        for interpolation in ("linear", "nearest"):
            results = []
            for threads, live in ((1, False), (2, False), (2, True), (3, False)):
                r = ev.VolumeReconstructor(0.5, interpolation=interpolation, plus_compatible=plus, threads=threads)
                r.fit_grid(mats, spine.frame_size, valid)
                if live:
                    for img, m, ok in zip(spine.images, mats, valid):
                        if ok:
                            r.insert(img, m)
                else:
                    r.insert_many(spine.images, mats, valid)
                v = r.volume()
                results.append((v.data, v.accumulation, r.fill_holes(stick).data))
            for d, a, f in results[1:]:
                np.testing.assert_array_equal(d, results[0][0])
                np.testing.assert_array_equal(a, results[0][1])
                np.testing.assert_array_equal(f, results[0][2])


def test_snapshot_while_inserting_and_hole_filling_methods():
    images, mats = _sphere_sweep(n=20)
    r = ev.VolumeReconstructor(0.4)
    r.fit_grid(mats, (160, 160))
    r.insert_many(images[:10], mats[:10])
    first = r.volume()
    r.insert_many(images[10:], mats[10:])
    later = r.volume()
    assert np.count_nonzero(first.accumulation) < np.count_nonzero(later.accumulation)
    holes_before = np.count_nonzero(later.accumulation == 0)
    for methods in (
        [ev.HoleFilling("stick")],
        [ev.HoleFilling("gaussian", size=5, stdev=1.0, min_ratio=0.1)],
        [ev.HoleFilling("nearest_neighbor", size=5, min_ratio=0.0)],
        [{"kind": "distance_weight_inverse", "size": 5, "min_ratio": 0.0}],
        [ev.HoleFilling("gaussian_accumulation", size=3, stdev=1.0, min_ratio=0.9), ev.HoleFilling("stick")],
    ):
        filled = r.fill_holes(methods)
        assert filled.info["holes_left"] < holes_before
        hit = later.accumulation > 0
        np.testing.assert_array_equal(filled.data[hit], later.data[hit])  # reached voxels unchanged
    with pytest.raises(ValueError, match="length limit of 2..255"):
        r.fill_holes([ev.HoleFilling("stick", stick_length_limit=300)])


def test_bad_input():
    m = np.eye(4)
    with pytest.raises(ValueError, match="spacing"):
        ev.VolumeReconstructor(0.0)
    with pytest.raises(ValueError, match="both origin and dimensions"):
        ev.VolumeReconstructor(1.0, origin=[0, 0, 0])
    with pytest.raises(ValueError, match="dimensions"):
        ev.VolumeReconstructor(1.0, origin=[0, 0, 0], dimensions=[0, 5, 5]).insert(np.zeros((4, 4), np.uint8), m)
    with pytest.raises(ValueError, match="interpolation"):
        ev.VolumeReconstructor(1.0, interpolation="cubic")
    with pytest.raises(ValueError, match="importance_mask"):
        ev.VolumeReconstructor(1.0, compounding="importance")
    r = ev.VolumeReconstructor(1.0, origin=[0, 0, 0], dimensions=[8, 8, 8])
    with pytest.raises(ValueError, match="grid is not set"):
        ev.VolumeReconstructor(1.0).insert(np.zeros((4, 4), np.uint8), m)
    with pytest.raises(TypeError, match="pixel type"):
        r.insert(np.zeros((4, 4), bool), m)
    assert r.insert(np.ones((4, 4), np.uint8), m)
    with pytest.raises(ValueError, match="frames must all be"):
        r.insert(np.ones((5, 4), np.uint8), m)
    with pytest.raises(ValueError, match="frames must all be"):
        r.insert(np.ones((4, 4), np.uint16), m)
    # a bad frame in a live stream is skipped and counted, never fatal
    bad = m.copy()
    bad[0, 3] = np.nan
    assert not r.insert(np.ones((4, 4), np.uint8), bad)
    singular = np.diag([1.0, 0.0, 1.0, 1.0])
    assert not r.insert(np.ones((4, 4), np.uint8), singular)
    assert r.frames_skipped == 2 and r.frames_inserted == 1
    with pytest.raises(ValueError, match="2 images but 3 transforms"):
        r.insert_many(np.ones((2, 4, 4), np.uint8), np.tile(m, (3, 1, 1)))
    with pytest.raises(ValueError, match="no frame with a valid transform"):
        ev.VolumeReconstructor(1.0).insert_many(np.ones((2, 4, 4), np.uint8), np.full((2, 4, 4), np.nan))


def test_memory_guard_names_the_problem():
    r = ev.VolumeReconstructor(0.001, origin=[0, 0, 0], dimensions=[100000, 100000, 40])
    with pytest.raises(ValueError) as info:
        r.insert(np.zeros((4, 4), np.uint8), np.eye(4))
    msg = str(info.value)
    assert "100000 x 100000 x 40" in msg and "0.001" in msg and "coarser spacing" in msg
    small = ev.VolumeReconstructor(1.0, origin=[0, 0, 0], dimensions=[100, 100, 100], max_bytes=1000)
    with pytest.raises(ValueError, match=r"needs \d+\.\d MiB, more than the budget of 1000 B"):
        small.insert(np.zeros((4, 4), np.uint8), np.eye(4))
    assert "GiB" in msg and "0.00 GiB" not in msg


def test_every_plus_test_config_reads(plus_images):
    folder = plus_images.parent / "ConfigFiles"
    configs = sorted(folder.rglob("*.xml"))
    assert len(configs) >= 12
    for path in configs:
        cfg = ev.io.read_plus_config(path)
        assert cfg.options["spacing"]
    nn = ev.io.read_plus_config(config_path(plus_images, "SonixRP_TRUS_D70mm_NN_LATE"))
    assert nn.options["fan"] == {
        "origin": (380.0, 20.0),
        "angles_deg": (-45.0, 45.0),
        "radius_start": 120.0,
        "radius_stop": 360.0,
    }
    assert nn.options["clip_rectangle"] == (192.0, 16.0, 420.0, 580.0)
    assert nn.options["compounding"] == "latest" and nn.options["plus_compatible"] is True
    im = ev.io.read_plus_config(config_path(plus_images, "ImportanceMaskNNFull"))
    assert im.options["compounding"] == "importance" and im.importance_mask_file.name == "ImportanceMask.png"
    none = ev.io.read_plus_config(config_path(plus_images, "ImportanceMaskLinearNone"))
    assert none.options["plus_compatible"] is False


def test_deprecated_attributes_and_errors(tmp_path):
    p = tmp_path / "old.xml"
    p.write_text(
        '<PlusConfiguration><VolumeReconstruction OutputSpacing="1 1 1" FanAngles="-30 30" FanOrigin="10 0" '
        'FanDepth="200" Compounding="OFF" Optimization="NONE" ImageCoordinateFrame="Img" '
        'ReferenceCoordinateFrame="World"/></PlusConfiguration>'
    )
    cfg = ev.io.read_plus_config(p)
    assert cfg.options["fan"] == {
        "origin": (10.0, 0.0),
        "angles_deg": (-30.0, 30.0),
        "radius_start": 0.0,
        "radius_stop": 200.0,
    }
    assert cfg.options["compounding"] == "latest" and cfg.image_to_reference_name == "ImgToWorld"
    p.write_text('<PlusConfiguration><VolumeReconstruction OutputSpacing="1 1" /></PlusConfiguration>')
    with pytest.raises(FormatError, match="OutputSpacing"):
        ev.io.read_plus_config(p)
    p.write_text(
        '<PlusConfiguration><VolumeReconstruction OutputSpacing="1 1 1" Interpolation="CUBIC"/></PlusConfiguration>'
    )
    with pytest.raises(FormatError, match="Interpolation"):
        ev.io.read_plus_config(p)
    p.write_text('<PlusConfiguration><VolumeReconstruction OutputSpacing="1 1 1" FillHoles="ON"/></PlusConfiguration>')
    with pytest.raises(FormatError, match="HoleFilling"):
        ev.io.read_plus_config(p)
    p.write_text("<not xml")
    with pytest.raises(FormatError, match="XML"):
        ev.io.read_plus_config(p)


def test_reconstruct_skips_invalid_chains_and_reports(plus_images, spine):
    seq = ev.io.read_sequence(plus_images / "SpinePhantomFreehand.igs.mha")
    seq.transform_valid["ProbeToTracker"][[2, 5, 9]] = False
    vol = ev.reconstruct(seq, config_path(plus_images, "SpinePhantom_LN_MAXI"))
    assert vol.info["frames_used"] == 18 and vol.info["frames_invalid_transform"] == 3
    with pytest.raises(ValueError, match="StylusToNowhere|cannot resolve"):
        ev.reconstruct(seq, config_path(plus_images, "SpinePhantom_LN_MAXI"), image_to_reference="StylusToNowhere")


def test_cli_reconstruct_writes_the_baseline(plus_images, tmp_path, capsys):
    from echovox.cli import main

    out, acc = tmp_path / "v.nrrd", tmp_path / "acc.nrrd"
    rc = main(
        [
            "reconstruct",
            "--config-file",
            str(config_path(plus_images, "SonixRP_TRUS_D70mm_NN_LATE")),
            "--source-seq-file",
            str(plus_images / "SpinePhantomFreehand.igs.mha"),
            "--output-volume-file",
            str(out),
            "--output-volume-accumulation-file",
            str(acc),
            "--quiet",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "21 used, 0 skipped" in text and "80 x 93 x 98 voxels" in text
    ref = ev.io.read_volume(plus_images / "vtkVolumeReconstructorTestNNLATEvolumeRef.mha")
    got = ev.io.read_volume(out, accumulation_path=acc)
    np.testing.assert_array_equal(got.data, ref.data)
    assert got.accumulation.dtype == np.uint16 and set(np.unique(got.accumulation)) <= {0, 256}
    assert (
        main(
            [
                "reconstruct",
                "--config-file",
                str(tmp_path / "missing.xml"),
                "--source-seq-file",
                "x.mha",
                "--output-volume-file",
                str(out),
            ]
        )
        == 2
    )


def test_cli_reconstruct_overrides_the_configuration(plus_images, tmp_path, capsys):
    """--spacing, --interpolation, --compounding, --clip, --no-fill-holes and --no-plus-compatible give
    what the same changes to the configuration give in Python."""
    from echovox.cli import main

    config = config_path(plus_images, "SpinePhantom_NN_MEAN")
    sweep = str(plus_images / "SpinePhantomFreehand.igs.mha")
    seq = ev.io.read_sequence(sweep)
    rc = main(
        ["reconstruct", "--config-file", str(config), "--source-seq-file", sweep,
         "--output-volume-file", str(tmp_path / "v.nrrd"), "--spacing", "1.5", "--interpolation", "linear",
         "--compounding", "max", "--clip", "100,50,600,500", "--no-fill-holes", "--no-plus-compatible", "--quiet"]
    )  # fmt: skip
    assert rc == 0 and "double precision" in capsys.readouterr().out
    cfg = ev.io.read_plus_config(config)
    cfg.options.update(spacing=[1.5] * 3, interpolation="linear", compounding="max", clip_rectangle=(100, 50, 600, 500))
    cfg.hole_filling = []
    want = ev.reconstruct(seq, cfg, plus_compatible=False)
    got = ev.io.read_volume(tmp_path / "v.nrrd")
    assert np.allclose(got.spacing, 1.5) and got.data.shape == want.data.shape
    np.testing.assert_array_equal(got.data, want.data)
    for extra, message in ((["--spacing", "1,2"], "one size or x,y,z"), (["--clip", "0,0,0,5"], "--clip needs")):
        rc = main(["reconstruct", "--config-file", str(config), "--source-seq-file", "x.mha", "--output-volume-file",
                   str(tmp_path / "w.nrrd"), *extra])  # fmt: skip
        assert rc == 2 and message in capsys.readouterr().err


def test_demo_reconstructs_the_phantom(tmp_path):
    from echovox.demo import run_demo

    r = run_demo(tmp_path, frames=40, spacing=0.5, quiet=True)
    assert r["frames"] == 40
    assert r["surface_columns"] > 1000
    assert r["surface_median_mm"] < 0.5  # one voxel
    for name in ("sweep.igs.mha", "volume.nrrd", "volume_accumulation.nrrd", "slice_axial.png"):
        assert (tmp_path / name).is_file()
    assert ev.io.read_png(tmp_path / "slice_axial.png").std() > 10


@pytest.mark.parametrize("dtype", [np.uint8, np.int8, np.uint16, np.int16, np.uint32, np.int32, np.float32, np.float64])
@pytest.mark.parametrize("plus", [False, True])
def test_pixel_types(dtype, plus):
    images, mats = _sphere_sweep(n=8)
    vals = images.astype(np.float64)
    if dtype == np.int8:
        vals = vals / 2 - 60  # 20, 200 -> -50, 40
    elif np.issubdtype(dtype, np.signedinteger):
        vals = vals - 60
    images = vals.astype(dtype)
    r = ev.VolumeReconstructor(0.5, plus_compatible=plus)
    r.insert_many(images, mats)
    vol = r.volume()
    assert vol.data.dtype == dtype
    hit = vol.accumulation > 0
    # every reached voxel holds a mean of the two pixel values present (20 and 200, shifted)
    lo, hi = vals.min(), vals.max()
    assert hit.sum() > 1000
    assert vol.data[hit].min() >= lo - 1 and vol.data[hit].max() <= hi + 1
    assert np.isclose(np.median(vol.data[hit].astype(float)), lo, atol=1)


def test_multicomponent_frames():
    images, mats = _sphere_sweep(n=8)
    rgb = np.stack([images, images // 2, 255 - images], axis=-1)
    r = ev.VolumeReconstructor(0.5)
    r.insert_many(rgb, mats)
    vol = r.volume()
    assert vol.data.shape[-1] == 3
    grey = ev.VolumeReconstructor(0.5)
    grey.insert_many(images, mats)
    np.testing.assert_array_equal(vol.data[..., 0], grey.volume().data)


@pytest.mark.parametrize("plus", [False, True])
def test_importance_mask_weights_pixels(plus):
    """Two frames on the same plane: the left half of the mask weighs 255, the right half 0,
    so the right half of the second frame never counts and IMPORTANCE gives the first."""
    m = np.eye(4)
    mask = np.zeros((4, 8), np.uint8)
    mask[:, :4] = 255
    r = ev.VolumeReconstructor(
        1.0,
        origin=[0, 0, 0],
        dimensions=[8, 4, 1],
        compounding="importance",
        importance_mask=mask,
        plus_compatible=plus,
    )
    r.insert(np.full((4, 8), 100, np.uint8), m)
    vol = r.volume()
    assert (vol.data[0, :, :4] == 100).all() and (vol.accumulation[0, :, 4:] == 0).all()
    r.insert(np.full((4, 8), 200, np.uint8), m)
    vol = r.volume()
    assert (vol.data[0, :, :4] == 150).all()  # equal weights: the mean
    assert (vol.accumulation[0, :, 4:] == 0).all()
    with pytest.raises(ValueError, match="importance_mask must have shape"):
        ev.VolumeReconstructor(
            1.0, origin=[0, 0, 0], dimensions=[8, 4, 1], compounding="importance", importance_mask=mask
        ).insert(np.zeros((5, 8), np.uint8), m)
