"""echovox.view and `echovox view`: the PNG's panels show the slices' voxels where its boxes say,
its labels sit where they belong; the HTML page, opened in a real headless Chromium, redraws the
slice a moved slider asks for, voxel for voxel; on echovox's demo volume and PLUS's reference."""

import re
import subprocess
import sys

import numpy as np
import pytest

import echovox as ev
from browser import chromium, open_page
from echovox.demo.samples import sample_sequence

pytest.importorskip("matplotlib")


def synthetic(direction=None):
    rng = np.random.default_rng(3)
    data = rng.integers(0, 256, size=(12, 16, 20)).astype(np.uint8)  # (k, j, i)
    return ev.io.Volume(data, origin=[-10.0, 5.0, 30.0], spacing=[0.5, 0.8, 1.2], direction=direction)


def expected_grey(values, lo, hi):
    """matplotlib's grey map: 256 levels, level = floor((v - lo) / (hi - lo) * 256) clipped."""
    f = (np.asarray(values, float) - lo) / (hi - lo)
    return np.clip(np.floor(f * 256), 0, 255)


def cell_centres(picture, name, image):
    """The pixel (x, y) of the centre of each of ``image``'s cells in the panel (rows as drawn)."""
    x0, y0, x1, y1 = picture.panels[name]
    rows, cols = image.shape
    xs = np.floor(x0 + (np.arange(cols) + 0.5) * (x1 - x0) / cols).astype(int)
    ys = np.floor(y0 + (np.arange(rows) + 0.5) * (y1 - y0) / rows).astype(int)
    return xs, ys


def panel_samples(picture, name, image):
    """The picture's pixels at the centres of ``image``'s cells (rows top to bottom as drawn)."""
    xs, ys = cell_centres(picture, name, image)
    return picture.pixels[ys[:, None], xs[None, :]]


def near_a_label(picture, name, image, margin=2):
    """Cells whose centre is inside one of the panel's labels' boxes (or ``margin`` px from one)."""
    xs, ys = cell_centres(picture, name, image)
    near = np.zeros((len(ys), len(xs)), bool)
    for x0, y0, x1, y1 in picture.label_boxes[name].values():
        near |= ((ys[:, None] >= y0 - margin) & (ys[:, None] <= y1 + margin)) & (
            (xs[None, :] >= x0 - margin) & (xs[None, :] <= x1 + margin)
        )
    return near


def drawn(vol, name, at):
    """The panel's image in drawing order (top row first)."""
    img = ev.view.geometry.slice_of(vol, name, at)
    return img if ev.view.geometry.PANELS[name][4] else img[::-1]


def check_pixels(picture, vol, names=("axial", "coronal", "sagittal", "mip")):
    lo, hi = picture.window
    for name in names:
        img = drawn(vol, name, picture.at)
        got = panel_samples(picture, name, img)
        want = expected_grey(img, lo, hi)
        grey = (got[..., 0] == got[..., 1]) & (got[..., 1] == got[..., 2])
        match = grey & (np.abs(got[..., 0].astype(int) - want) <= 1)
        # what does not match is under the overlays: the dashed cut lines and letters (coloured), the
        # scale bar and its label (white, their smoothed edges grey)
        assert np.all(match | ~grey | near_a_label(picture, name, img)), name
        assert match.mean() > 0.8, (name, match.mean())  # the cut lines run through a row and a column


def test_png_slices_pixels_and_labels(tmp_path):
    vol = synthetic()
    pic = ev.view.slices(vol, point=[-8.0, 9.0, 36.0], output=tmp_path / "v.png")
    assert pic.at == (4, 5, 5)
    assert (ev.io.read_png(tmp_path / "v.png") == pic.pixels).all()
    check_pixels(pic, vol)
    # the letters of an LPS volume: R left and L right everywhere; A above P (axial), S above I
    for name, (left, right, top, bottom) in {
        "axial": ("R", "L", "A", "P"),
        "coronal": ("R", "L", "S", "I"),
        "sagittal": ("A", "P", "S", "I"),
        "mip": ("R", "L", "A", "P"),
    }.items():
        lab = pic.labels[name]
        x0, y0, x1, y1 = pic.panels[name]
        (lx, ly), (rx, ry) = lab[f"left:{left}"], lab[f"right:{right}"]
        (tx, ty), (bx, by) = lab[f"top:{top}"], lab[f"bottom:{bottom}"]
        assert x0 <= lx < (x0 + x1) / 2 < rx <= x1 and abs(ly - ry) < 1, name
        assert y0 <= ty < (y0 + y1) / 2 < by <= y1 and abs(tx - bx) < 1, name
        scale = [k for k in lab if k.startswith("scale:")]
        assert "scale bar" in lab
        assert len(scale) == 1 and scale[0].endswith(" mm")
        sx, sy = lab[scale[0]]
        assert x0 <= sx < (x0 + x1) / 2 and y0 <= sy <= y1
    # the boxes keep millimetres square: width / height as the extents'
    for name, (x0, y0, x1, y1) in pic.panels.items():
        left, right, bottom, top = pic.extents[name]
        assert (x1 - x0) / (y1 - y0) == pytest.approx(abs(right - left) / abs(top - bottom), rel=0.03)


def test_letters_follow_the_direction():
    flipped = synthetic(direction=np.diag([-1.0, 1.0, -1.0]))
    pic = ev.view.slices(flipped)
    assert {"left:L", "right:R", "top:A", "bottom:P"} <= set(pic.labels["axial"])
    assert {"left:L", "right:R", "top:I", "bottom:S"} <= set(pic.labels["coronal"])
    check_pixels(pic, flipped)


def test_mesh_drawn_where_it_cuts(tmp_path):
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=4, radius=5.0)
    vol = ev.io.Volume(np.zeros((30, 30, 30), np.uint8), origin=[-7.25, -7.25, -7.25], spacing=[0.5] * 3)
    pic = ev.view.slices(vol, point=[0.0, 0.0, 3.0], mesh=ball)
    x0, y0, x1, y1 = pic.panels["axial"]
    region = pic.pixels[y0:y1, x0:x1].astype(int)
    orange = (region[..., 0] > 200) & (region[..., 1] > 120) & (region[..., 1] < 200) & (region[..., 2] < 80)
    ys, xs = np.nonzero(orange)
    mm_per_px = 15.0 / (x1 - x0)
    r = np.hypot((xs + 0.5 - (x1 - x0) / 2) * mm_per_px, (ys + 0.5 - (y1 - y0) / 2) * mm_per_px)
    k = pic.at[2]
    z = -7.25 + k * 0.5
    assert len(r) > 50 and np.median(np.abs(r - np.sqrt(25 - z * z))) < 0.25
    alone = ev.view.mesh(ball)
    assert set(alone.panels) == {"axial", "coronal", "sagittal"}


def test_input_checks():
    vol = synthetic()
    with pytest.raises(TypeError, match="Volume"):
        ev.view.slices(np.zeros((3, 3, 3)))
    with pytest.raises(ValueError, match="3 finite numbers"):
        ev.view.slices(vol, point=[1, 2])
    with pytest.raises(ValueError, match="low < high"):
        ev.view.slices(vol, window=(5, 5))
    with pytest.raises(ValueError, match="triangles"):
        ev.view.slices(vol, mesh=ev.io.Mesh(np.zeros((3, 3)), np.array([[0, 1, 5]])))
    with pytest.raises(ValueError, match="frames must be 1 to 12"):
        ev.view.sequence(sample_sequence(), frames=0)


@pytest.fixture(scope="module")
def demo_volume(tmp_path_factory):
    from echovox.demo import run_demo

    out = tmp_path_factory.mktemp("demo")
    run_demo(out, frames=30, spacing=0.8, quiet=True)
    return out / "volume.nrrd"


def volumes(demo_volume, shared=None):
    out = [("demo", demo_volume)]
    if shared is not None:
        out.append(("plus", shared / "plus" / "TestImages" / "vtkVolumeReconstructorTestNNMEANvolumeRef.mha"))
    return out


def test_png_on_the_demo_and_plus_volumes(demo_volume, plus_images):
    for name, path in volumes(demo_volume, plus_images.parent.parent):
        vol = ev.io.read_volume(path)
        pic = ev.view.slices(vol)
        check_pixels(pic, vol)
        assert pic.at == tuple(n // 2 for n in vol.dimensions), name


def test_sequence_picture():
    seq = sample_sequence()
    pic = ev.view.sequence(seq, frames=4)
    assert len([p for p in pic.panels if p.startswith("frame ")]) == 4 and "path" in pic.panels
    title = next(iter(pic.labels["path"]))
    assert f"of {len(seq)} frames valid" in title


def page_slice(page, name):
    """The panel's drawn image region, read back from the page's canvas: (rows, cols, 4)."""
    box = page.evaluate(
        f"(() => {{ const d = echovox.panels[{name!r}]; const p = echovox.meta.panels_by_name[{name!r}];"
        " const px = d.ctx.getImageData(d.x0, d.y0, d.width, d.height);"
        " return [d.width, d.height, p.cols, p.rows, Array.from(px.data)]; })()"
    )
    w, h, cols, rows, flat = box
    img = np.array(flat, np.uint8).reshape(h, w, 4)
    xs = np.floor((np.arange(cols) + 0.5) * w / cols).astype(int)
    ys = np.floor((np.arange(rows) + 0.5) * h / rows).astype(int)
    return img[ys[:, None], xs[None, :]]


def page_letters(page):
    """How many yellow pixels each panel's canvas has around its letters' places (edge middles)."""
    return page.evaluate(
        "(() => { const out = {}; for (const [name, d] of Object.entries(echovox.panels)) {"
        " const px = d.ctx.getImageData(d.x0, d.y0, d.width, d.height).data; let n = 0;"
        " for (let k = 0; k < px.length; k += 4) if (px[k] > 200 && px[k + 1] > 150 && px[k + 2] < 140) n++;"
        " out[name] = n; } return out; })()"
    )


def move(page, axis, value):
    page.evaluate(
        f"(() => {{ const s = document.getElementById('slider-{axis}'); s.value = {value};"
        " s.dispatchEvent(new Event('input', {bubbles: true})); })()"
    )


def test_html_page_in_chromium(tmp_path, demo_volume, request):
    if chromium() is None:
        pytest.skip("Chromium not found: .ci/system-packages installs Debian's chromium")
    shared = request.getfixturevalue("shared_data") if ev.data.local_folder() else None
    for name, path in volumes(demo_volume, shared):
        vol = ev.io.read_volume(path)
        out = tmp_path / f"{name}.html"
        meta = ev.view.html_page(vol, out, title=name)
        text = out.read_text()
        assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text), "the page must not load anything"
        lo, hi = meta["window"]
        u8 = np.clip((vol.data.astype(float) - lo) / (hi - lo) * 255 + 0.5, 0, 255).astype(np.uint8)
        nx, ny, nz = vol.dimensions
        with open_page(out) as page:
            assert page.evaluate("echovox.at") == [nx // 2, ny // 2, nz // 2]
            letters = page_letters(page)
            assert letters and all(v > 40 for v in letters.values()), letters  # yellow where they are drawn
            page.evaluate("document.getElementById('overlays').click()")  # the image alone, as the user can
            assert not page.evaluate("document.getElementById('overlays').checked")
            for axis, value in (("k", nz // 3), ("j", 2 * ny // 3), ("i", nx // 4)):
                move(page, axis, value)
                at = page.evaluate("echovox.at")
                assert at["ijk".index(axis)] == value
                u = ev.io.Volume(u8, vol.origin, vol.spacing, vol.direction)
                for panel in ("axial", "coronal", "sagittal", "mip"):
                    got = page_slice(page, panel)
                    want = drawn(u, panel, tuple(at))
                    assert got.shape[:2] == want.shape, (name, panel)
                    bad = np.argwhere(got[..., 0] != want)
                    assert not len(bad), (
                        name,
                        axis,
                        panel,
                        len(bad),
                        bad[:5].tolist(),
                        got[..., 0][tuple(bad[:5].T)],
                        want[tuple(bad[:5].T)],
                    )
                    assert (got[..., 3] == 255).all()
            assert page.console_errors() == []
            labels = page.evaluate(
                "Array.from(document.querySelectorAll('.panel > div:first-child')).map(e => e.textContent)"
            )
            assert (
                labels[0].startswith("axial (k): k = ")
                and f"({vol.origin[2] + at[2] * vol.spacing[2]:.1f} mm)" in labels[0]
            )


def cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "echovox", *args], capture_output=True, text=True, timeout=300, cwd=cwd
    )


def test_cli_view(tmp_path, demo_volume):
    seq = tmp_path / "s.igs.mha"
    ev.io.write_sequence(seq, sample_sequence())
    r = cli("view", str(demo_volume), cwd=tmp_path)
    assert r.returncode == 0 and (tmp_path / "volume.png").is_file(), r.stderr
    r = cli(
        "view", str(demo_volume), "--html", "--point", "0,0,0", "--window", "0,200", "--output", "v.html", cwd=tmp_path
    )
    assert r.returncode == 0 and "wrote v.html" in r.stdout, r.stderr
    r = cli("view", str(seq), "--frames", "3", cwd=tmp_path)
    assert r.returncode == 0 and (tmp_path / "s.png").is_file(), r.stderr
    r = cli("view", str(seq), "--html", cwd=tmp_path)
    assert r.returncode == 0 and (tmp_path / "s.html").is_file(), r.stderr
    for args, message in (
        (["view", str(demo_volume), "--point", "1,2"], "x,y,z in mm"),
        (["view", str(demo_volume), "--window", "5,1"], "low < high"),
        (["view", str(demo_volume), "--output", "v.jpg"], "unsupported file type"),
        (["view", str(seq), "--mesh", str(demo_volume)], "must be a volume"),
        (["view", str(tmp_path / "missing.nrrd")], "does not exist"),
        (["view", str(demo_volume), "--frames", "13"], "at most 12"),
    ):
        r = cli(*args, cwd=tmp_path)
        assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
