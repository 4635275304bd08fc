"""N-wire probe calibration: PLUS fCal's own recording and result (fCal_Test_Calibration_3NWires
with FreehandCalibration3NWires.results.xml), and rendered phantoms with a known ImageToProbe,
clean and as hard as a real scan (speckle, blur, clutter, missing wires)."""

import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest

import echovox.io as io
from echovox import transforms as tf
from echovox.calibration import WireSegmentation, nwire, nwire_validate, segment_wires
from echovox.io import TrackedSequence

PLUS_IMAGE_TO_PROBE = np.array(
    [
        [0.00183186, 0.0729281, -0.0100928, 11.1551],
        [-0.0777188, 0.00280788, 0.00822424, 45.9713],
        [0.008793, 0.00953226, 0.0747944, -7.35909],
        [0, 0, 0, 1],
    ]
)
CORNERS = np.array([[0, 0, 0, 1], [820, 0, 0, 1], [0, 616, 0, 1], [820, 616, 0, 1]], float)

PHANTOM_XML = """<PlusConfiguration version="2.1">
  <CoordinateDefinitions>
    <Transform From="Phantom" To="Reference" Matrix="{p2r}" />
  </CoordinateDefinitions>
  <Segmentation ApproximateSpacingMmPerPixel="0.08" ClipRectangleOrigin="10 10" ClipRectangleSize="620 460" />
  <PhantomDefinition><Description Name="test"/><Geometry>
    <Pattern Type="NWire">
      <Wire Name="1:a" EndPointFront="20.0 0.0 10.0" EndPointBack="20.0 40.0 10.0" />
      <Wire Name="2:b" EndPointFront="40.0 0.0 10.0" EndPointBack="25.0 40.0 10.0" />
      <Wire Name="3:c" EndPointFront="45.0 0.0 10.0" EndPointBack="45.0 40.0 10.0" />
    </Pattern>
    <Pattern Type="NWire">
      <Wire Name="4:d" EndPointFront="20.0 0.0 5.0" EndPointBack="20.0 40.0 5.0" />
      <Wire Name="5:e" EndPointFront="25.0 0.0 5.0" EndPointBack="45.0 40.0 5.0" />
      <Wire Name="6:f" EndPointFront="50.0 0.0 5.0" EndPointBack="50.0 40.0 5.0" />
    </Pattern>
    <Pattern Type="NWire">
      <Wire Name="7:g" EndPointFront="20.0 0.0 0.0" EndPointBack="20.0 40.0 0.0" />
      <Wire Name="8:h" EndPointFront="45.0 0.0 0.0" EndPointBack="25.0 40.0 0.0" />
      <Wire Name="9:i" EndPointFront="50.0 0.0 0.0" EndPointBack="50.0 40.0 0.0" />
    </Pattern>
  </Geometry></PhantomDefinition>
</PlusConfiguration>
"""


@pytest.fixture(scope="module")
def fcal(plus_images):
    config = plus_images.parent / "ConfigFiles" / "Testing" / "PlusDeviceSet_fCal_Sim_SpatialCalibration_1.2.xml"
    root = ET.parse(plus_images / "FreehandCalibration3NWires.results.xml").getroot()

    def frames(tag):
        pts, probe, ref = [], [], []
        for f in root.find(f".//{tag}").findall("Frame"):
            pts.append(
                [[float(v) for v in p.get("Position").split()[:2]] for p in f.find("SegmentedPoints").findall("Point")]
            )
            fields = {c.get("Name"): c.get("Value") for c in f.find("TrackedFrame").findall("CustomFrameField")}
            probe.append(np.array(fields["ProbeToTrackerTransform"].split(), float).reshape(4, 4))
            ref.append(np.array(fields["ReferenceToTrackerTransform"].split(), float).reshape(4, 4))
        return np.array(pts), np.array(probe), np.array(ref)

    stats = root.find(".//ReprojectionError3DStatistics").attrib
    wires = {w.get("Name"): w.attrib for w in root.find(".//ReprojectionError2DStatistics").findall("Wire")}
    return {
        "config": config,
        "sequence": io.read_sequence(plus_images / "fCal_Test_Calibration_3NWires.igs.mha"),
        "calibration": frames("CalibrationData"),
        "validation": frames("ValidationData"),
        "stats": stats,
        "wires": wires,
    }


def corner_distance(a, b):
    return np.linalg.norm((CORNERS @ (a - b).T)[:, :3], axis=1).max()


def test_plus_fcal_recording_calibrates_as_plus_does(fcal):
    seq = fcal["sequence"]
    plus_points = fcal["calibration"][0]
    assert len(seq) == len(plus_points) == 188
    # our own segmentation, against the points PLUS segmented in the same frames
    r = nwire(seq, fcal["config"])
    assert r.segmented.all()
    d = np.linalg.norm(r.points_px - plus_points, axis=2)
    assert np.median(d) < 0.15 and np.percentile(d, 95) < 0.3 and d.max() < 2.0
    # ImageToProbe within 0.5 mm of PLUS's result at the image corners, the error within 10 %
    assert corner_distance(r.image_to_probe, PLUS_IMAGE_TO_PROBE) < 0.05
    plus_error = float(fcal["stats"]["CalibrationMeanMm"])
    assert abs(r.reprojection_3d_mean - plus_error) < 0.01 * plus_error
    assert r.residuals.shape == (188, 3) and r.inliers.shape == (188, 3) and 0.9 < r.inliers.mean() < 1.0
    assert np.allclose(r.scales, np.linalg.norm(PLUS_IMAGE_TO_PROBE[:3, :2], axis=0), rtol=1e-3)
    # PLUS's own points give PLUS's own numbers: the method, not only the answer
    same = nwire(seq, fcal["config"], points_px=plus_points)
    assert corner_distance(same.image_to_probe, PLUS_IMAGE_TO_PROBE) < 1e-3
    assert abs(same.reprojection_3d_mean - plus_error) < 1e-4
    for k, name in enumerate(same.errors.wire_names):
        plus_mean = [float(v) for v in fcal["wires"][name]["CalibrationMeanPx"].split()]
        assert np.allclose(same.errors.wire_mean_px[k], plus_mean, atol=0.01)
    snippet = r.to_plus_config()
    assert snippet.startswith('<Transform From="Image" To="Probe" Matrix="')
    assert np.allclose(
        np.array(snippet.split('Matrix="')[1].split('"')[0].split(), float).reshape(4, 4), r.image_to_probe, atol=1e-6
    )


def test_plus_validation_frames_give_plus_validation_errors(fcal):
    pts, probe, ref = fcal["validation"]
    n = len(pts)
    seq = TrackedSequence(
        images=np.zeros((n, 0, 0), np.uint8),
        timestamps=np.arange(n) * 0.08,
        transforms={"ProbeToTracker": probe, "ReferenceToTracker": ref},
    )
    v = nwire_validate(seq, fcal["config"], PLUS_IMAGE_TO_PROBE, points_px=pts)
    assert abs(v.reprojection_3d_mean - float(fcal["stats"]["ValidationMeanMm"])) < 1e-3
    assert abs(v.reprojection_3d_std - float(fcal["stats"]["ValidationStdDevMm"])) < 1e-3
    for k, name in enumerate(v.wire_names):
        assert np.allclose(
            v.wire_mean_px[k], [float(x) for x in fcal["wires"][name]["ValidationMeanPx"].split()], atol=0.01
        )
        assert np.allclose(
            v.wire_std_px[k], [float(x) for x in fcal["wires"][name]["ValidationStdDevPx"].split()], atol=0.01
        )
    # our calibration from our segmentation validates as well as PLUS's
    ours = nwire(fcal["sequence"], fcal["config"])
    assert nwire_validate(seq, fcal["config"], ours, points_px=pts).reprojection_3d_mean < v.reprojection_3d_mean * 1.02
    with pytest.raises(ValueError, match="no images"):
        nwire_validate(seq, fcal["config"], ours)


# -- rendered phantoms ---------------------------------------------------------------------

IMAGE_TO_PROBE = tf.from_euler("xyz", [178.0, 3.0, -91.0], [12.0, 44.0, -6.0], degrees=True)
IMAGE_TO_PROBE[:3, 0] *= 0.081
IMAGE_TO_PROBE[:3, 1] *= 0.077
PHANTOM_TO_REFERENCE = tf.from_euler("zyx", [30.0, -20.0, 95.0], [10.0, 40.0, 90.0], degrees=True)


def render(config_path, n=40, hard=False, seed=0):
    """Frames of the test phantom: the image plane sweeps the wires with tilts of up to 8 deg;
    each wire is a bright blob where it crosses the plane. ``hard`` adds Rayleigh speckle, a
    defocus blur, reverberation tails under each wire, small bright clutter and a frame in
    eight with one wire missing."""
    rng = np.random.default_rng(seed)
    cfg = io.read_plus_config(config_path)
    ph = cfg.phantom
    h, w = 480, 640
    images = np.zeros((n, h, w), np.uint8)
    probe_to_tracker, truth = [], np.full((n, 9, 2), np.nan)
    reference_to_tracker = tf.from_euler("xyz", [10.0, -5.0, 40.0], [300.0, -20.0, 1000.0], degrees=True)
    yy, xx = np.mgrid[0:h, 0:w]
    for i in range(n):
        # image plane: u along phantom -x, v along phantom -z, through y = 8..32
        base = np.array([[-1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]).T
        tilt = tf.from_euler("xyz", rng.uniform(-8, 8, 3), degrees=True)[:3, :3]
        image_to_phantom = np.eye(4)
        image_to_phantom[:3, :3] = tilt @ base
        image_to_phantom[:3, 3] = [62.0 + rng.uniform(-4, 4), rng.uniform(8, 32), 24.0 + rng.uniform(-2, 2)]
        image_to_phantom[:3, 0] *= 0.081
        image_to_phantom[:3, 1] *= 0.077
        probe_to_phantom = image_to_phantom @ np.linalg.inv(IMAGE_TO_PROBE)
        probe_to_tracker.append(reference_to_tracker @ PHANTOM_TO_REFERENCE @ probe_to_phantom)
        phantom_to_image = np.linalg.inv(image_to_phantom)
        img = np.zeros((h, w))
        missing = rng.integers(9) if hard and i % 8 == 3 else -1
        for k, (f, b) in enumerate(zip(ph.front.reshape(-1, 3), ph.back.reshape(-1, 3))):
            fi = phantom_to_image[:3, :3] @ f + phantom_to_image[:3, 3]
            bi = phantom_to_image[:3, :3] @ b + phantom_to_image[:3, 3]
            t = fi[2] / (fi[2] - bi[2])
            u, v = fi[:2] + t * (bi[:2] - fi[:2])
            truth[i, k] = u, v
            if k == missing:
                continue
            # a wire echo: wider than deep, brighter on top
            blob = np.exp(-0.5 * (((xx - u) / 4.5) ** 2 + ((yy - v) / 2.5) ** 2))
            img += 230 * blob
            if hard:
                tail = np.exp(-0.5 * ((xx - u) / 3.0) ** 2) * np.exp(-np.clip(yy - v - 6, 0, None) / 4.0) * (yy > v + 6)
                img += 40 * tail
        if hard:
            for _ in range(25):  # speckle-sized clutter the opening removes
                cx, cy = rng.uniform(20, w - 20), rng.uniform(20, h - 20)
                img += 200 * np.exp(-0.5 * (((xx - cx) / 1.0) ** 2 + ((yy - cy) / 1.0) ** 2))
            img = cv2.GaussianBlur(img, (0, 0), 1.2)
            img = img * rng.rayleigh(0.8, img.shape) + rng.rayleigh(6.0, img.shape)
        images[i] = np.clip(img, 0, 255).astype(np.uint8)
    seq = TrackedSequence(
        images=images,
        timestamps=np.arange(n) * 0.05,
        transforms={
            "ProbeToTracker": np.array(probe_to_tracker),
            "ReferenceToTracker": np.broadcast_to(reference_to_tracker, (n, 4, 4)).copy(),
        },
    )
    return seq, truth


@pytest.fixture(scope="module")
def phantom_config(tmp_path_factory):
    p = tmp_path_factory.mktemp("nwire") / "phantom.xml"
    p.write_text(PHANTOM_XML.format(p2r=" ".join(f"{v:.17g}" for v in PHANTOM_TO_REFERENCE.reshape(-1))))
    return p


def test_rendered_phantom_gives_the_true_calibration(phantom_config):
    seq, truth = render(phantom_config, n=30)
    r = nwire(seq, phantom_config)
    assert r.segmented.all()
    assert np.abs(r.points_px - truth).max() < 0.1
    assert corner_distance(r.image_to_probe, IMAGE_TO_PROBE) < 0.02 and r.reprojection_3d_mean < 0.01
    assert np.allclose(r.scales, [0.081, 0.077], rtol=1e-3)


def test_hard_rendered_phantom_within_a_few_tenths(phantom_config):
    seq, truth = render(phantom_config, n=48, hard=True, seed=3)
    r = nwire(seq, phantom_config)
    lost = np.arange(48) % 8 == 3  # the frames with a missing wire cannot be used ...
    assert not r.segmented[lost].any() and r.segmented[~lost].all()  # ... and are left out, not mislabelled
    d = np.linalg.norm(r.points_px[~lost] - truth[~lost], axis=2)
    assert np.median(d) < 1.0 and d.max() < 2.5  # the reverberation tails pull the centroids down (as in fCal)
    assert corner_distance(r.image_to_probe, IMAGE_TO_PROBE) < 0.5
    for i in np.flatnonzero(lost):
        assert (
            segment_wires(
                seq.images[i],
                io.read_plus_config(phantom_config).phantom,
                WireSegmentation.from_plus(io.read_plus_config(phantom_config).segmentation),
            )
            is None
        )


def test_nwire_refuses_bad_input(phantom_config, tmp_path):
    seq, _ = render(phantom_config, n=12)
    with pytest.raises(ValueError, match="at least 10 frames"):
        nwire(seq, phantom_config, points_px=np.full((12, 9, 2), np.nan))
    with pytest.raises(ValueError, match=r"points_px must be \(frames"):
        nwire(seq, phantom_config, points_px=np.zeros((12, 6, 2)))
    with pytest.raises(TypeError, match="TrackedSequence"):
        nwire(np.zeros((3, 4, 4)), phantom_config)
    with pytest.raises(TypeError, match="config"):
        nwire(seq, 42)
    bare = tmp_path / "bare.xml"
    bare.write_text("<PlusConfiguration/>")
    with pytest.raises(ValueError, match="no PhantomDefinition"):
        nwire(seq, bare)
    no_reg = tmp_path / "noreg.xml"
    no_reg.write_text(PHANTOM_XML.replace('<Transform From="Phantom" To="Reference" Matrix="{p2r}" />', ""))
    with pytest.raises(ValueError, match="PhantomToReference"):
        nwire(seq, no_reg)
    with pytest.raises(ValueError, match="cannot resolve ProbeToPhantom"):
        nwire(TrackedSequence(images=seq.images, timestamps=seq.timestamps), phantom_config)
    with pytest.raises(ValueError, match="singular"):
        nwire_validate(seq, phantom_config, np.eye(4) * [1, 1, 0, 1])
    with pytest.raises(ValueError, match="spacing_mm"):
        WireSegmentation(spacing_mm=0)
    with pytest.raises(ValueError, match="clip_rectangle"):
        WireSegmentation(clip_rectangle=(0, 0, -5, 10))
    with pytest.raises(ValueError, match="image must be"):
        segment_wires(np.zeros((2, 3, 4, 5)), io.read_plus_config(phantom_config).phantom)


@pytest.mark.parametrize(
    "pattern, message",
    [
        ('<Pattern Type="NWire"><Wire EndPointFront="0 0 0" EndPointBack="0 40 0"/></Pattern>', "has 3 wires"),
        (
            '<Pattern Type="NWire"><Wire EndPointFront="0 0 0" EndPointBack="0 40 0"/><Wire EndPointFront="5 0 0" '
            'EndPointBack="9 40 3"/>'
            '<Wire EndPointFront="10 0 0" EndPointBack="10 40 0"/></Pattern>',
            "one plane",
        ),
        (
            '<Pattern Type="NWire"><Wire EndPointFront="0 0 0" EndPointBack="0 40 0"/><Wire EndPointFront="5 0 0" '
            'EndPointBack="9 40 0"/>'
            '<Wire EndPointFront="10 0 0" EndPointBack="14 40 0"/></Pattern>',
            "parallel",
        ),
        (
            '<Pattern Type="NWire"><Wire EndPointFront="0 0 nan" EndPointBack="0 40 0"/><Wire EndPointFront="5 0 0" '
            'EndPointBack="9 40 0"/>'
            '<Wire EndPointFront="10 0 0" EndPointBack="10 40 0"/></Pattern>',
            "non-finite",
        ),
        ('<Pattern Type="CIRS"/>', "only NWire"),
    ],
)
def test_phantom_definitions_that_are_not_n_wires_are_refused(tmp_path, pattern, message):
    p = tmp_path / "p.xml"
    p.write_text(
        f"<PlusConfiguration><PhantomDefinition><Geometry>{pattern}</Geometry></PhantomDefinition></PlusConfiguration>"
    )
    with pytest.raises(io.FormatError, match=message):
        io.read_plus_config(p)


def test_a_calibration_config_has_no_reconstruction(phantom_config):
    from echovox.volume import reconstruct

    cfg = io.read_plus_config(phantom_config)
    assert (
        not cfg.has_reconstruction
        and cfg.phantom.patterns == 3
        and cfg.segmentation["ApproximateSpacingMmPerPixel"] == 0.08
    )
    seq, _ = render(phantom_config, n=2)
    with pytest.raises(io.FormatError, match="no VolumeReconstruction"):
        reconstruct(seq, cfg)
