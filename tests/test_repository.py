import numpy as np
import pytest

import echovox as ev
from echovox import transforms as tf
from echovox.repository import split_transform_name


def test_name_parsing():
    assert split_transform_name("ToolToTracker") == ("Tool", "Tracker")
    assert split_transform_name("ProbeToTrackerTransform") == ("Probe", "Tracker")
    assert split_transform_name("IdentityToIdentity") == ("Identity", "Identity")
    with pytest.raises(ValueError, match="FromToTo"):
        split_transform_name("probe_to_tracker")


def test_image_to_reference_chain_single_and_trajectory():
    rng = np.random.default_rng(0)
    image_to_probe = np.diag([0.2, 0.2, 0.2, 1.0])
    probe = tf.from_rotvec(rng.normal(size=(6, 3)), rng.normal(size=(6, 3)) * 100)
    reference = tf.from_rotvec(rng.normal(size=(6, 3)), rng.normal(size=(6, 3)) * 100)
    valid = np.array([1, 1, 0, 1, 1, 1], bool)
    repo = ev.TransformRepository()
    repo.set("ImageToProbe", image_to_probe)
    repo.set("ProbeToTracker", probe, valid)
    repo.set("ReferenceToTracker", reference)
    got, ok = repo.get("ImageToReference")
    expect = tf.compose(tf.invert(reference), probe, image_to_probe)
    np.testing.assert_allclose(got, expect, atol=1e-10)
    assert ok.tolist() == valid.tolist()
    back, ok2 = repo.get("ReferenceToImage")
    np.testing.assert_allclose(np.matmul(back, got), np.tile(np.eye(4), (6, 1, 1)), atol=1e-9)
    single = ev.TransformRepository()
    single.set("ImageToProbe", image_to_probe)
    single.set("ProbeToTracker", probe[0])
    m, ok = single.get("ImageToTracker")
    assert m.shape == (4, 4) and ok is True


def test_loops_lengths_and_missing():
    repo = ev.TransformRepository()
    repo.set("AToB", np.eye(4))
    repo.set("BToC", np.eye(4))
    with pytest.raises(ValueError, match="loop"):
        repo.set("AToC", np.eye(4))
    repo.set("CToB", tf.from_rotvec([0, 0, 0], [1, 0, 0]))  # updates the same edge, inverted
    np.testing.assert_allclose(repo.get("BToC")[0][:3, 3], [-1, 0, 0])
    with pytest.raises(KeyError, match="no chain"):
        repo.get("AToD")
    repo.set("DToC", np.tile(np.eye(4), (3, 1, 1)))
    with pytest.raises(ValueError, match="3"):
        repo.set("EToD", np.tile(np.eye(4), (4, 1, 1)))
    repo.remove("BToC")
    assert not repo.has("AToC")
    with pytest.raises(ValueError, match="not finite but marked valid"):
        repo.set("XToY", np.full((4, 4), np.nan))
    repo.set("XToY", np.full((4, 4), np.nan), valid=False)
    assert repo.get("XToY")[1] is False


def test_from_a_real_sequence(plus_images):
    seq = ev.io.read_sequence(plus_images / "SpinePhantomFreehand.igs.mha")
    repo = ev.TransformRepository()
    repo.set_from_sequence(seq)
    probe_to_ref, valid = repo.get("ProbeToReference")
    expect = np.matmul(np.linalg.inv(seq.transforms["ReferenceToTracker"]), seq.transforms["ProbeToTracker"])
    np.testing.assert_allclose(probe_to_ref, expect, atol=1e-9)
    np.testing.assert_array_equal(
        valid, seq.transform_valid["ProbeToTracker"] & seq.transform_valid["ReferenceToTracker"]
    )
    # a chain through the stylus is invalid wherever the stylus is
    _, v = repo.get("StylusToProbe")
    assert (v <= seq.transform_valid["StylusToTracker"]).all()
